"""The ``synth`` config section: motion, sensors and rendering of synthetic clips."""

from __future__ import annotations

import math
from dataclasses import dataclass

from opal.config import require


@dataclass(frozen=True, slots=True, kw_only=True)
class SynthConfig:
    """Tunables of the synthetic clip generator (the camera itself comes from ``camera``)."""

    step_m: float = 0.05  # walk between frames, as the rover photographs (thesis 4.2.1)
    video_fps: float = 10.0  # --video-rate: continuous walking filmed at this rate
    speed_m_s: float = 0.05  # so a frame every step_m / speed_m_s = 1 s
    turn_step_rad: float = math.radians(15.0)
    stand_s: float = 2.0  # standing still before the first frame (gyro bias can be learnt); 0: walking from it
    stride_m: float = 0.14  # per leg revolution at full grip
    track_width_m: float = 0.16
    slip_mean: float = 0.06
    slip_std: float = 0.03  # spread of a step's slip, common to both sides (the soil under the rover)
    # each side's own part of a step's slip: the feet of the two sides, 16 cm apart, stand on
    # nearly the same soil, so their slips move together and differ by this (a stone under one
    # foot). The two sides' difference is what makes the legs' heading wander
    slip_side_std: float = 0.01
    slip_max: float = 0.45  # a step's drawn slip is clipped to [0, this]
    bob_roll_rad: float = math.radians(2.5)
    bob_pitch_rad: float = math.radians(2.0)
    bob_height_m: float = 0.004
    heading_drift_rad_per_m: float = 0.03
    odometry_rate_hz: float = 20.0
    imu_rate_hz: float = 50.0
    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.004  # spread of the per-clip bias, per axis
    gyro_bias_uniform: bool = False  # true: each axis's bias uniform in +-gyro_bias_rad_s, else normal with that std
    log_clock_offset_s: float = 0.0  # the logs' clock is behind the camera's: rows are stamped t - this
    accel_noise_m_s2: float = 0.02
    gravity_m_s2: float = 1.62  # the Moon
    image_noise: float = 1.5
    lens_blur_px: float = 0.6
    exposure_gain: float = 900.0
    distortion_k1: float = -0.03
    right_yaw_rad: float = math.radians(0.15)  # right camera mis-alignment, exercises rectify
    right_roll_rad: float = math.radians(0.1)
    # rays a pixel per side: 1 casts one through the pixel's centre; 2 averages 2 x 2, as a
    # sensor integrates its pixel's area (fine shading and edges far away then do not alias;
    # the texture is filtered by footprint either way). Costs about 4.5x the rendering
    supersample: int = 1
    sun_elevation_rad: float = math.radians(20.0)
    sun_azimuth_rad: float = math.radians(135.0)  # behind-left of the start heading
    ambient: float = 0.03
    sky: str = "black"
    regolith_albedo: float = 0.12  # the ground's mean albedo (lunar maria 0.07-0.12, highlands to 0.2)
    regolith_contrast: float = 0.3  # relative amplitude of the ground's albedo texture
    rock_contrast: float = 0.45  # relative amplitude of a rock's surface texture
    vignetting: float = 0.0  # the lens' light falloff: the corners get 1 - this of the centre's
    jpeg_quality: int = 0  # 0: images as the sensor gives them; 1-100: through a JPEG camera
    # automatic exposure (the randomized scenes; the named ones keep exposure_gain): the image's
    # lower half, the ground's, at this share of full scale (linear), about 108 grey levels after
    # the gamma: the named scenes' fixed gain puts it near 0.45, so that +1 stop still leaves
    # most of the lit ground under saturation
    auto_exposure_target: float = 0.3

    def __post_init__(self) -> None:
        for name in ("step_m", "video_fps", "speed_m_s", "turn_step_rad", "stride_m",
                     "track_width_m", "odometry_rate_hz", "imu_rate_hz", "exposure_gain"):
            require(getattr(self, name) > 0, f"{name}: must be > 0, got {getattr(self, name)}")
        for name in ("stand_s", "slip_std", "slip_side_std", "bob_roll_rad", "bob_pitch_rad", "bob_height_m",
                     "heading_drift_rad_per_m", "gyro_noise_rad_s", "gyro_bias_rad_s",
                     "accel_noise_m_s2", "image_noise", "lens_blur_px", "ambient", "gravity_m_s2",
                     "regolith_contrast", "rock_contrast"):
            require(getattr(self, name) >= 0, f"{name}: must be >= 0, got {getattr(self, name)}")
        require(0 <= self.slip_mean < 0.5, f"slip_mean: must be in [0, 0.5), got {self.slip_mean}")
        require(0 < self.slip_max < 0.5, f"slip_max: must be in (0, 0.5), got {self.slip_max}")
        require(abs(self.distortion_k1) < 0.5, "distortion_k1: must be within +-0.5")
        require(1 <= self.supersample <= 4, f"supersample: must be in [1, 4], got {self.supersample}")
        require(0 < self.sun_elevation_rad < math.pi / 2,
                f"sun_elevation_rad: must be in (0, pi/2), got {self.sun_elevation_rad}")
        require(self.sky in ("black", "cloudy"), f"sky: must be black or cloudy, got {self.sky!r}")
        require(0 < self.regolith_albedo <= 1, f"regolith_albedo: must be in (0, 1], got {self.regolith_albedo}")
        require(0 <= self.vignetting < 1, f"vignetting: must be in [0, 1), got {self.vignetting}")
        require(0 <= self.jpeg_quality <= 100, f"jpeg_quality: must be in [0, 100], got {self.jpeg_quality}")
        require(0 < self.auto_exposure_target < 1,
                f"auto_exposure_target: must be in (0, 1), got {self.auto_exposure_target}")
