"""Configuration of the ``tracking`` package."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackerConfig:
    """Track lifecycle, gating and the static-landmark filter.

    A rock is confirmed after ``confirm_hits`` detections within ``confirm_window`` frames of
    its birth; a confirmed rock is lost after ``lost_after_misses`` expected-but-missed frames in
    a row and deleted after ``delete_after_misses``. Frames where it could not be seen (out of
    view, out of range, behind a nearer rock, a failed frame) count as neither.
    """

    gate_probability: float = 0.99  # chi-square gate on 3 degrees of freedom: 11.34
    process_noise_m_per_sqrt_s: float = 0.003  # a static rock; this absorbs slow odometry drift
    confirm_hits: int = 3
    confirm_window: int = 5
    lost_after_misses: int = 2
    delete_after_misses: int = 5
    merge_probability: float = 0.5  # two tracks closer than this chi-square quantile are one rock
    min_range_m: float = 0.35  # nearer, a rock's foot is below the view (blind line): no miss counts
    max_range_m: float = 2.5  # detections are not made farther (classify.max_range_m)
    miss_range_per_height: float = 20.0  # a rock h tall is missed only within h * this (5 cm: 1 m)
    fov_margin_rad: float = math.radians(3.0)  # a rock this close to the view's edge may be cut
    max_point_height_m: float = 0.6  # plausibility: a measured point higher above the ground is no rock
    min_point_height_m: float = -0.15  # ... or this far below it

    def __post_init__(self) -> None:
        if not 0 < self.gate_probability < 1:
            raise ValueError(f"gate_probability: must be in (0, 1), got {self.gate_probability}")
        if not 0 < self.merge_probability < 1:
            raise ValueError(f"merge_probability: must be in (0, 1), got {self.merge_probability}")
        if self.process_noise_m_per_sqrt_s < 0:
            raise ValueError("process_noise_m_per_sqrt_s: must be >= 0")
        if not 1 <= self.confirm_hits <= self.confirm_window:
            raise ValueError(f"confirm_hits: must be in [1, confirm_window], got {self.confirm_hits}")
        if not 1 <= self.lost_after_misses <= self.delete_after_misses:
            raise ValueError("lost_after_misses: must be in [1, delete_after_misses]")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError("min_range_m: must be in [0, max_range_m)")
        if self.miss_range_per_height <= 0:
            raise ValueError("miss_range_per_height: must be > 0")
        if self.fov_margin_rad < 0:
            raise ValueError("fov_margin_rad: must be >= 0")
        if not self.min_point_height_m < self.max_point_height_m:
            raise ValueError("min_point_height_m: must be below max_point_height_m")
