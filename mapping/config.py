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
    unseen_length_factor: float = 1.5  # a rock's unseen length, times its larger seen size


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
        if self.unseen_length_factor < 0:
            raise ValueError(f"unseen_length_factor: must be >= 0, got {self.unseen_length_factor}")


@dataclass(frozen=True, slots=True, kw_only=True)
class OdometryConfig:
    """Leg odometry and IMU attitude (SHRIMP-class rover, synth defaults measured alike)."""

    stride_m: float = 0.14  # ground per leg revolution at full grip
    slip: float = 0.06  # expected slip: the ground gives (1 - slip) of the stride
    slip_sigma: float = 0.03  # its spread, per stride: the along-track error grows with distance
    tilt_time_constant_s: float = 2.0  # complementary filter: the accelerometer corrects tilt this slowly
    gyro_noise_rad_s: float = 0.002
    turn_scale_sigma: float = 0.01  # gyro scale-factor uncertainty: heading error per radian turned
    max_gap_s: float = 0.5  # odometry older than this at a frame: the pose is predicted (status 12)
    standing_rev_per_s: float = 0.01  # leg motion below this is standing still (gyro bias estimation)

    def __post_init__(self) -> None:
        for name in ("stride_m", "tilt_time_constant_s", "max_gap_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not 0 <= self.slip < 0.5:
            raise ValueError(f"slip: must be in [0, 0.5), got {self.slip}")
        for name in ("slip_sigma", "gyro_noise_rad_s", "turn_scale_sigma", "standing_rev_per_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True, kw_only=True)
class MapConfig:
    """The persistent local rock map and the report's doubt rules."""

    behind_radius_m: float = 3.0  # rocks farther than this behind the rover are forgotten
    capacity: int = 256  # at most this many rocks, the farthest dropped first
    unknown_after_failed_frames: int = 5  # this many unusable frames in a row: the zone is unknown
    checkpoint_every_frames: int = 10

    def __post_init__(self) -> None:
        if self.behind_radius_m <= 0:
            raise ValueError(f"behind_radius_m: must be > 0, got {self.behind_radius_m}")
        if self.capacity < 1:
            raise ValueError(f"capacity: must be >= 1, got {self.capacity}")
        if self.unknown_after_failed_frames < 1:
            raise ValueError("unknown_after_failed_frames: must be >= 1")
        if self.checkpoint_every_frames < 1:
            raise ValueError("checkpoint_every_frames: must be >= 1")
