"""Scoring detections against ground truth: per-frame matching at IoU (thesis 3.5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from opal.clip import TruthFrame
from opal.cluster import box_iou


@dataclass(frozen=True, slots=True, kw_only=True)
class CountRule:
    """Which true rocks count: obstacles in a distance band, at least partly visible.

    A rock counts when taller than ``obstacle_height_m`` and its height is in
    [``min_height_m``, ``max_height_m``); a detection on any other visible obstacle (too far,
    too hidden, in another height class) is neither a hit nor a false positive.
    """

    obstacle_height_m: float = 0.03
    min_height_m: float = 0.03
    max_height_m: float = float("inf")
    min_distance_m: float = 0.3
    max_distance_m: float = 2.0
    min_visible_fraction: float = 0.5
    iou: float = 0.5


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameMatch:
    """One frame's matching: (detection index, rock id) true positives, false positives, misses."""

    true_positives: tuple[tuple[int, int], ...]
    false_positives: tuple[int, ...]
    missed: tuple[int, ...]


def counted_rocks(frame: TruthFrame, heights_m: dict[int, float], rule: CountRule, *, hidden_too: bool = False) -> list:
    """The frame's true rocks that ``rule`` counts: visible obstacles in its distance band and height class.

    Args:
        hidden_too: Count rocks under ``rule.min_visible_fraction`` visible too (the tracking
            metrics follow a rock however little of it shows).
    """
    return [
        r
        for r in _visible_obstacles(frame, heights_m, rule)
        if r.distance_m is not None
        and rule.min_distance_m <= r.distance_m <= rule.max_distance_m
        and (hidden_too or r.visible_fraction >= rule.min_visible_fraction)
        and rule.min_height_m <= heights_m[r.id] < rule.max_height_m
    ]


def _visible_obstacles(frame: TruthFrame, heights_m: dict[int, float], rule: CountRule) -> list:
    return [r for r in frame.rocks if r.box_px is not None and heights_m.get(r.id, 0.0) > rule.obstacle_height_m]


def match_frame(boxes_px: np.ndarray, frame: TruthFrame, heights_m: dict[int, float], rule: CountRule) -> FrameMatch:
    """Match a frame's detection boxes to its true rocks, one to one, by IoU.

    A detection on a counted rock is a true positive; on a visible obstacle that does not
    count (too far, too hidden) it is neither; anything else (ground, sky, a pebble) is a
    false positive. Counted rocks left unmatched are missed.
    """
    boxes_px = np.asarray(boxes_px, dtype=np.float64).reshape(-1, 4)
    visible = _visible_obstacles(frame, heights_m, rule)
    counted = counted_rocks(frame, heights_m, rule)
    if boxes_px.shape[0] == 0 or not visible:
        return FrameMatch(
            true_positives=(), false_positives=tuple(range(boxes_px.shape[0])), missed=tuple(r.id for r in counted)
        )
    iou = box_iou(boxes_px, np.array([r.box_px for r in visible], dtype=np.float64))
    rows, cols = linear_sum_assignment(-iou)
    counted_ids = {r.id for r in counted}
    tps, ignored = [], set()
    for i, j in zip(rows, cols):
        if iou[i, j] < rule.iou:
            continue
        if visible[j].id in counted_ids:
            tps.append((int(i), visible[j].id))
        else:
            ignored.add(int(i))
    matched = {i for i, _ in tps}
    fps = tuple(i for i in range(boxes_px.shape[0]) if i not in matched and i not in ignored)
    missed = tuple(sorted(counted_ids - {rid for _, rid in tps}))
    return FrameMatch(true_positives=tuple(tps), false_positives=fps, missed=missed)
