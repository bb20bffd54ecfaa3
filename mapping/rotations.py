"""Rotation helpers of the odometry filter: Exp and Log of rotation vectors, [v]x, a tilt from gravity."""

from __future__ import annotations

import cv2
import numpy as np


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """[v]x: the (3, 3) matrix of the cross product v x ."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def tilt_from_gravity(specific_force: np.ndarray, *, yaw: float) -> np.ndarray:
    """The rotation rover -> odometry frame with this heading whose up agrees with the accelerometer.

    At rest the accelerometer measures +g along the rover's up: f_rover = R^T (0, 0, g).
    Yaw, then pitch, then roll (intrinsic Z-Y-X).
    """
    f = specific_force / max(float(np.linalg.norm(specific_force)), 1e-9)
    pitch = float(np.arctan2(-f[0], np.hypot(f[1], f[2])))
    roll = float(np.arctan2(f[1], f[2]))
    return (
        exp_rotation(np.array([0.0, 0.0, yaw]))
        @ exp_rotation(np.array([0.0, pitch, 0.0]))
        @ exp_rotation(np.array([roll, 0.0, 0.0]))
    )


def exp_rotation(rotvec: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (OpenCV's Rodrigues: a tenth of scipy's cost here)."""
    return cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3, 1))[0]


def log_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) of a rotation matrix (OpenCV's Rodrigues)."""
    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()
