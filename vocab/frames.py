"""Rigid transforms between the camera, rover and world frames (DESIGN.md conventions).

camera: OpenCV (x right, y down, z forward), origin at the left camera.
rover: x forward, y left, z up, origin on the ground under the left camera.
world: the rover frame at the clip's first frame.
A transform ``T_a_b`` is a (4, 4) float64 matrix mapping b-coordinates to a-coordinates.
"""

from __future__ import annotations

import numpy as np

# Axes of a level camera expressed in the rover frame (columns: camera x, y, z).
R_ROVER_CAMERA_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
R_ROVER_CAMERA_LEVEL.setflags(write=False)


def rotation_x(angle_rad: float) -> np.ndarray:
    """Return the (3, 3) rotation by ``angle_rad`` about +x."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle_rad: float) -> np.ndarray:
    """Return the (3, 3) rotation by ``angle_rad`` about +y."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle_rad: float) -> np.ndarray:
    """Return the (3, 3) rotation by ``angle_rad`` about +z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Return R = Rz(yaw) Ry(pitch) Rx(roll): the attitude of a body in its parent frame."""
    return rotation_z(yaw_rad) @ rotation_y(pitch_rad) @ rotation_x(roll_rad)


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Return the (4, 4) transform of a (3, 3) rotation and a (3,) translation."""
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    if rotation.shape != (3, 3) or translation.shape != (3,):
        raise ValueError(f"rotation must be (3, 3) and translation (3,), got {rotation.shape} and {translation.shape}")
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """Return ``T_b_a`` for a rigid (4, 4) transform ``T_a_b``."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    if T_a_b.shape != (4, 4):
        raise ValueError(f"T_a_b must be (4, 4), got {T_a_b.shape}")
    R = T_a_b[:3, :3]
    return make_transform(R.T, -R.T @ T_a_b[:3, 3])


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map (N, 3) points from frame b to frame a; returns (N, 3) float64."""
    points_b = np.asarray(points_b, dtype=np.float64)
    if points_b.ndim != 2 or points_b.shape[1] != 3:
        raise ValueError(f"points_b must be (N, 3), got {points_b.shape}")
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rover_camera_transform(
    *, height_m: float, pitch_rad: float = 0.0, roll_rad: float = 0.0, x_m: float = 0.0, y_m: float = 0.0
) -> np.ndarray:
    """Return ``T_rover_camera`` of a camera mounted at (x_m, y_m, height_m).

    The mount's pitch is about rover +y (positive looks down), its roll about rover +x.
    """
    R = rotation_x(roll_rad) @ rotation_y(pitch_rad) @ R_ROVER_CAMERA_LEVEL
    return make_transform(R, np.array([x_m, y_m, height_m]))


def yaw_of(T: np.ndarray) -> float:
    """Return the heading (rotation about +z) of a transform's x axis."""
    return float(np.arctan2(T[1, 0], T[0, 0]))
