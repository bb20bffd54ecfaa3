"""Run the detector over a clip and score its per-frame detections against the clip's truth.

With ``exact_disparity_maps``, the matcher is replaced by the disparity the renderer's depth maps
give (a clip synthesized with ``opal synth ... --depth``): what the stages after matching reach
when matching is perfect, which tells the matcher's losses from theirs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from opal.app.scoring.bands import DISTANCE_BANDS, HEIGHT_BANDS, band_of
from opal.app.scoring.matching import CountRule, match_frame
from opal.calibration import Rectification
from opal.clip import open_clip
from opal.detector import Detector, DetectorSettings
from opal.status import FrameError, InputError
from opal.stereo import Disparity


@dataclass(slots=True, kw_only=True)
class DetectorScore:
    """Per-frame detection counts over a clip, and distance errors of the true positives.

    sigma_ratio: each true positive's |distance error| / its reported sigma.
    distance_error_m: each true positive's |distance error|.
    """

    frames: int = 0
    frames_with_detections: int = 0
    true_positives: int = 0
    false_positives: int = 0
    missed: int = 0
    sigma_ratio: list[float] = field(default_factory=list)
    distance_error_m: list[float] = field(default_factory=list)
    statuses: dict[int, int] = field(default_factory=dict)
    stereo_ms: list[float] = field(default_factory=list)
    total_ms: list[float] = field(default_factory=list)
    # band name -> [found, counted] of the counted rocks
    by_height: dict[str, list[int]] = field(default_factory=dict)
    by_distance: dict[str, list[int]] = field(default_factory=dict)

    @property
    def precision(self) -> float:
        """Share of the detections that are rocks counted (1 with none)."""
        found = self.true_positives + self.false_positives
        return self.true_positives / found if found else 1.0

    @property
    def recall(self) -> float:
        """Share of the counted rocks detected (1 with none)."""
        counted = self.true_positives + self.missed
        return self.true_positives / counted if counted else 1.0

    @property
    def within_2_sigma(self) -> float:
        """Share of true positives whose distance error is inside the stereo error curve (2 sigma)."""
        return float(np.mean(np.asarray(self.sigma_ratio) <= 2.0)) if self.sigma_ratio else 1.0

    def merge(self, other: DetectorScore) -> None:
        """Add another clip's counts and errors to this score."""
        for name in ("frames", "frames_with_detections", "true_positives", "false_positives", "missed"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in ("sigma_ratio", "distance_error_m", "stereo_ms", "total_ms"):
            getattr(self, name).extend(getattr(other, name))
        for code, count in other.statuses.items():
            self.statuses[code] = self.statuses.get(code, 0) + count
        for mine, theirs in ((self.by_height, other.by_height), (self.by_distance, other.by_distance)):
            for name, (found, counted) in theirs.items():
                tally = mine.setdefault(name, [0, 0])
                tally[0] += found
                tally[1] += counted

    def count(self, height_m: float, distance_m: float, *, found: bool) -> None:
        """Tally one counted rock of a frame in its height and distance bands."""
        for tallies, value, bands in (
            (self.by_height, height_m, HEIGHT_BANDS),
            (self.by_distance, distance_m, DISTANCE_BANDS),
        ):
            band = band_of(value, bands)
            if band is not None:
                tally = tallies.setdefault(band[0], [0, 0])
                tally[0] += found
                tally[1] += 1

    def bands(self) -> str:
        """Recall per band of true height and of distance, e.g. 'recall by height: 3-5 cm 0.35 (38/110), ...'."""

        def line(tallies: dict[str, list[int]], bands: tuple[tuple[str, float, float], ...]) -> str:
            return ", ".join(
                f"{name} {tallies[name][0] / tallies[name][1]:.2f} ({tallies[name][0]}/{tallies[name][1]})"
                for name, _, _ in bands
                if name in tallies
            )

        return f"recall by height: {line(self.by_height, HEIGHT_BANDS)}; by distance: {line(self.by_distance, DISTANCE_BANDS)}"

    def summary(self) -> str:
        """One line: precision, recall, counts, distances within 2 sigma, frames with detections."""
        return (
            f"P {self.precision:.3f} R {self.recall:.3f} (TP {self.true_positives} FP {self.false_positives} "
            f"FN {self.missed}) within 2 sigma {self.within_2_sigma:.3f} "
            f"frames with detections {self.frames_with_detections}/{self.frames}"
        )


def exact_disparity(depth_m: np.ndarray, rectification: Rectification) -> np.ndarray:
    """The rectified left view's disparity from a depth map of the raw left camera.

    Each rectified pixel's ray is taken back to the raw camera, the depth is read there (the
    nearest raw pixel), the point is turned into the rectified frame, and d = f b / z.

    Args:
        depth_m: (H, W) float32 z of the raw left camera, metres, NaN where nothing was hit.

    Returns:
        (H, W) float32 disparity, NaN where the depth is NaN or the ray leaves the raw image.
    """
    h, w = depth_m.shape
    map_x, map_y = cv2.convertMaps(*rectification.map_left, cv2.CV_32FC1)
    raw_z = cv2.remap(
        depth_m.astype(np.float32),
        map_x,
        map_y,
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float("nan"),
    )
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    f, cx, cy = rectification.focal_px, rectification.cx_px, rectification.cy_px
    rays = np.stack([(u - cx) / f, (v - cy) / f, np.ones_like(u)], axis=-1)
    raw_rays = rays @ rectification.R_left  # R_left takes raw to rectified: R^T r, row-wise
    points_raw = raw_rays / raw_rays[..., 2:] * raw_z[..., None]
    z = points_raw @ rectification.R_left[2]
    return (f * rectification.baseline_m / z).astype(np.float32)


class _ExactMatcher:
    """Hands the detector the frame's exact disparity, confidence 1, instead of matching."""

    def __init__(self) -> None:
        self.disparity_px: np.ndarray | None = None

    def compute(self, left: np.ndarray, right: np.ndarray) -> Disparity:
        if self.disparity_px is None or self.disparity_px.shape != left.shape:
            raise ValueError(
                f"exact disparity {None if self.disparity_px is None else self.disparity_px.shape} "
                f"does not cover the pair {left.shape}"
            )
        return Disparity(disparity_px=self.disparity_px.copy(), confidence=np.ones_like(self.disparity_px))


def score_detector(
    clip_path: str | Path,
    settings: DetectorSettings,
    *,
    rule: CountRule = CountRule(),
    exact_disparity_maps: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> DetectorScore:
    """Detect every frame of a clip (no tracking) and match the boxes to the truth at ``rule.iou``.

    Args:
        exact_disparity_maps: Match nothing: feed the detector the disparity of the clip's depth
            maps (depth/NNNNNN.npy, from ``opal synth --depth``). The whole pair is handed over
            (no crop before matching); texture masks and everything after matching run as usual.

    Raises:
        InputError: ``exact_disparity_maps`` and the clip has no depth maps.
    """
    score = DetectorScore()
    depth_dir = Path(clip_path) / "depth"
    if exact_disparity_maps:
        if not depth_dir.is_dir():
            raise InputError(depth_dir, "no depth maps: synthesize the clip with `opal synth SCENARIO --depth`")
        settings = dataclasses.replace(settings, roi=dataclasses.replace(settings.roi, crop_before_matching=False))
    with open_clip(clip_path) as clip:
        truth = clip.read_truth()
        heights = {r.id: r.size_m[2] for r in truth.rocks}
        by_frame = {f.frame: f for f in truth.frames}
        exact = _ExactMatcher() if exact_disparity_maps else None
        detector = Detector(clip.calibration, settings, matcher=exact)
        for i, (frame, _t, pair) in enumerate(clip.iter_pairs()):
            score.frames += 1
            if isinstance(pair, FrameError):
                score.statuses[int(pair.code)] = score.statuses.get(int(pair.code), 0) + 1
                continue
            if exact is not None:
                depth_file = depth_dir / f"{frame:06d}.npy"
                if not depth_file.is_file():
                    raise InputError(depth_file, "depth map missing")
                exact.disparity_px = exact_disparity(np.load(depth_file), detector.rectification)
            result = detector.detect(pair.left, pair.right)
            score.statuses[int(result.status)] = score.statuses.get(int(result.status), 0) + 1
            score.stereo_ms.append(result.timings_ms.stereo)
            score.total_ms.append(result.timings_ms.total)
            score.frames_with_detections += bool(result.detections)
            match = match_frame(
                np.array([d.box_px for d in result.detections], float).reshape(-1, 4), by_frame[frame], heights, rule
            )
            score.true_positives += len(match.true_positives)
            score.false_positives += len(match.false_positives)
            score.missed += len(match.missed)
            distances = {r.id: r.distance_m for r in by_frame[frame].rocks}
            found = {rock_id for _, rock_id in match.true_positives}
            for rock_id in (*found, *match.missed):
                score.count(heights[rock_id], distances[rock_id], found=rock_id in found)
            for index, rock_id in match.true_positives:
                d = result.detections[index]
                error = abs(d.distance_m - distances[rock_id])
                score.distance_error_m.append(error)
                score.sigma_ratio.append(error / d.distance_sigma_m)
            if progress is not None:
                progress(i + 1, len(clip))
    return score
