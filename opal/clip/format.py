"""The clip format's constants and types: layout, clip.yaml's info, frames.csv's times, image checks."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from opal import safe_io
from opal.config import LimitsConfig
from opal.safe_io import describe
from opal.status import FrameError
from vocab.arrays import readonly

CLIP_FORMAT = "opal-clip/1"
TRUTH_FORMAT = "opal-truth/1"
DEFAULT_LIMITS = LimitsConfig()


class StereoLayout(enum.Enum):
    """How a clip stores its stereo pairs."""

    PAIRS = "pairs"  # left/NNNNNN.png and right/NNNNNN.png
    SIDE_BY_SIDE = "side_by_side"  # stereo.mp4, left|right in one frame, as a StereoPi records


def check_image(image: np.ndarray | None, where: Path | str, size: tuple[int, int]) -> np.ndarray:
    """A decoded camera image, checked: 8-bit gray or BGR (BGRA made BGR) of ``size`` (w, h).

    Raises:
        FrameError: Code 20, naming ``where``: undecodable (None), not 8-bit, wrong shape or size.
    """
    if image is None:
        raise FrameError(where, "unreadable or corrupt image")
    if image.dtype != np.uint8:
        raise FrameError(where, f"image must be 8-bit, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise FrameError(where, f"image must be gray or BGR, got shape {image.shape}")
    w, h = size
    if image.shape[:2] != (h, w):
        raise FrameError(where, f"image is {image.shape[1]}x{image.shape[0]}, expected {w}x{h}")
    return image


PNG_SIGNATURE = safe_io.PNG_SIGNATURE
PNG_END = b"IEND\xaeB`\x82"  # the IEND chunk's type and CRC: the last 8 bytes of every PNG


def decode_image(data: bytes | np.ndarray, where: Path | str, size: tuple[int, int]) -> np.ndarray:
    """Decode a PNG or JPEG and check it (:func:`check_image`).

    Its header is read first: a width x height other than ``size`` (a decompression bomb of
    30000 x 30000 is 1.75 MB on the wire and 900 MB decoded) or other than 8 bits is refused
    before anything is decoded, and so is a PNG cut short (libpng would print on stderr).

    Raises:
        FrameError: Code 20, naming ``where``.
    """
    raw = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray)) else data
    if raw.size == 0:
        raise FrameError(where, "empty image file")
    tail = raw[-8:].tobytes()
    try:
        header = safe_io.read_image_header(memoryview(np.ascontiguousarray(raw)))
    except ValueError as exc:
        raise FrameError(where, str(exc)) from None
    w, h = size
    if (header.width_px, header.height_px) != (w, h):
        raise FrameError(
            where,
            f"image is {header.width_px}x{header.height_px}, expected {w}x{h} (read from its header; not decoded)",
        )
    if header.bit_depth != 8:
        raise FrameError(where, f"image must be 8-bit, its header says {header.bit_depth}-bit")
    if header.format == "png" and tail != PNG_END:
        raise FrameError(where, "truncated PNG (no end chunk)")
    return check_image(cv2.imdecode(raw, cv2.IMREAD_UNCHANGED), where, size)


@dataclass(frozen=True, slots=True, kw_only=True)
class ClipInfo:
    """The contents of clip.yaml."""

    name: str
    fps: float
    image_size: tuple[int, int]
    stereo: StereoLayout

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name must not be empty")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number, got {self.fps}")
        w, h = self.image_size
        if not (w > 0 and h > 0):
            raise ValueError(f"image_size must be positive, got {self.image_size}")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FrameTimes:
    """frames.csv. frame: (N,) int64 strictly increasing; t_s: (N,) float64 strictly increasing."""

    frame: np.ndarray
    t_s: np.ndarray

    def __post_init__(self) -> None:
        if self.frame.shape != self.t_s.shape or self.frame.ndim != 1:
            raise ValueError(f"frame and t_s must be (N,) alike, got {self.frame.shape}, {self.t_s.shape}")
        readonly(self.frame)
        readonly(self.t_s)


def finite_number(value: Any, where: str) -> float:
    """``value`` as a float.

    Raises:
        ValueError: When it is no finite number (a bool is none), naming ``where``.
    """
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {describe(value)}")
    return float(value)
