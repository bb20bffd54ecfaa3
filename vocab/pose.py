"""The rover's pose at a frame and its uncertainty (the world: the rover frame at the first frame)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vocab.arrays import frozen_finite


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Pose:
    """The rover's pose at a frame: T_world_rover (4, 4) and its uncertainty.

    position_covariance_m2: (3, 3) of the rover's position in the world; yaw_variance_rad2 of
    its heading (a heading error swings far rocks sideways: the lever arm is added per rock).
    """

    T_world_rover: np.ndarray
    position_covariance_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    yaw_variance_rad2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_world_rover", frozen_finite(self.T_world_rover, (4, 4), "T_world_rover"))
        object.__setattr__(
            self, "position_covariance_m2", frozen_finite(self.position_covariance_m2, (3, 3), "position_covariance_m2")
        )
        if not (np.isfinite(self.yaw_variance_rad2) and self.yaw_variance_rad2 >= 0):
            raise ValueError(f"yaw_variance_rad2 must be >= 0, got {self.yaw_variance_rad2}")

    def to_rover(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points in the rover frame."""
        R, t = self.T_world_rover[:3, :3], self.T_world_rover[:3, 3]
        return (np.asarray(points_world, dtype=np.float64) - t) @ R
