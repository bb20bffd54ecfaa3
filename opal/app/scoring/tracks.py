"""Standard multi-object tracking metrics (CLEAR, Identity, HOTA) through TrackEval.

``trackeval`` (PyPI) runs on NumPy 2; it is a dev/analysis dependency, imported here only.
Input: per frame, the ground-truth ids and boxes and the tracker's ids and boxes; similarity is
box IoU. MOTP is reported as motmetrics does (mean 1 - IoU of the matches) beside TrackEval's
own (mean IoU).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from opal.cluster import box_iou


@dataclass(frozen=True, slots=True)
class FrameBoxes:
    """One frame: ids (N,) and boxes (N, 4) [x0, y0, x1, y1] of the truth and of the tracker."""

    gt_ids: np.ndarray
    gt_boxes: np.ndarray
    tracker_ids: np.ndarray
    tracker_boxes: np.ndarray


def tracking_metrics(frames: Sequence[FrameBoxes], *, iou: float = 0.5) -> dict[str, float]:
    """MOTA, MOTP, IDF1, HOTA and the counts (FP, FN, IDSW, Frag, MT, ML) over a sequence."""
    from trackeval.metrics import CLEAR, HOTA, Identity

    gt_map = {g: i for i, g in enumerate(sorted({int(v) for f in frames for v in f.gt_ids}))}
    tr_map = {t: i for i, t in enumerate(sorted({int(v) for f in frames for v in f.tracker_ids}))}
    data = {
        "num_timesteps": len(frames),
        "num_gt_ids": len(gt_map),
        "num_tracker_ids": len(tr_map),
        "num_gt_dets": int(sum(len(f.gt_ids) for f in frames)),
        "num_tracker_dets": int(sum(len(f.tracker_ids) for f in frames)),
        "gt_ids": [np.array([gt_map[int(v)] for v in f.gt_ids], dtype=int) for f in frames],
        "tracker_ids": [np.array([tr_map[int(v)] for v in f.tracker_ids], dtype=int) for f in frames],
        "similarity_scores": [box_iou(f.gt_boxes, f.tracker_boxes) for f in frames],
    }
    config = {"THRESHOLD": iou, "PRINT_CONFIG": False}
    clear = CLEAR(config).eval_sequence(data)
    identity = Identity(config).eval_sequence(data)
    hota = HOTA().eval_sequence(data)
    matches = clear["CLR_TP"]
    return {
        "MOTA": float(clear["MOTA"]),
        "MOTP": float(1.0 - clear["MOTP"]) if matches else float("nan"),  # motmetrics' (1 - IoU)
        "MOTP_iou": float(clear["MOTP"]),
        "IDF1": float(identity["IDF1"]),
        "HOTA": float(np.mean(hota["HOTA"])),
        "TP": int(matches),
        "FP": int(clear["CLR_FP"]),
        "FN": int(clear["CLR_FN"]),
        "IDSW": int(clear["IDSW"]),
        "Frag": int(clear["Frag"]),
        "MT": int(clear["MT"]),
        "ML": int(clear["ML"]),
        "gt_ids": len(gt_map),
        "tracker_ids": len(tr_map),
    }


def read_mot_file(path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """A MOTChallenge text file: {frame: (ids, boxes [x0, y0, x1, y1])}."""
    rows = np.loadtxt(path, delimiter=",", ndmin=2)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for frame in np.unique(rows[:, 0]).astype(int):
        r = rows[rows[:, 0] == frame]
        boxes = np.stack([r[:, 2], r[:, 3], r[:, 2] + r[:, 4], r[:, 3] + r[:, 5]], axis=1)
        out[int(frame)] = (r[:, 1].astype(int), boxes)
    return out
