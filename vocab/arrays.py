"""Read-only numpy arrays, as the frozen dataclasses passed between stages hold them; a fast median and nonzero."""

from __future__ import annotations

import numpy as np


def readonly(array: np.ndarray) -> np.ndarray:
    """``array`` itself, made read-only."""
    array.setflags(write=False)
    return array


def frozen_finite(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A read-only float64 copy of ``value``.

    Raises:
        ValueError: When it is not finite or not of ``shape``.
    """
    array = np.array(value, dtype=np.float64)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be a finite array of shape {shape}, got {array.shape}")
    return readonly(array)


def median(values: np.ndarray):
    """The median of a 1-D array, equal to ``np.median``'s (the mean of the two middle values).

    Without numpy's overhead: a frame takes a few thousand medians of a few dozen values.
    """
    ordered = np.sort(values)
    n = ordered.size
    if n == 0:
        raise ValueError("median of an empty array")
    return (ordered[(n - 1) // 2] + ordered[n // 2]) / 2


def nonzero_rc(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of a 2-D mask's true elements, in raster order: ``np.nonzero``'s result.

    Through the flat index: numpy's 2-D nonzero takes 2.1 ms on a 480 x 640 mask a third true,
    this 0.4 ms, and a frame takes several.
    """
    if mask.ndim != 2:
        raise ValueError(f"nonzero_rc takes a 2-D mask, got {mask.ndim}-D")
    flat = np.flatnonzero(mask)
    rows = flat // mask.shape[1]
    return rows, flat - rows * mask.shape[1]
