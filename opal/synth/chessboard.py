"""Chessboard views of the synthetic stereo pair, rendered through its exact lens model.

Each pixel's ray comes from OpenCV's own undistortion of that pixel, so the views obey the
same distortion model ``stereoCalibrate`` fits: a calibration run on them must give back the
calibration they were rendered with.
"""

from __future__ import annotations

import cv2
import numpy as np

from vocab.frames import rotation_x, rotation_y
from opal.calibration import StereoCalibration

SUPERSAMPLE = 3  # sub-pixel samples per axis: anti-aliased square edges


def _pixel_rays(K: np.ndarray, dist: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H * s, W * s, 3) unit-z rays of every sub-pixel sample, undistorted."""
    w, h = size
    offsets = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
    xs = (np.arange(w)[:, None] + offsets[None, :]).ravel()
    ys = (np.arange(h)[:, None] + offsets[None, :]).ravel()
    u, v = np.meshgrid(xs, ys)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    normalised = cv2.undistortPoints(pixels, K, dist, R=None, P=None,
                                     criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))
    xy = normalised.reshape(v.shape + (2,))
    return np.concatenate([xy, np.ones(v.shape + (1,))], axis=2)


def _render(rays: np.ndarray, R_camera_board: np.ndarray, t_camera_board: np.ndarray,
            board: tuple[int, int], square_m: float, rng: np.random.Generator, noise: float) -> np.ndarray:
    """One camera's view of the board plane (white border of one square round the pattern)."""
    normal = R_camera_board[:, 2]
    scale = (normal @ t_camera_board) / (rays @ normal)  # ray length to the plane
    hit = rays * scale[..., None] - t_camera_board
    local = hit @ R_camera_board  # board coordinates
    # squares: corner (0, 0) is an inner corner, so the pattern spans -1 .. cols squares
    i = np.floor(local[..., 0] / square_m)
    j = np.floor(local[..., 1] / square_m)
    cols, rows = board
    on_pattern = (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
    on_board = (i >= -2) & (i <= cols) & (j >= -2) & (j <= rows) & (scale > 0)
    value = np.where(on_board, 230.0, 60.0)
    value = np.where(on_pattern & ((i + j) % 2 == 0), 25.0, value)
    h, w = rays.shape[0] // SUPERSAMPLE, rays.shape[1] // SUPERSAMPLE
    image = value.reshape(h, SUPERSAMPLE, w, SUPERSAMPLE).mean(axis=(1, 3))
    image += rng.normal(0.0, noise, image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def render_chessboard_views(calibration: StereoCalibration, *, board: tuple[int, int] = (9, 6),
                            square_m: float = 0.025, views: int = 12, noise: float = 1.0,
                            seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Render ``views`` stereo pairs of a chessboard held 0.35-0.6 m before the cameras, tilted.

    Returns:
        (left, right) uint8 gray images of the calibration's size.
    """
    rng = np.random.default_rng(seed)
    size = calibration.image_size
    rays_left = _pixel_rays(calibration.K_left, calibration.dist_left, size)
    rays_right = _pixel_rays(calibration.K_right, calibration.dist_right, size)
    cols, rows = board
    centre = np.array([(cols - 1) * square_m / 2.0, (rows - 1) * square_m / 2.0, 0.0])
    pairs = []
    for _ in range(views):
        R = rotation_x(rng.uniform(-0.5, 0.5)) @ rotation_y(rng.uniform(-0.5, 0.5))
        distance = rng.uniform(0.35, 0.6)
        spread = 0.25 * distance
        target = np.array([rng.uniform(-spread, spread) + 0.02, rng.uniform(-spread, spread) * 0.7, distance])
        t = target - R @ centre  # x_left = R x_board + t
        left = _render(rays_left, R, t, board, square_m, rng, noise)
        right = _render(rays_right, calibration.R @ R, calibration.R @ t + calibration.T_m, board,
                        square_m, rng, noise)
        pairs.append((left, right))
    return pairs
