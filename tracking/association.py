"""Gating and global nearest neighbour assignment of detections to tracks."""

from __future__ import annotations

from dataclasses import dataclass

import lap
import numpy as np

from tracking.config import TrackerConfig
from tracking.models import Measurement


def mahalanobis_sq(track_x: np.ndarray, track_P: np.ndarray, z: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances of every detection to every track, before any update.

    Args:
        track_x: (T, 3) track positions; track_P: (T, 3, 3) their covariances.
        z: (D, 3) measured positions; R: (D, 3, 3) their covariances.

    Returns:
        (T, D) y^T S^-1 y with S = P + R (H = I).
    """
    if track_x.shape[0] == 0 or z.shape[0] == 0:
        return np.zeros((track_x.shape[0], z.shape[0]))
    S = track_P[:, None, :, :] + R[None, :, :, :]
    y = z[None, :, :] - track_x[:, None, :]
    # y^T S^-1 y = y^T adj(S) y / det(S), S symmetric 3x3: six cofactors, vectorised
    a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 0, 2]
    d, e, f = S[..., 1, 1], S[..., 1, 2], S[..., 2, 2]
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A + b * B + c * C
    y0, y1, y2 = y[..., 0], y[..., 1], y[..., 2]
    quadratic = A * y0 * y0 + D * y1 * y1 + F * y2 * y2 + 2.0 * (B * y0 * y1 + C * y0 * y2 + E * y1 * y2)
    return quadratic / det


@dataclass(frozen=True, slots=True)
class Assignment:
    """Pairs (track index, detection index) and the indices left over on either side."""

    pairs: tuple[tuple[int, int], ...]
    unassigned_tracks: tuple[int, ...]
    unassigned_detections: tuple[int, ...]


def assign(costs: np.ndarray, gate: float) -> Assignment:
    """Global nearest neighbour: the assignment of least total cost, only pairs inside the gate.

    One detection updates at most one track and the reverse: the most pairs inside the gate,
    and of those the least total cost, as scipy's ``linear_sum_assignment`` finds it (the
    tracking field's LAPJV solver, ``lap``: scipy.optimize would bring 44 MB to the rover).
    """
    n_tracks, n_detections = costs.shape
    if n_tracks == 0 or n_detections == 0:
        return Assignment((), tuple(range(n_tracks)), tuple(range(n_detections)))
    # a pair outside the gate costs more than any assignment of pairs inside it, so the solver
    # takes as few of them as it can; it must stay under lap's own infinity (lap.LARGE, 1e6)
    outside = gate * (min(n_tracks, n_detections) + 1)
    if not outside < lap.LARGE:
        raise ValueError(f"gate {gate} too wide for {min(n_tracks, n_detections)} pairs (lap.LARGE)")
    gated = np.where(costs <= gate, costs, outside)
    _, column_of, _ = lap.lapjv(gated, extend_cost=True)
    pairs = tuple((r, int(c)) for r, c in enumerate(column_of) if c >= 0 and gated[r, c] < outside)
    used_tracks = {r for r, _ in pairs}
    used_detections = {c for _, c in pairs}
    return Assignment(
        pairs,
        tuple(i for i in range(n_tracks) if i not in used_tracks),
        tuple(j for j in range(n_detections) if j not in used_detections),
    )


def implausible(measurement: Measurement, config: TrackerConfig) -> str:
    """'' for a measurement that can be a rock, else why not (checked before matching).

    The measured point is the rock's front face, between the ground and the rock's top: far
    above the ground (a lit-up sky, a mismatched skyline) or below it, it is no rock.
    """
    z = float(measurement.position_m[2])
    if z > config.max_point_height_m:
        return f"measured point {z:.2f} m above the ground"
    if z < config.min_point_height_m:
        return f"measured point {-z:.2f} m below the ground"
    if measurement.position_m[0] <= 0:
        return "behind the camera"
    return ""
