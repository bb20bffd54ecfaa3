"""Checkpoints of the rover's memory: the tracker's state (and so the map) as JSON, written atomically.

Never pickle: a checkpoint is plain JSON (numbers and lists), written to a temporary file in
the same folder, flushed and fsynced, then renamed over the old one (atomic on POSIX), so a
process killed mid-save leaves the previous checkpoint whole.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from tracking.models import PoseDoubt, landmark_filter
from tracking.quality import TrackStats
from tracking.tracker import Track, Tracker, TrackState

FORMAT = "opal-checkpoint/1"
MAX_NIS_KEPT = 200  # per track, the most recent: enough for consistency statistics


def write_json_atomic(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temp file, fsync, rename, fsync the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(data, handle, separators=(",", ":"))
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
            "doubt": {"position_covariance_m2": t.doubt.position_covariance_m2.tolist(),
                      "yaw_variance_rad2": t.doubt.yaw_variance_rad2},
            "stats": {"born_t_s": t.stats.born_t_s, "last_hit_t_s": t.stats.last_hit_t_s, "hits": t.stats.hits,
                      "expected_misses": t.stats.expected_misses, "unseen_frames": t.stats.unseen_frames,
                      "nis": t.stats.nis[-MAX_NIS_KEPT:]},
        } for t in tracker.tracks],
    }


def tracker_from_dict(tracker: Tracker, data: dict[str, Any]) -> None:
    """Restore a tracker (built with its config and sensor) from :func:`tracker_to_dict` data.

    Raises:
        ValueError: When a field is missing or malformed.
    """
    try:
        tracks = []
        for item in data["tracks"]:
            x, P = np.array(item["x"], dtype=np.float64), np.array(item["P"], dtype=np.float64)
            if x.shape != (3,) or P.shape != (3, 3) or not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
                raise ValueError(f"track {item.get('id')}: x must be 3 and P 3x3 finite numbers")
            stats = item["stats"]
            doubt = item.get("doubt")  # absent in checkpoints written before issue 23: none
            doubt = PoseDoubt() if doubt is None else PoseDoubt(
                position_covariance_m2=np.array(doubt["position_covariance_m2"], dtype=np.float64),
                yaw_variance_rad2=float(doubt["yaw_variance_rad2"]))
            tracks.append(Track(
                id=int(item["id"]), kf=landmark_filter(x, P), state=TrackState(item["state"]),
                stats=TrackStats(born_t_s=float(stats["born_t_s"]), last_hit_t_s=float(stats["last_hit_t_s"]),
                                 hits=int(stats["hits"]), expected_misses=int(stats["expected_misses"]),
                                 unseen_frames=int(stats["unseen_frames"]), nis=[float(v) for v in stats["nis"]]),
                born_frame=int(item["born_frame"]), window=[bool(v) for v in item["window"]],
                misses=int(item["misses"]), height_m=float(item["height_m"]), width_m=float(item["width_m"]),
                box_px=None if item["box_px"] is None else tuple(int(v) for v in item["box_px"]),
                in_view=bool(item["in_view"]), pending_s=float(item["pending_s"]),
                view_xy=tuple(float(v) for v in item["view_xy"]),
                process_noise=tracker.config.process_noise_m_per_sqrt_s, doubt=doubt,
            ))
        tracker.tracks = tracks
        tracker._next_id = int(data["next_id"])
        tracker._t_s = None if data["t_s"] is None else float(data["t_s"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"malformed tracker state ({type(exc).__name__}: {exc})") from None


def save_checkpoint(path: str | Path, tracker: Tracker, extra: dict[str, Any]) -> None:
    """Checkpoint the tracker and the caller's own state (``extra``: JSON-ready)."""
    write_json_atomic(path, {"format": FORMAT, "tracker": tracker_to_dict(tracker), "extra": extra})


def load_checkpoint(path: str | Path, tracker: Tracker) -> dict[str, Any]:
    """Restore ``tracker`` from a checkpoint; return its ``extra``.

    Raises:
        ValueError: Naming the file, when it is not a whole checkpoint of this format.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable checkpoint ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path}: format must be {FORMAT!r}")
    try:
        tracker_from_dict(tracker, data["tracker"])
    except (ValueError, KeyError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    return data.get("extra", {})
