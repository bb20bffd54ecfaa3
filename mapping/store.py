"""Checkpoints of the rover's memory: the tracker's state (and so the map) as JSON, written atomically.

Never pickle: a checkpoint is plain JSON (numbers and lists), written to a temporary file in
the same folder, flushed and fsynced, then renamed over the old one (atomic on POSIX), so a
process killed mid-save leaves the previous checkpoint whole. Nothing that cannot be encoded is
written (NaN and infinity are refused), and what is loaded is checked as strictly as what a
sender gives: every number finite and in its range, every count a whole number.

The file is read by the caller (``opal.app``, bounded: ``opal.safe_io``); this module turns its
data back into a tracker (:func:`restore_checkpoint`). :func:`snapshot_tracker` and
:func:`restore_tracker` keep a tracker's state in memory, for a request that must apply whole or
not at all.
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tracking.models import landmark_filter
from tracking.quality import TrackStats
from tracking.tracker import Track, Tracker, TrackState

FORMAT = "opal-checkpoint/1"
MAX_NIS_KEPT = 200  # per track, the most recent: enough for consistency statistics


def write_atomic(path: str | Path, chunks: Iterable[bytes]) -> None:
    """Write ``chunks`` to ``path`` atomically: a temp file beside it, fsync, rename, fsync the folder.

    A process killed at any moment leaves either the old file whole or the new one whole.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            for chunk in chunks:
                handle.write(chunk)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def write_json_atomic(path: str | Path, data: dict[str, Any], *, allow_nan: bool = True) -> None:
    """Write ``data`` as JSON to ``path`` atomically (:func:`write_atomic`).

    Raises:
        ValueError: ``allow_nan`` False and a value is NaN or infinite (nothing is written).
    """
    write_atomic(path, [json.dumps(data, separators=(",", ":"), allow_nan=allow_nan).encode("utf-8")])


def tracker_to_dict(tracker: Tracker) -> dict[str, Any]:
    """The tracker's full state as JSON-ready data."""
    return {
        "next_id": tracker._next_id,
        "t_s": tracker._t_s,
        "tracks": [{
            "id": t.id, "state": t.state.value, "x": t.kf.x[:, 0].tolist(), "P": t.kf.P.tolist(),
            "born_frame": t.born_frame, "window": t.window, "misses": t.misses, "height_m": t.height_m,
            "width_m": t.width_m, "box_px": None if t.box_px is None else list(t.box_px), "in_view": t.in_view,
            "pending_s": t.pending_s, "view_xy": list(t.view_xy),
            "stats": {"born_t_s": t.stats.born_t_s, "last_hit_t_s": t.stats.last_hit_t_s, "hits": t.stats.hits,
                      "expected_misses": t.stats.expected_misses, "unseen_frames": t.stats.unseen_frames,
                      "nis": t.stats.nis[-MAX_NIS_KEPT:]},
        } for t in tracker.tracks],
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
            if box is not None and not (isinstance(box, list) and len(box) == 4
                                        and all(isinstance(v, int) and not isinstance(v, bool) for v in box)):
                raise ValueError(f"{where}.box_px must be null or 4 integers")
            view = _finite_list(item["view_xy"], 2, f"{where}.view_xy")
            if not isinstance(item["in_view"], bool):
                raise ValueError(f"{where}.in_view must be true or false")
            nis = _finite_list(stats["nis"], None, f"{where}.stats.nis")
            if any(v < 0 for v in nis):
                raise ValueError(f"{where}.stats.nis must not be negative")
            tracks.append(Track(
                id=_count(item["id"], f"{where}.id", low=1), kf=landmark_filter(x, P), state=TrackState(item["state"]),
                stats=TrackStats(born_t_s=_finite(stats["born_t_s"], f"{where}.stats.born_t_s"),
                                 last_hit_t_s=_finite(stats["last_hit_t_s"], f"{where}.stats.last_hit_t_s"),
                                 hits=_count(stats["hits"], f"{where}.stats.hits"),
                                 expected_misses=_count(stats["expected_misses"], f"{where}.stats.expected_misses"),
                                 unseen_frames=_count(stats["unseen_frames"], f"{where}.stats.unseen_frames"),
                                 nis=nis),
                born_frame=_count(item["born_frame"], f"{where}.born_frame"), window=list(window),
                misses=_count(item["misses"], f"{where}.misses"),
                height_m=_finite(item["height_m"], f"{where}.height_m", low=0.0),
                width_m=_finite(item["width_m"], f"{where}.width_m", low=0.0),
                box_px=None if box is None else tuple(box), in_view=item["in_view"],
                pending_s=_finite(item["pending_s"], f"{where}.pending_s", low=0.0), view_xy=tuple(view),
                process_noise=tracker.config.process_noise_m_per_sqrt_s,
            ))
        ids = [t.id for t in tracks]
        next_id = _count(data["next_id"], "tracker.next_id", low=1)
        if len(set(ids)) != len(ids) or (ids and max(ids) >= next_id):
            raise ValueError("track ids must be unique and below tracker.next_id")
        t_s = None if data["t_s"] is None else _finite(data["t_s"], "tracker.t_s")
    except (KeyError, TypeError) as exc:
        raise ValueError(f"malformed tracker state ({type(exc).__name__}: {str(exc)[:80]})") from None
    tracker.tracks = tracks
    tracker._next_id = next_id
    tracker._t_s = t_s


def save_checkpoint(path: str | Path, tracker: Tracker, extra: dict[str, Any]) -> None:
    """Checkpoint the tracker and the caller's own state (``extra``: JSON-ready).

    Raises:
        ValueError: A value is NaN or infinite; the previous checkpoint stays as it was.
    """
    write_json_atomic(path, {"format": FORMAT, "tracker": tracker_to_dict(tracker), "extra": extra},
                      allow_nan=False)


def restore_checkpoint(data: Any, tracker: Tracker) -> dict[str, Any]:
    """Restore ``tracker`` from a checkpoint's parsed JSON; return its ``extra``.

    Raises:
        ValueError: When it is not a whole checkpoint of this format (``tracker`` unchanged).
    """
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"format must be {FORMAT!r}")
    extra = data.get("extra", {})
    if not isinstance(extra, dict):
        raise ValueError("extra must be a mapping")
    if "tracker" not in data:
        raise ValueError("the checkpoint has no tracker")
    tracker_from_dict(tracker, data["tracker"])
    return extra


@dataclass(frozen=True, slots=True)
class TrackerSnapshot:
    """A tracker's state kept in memory (:func:`snapshot_tracker`)."""

    tracks: tuple[Track, ...]
    next_id: int
    t_s: float | None


def _copy_track(track: Track) -> Track:
    # filterpy rebinds x and P on predict/update; the copies keep them anyway, with every list
    kf = copy.copy(track.kf)
    kf.__dict__.update({k: v.copy() for k, v in vars(kf).items() if isinstance(v, np.ndarray)})
    return replace(track, kf=kf, stats=replace(track.stats, nis=list(track.stats.nis)), window=list(track.window))


def snapshot_tracker(tracker: Tracker) -> TrackerSnapshot:
    """A copy of the tracker's state that later steps cannot change (7 ms for 256 tracks)."""
    return TrackerSnapshot(tracks=tuple(_copy_track(t) for t in tracker.tracks), next_id=tracker._next_id,
                           t_s=tracker._t_s)


def restore_tracker(tracker: Tracker, snapshot: TrackerSnapshot) -> None:
    """Put the tracker back as it was at :func:`snapshot_tracker` (the snapshot stays usable)."""
    tracker.tracks = [_copy_track(t) for t in snapshot.tracks]
    tracker._next_id = snapshot.next_id
    tracker._t_s = snapshot.t_s
