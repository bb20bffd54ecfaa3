"""Run the detector over a clip and score its per-frame detections against the clip's truth."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from opal.app.scoring import CountRule, match_frame
from opal.clip import open_clip
from opal.detector import Detector, DetectorSettings
from opal.status import FrameError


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

    @property
    def precision(self) -> float:
        found = self.true_positives + self.false_positives
        return self.true_positives / found if found else 1.0

    @property
    def recall(self) -> float:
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

    def summary(self) -> str:
        return (f"P {self.precision:.3f} R {self.recall:.3f} (TP {self.true_positives} FP {self.false_positives} "
                f"FN {self.missed}) within 2 sigma {self.within_2_sigma:.3f} "
                f"frames with detections {self.frames_with_detections}/{self.frames}")


def score_detector(clip_path: str | Path, settings: DetectorSettings, *, rule: CountRule = CountRule(),
                   progress: Callable[[int, int], None] | None = None) -> DetectorScore:
    """Detect every frame of a clip (no tracking) and match the boxes to the truth at ``rule.iou``."""
    score = DetectorScore()
    with open_clip(clip_path) as clip:
        truth = clip.read_truth()
        heights = {r.id: r.size_m[2] for r in truth.rocks}
        by_frame = {f.frame: f for f in truth.frames}
        detector = Detector(clip.calibration, settings)
        for i, (frame, _t, pair) in enumerate(clip.iter_pairs()):
            score.frames += 1
            if isinstance(pair, FrameError):
                score.statuses[int(pair.code)] = score.statuses.get(int(pair.code), 0) + 1
                continue
            result = detector.detect(pair.left, pair.right)
            score.statuses[int(result.status)] = score.statuses.get(int(result.status), 0) + 1
            score.stereo_ms.append(result.timings_ms.stereo)
            score.total_ms.append(result.timings_ms.total)
            score.frames_with_detections += bool(result.detections)
            match = match_frame(np.array([d.box_px for d in result.detections], float).reshape(-1, 4),
                                by_frame[frame], heights, rule)
            score.true_positives += len(match.true_positives)
            score.false_positives += len(match.false_positives)
            score.missed += len(match.missed)
            distances = {r.id: r.distance_m for r in by_frame[frame].rocks}
            for index, rock_id in match.true_positives:
                d = result.detections[index]
                error = abs(d.distance_m - distances[rock_id])
                score.distance_error_m.append(error)
                score.sigma_ratio.append(error / d.distance_sigma_m)
            if progress is not None:
                progress(i + 1, len(clip))
    return score
