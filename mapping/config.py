"""Configuration sections of the ``mapping`` package."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True, kw_only=True)
class ZonesConfig:
    """Zone lines on the forward distance and the walking corridor (thesis 4.2.1).

    stop: 0.486 m danger line + 0.048 m stereo error; danger: the blind line + one worst-case
    0.14 m step; blind: the rock may be out of view.
    """

    stop_m: float = 0.534
    danger_m: float = 0.486
    blind_m: float = 0.346
    corridor_half_width_m: float = 0.15
    sigma_margin: float = 2.0

    def __post_init__(self) -> None:
        if not 0 < self.blind_m < self.danger_m < self.stop_m:
            raise ValueError(
                "stop_m: the zone lines must satisfy 0 < blind_m < danger_m < stop_m, got "
                f"blind {self.blind_m}, danger {self.danger_m}, stop {self.stop_m}"
            )
        if self.corridor_half_width_m <= 0:
            raise ValueError(
                f"corridor_half_width_m: must be > 0, got {self.corridor_half_width_m}"
            )
        if self.sigma_margin < 0:
            raise ValueError(f"sigma_margin: must be >= 0, got {self.sigma_margin}")
