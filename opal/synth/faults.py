"""Faults injectable into any clip, named in truth.json per frame.

Each image fault is a pure function of the two 8-bit images (and what it needs of the scene);
frame-level faults (``drop``, ``corrupt``) act on the written files, ``odometry_gap`` on the log.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FAULTS = ("sky_glitch", "drop", "corrupt", "exposure_jump", "lens_flare", "dust", "odometry_gap")
ODOMETRY_GAP_S = (0.5, 2.5)  # the log misses this long before and after the fault's frame


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultPlan:
    """Which fault starts at which frame index; ``dust`` lasts from its frame to the end."""

    onsets: tuple[tuple[str, int], ...]

    def active(self, index: int, t_s: float, frame_times: np.ndarray) -> tuple[str, ...]:
        """Names of the faults affecting frame ``index`` (at ``t_s``)."""
        names = []
        for name, onset in self.onsets:
            if name == "dust" and index >= onset:
                names.append(name)
            elif name == "odometry_gap":
                t0 = frame_times[onset]
                if t0 - ODOMETRY_GAP_S[0] <= t_s <= t0 + ODOMETRY_GAP_S[1]:
                    names.append(name)
            elif index == onset:
                names.append(name)
        return tuple(dict.fromkeys(names))


def parse_faults(specs: list[str], n_frames: int, rng: np.random.Generator) -> FaultPlan:
    """Parse ``name`` or ``name@frame`` specs; a bare name gets a random frame after the first 3.

    Raises:
        ValueError: For an unknown name or a frame outside the clip.
    """
    onsets = []
    for spec in specs:
        name, _, at = spec.partition("@")
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r} (known: {', '.join(FAULTS)})")
        if at:
            try:
                frame = int(at)
            except ValueError:
                raise ValueError(f"fault {spec!r}: the frame after @ must be an integer") from None
        else:
            frame = int(rng.integers(min(3, n_frames - 1), n_frames))
        if not 0 <= frame < n_frames:
            raise ValueError(f"fault {spec!r}: frame {frame} is outside the clip's {n_frames} frames")
        onsets.append((name, frame))
    return FaultPlan(onsets=tuple(onsets))


def _textured_blob(shape: tuple[int, int], center: tuple[float, float], radii: tuple[float, float],
                   brightness: float, rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - center[0]) / radii[0]) ** 2 + ((yy - center[1]) / radii[1]) ** 2
    texture = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2.0) * 4.0
    return np.clip(1.0 - r2, 0.0, None) ** 0.5 * brightness * (1.0 + 0.35 * texture)


def add_sky_glitch(left: np.ndarray, right: np.ndarray, sky_mask: np.ndarray,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A bright, textured transient in the sky, offset between the views as if it were near.

    Like the thesis' cloud (figure 7.10): a fake disparity of 25-45 px, i.e. 0.45-0.8 m away.
    """
    h, w = left.shape[:2]
    rows = np.flatnonzero(sky_mask[:, w // 4: 3 * w // 4].mean(axis=1) > 0.5)
    v = float(rows.max() - 25) if rows.size and rows.max() > 40 else 30.0
    u = float(rng.uniform(0.4 * w, 0.75 * w))
    disparity = float(rng.uniform(25, 45))
    radii = (float(rng.uniform(50, 80)), float(rng.uniform(18, 28)))
    blob_left = _textured_blob((h, w), (u, v), radii, 170.0, rng)
    blob_right = np.roll(blob_left, -int(round(disparity)), axis=1)
    return _add(left, blob_left), _add(right, blob_right)


def add_lens_flare(left: np.ndarray, right: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Ghost discs and a streak along a line through the centre; each lens's own positions."""
    h, w = left.shape[:2]
    angle = rng.uniform(0, np.pi)
    out = []
    for image in (left, right):
        flare = np.zeros((h, w), np.float32)
        offset = rng.normal(0, 6, 2)
        direction = np.array([np.cos(angle), np.sin(angle)])
        for k, t in enumerate((-0.6, -0.25, 0.2, 0.5)):
            centre = np.array([w / 2, h / 2]) + t * 0.5 * w * direction + offset
            cv2.circle(flare, (int(centre[0]), int(centre[1])), int(12 + 10 * k), 60.0 + 20 * k, -1)
        p0 = (np.array([w / 2, h / 2]) - w * direction).astype(int)
        p1 = (np.array([w / 2, h / 2]) + w * direction).astype(int)
        cv2.line(flare, tuple(int(v) for v in p0), tuple(int(v) for v in p1), 90.0, 3)
        out.append(_add(image, cv2.GaussianBlur(flare, (0, 0), 3.0)))
    return out[0], out[1]


def add_dust(image: np.ndarray, center: tuple[float, float], radius_px: float) -> np.ndarray:
    """A smudge on one lens: a soft dark, blurred spot at a fixed place of that camera's image."""
    h, w = image.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    weight = np.exp(-(((xx - center[0]) ** 2 + (yy - center[1]) ** 2) / (2 * radius_px**2)))
    blurred = cv2.GaussianBlur(image, (0, 0), 4.0).astype(np.float32)
    mixed = (1 - weight) * image.astype(np.float32) + weight * 0.5 * blurred
    return np.clip(mixed, 0, 255).astype(np.uint8)


def exposure_factor(rng: np.random.Generator) -> float:
    """An exposure jump: the auto-exposure overshoots up or down for one frame."""
    return float(rng.choice([0.35, 2.5]))


def tear_frame(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A torn video frame (a decoding glitch): the lower part shifted and replaced by blocks."""
    torn = image.copy()
    h = image.shape[0]
    cut = int(rng.uniform(0.3, 0.7) * h)
    torn[cut:] = np.roll(torn[cut:], int(rng.integers(40, 200)), axis=1)
    torn[cut + (h - cut) // 2:] = 128
    return torn


def _add(image: np.ndarray, light: np.ndarray) -> np.ndarray:
    return np.clip(image.astype(np.float32) + light, 0, 255).astype(np.uint8)
