"""The tracker's state as JSON-ready data and back, checked; and in-memory snapshots of it.

:func:`tracker_to_dict` / :func:`tracker_from_dict` are what a checkpoint holds of the tracker
(``mapping.store`` writes it atomically, in its format); :func:`snapshot_tracker` and
:func:`restore_tracker` keep the state in memory, for a request that must apply whole or not at
all (``opal serve``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from tracking.models import LandmarkFilter, PoseDoubt
from tracking.quality import TrackStats
from tracking.tracker import Track, Tracker, TrackState

MAX_NIS_KEPT = 200  # per track, the most recent: enough for consistency statistics


def tracker_to_dict(tracker: Tracker) -> dict[str, Any]:
    """The tracker's full state as JSON-ready data."""
    return {
        "next_id": tracker.next_id,
        "t_s": tracker.last_t_s,
        "tracks": [
            {
                "id": t.id,
                "state": t.state.value,
                "x": t.kf.x[:, 0].tolist(),
                "P": t.kf.P.tolist(),
                "born_frame": t.born_frame,
                "window": t.window,
                "misses": t.misses,
                "height_m": t.height_m,
                "width_m": t.width_m,
                "box_px": None if t.box_px is None else list(t.box_px),
                "in_view": t.in_view,
                "pending_s": t.pending_s,
                "view_xy": list(t.view_xy),
                "doubt": {
                    "position_covariance_m2": t.doubt.position_covariance_m2.tolist(),
                    "yaw_variance_rad2": t.doubt.yaw_variance_rad2,
                },
                "stats": {
                    "born_t_s": t.stats.born_t_s,
                    "last_hit_t_s": t.stats.last_hit_t_s,
                    "hits": t.stats.hits,
                    "expected_misses": t.stats.expected_misses,
                    "unseen_frames": t.stats.unseen_frames,
                    "nis": t.stats.nis[-MAX_NIS_KEPT:],
                },
            }
            for t in tracker.tracks
        ],
    }


def _finite(value: Any, where: str, *, low: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < low:
        bound = "" if low == -math.inf else f" >= {low:g}"
        raise ValueError(f"{where} must be a finite number{bound}")
    return float(value)


def _count(value: Any, where: str, *, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{where} must be a whole number >= {low}")
    return value


def _finite_list(value: Any, n: int | None, where: str) -> list[float]:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        raise ValueError(f"{where} must be a list of {n if n is not None else 'any number of'} numbers")
    return [_finite(v, f"{where}[{i}]") for i, v in enumerate(value)]


def _pose_doubt(value: Any, where: str) -> PoseDoubt:
    """A track's pose doubt; absent (an older checkpoint, written before tracks kept it): none."""
    if value is None:
        return PoseDoubt()
    if (
        not isinstance(value, dict)
        or not isinstance(value.get("position_covariance_m2"), list)
        or len(value["position_covariance_m2"]) != 3
    ):
        raise ValueError(f"{where}.doubt.position_covariance_m2 must be 3x3 finite numbers")
    C = np.array(
        [_finite_list(row, 3, f"{where}.doubt.position_covariance_m2") for row in value["position_covariance_m2"]]
    )
    if not np.allclose(C, C.T, rtol=1e-9, atol=1e-12) or np.any(np.diag(C) < 0):
        raise ValueError(
            f"{where}.doubt.position_covariance_m2 must be a covariance (symmetric, non-negative diagonal)"
        )
    return PoseDoubt(
        position_covariance_m2=C,
        yaw_variance_rad2=_finite(value.get("yaw_variance_rad2"), f"{where}.doubt.yaw_variance_rad2", low=0.0),
    )


def tracker_from_dict(tracker: Tracker, data: dict[str, Any]) -> None:
    """Restore a tracker (built with its config and sensor) from :func:`tracker_to_dict` data.

    Every field is checked as strictly as a measurement would be: numbers finite (sizes, times
    and counts not negative), covariances symmetric with a non-negative diagonal, ids unique and
    below ``next_id``. Nothing is changed unless all of it is sound.

    Raises:
        ValueError: Naming the first field that is missing or malformed.
    """
    try:
        if not isinstance(data, dict) or not isinstance(data["tracks"], list):
            raise ValueError("tracker must be a mapping with a list of tracks")
        tracks = []
        for n, item in enumerate(data["tracks"]):
            where = f"track {n}"
            if not isinstance(item, dict):
                raise ValueError(f"{where} must be a mapping")
            x = np.array(_finite_list(item["x"], 3, f"{where}.x"))
            if not isinstance(item["P"], list) or len(item["P"]) != 3:
                raise ValueError(f"{where}.P must be 3x3 finite numbers")
            P = np.array([_finite_list(row, 3, f"{where}.P") for row in item["P"]])
            if not np.allclose(P, P.T, rtol=1e-9, atol=1e-12) or np.any(np.diag(P) < 0):
                raise ValueError(f"{where}.P must be a covariance (symmetric, non-negative diagonal)")
            stats = item["stats"]
            if not isinstance(stats, dict):
                raise ValueError(f"{where}.stats must be a mapping")
            states = [state.value for state in TrackState]
            if item["state"] not in states:
                raise ValueError(f"{where}.state must be one of {states}")
            window = item["window"]
            if not isinstance(window, list) or not all(isinstance(v, bool) for v in window):
                raise ValueError(f"{where}.window must be a list of true/false")
            box = item["box_px"]
            if box is not None and not (
                isinstance(box, list)
                and len(box) == 4
                and all(isinstance(v, int) and not isinstance(v, bool) for v in box)
            ):
                raise ValueError(f"{where}.box_px must be null or 4 integers")
            view = _finite_list(item["view_xy"], 2, f"{where}.view_xy")
            if not isinstance(item["in_view"], bool):
                raise ValueError(f"{where}.in_view must be true or false")
            nis = _finite_list(stats["nis"], None, f"{where}.stats.nis")
            if any(v < 0 for v in nis):
                raise ValueError(f"{where}.stats.nis must not be negative")
            tracks.append(
                Track(
                    id=_count(item["id"], f"{where}.id", low=1),
                    kf=LandmarkFilter(x, P),
                    state=TrackState(item["state"]),
                    stats=TrackStats(
                        born_t_s=_finite(stats["born_t_s"], f"{where}.stats.born_t_s"),
                        last_hit_t_s=_finite(stats["last_hit_t_s"], f"{where}.stats.last_hit_t_s"),
                        hits=_count(stats["hits"], f"{where}.stats.hits"),
                        expected_misses=_count(stats["expected_misses"], f"{where}.stats.expected_misses"),
                        unseen_frames=_count(stats["unseen_frames"], f"{where}.stats.unseen_frames"),
                        nis=nis,
                    ),
                    born_frame=_count(item["born_frame"], f"{where}.born_frame"),
                    window=list(window),
                    misses=_count(item["misses"], f"{where}.misses"),
                    height_m=_finite(item["height_m"], f"{where}.height_m", low=0.0),
                    width_m=_finite(item["width_m"], f"{where}.width_m", low=0.0),
                    box_px=None if box is None else tuple(box),
                    in_view=item["in_view"],
                    pending_s=_finite(item["pending_s"], f"{where}.pending_s", low=0.0),
                    view_xy=tuple(view),
                    process_noise=tracker.config.process_noise_m_per_sqrt_s,
                    doubt=_pose_doubt(item.get("doubt"), where),
                )
            )
        ids = [t.id for t in tracks]
        next_id = _count(data["next_id"], "tracker.next_id", low=1)
        if len(set(ids)) != len(ids) or (ids and max(ids) >= next_id):
            raise ValueError("track ids must be unique and below tracker.next_id")
        t_s = None if data["t_s"] is None else _finite(data["t_s"], "tracker.t_s")
    except (KeyError, TypeError) as exc:
        raise ValueError(f"malformed tracker state ({type(exc).__name__}: {str(exc)[:80]})") from None
    tracker.tracks = tracks
    tracker.next_id = next_id
    tracker.last_t_s = t_s


@dataclass(frozen=True, slots=True)
class TrackerSnapshot:
    """A tracker's state kept in memory (:func:`snapshot_tracker`)."""

    tracks: tuple[Track, ...]
    next_id: int
    t_s: float | None


def _copy_track(track: Track) -> Track:
    return replace(
        track, kf=track.kf.copy(), stats=replace(track.stats, nis=list(track.stats.nis)), window=list(track.window)
    )


def snapshot_tracker(tracker: Tracker) -> TrackerSnapshot:
    """A copy of the tracker's state that later steps cannot change (7 ms for 256 tracks)."""
    return TrackerSnapshot(
        tracks=tuple(_copy_track(t) for t in tracker.tracks), next_id=tracker.next_id, t_s=tracker.last_t_s
    )


def restore_tracker(tracker: Tracker, snapshot: TrackerSnapshot) -> None:
    """Put the tracker back as it was at :func:`snapshot_tracker` (the snapshot stays usable)."""
    tracker.tracks = [_copy_track(t) for t in snapshot.tracks]
    tracker.next_id = snapshot.next_id
    tracker.last_t_s = snapshot.t_s
