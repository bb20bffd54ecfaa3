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
            raise ValueError(f"corridor_half_width_m: must be > 0, got {self.corridor_half_width_m}")
        if self.sigma_margin < 0:
            raise ValueError(f"sigma_margin: must be >= 0, got {self.sigma_margin}")
        if self.unseen_length_factor < 0:
            raise ValueError(f"unseen_length_factor: must be >= 0, got {self.unseen_length_factor}")


@dataclass(frozen=True, slots=True, kw_only=True)
class OdometryConfig:
    """Leg and IMU odometry: the error-state Kalman filter's model.

    Leg and IMU odometry: the error-state Kalman filter's model (SHRIMP-class rover; the synth's
    defaults measured alike). Physical meaning and the reason for each value: configs/default.yaml.
    """

    stride_m: float = 0.14  # ground per leg revolution at full grip
    track_width_m: float = 0.16  # between the two sides' feet: the legs' differential turns into yaw by it
    slip: float = 0.06  # expected slip: the ground gives (1 - slip) of the stride
    slip_sigma: float = 0.03  # its spread, per stride: the along-track error grows with distance
    # the legs' heading wanders as the two sides' slips differ step by step: per sqrt(m) of leg travel
    legs_yaw_noise_rad_per_sqrt_m: float = 0.015
    legs_turn_scale_sigma: float = 0.06  # the legs' differential reads a turn (1 + k) times: k's spread
    legs_turn_scale_time_s: float = 10.0  # k changes as the gait does (walking, turning on the spot)
    gyro_noise_rad_s: float = 0.002  # white noise of one gyro reading
    gyro_bias_sigma_rad_s: float = 0.005  # the bias before any is learnt (after the start-up calibration)
    gyro_bias_walk_rad_s_per_sqrt_s: float = 2.0e-6  # bias instability: a random walk
    turn_scale_sigma: float = 0.01  # gyro scale-factor uncertainty: heading error per radian turned
    gravity_tilt_sigma_rad: float = 0.03  # tilt error of the accelerometer's mean over a window, walking
    gravity_correlation_s: float = 1.4  # the gait's jolts repeat: the readings of a window this long are one
    gate_probability: float = 0.999  # chi-square gate: beyond it an update is down-weighted (slip, jolts, bumps)
    max_gap_s: float = 0.5  # a log older than this at a frame: the pose is predicted (status 12)
    standing_rev_per_s: float = 0.01  # leg motion below this is standing still (zero-rate update)
    max_heading_sigma_rad: float = 0.047  # the heading's sigma above this: pose uncertain (status 13)

    def __post_init__(self) -> None:
        for name in (
            "stride_m",
            "track_width_m",
            "max_gap_s",
            "legs_turn_scale_time_s",
            "gravity_tilt_sigma_rad",
            "gravity_correlation_s",
            "gyro_noise_rad_s",
            "gyro_bias_sigma_rad_s",
            "max_heading_sigma_rad",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not 0 <= self.slip < 0.5:
            raise ValueError(f"slip: must be in [0, 0.5), got {self.slip}")
        if not 0 < self.gate_probability < 1:
            raise ValueError(f"gate_probability: must be in (0, 1), got {self.gate_probability}")
        for name in (
            "slip_sigma",
            "legs_yaw_noise_rad_per_sqrt_m",
            "legs_turn_scale_sigma",
            "gyro_bias_walk_rad_s_per_sqrt_s",
            "turn_scale_sigma",
            "standing_rev_per_s",
        ):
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
