"""Stereo calibration: the calibration.yaml file, and rectification maps built once from it.

The file follows OpenCV's ``stereoCalibrate`` convention: ``R`` and ``T_m`` map points from the
left camera's frame into the right camera's (``x_right = R @ x_left + T_m``), so a right
camera 40 mm to the right of the left one has ``T_m = [-0.040, 0, 0]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from opal import safe_io
from opal.config import CameraConfig, LimitsConfig
from opal.safe_io import describe
from opal.status import InputError
from vocab.frames import rover_camera_transform


def _frozen_array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (ValueError, TypeError):
        raise ValueError(f"{name} must be numbers of shape {shape}, got {describe(value)}") from None
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True, kw_only=True)
class Mount:
    """Where the left camera sits on the rover (rover frame: x forward, y left, z up).

    pitch_rad is a rotation about rover +y (positive looks down), roll_rad about rover +x.
    """

    height_m: float
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("height_m", "pitch_rad", "roll_rad", "x_m", "y_m"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"mount.{name} must be a finite number, got {describe(value)}")
        if not 0 < self.height_m <= 2.0:
            raise ValueError(f"mount.height_m must be in (0, 2], got {self.height_m}")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StereoCalibration:
    """Intrinsics, distortion and extrinsics of a stereo pair, and its mount on the rover.

    Attributes:
        image_size: (width, height) in pixels.
        K_left, K_right: (3, 3) float64 camera matrices, pixels.
        dist_left, dist_right: (5,) float64 distortion [k1, k2, p1, p2, k3].
        R: (3, 3) float64 rotation, left camera frame to right camera frame.
        T_m: (3,) float64 translation, left to right camera frame, metres.
        mount: The left camera's pose on the rover.
        reprojection_error_px: RMS error of the calibration, when known.
    """

    image_size: tuple[int, int]
    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T_m: np.ndarray
    mount: Mount
    reprojection_error_px: float | None = None

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise ValueError(f"image_size must be two positive integers, got {self.image_size}")
        for name, shape in (
            ("K_left", (3, 3)),
            ("K_right", (3, 3)),
            ("dist_left", (5,)),
            ("dist_right", (5,)),
            ("R", (3, 3)),
            ("T_m", (3,)),
        ):
            object.__setattr__(self, name, _frozen_array(getattr(self, name), shape, name))
        for name in ("K_left", "K_right"):
            K = getattr(self, name)
            if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0:
                raise ValueError(f"{name} must have positive focal lengths and K[2,2] = 1")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise ValueError("R must be a rotation matrix (orthonormal, det +1)")
        if not 0.001 <= float(np.linalg.norm(self.T_m)) <= 1.0:
            raise ValueError(f"T_m must be a baseline of 1 mm to 1 m, got {self.T_m.tolist()}")

    @property
    def baseline_m(self) -> float:
        """Distance between the two camera centres."""
        return float(np.linalg.norm(self.T_m))


def ideal_calibration(camera: CameraConfig) -> StereoCalibration:
    """Return the calibration of an ideal, distortion-free, aligned pair built from the config."""
    f = camera.focal_px
    w, h = camera.image_width_px, camera.image_height_px
    K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    return StereoCalibration(
        image_size=(w, h),
        K_left=K,
        dist_left=np.zeros(5),
        K_right=K,
        dist_right=np.zeros(5),
        R=np.eye(3),
        T_m=np.array([-camera.baseline_m, 0.0, 0.0]),
        mount=Mount(height_m=camera.height_m, pitch_rad=camera.pitch_rad, roll_rad=camera.roll_rad),
    )


def calibration_to_dict(calibration: StereoCalibration) -> dict[str, Any]:
    """Return the calibration as the plain data of calibration.yaml."""
    m = calibration.mount
    data: dict[str, Any] = {
        "image_size": list(calibration.image_size),
        "left": {"K": calibration.K_left.tolist(), "dist": calibration.dist_left.tolist()},
        "right": {"K": calibration.K_right.tolist(), "dist": calibration.dist_right.tolist()},
        "R": calibration.R.tolist(),
        "T_m": calibration.T_m.tolist(),
        "mount": {"height_m": m.height_m, "pitch_rad": m.pitch_rad, "roll_rad": m.roll_rad, "x_m": m.x_m, "y_m": m.y_m},
    }
    if calibration.reprojection_error_px is not None:
        data["reprojection_error_px"] = float(calibration.reprojection_error_px)
    return data


def calibration_from_dict(data: Any, *, source: str) -> StereoCalibration:
    """Build a calibration from calibration.yaml's data.

    Raises:
        InputError: Naming ``source`` and the key that is missing or wrong.
    """
    if not isinstance(data, dict):
        raise InputError(source, "calibration must be a mapping with image_size, left, right, R, T_m, mount")
    known = {"image_size", "left", "right", "R", "T_m", "mount", "reprojection_error_px"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(source, f"unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    for key in ("image_size", "left", "right", "R", "T_m", "mount"):
        if key not in data:
            raise InputError(source, f"missing key {key!r}")
    try:
        size = data["image_size"]
        if not (isinstance(size, list) and len(size) == 2 and all(type(v) is int for v in size)):
            raise ValueError(f"image_size must be [width, height] in pixels, got {describe(size)}")
        sides = {}
        for side in ("left", "right"):
            body = data[side]
            if not isinstance(body, dict) or set(body) != {"K", "dist"}:
                raise ValueError(f"{side} must be a mapping with exactly K and dist")
            sides[side] = body
        mount = data["mount"]
        if not isinstance(mount, dict):
            raise ValueError("mount must be a mapping {height_m, pitch_rad, roll_rad, x_m, y_m}")
        error = data.get("reprojection_error_px")
        if error is not None and (
            isinstance(error, bool) or not isinstance(error, int | float) or not math.isfinite(error) or error < 0
        ):
            raise ValueError(f"reprojection_error_px must be a number >= 0, got {describe(error)}")
        return StereoCalibration(
            image_size=(size[0], size[1]),
            K_left=sides["left"]["K"],
            dist_left=sides["left"]["dist"],
            K_right=sides["right"]["K"],
            dist_right=sides["right"]["dist"],
            R=data["R"],
            T_m=data["T_m"],
            mount=Mount(**mount),
            reprojection_error_px=None if error is None else float(error),
        )
    except (ValueError, TypeError) as exc:
        raise InputError(source, str(exc)) from None


def load_calibration(path: str | Path, *, limits: LimitsConfig | None = None) -> StereoCalibration:
    """Read calibration.yaml: a regular file within ``limits`` (the defaults when None).

    Raises:
        InputError: One line naming the file and what is wrong with it.
    """
    path = Path(path)
    limits = limits or LimitsConfig()
    data = safe_io.read_yaml(
        path,
        max_bytes=limits.max_yaml_bytes,
        max_depth=limits.max_nesting,
        max_nodes=limits.max_yaml_nodes,
        missing="calibration file not found",
    )
    calibration = calibration_from_dict(data, source=str(path))
    w, h = calibration.image_size
    if w * h > limits.max_image_pixels:
        raise InputError(
            path, f"image_size {w}x{h} is more than {limits.max_image_pixels} pixels (limits.max_image_pixels)"
        )
    return calibration


def save_calibration(calibration: StereoCalibration, path: str | Path) -> None:
    """Write calibration.yaml."""
    text = yaml.safe_dump(calibration_to_dict(calibration), sort_keys=False)
    Path(path).write_text(text, encoding="utf-8")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Rectification:
    """Undistort-and-rectify maps of one calibration, and the rectified camera geometry.

    Attributes:
        map_left, map_right: pairs of (H, W) maps for ``cv2.remap`` (int16 x/y, uint16 fraction).
        P_left, P_right: (3, 4) float64 rectified projection matrices.
        Q: (4, 4) float64 disparity-to-depth matrix.
        R_left, R_right: (3, 3) float64 rotations from each unrectified camera frame to its
            rectified one.
        focal_px: Rectified focal length, pixels.
        cx_px, cy_px: Rectified principal point of the left camera, pixels.
        baseline_m: Distance between the rectified camera centres, metres.
        image_size: (width, height).
    """

    map_left: tuple[np.ndarray, np.ndarray]
    map_right: tuple[np.ndarray, np.ndarray]
    P_left: np.ndarray
    P_right: np.ndarray
    Q: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    image_size: tuple[int, int]


def build_rectification(calibration: StereoCalibration) -> Rectification:
    """Build the rectification maps of a calibration (once per calibration, not per frame).

    Uses ``cv2.stereoRectify`` with ``alpha=0`` (only valid pixels, no black borders) and
    ``CALIB_ZERO_DISPARITY`` (both principal points aligned, so disparity 0 is at infinity).
    """
    size = calibration.image_size
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        calibration.K_left,
        calibration.dist_left,
        calibration.K_right,
        calibration.dist_right,
        size,
        calibration.R,
        calibration.T_m.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0.0,
    )
    map_left = cv2.initUndistortRectifyMap(calibration.K_left, calibration.dist_left, R1, P1, size, cv2.CV_16SC2)
    map_right = cv2.initUndistortRectifyMap(calibration.K_right, calibration.dist_right, R2, P2, size, cv2.CV_16SC2)
    for array in (*map_left, *map_right, P1, P2, Q, R1, R2):
        array.setflags(write=False)
    return Rectification(
        map_left=map_left,
        map_right=map_right,
        P_left=P1,
        P_right=P2,
        Q=Q,
        R_left=R1,
        R_right=R2,
        focal_px=float(P1[0, 0]),
        cx_px=float(P1[0, 2]),
        cy_px=float(P1[1, 2]),
        baseline_m=float(abs(P2[0, 3] / P2[0, 0])),
        image_size=size,
    )


def rectify_pair(left: np.ndarray, right: np.ndarray, rectification: Rectification) -> tuple[np.ndarray, np.ndarray]:
    """Undistort and rectify a stereo pair with precomputed maps.

    Args:
        left: (H, W) or (H, W, 3) uint8 left image.
        right: Right image of the same shape.
        rectification: Maps from :func:`build_rectification` for images of this size.

    Returns:
        The rectified (left, right) images, same shape and dtype as the inputs.
    """
    w, h = rectification.image_size
    if left.shape != right.shape:
        raise ValueError(f"left and right must have the same shape, got {left.shape} and {right.shape}")
    if left.shape[:2] != (h, w):
        raise ValueError(f"images must be {w}x{h} to match the calibration, got {left.shape[1]}x{left.shape[0]}")
    rect_left = cv2.remap(left, *rectification.map_left, cv2.INTER_LINEAR)
    rect_right = cv2.remap(right, *rectification.map_right, cv2.INTER_LINEAR)
    return rect_left, rect_right


def mount_transform(mount: Mount) -> np.ndarray:
    """Return ``T_rover_camera`` (4, 4) of the left camera from its mount."""
    return rover_camera_transform(
        height_m=mount.height_m, pitch_rad=mount.pitch_rad, roll_rad=mount.roll_rad, x_m=mount.x_m, y_m=mount.y_m
    )


def rectified_to_raw_pixels(
    points_px: np.ndarray, rectification: Rectification, calibration: StereoCalibration
) -> np.ndarray:
    """Map (N, 2) pixels of the rectified left image to the raw (distorted) left image."""
    points_px = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    rays = np.stack(
        [
            (points_px[:, 0] - rectification.cx_px) / rectification.focal_px,
            (points_px[:, 1] - rectification.cy_px) / rectification.focal_px,
            np.ones(points_px.shape[0]),
        ],
        axis=1,
    )
    raw_rays = rays @ rectification.R_left  # R_left^T applied to each row
    raw, _ = cv2.projectPoints(raw_rays, np.zeros(3), np.zeros(3), calibration.K_left, calibration.dist_left)
    return raw.reshape(-1, 2)


@dataclass(frozen=True, slots=True, kw_only=True)
class ChessboardCalibration:
    """The outcome of a chessboard calibration: the pair, its RMS error and the views used."""

    calibration: StereoCalibration
    rms_px: float
    views_used: int
    views_rejected: tuple[int, ...]  # indices where the board was not found in both images


def find_chessboard(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """(cols * rows, 1, 2) float32 sub-pixel inner corners, or None when the board is not found."""
    found, corners = cv2.findChessboardCorners(
        gray, board, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)


def calibrate_chessboard(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]], *, board: tuple[int, int], square_m: float, mount: Mount
) -> ChessboardCalibration:
    """Calibrate a stereo pair from chessboard views (OpenCV's corner search and stereoCalibrate).

    Each camera is calibrated alone first (k3 fixed at 0: a 65-degree lens needs k1, k2 and the
    tangential terms; k3 over-fits a dozen views), then both together with those intrinsics as
    the starting guess.

    Args:
        pairs: (left, right) 8-bit images, gray or BGR, all of one size.
        board: Inner corners (columns, rows).
        square_m: The side of one square.

    Raises:
        ValueError: Fewer than 3 views with the board found in both images, or mixed sizes.
    """
    if not pairs:
        raise ValueError("no views given")
    size = (pairs[0][0].shape[1], pairs[0][0].shape[0])
    objects, left_points, right_points, rejected = [], [], [], []
    template = board_corners_m(board, square_m)
    for index, (left, right) in enumerate(pairs):
        if left.shape[:2] != (size[1], size[0]) or right.shape[:2] != (size[1], size[0]):
            raise ValueError(f"view {index} is {left.shape[1]}x{left.shape[0]}, the first is {size[0]}x{size[1]}")
        gray = [img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) for img in (left, right)]
        corners = [find_chessboard(g, board) for g in gray]
        if corners[0] is None or corners[1] is None:
            rejected.append(index)
            continue
        objects.append(template)
        left_points.append(corners[0])
        right_points.append(corners[1])
    if len(objects) < 3:
        raise ValueError(
            f"the {board[0]}x{board[1]} board was found in both images of only "
            f"{len(objects)} of {len(pairs)} views; at least 3 are needed"
        )
    flags = cv2.CALIB_FIX_K3
    _, K_left, dist_left, _, _ = cv2.calibrateCamera(objects, left_points, size, None, None, flags=flags)
    _, K_right, dist_right, _, _ = cv2.calibrateCamera(objects, right_points, size, None, None, flags=flags)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-9)
    rms, K_left, dist_left, K_right, dist_right, R, T, _, _ = cv2.stereoCalibrate(
        objects,
        left_points,
        right_points,
        K_left,
        dist_left,
        K_right,
        dist_right,
        size,
        flags=cv2.CALIB_USE_INTRINSIC_GUESS | flags,
        criteria=criteria,
    )
    calibration = StereoCalibration(
        image_size=size,
        K_left=K_left,
        dist_left=dist_left.ravel()[:5],
        K_right=K_right,
        dist_right=dist_right.ravel()[:5],
        R=R,
        T_m=T.ravel(),
        mount=mount,
        reprojection_error_px=float(rms),
    )
    return ChessboardCalibration(
        calibration=calibration, rms_px=float(rms), views_used=len(objects), views_rejected=tuple(rejected)
    )


def board_corners_m(board: tuple[int, int], square_m: float) -> np.ndarray:
    """(cols * rows, 3) float32 inner-corner positions on the board plane z = 0, row by row."""
    cols, rows = board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32) * np.float32(square_m)
    return np.hstack([grid, np.zeros((grid.shape[0], 1), np.float32)])
