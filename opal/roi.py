"""Region of interest: the sky cut by a Canny horizon search, side and bottom bands (thesis 6.4)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from opal.config import RoiConfig


@dataclass(frozen=True, slots=True, kw_only=True)
class Roi:
    """Rows [top, bottom) and columns [left, right) of the rectified left image kept for matching.

    ``left`` and ``right`` cut the side margins, where the matching block hangs over the
    image's edge.
    """

    top: int
    bottom: int
    left: int
    right: int
    horizon_row: int  # first row of the ground (edge search), before the margin

    def __post_init__(self) -> None:
        if not (0 <= self.top < self.bottom and 0 <= self.left < self.right):
            raise ValueError(f"empty ROI: rows [{self.top}, {self.bottom}) columns [{self.left}, {self.right})")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the ROI."""
        return self.bottom - self.top, self.right - self.left


def find_horizon_row(gray: np.ndarray, *, config: RoiConfig) -> int:
    """Return the first row with scene edges: the horizon, or the top when there is no sky.

    A row counts when its Canny edges are spread over the image, not a speck of noise: the
    5th percentile over columns of each column's first edge row, so a tilted horizon (gait
    roll) counts at its highest point and a few noisy sky pixels do not.

    Args:
        gray: (H, W) uint8 rectified left image.
    """
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"gray must be (H, W) uint8, got {gray.shape} {gray.dtype}")
    edges = cv2.Canny(gray, config.canny_low, config.canny_high) > 0
    has_edge = edges.any(axis=0)
    if not has_edge.any():
        return 0
    first = np.argmax(edges, axis=0)[has_edge]
    if has_edge.mean() < 0.25:  # edges in a few columns only: no horizon to speak of
        return int(first.min())
    return int(np.percentile(first, 5))


def select_roi(gray: np.ndarray, *, config: RoiConfig) -> Roi:
    """Choose the region to match: below the horizon (minus a margin), inside the side bands.

    Args:
        gray: (H, W) uint8 rectified left image.
    """
    h, w = gray.shape
    horizon = find_horizon_row(gray, config=config)
    top = max(horizon - config.horizon_margin_px, 0)
    bottom = h - int(round(config.bottom_fraction * h))
    # the matcher pads its input, so only the side margin is cut (where a block hangs over the edge)
    left = min(config.side_margin_px, w - 1)
    right = w - config.side_margin_px
    if bottom - top < 16:  # the horizon at the bottom: nothing left to match but a sliver
        top = max(bottom - 16, 0)
    return Roi(top=top, bottom=bottom, left=left, right=max(right, left + 1), horizon_row=horizon)
