"""The rover's logs as the odometry reads them: leg revolutions and the IMU (DESIGN.md's clip format)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vocab.arrays import readonly


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class OdometryLog:
    """odometry.csv: (N,) float64 each; cumulative leg revolutions of each side's tripod."""

    t_s: np.ndarray
    left_rev: np.ndarray
    right_rev: np.ndarray

    def __post_init__(self) -> None:
        for name in ("t_s", "left_rev", "right_rev"):
            if getattr(self, name).shape != self.t_s.shape or self.t_s.ndim != 1:
                raise ValueError(f"{name} must be (N,) like t_s, got {getattr(self, name).shape}")
            readonly(getattr(self, name))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ImuLog:
    """imu.csv. t_s: (N,) float64; gyro_rad_s, accel_m_s2: (N, 3) float64, rover frame."""

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        for name in ("gyro_rad_s", "accel_m_s2"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"{name} must be ({n}, 3), got {getattr(self, name).shape}")
        for name in ("t_s", "gyro_rad_s", "accel_m_s2"):
            readonly(getattr(self, name))
