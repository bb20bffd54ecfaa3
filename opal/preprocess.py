"""Pre-processing: gray-scale, bilateral filter, CLAHE (thesis 6.2, OPAL-FUN-02)."""

from __future__ import annotations

import cv2
import numpy as np

from opal.config import PreprocessConfig


def to_gray(image: np.ndarray) -> np.ndarray:
    """Return a (H, W) uint8 gray image of a (H, W) or (H, W, 3) BGR uint8 image."""
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")


def preprocess_image(image: np.ndarray, *, config: PreprocessConfig) -> np.ndarray:
    """Gray-scale, then edge-preserving smoothing, then contrast-limited equalisation.

    Thesis 6.2 filters colour first and converts last; filtering the gray image is the same
    for matching at a third of the cost.

    Args:
        image: (H, W) or (H, W, 3) uint8.

    Returns:
        (H, W) uint8.
    """
    gray = to_gray(image)
    if config.bilateral_diameter_px > 0:
        gray = cv2.bilateralFilter(
            gray, config.bilateral_diameter_px, config.bilateral_sigma_color, config.bilateral_sigma_space_px
        )
    if config.clahe_clip_limit > 0:
        tiles = (config.clahe_tile_grid, config.clahe_tile_grid)
        gray = cv2.createCLAHE(clipLimit=config.clahe_clip_limit, tileGridSize=tiles).apply(gray)
    return gray
