"""3D points from disparity, and the stereo measurement covariance (thesis 2.3.7, eq. 7.3)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StereoGeometry:
    """The rectified left camera: pinhole intrinsics, baseline, and its pose on the rover.

    T_rover_camera: (4, 4) float64, rectified left camera frame to rover frame.
    """

    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    T_rover_camera: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        values = (self.focal_px, self.cx_px, self.cy_px, self.baseline_m)
        if not all(np.isfinite(values)) or self.focal_px <= 0 or self.baseline_m <= 0:
            raise ValueError(f"focal_px and baseline_m must be finite and > 0, got {values}")
        T = np.asarray(self.T_rover_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError("T_rover_camera must be a finite (4, 4) transform")
        T.setflags(write=False)
        object.__setattr__(self, "T_rover_camera", T)

    @property
    def focal_baseline(self) -> float:
        """F * b, pixel-metres: depth z = f b / d."""
        return self.focal_px * self.baseline_m


def reproject_points(
    u_px: np.ndarray, v_px: np.ndarray, disparity_px: np.ndarray, geometry: StereoGeometry
) -> np.ndarray:
    """Triangulate rectified pixels: (N,) u, v, disparity -> (N, 3) float64 camera-frame metres.

    A disparity <= 0 has no finite depth: its point is NaN (never a huge fake depth).
    """
    u_px, v_px, disparity_px = (np.asarray(a) for a in (u_px, v_px, disparity_px))
    if not (u_px.shape == v_px.shape == disparity_px.shape) or u_px.ndim != 1:
        raise ValueError(f"u, v, disparity must be (N,) alike, got {u_px.shape}, {v_px.shape}, {disparity_px.shape}")
    # computed in the output's columns: a frame has some 100,000 points, and the temporaries and
    # their stacking took five times as long
    points = np.empty((u_px.size, 3))
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(geometry.focal_baseline, disparity_px, out=z, dtype=np.float64)
    z[~(disparity_px > 0)] = np.nan
    for column, (pixel, centre) in enumerate(((u_px, geometry.cx_px), (v_px, geometry.cy_px))):
        axis = points[:, column]  # (u - cx) z / f
        np.subtract(pixel, centre, out=axis, dtype=np.float64)
        axis *= z
        axis /= geometry.focal_px
    return points


def transform_points(points_m: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N, 3) points through a (4, 4) rigid transform, as (N, 3) float64.

    ``cv2.transform``: numpy's ``points @ R.T`` with an inner dimension of 3 takes 4-8 ms for
    100,000 points here (OpenBLAS' gemm), this 0.1 ms.
    """
    points_m = np.ascontiguousarray(points_m, dtype=np.float64)
    if points_m.size == 0:
        return points_m.reshape(0, 3)
    return cv2.transform(points_m.reshape(-1, 1, 3), np.asarray(T, dtype=np.float64)[:3]).reshape(-1, 3)


def stereo_covariance(
    point_camera_m: np.ndarray,
    geometry: StereoGeometry,
    *,
    k_px: float,
    point_sigma_m: float = 0.0,
    pixel_sigma_px: float = 0.5,
) -> np.ndarray:
    """Covariance (3, 3) of a measured point: the Jacobian of (u, v, d) -> (x, y, z), plus a floor.

    The disparity error is ``k_px`` (thesis eq. 7.3: sigma_z = k z^2 / (f b)); the image
    coordinates carry ``pixel_sigma_px``. Depth error grows as z^2, lateral as z. A rock's
    measured point is not one fixed pixel but the middle of its front face, which wanders by
    ``point_sigma_m`` in every direction from frame to frame (isotropic, added).

    Args:
        point_camera_m: (3,) camera-frame point with z > 0.
    """
    x, y, z = (float(v) for v in point_camera_m)
    if not z > 0:
        raise ValueError(f"point_camera_m must have z > 0, got {point_camera_m}")
    f, fb = geometry.focal_px, geometry.focal_baseline
    d = fb / z
    # x = (u - cx) b / d, y = (v - cy) b / d, z = f b / d
    J = np.array([[z / f, 0.0, -x / d], [0.0, z / f, -y / d], [0.0, 0.0, -z / d]])
    S = np.diag([pixel_sigma_px**2, pixel_sigma_px**2, k_px**2])
    return J @ S @ J.T + point_sigma_m**2 * np.eye(3)


def stereo_sigma_m(distance_m, focal_baseline: float, *, k_px: float, point_sigma_m: float = 0.0):
    """The stereo error curve: sqrt((k z^2 / (f b))^2 + point_sigma^2) (thesis eq. 7.3 plus a floor).

    Args:
        distance_m: Depth z, metres: a float or an array of any shape (the result has its shape).
        focal_baseline: f b, pixels x metres.
    """
    return np.hypot(k_px * distance_m**2 / focal_baseline, point_sigma_m)


def distance_sigma_m(distance_m: float, geometry: StereoGeometry, *, k_px: float, point_sigma_m: float = 0.0) -> float:
    """The stereo error curve (:func:`stereo_sigma_m`) of a distance seen through ``geometry``."""
    return float(stereo_sigma_m(distance_m, geometry.focal_baseline, k_px=k_px, point_sigma_m=point_sigma_m))
