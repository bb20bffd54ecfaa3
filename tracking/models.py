"""Measurements, poses and the static-landmark Kalman filter of one rock."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vocab.arrays import frozen_finite
from vocab.pose import Pose


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Measurement:
    """One detection as the tracker sees it, in the rover frame.

    position_m: (3,) the measured point; covariance_m2: (3, 3) its covariance (the stereo
    covariance, depth error growing as z^2); box_px: [x0, y0, x1, y1] in the image, for reports;
    height_m, width_m: the rock's size.
    """

    position_m: np.ndarray
    covariance_m2: np.ndarray
    box_px: tuple[int, int, int, int] = (0, 0, 0, 0)
    height_m: float = 0.0
    width_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", frozen_finite(self.position_m, (3,), "position_m"))
        covariance = frozen_finite(self.covariance_m2, (3, 3), "covariance_m2")
        if np.abs(covariance - covariance.T).max() > 1e-12 or np.linalg.eigvalsh(covariance)[0] <= 0:
            raise ValueError("covariance_m2 must be symmetric positive definite")
        object.__setattr__(self, "covariance_m2", covariance)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PoseDoubt:
    """How uncertain the pose was when a rock was last measured from it (a track's mark).

    position_covariance_m2: (3, 3) world frame; yaw_variance_rad2: the heading's variance. Both
    since the world's origin (the first frame), as the pose carries them.
    """

    position_covariance_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    yaw_variance_rad2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "position_covariance_m2", frozen_finite(self.position_covariance_m2, (3, 3), "position_covariance_m2")
        )
        if not (np.isfinite(self.yaw_variance_rad2) and self.yaw_variance_rad2 >= 0):
            raise ValueError(f"yaw_variance_rad2 must be >= 0, got {self.yaw_variance_rad2}")

    @staticmethod
    def of(pose: Pose) -> PoseDoubt:
        """The doubt of ``pose``: its position covariance and heading variance."""
        return PoseDoubt(position_covariance_m2=pose.position_covariance_m2, yaw_variance_rad2=pose.yaw_variance_rad2)


def doubt_grown(marks: list[PoseDoubt], pose: Pose, points_world: np.ndarray) -> np.ndarray:
    """The pose's doubt grown since each mark, at each point: (N, 3, 3) world covariances.

    A rock measured from the pose of its mark sits, relative to the rover now, as uncertain as
    the odometry has become since: the position covariance's growth (its positive part) plus
    the heading variance's growth through the lever arm (a yaw error dpsi moves a point by
    e_z x (point - rover) dpsi, along the track and across it). Never negative: a pose that got
    surer since does not make a remembered rock surer.

    Args:
        marks: N pose doubts; pose: the pose now; points_world: (N, 3) the rocks, world frame.
    """
    n = len(marks)
    if n == 0:
        return np.zeros((0, 3, 3))
    points_world = np.asarray(points_world, dtype=np.float64).reshape(n, 3)
    grown = pose.position_covariance_m2[None] - np.array([m.position_covariance_m2 for m in marks])
    values, vectors = np.linalg.eigh(0.5 * (grown + grown.transpose(0, 2, 1)))
    grown = (vectors * np.maximum(values, 0.0)[:, None, :]) @ vectors.transpose(0, 2, 1)
    yaw = np.maximum(pose.yaw_variance_rad2 - np.array([m.yaw_variance_rad2 for m in marks]), 0.0)
    arm = points_world - pose.T_world_rover[:3, 3]
    lever = np.stack([-arm[:, 1], arm[:, 0], np.zeros(n)], axis=1)  # e_z x arm
    return grown + yaw[:, None, None] * lever[:, :, None] * lever[:, None, :]


def world_measurements(measurements: list[Measurement], pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """The measurements in the world frame: positions (N, 3) and covariances (N, 3, 3).

    The stereo covariance is rotated into the world, and that is all: a measurement is exact
    relative to the pose it was made from. The pose's doubt enters a track as it grows after
    (:func:`doubt_grown`), so the map follows the odometry's drift instead of averaging it.
    """
    if not measurements:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    R, t = pose.T_world_rover[:3, :3], pose.T_world_rover[:3, 3]
    positions = np.array([m.position_m for m in measurements]) @ R.T + t
    covariances = R @ np.array([m.covariance_m2 for m in measurements]) @ R.T
    return positions, 0.5 * (covariances + covariances.transpose(0, 2, 1))


class LandmarkFilter:
    """The Kalman filter of a static rock: the state is its world position, measured directly.

    F = H = I, so predict only adds Q and update is the textbook step with the Joseph form of
    the covariance, as filterpy's ``KalmanFilter`` computes them (tests/tracking compares the two
    over a sequence). Not filterpy itself: its package imports every module it has, and with
    them scipy.stats, 21 MB of the rover's memory for these few lines (docs/architecture.md).

    x: (3, 1) the position; P: (3, 3) its covariance; mahalanobis: sqrt(y^T S^-1 y) of the last
    update's innovation y (0 before any).
    """

    __slots__ = ("x", "P", "mahalanobis")

    def __init__(self, position_m: np.ndarray, covariance_m2: np.ndarray) -> None:
        self.x = np.asarray(position_m, dtype=np.float64).reshape(3, 1).copy()
        self.P = np.asarray(covariance_m2, dtype=np.float64).copy()
        self.mahalanobis = 0.0

    def predict(self, Q: np.ndarray) -> None:
        """The rock stays put; its position's doubt grows by ``Q``."""
        self.P = self.P + Q

    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        """Fuse a measurement ``z`` (3, 1) of covariance ``R`` (3, 3)."""
        y = z - self.x
        S_inv = np.linalg.inv(self.P + R)
        K = self.P @ S_inv
        self.x = self.x + K @ y
        I_K = _IDENTITY - K
        self.P = I_K @ self.P @ I_K.T + K @ R @ K.T
        self.mahalanobis = float(np.sqrt(max((y.T @ S_inv @ y).item(), 0.0)))

    def copy(self) -> LandmarkFilter:
        """An independent copy (a snapshot of the track)."""
        twin = LandmarkFilter(self.x, self.P)
        twin.mahalanobis = self.mahalanobis
        return twin


_IDENTITY = np.eye(3)
_IDENTITY.setflags(write=False)


def random_walk_noise(dt_s: float, noise_m_per_sqrt_s: float) -> np.ndarray:
    """Q of a static rock over ``dt_s``: its position variance grows as a random walk."""
    return _IDENTITY * (noise_m_per_sqrt_s**2 * max(dt_s, 0.0))  # a new array; np.eye per call cost more


def rock_footprint(
    front_xy: np.ndarray, view_xy: np.ndarray, width_m: float, height_m: float
) -> tuple[np.ndarray, float]:
    """The ground a rock covers, as a disc: (centre (2,), radius).

    The camera measures a rock's front face; how far it reaches back is not seen. Boulders are
    about as long as their larger seen size (width or height), so the rock is taken as a disc of
    that diameter behind its front, along the direction it was seen in (``view_xy``, unit).
    """
    size = max(width_m, height_m, 0.02)
    return np.asarray(front_xy, dtype=np.float64) + 0.5 * size * np.asarray(view_xy, dtype=np.float64), 0.5 * size
