"""Checkpoints of the rover's memory: the tracker's state (and so the map) as JSON, written atomically.

Never pickle: a checkpoint is plain JSON (numbers and lists), written to a temporary file in
the same folder, flushed and fsynced, then renamed over the old one (atomic on POSIX), so a
process killed mid-save leaves the previous checkpoint whole. Nothing that cannot be encoded is
written (NaN and infinity are refused), and what is loaded is checked as strictly as what a
sender gives: every number finite and in its range, every count a whole number.

The file is read by the caller (``opal.app``, bounded: ``opal.safe_io``); this module turns its
data back into a tracker (:func:`restore_checkpoint`) through :mod:`tracking.state`, which owns
the tracker's state.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tracking.state import tracker_from_dict, tracker_to_dict
from tracking.tracker import Tracker

FORMAT = "opal-checkpoint/1"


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


def save_checkpoint(path: str | Path, tracker: Tracker, extra: dict[str, Any]) -> None:
    """Checkpoint the tracker and the caller's own state (``extra``: JSON-ready).

    Raises:
        ValueError: A value is NaN or infinite; the previous checkpoint stays as it was.
    """
    write_json_atomic(path, {"format": FORMAT, "tracker": tracker_to_dict(tracker), "extra": extra}, allow_nan=False)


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
