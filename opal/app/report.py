"""The per-frame report (DESIGN.md, docs/formats.md): built by the runtime, read back by the rest.

One JSON object a line. :class:`FrameReport` is the line; ``to_dict`` gives the JSON object with
the keys in the documented order, and :func:`read_reports` reads a report.jsonl back into it.
The runtime rounds the values when it builds a report (:func:`make_report`), so a report read
back from its line equals the one written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opal.status import InputError, Status, StatusCode
from tracking.tracker import TrackState
from vocab.zones import Zone


@dataclass(frozen=True, slots=True, kw_only=True)
class ClosestRock:
    """The closest confirmed rock in the corridor (rover frame, metres); ``in_view``: seen or should have been."""

    track_id: int | None
    distance_m: float
    distance_sigma_m: float
    lateral_m: float
    height_m: float
    width_m: float
    in_view: bool


@dataclass(frozen=True, slots=True, kw_only=True)
class ReportedDetection:
    """One detection of the frame: its box (x0, y0, x1, y1; pixels), rover-frame measures, its track."""

    box_px: tuple[int, int, int, int]
    distance_m: float
    lateral_m: float
    height_m: float
    track_id: int | None


@dataclass(frozen=True, slots=True, kw_only=True)
class ReportedTrack:
    """One track: its lifecycle state; world position and its sigmas, metres."""

    id: int
    state: TrackState
    position_m: tuple[float, float, float]
    sigma_m: tuple[float, float, float]
    hits: int
    misses: int


@dataclass(frozen=True, slots=True, kw_only=True)
class ReportedPose:
    """The rover's world pose (the world: the first frame) and the sigmas since the first frame."""

    x_m: float
    y_m: float
    yaw_rad: float
    x_sigma_m: float
    y_sigma_m: float
    yaw_sigma_rad: float


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameReport:
    """One frame's report line.

    ``timing_ms``: (stage, milliseconds) pairs, ``total`` last. The enums are ``StrEnum`` and
    ``IntEnum``: each compares equal to its value in the line.
    """

    frame: int
    t_s: float
    status: Status
    code: StatusCode
    message: str
    closest: ClosestRock | None
    zone: Zone
    corridor_verified_m: float | None
    detections: tuple[ReportedDetection, ...]
    tracks: tuple[ReportedTrack, ...]
    pose: ReportedPose
    timing_ms: tuple[tuple[str, float], ...]

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of the line, keys in the documented order."""
        closest = self.closest
        return {
            "frame": self.frame,
            "t_s": self.t_s,
            "status": self.status.value,
            "code": int(self.code),
            "message": self.message,
            "closest": None
            if closest is None
            else {
                "track_id": closest.track_id,
                "distance_m": closest.distance_m,
                "distance_sigma_m": closest.distance_sigma_m,
                "lateral_m": closest.lateral_m,
                "height_m": closest.height_m,
                "width_m": closest.width_m,
                "in_view": closest.in_view,
            },
            "zone": self.zone.value,
            "corridor_verified_m": self.corridor_verified_m,
            "detections": [
                {
                    "box_px": list(d.box_px),
                    "distance_m": d.distance_m,
                    "lateral_m": d.lateral_m,
                    "height_m": d.height_m,
                    "track_id": d.track_id,
                }
                for d in self.detections
            ],
            "tracks": [
                {
                    "id": t.id,
                    "state": t.state.value,
                    "position_m": list(t.position_m),
                    "sigma_m": list(t.sigma_m),
                    "hits": t.hits,
                    "misses": t.misses,
                }
                for t in self.tracks
            ],
            "pose": {
                "x_m": self.pose.x_m,
                "y_m": self.pose.y_m,
                "yaw_rad": self.pose.yaw_rad,
                "x_sigma_m": self.pose.x_sigma_m,
                "y_sigma_m": self.pose.y_sigma_m,
                "yaw_sigma_rad": self.pose.yaw_sigma_rad,
            },
            "timing_ms": dict(self.timing_ms),
        }

    def to_json(self) -> str:
        """The report line, without its newline."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FrameReport:
        """A report from its JSON object.

        Raises:
            KeyError, TypeError, ValueError: When ``data`` is no report object.
        """
        c = data["closest"]
        return cls(
            frame=int(data["frame"]),
            t_s=float(data["t_s"]),
            status=Status(data["status"]),
            code=StatusCode(data["code"]),
            message=str(data["message"]),
            closest=None
            if c is None
            else ClosestRock(
                track_id=c["track_id"],
                distance_m=c["distance_m"],
                distance_sigma_m=c["distance_sigma_m"],
                lateral_m=c["lateral_m"],
                height_m=c["height_m"],
                width_m=c["width_m"],
                in_view=bool(c["in_view"]),
            ),
            zone=Zone(data["zone"]),
            corridor_verified_m=None if data.get("corridor_verified_m") is None else float(data["corridor_verified_m"]),
            detections=tuple(
                ReportedDetection(
                    box_px=tuple(d["box_px"]),
                    distance_m=d["distance_m"],
                    lateral_m=d["lateral_m"],
                    height_m=d["height_m"],
                    track_id=d["track_id"],
                )
                for d in data["detections"]
            ),
            tracks=tuple(
                ReportedTrack(
                    id=t["id"],
                    state=TrackState(t["state"]),
                    position_m=tuple(t["position_m"]),
                    sigma_m=tuple(t["sigma_m"]),
                    hits=t["hits"],
                    misses=t["misses"],
                )
                for t in data["tracks"]
            ),
            pose=ReportedPose(**data["pose"]),
            timing_ms=tuple((str(k), v) for k, v in data["timing_ms"].items()),
        )


def make_report(
    *,
    frame: int,
    t_s: float,
    status: Status,
    code: StatusCode,
    message: str,
    closest,
    zone: Zone,
    corridor_verified_m: float | None,
    detections: Sequence,
    track_ids: Sequence[int | None],
    tracks: Iterable,
    pose,
    timing_ms: dict[str, float],
) -> FrameReport:
    """A frame's report from the runtime's objects, rounded as the line carries them.

    Args:
        closest: A :class:`mapping.zones.Closest` or None.
        detections: The detector's detections (box, rover-frame measures), with ``track_ids``.
        tracks: The tracker's tracks.
        pose: The frame's :class:`tracking.models.Pose`.
    """
    return FrameReport(
        frame=frame,
        t_s=t_s,
        status=status,
        code=code,
        message=message,
        closest=None
        if closest is None
        else ClosestRock(
            track_id=closest.track_id or None,
            distance_m=round(closest.distance_m, 4),
            distance_sigma_m=round(closest.distance_sigma_m, 4),
            lateral_m=round(closest.lateral_m, 4),
            height_m=round(closest.height_m, 4),
            width_m=round(closest.width_m, 4),
            in_view=closest.in_view,
        ),
        zone=zone,
        corridor_verified_m=None if corridor_verified_m is None else round(corridor_verified_m, 3),
        detections=tuple(
            ReportedDetection(
                box_px=tuple(d.box_px),
                distance_m=round(d.distance_m, 4),
                lateral_m=round(d.lateral_m, 4),
                height_m=round(d.height_m, 4),
                track_id=track_id,
            )
            for d, track_id in zip(detections, track_ids)
        ),
        tracks=tuple(
            ReportedTrack(
                id=t.id,
                state=t.state,
                position_m=tuple(round(v, 4) for v in t.position_m),
                sigma_m=tuple(round(float(math.sqrt(max(v, 0.0))), 4) for v in np.diag(t.covariance_m2)),
                hits=t.stats.hits,
                misses=t.misses,
            )
            for t in tracks
        ),
        pose=pose_report(pose),
        timing_ms=tuple(timing_ms.items()),
    )


def pose_report(pose) -> ReportedPose:
    """The report's pose: world position and heading, and their sigmas (the world: the first frame)."""
    T, cov = pose.T_world_rover, pose.position_covariance_m2
    return ReportedPose(
        x_m=round(float(T[0, 3]), 4),
        y_m=round(float(T[1, 3]), 4),
        yaw_rad=round(float(math.atan2(T[1, 0], T[0, 0])), 5),
        x_sigma_m=round(math.sqrt(max(float(cov[0, 0]), 0.0)), 4),
        y_sigma_m=round(math.sqrt(max(float(cov[1, 1]), 0.0)), 4),
        yaw_sigma_rad=round(math.sqrt(pose.yaw_variance_rad2), 5),
    )


def report_file(path: str | Path) -> Path:
    """The report.jsonl of a run given as the file or as a reconstruct folder."""
    path = Path(path)
    return path / "report.jsonl" if path.is_dir() else path


def read_reports(path: str | Path) -> list[FrameReport]:
    """A run's reports: a report.jsonl, or a reconstruct folder holding one.

    Raises:
        InputError: Naming the file (once) and the line that is no report.
    """
    path = report_file(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "not found (a report.jsonl, or a folder of opal reconstruct)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read ({exc})") from None
    reports = []
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            reports.append(FrameReport.from_dict(json.loads(line)))
        except (ValueError, KeyError, TypeError, AttributeError):
            raise InputError(path, f"line {number} is not a report line") from None
    return reports


MAX_REPORT_LINE_BYTES = 16 * 1024 * 1024  # a report line: 256 tracks at ~130 bytes each are ~35 KB


def keep_report_until(report_path, last_frame: int, clip_frames: np.ndarray) -> None:
    """Keep the report's lines up to ``last_frame`` (a checkpoint's), rewritten atomically.

    The kept lines stream to a file beside the report, fsynced, then renamed over it, so a kill
    at any moment leaves the old report or the new one, never an empty one. A report lacking
    some of the lines the checkpoint counts (deleted, edited) is refused, and left as it was,
    rather than resumed with a hole in it.

    Raises:
        InputError: Naming the report: not a regular file, or lines missing before the checkpoint.
    """
    import os

    from mapping.store import write_atomic
    from opal.safe_io import open_text

    report_path = Path(report_path)
    expected = {int(f) for f in clip_frames if f <= last_frame}

    def kept_lines():
        seen: set[int] = set()
        if os.path.lexists(report_path):
            with open_text(
                report_path,
                max_bytes=(len(clip_frames) + 1) * MAX_REPORT_LINE_BYTES,
                limit=f"{MAX_REPORT_LINE_BYTES} bytes a line",
            ) as handle:
                while True:
                    try:
                        line = handle.readline(MAX_REPORT_LINE_BYTES)
                    except UnicodeDecodeError:
                        break  # not text from here on
                    if not line.endswith("\n"):
                        break  # a torn last line: its frame is done again
                    try:
                        frame = json.loads(line)["frame"]
                    except (ValueError, KeyError, TypeError):
                        break
                    if isinstance(frame, int) and frame in expected and frame not in seen:
                        seen.add(frame)
                        yield line.encode("utf-8")
        if seen != expected:
            missing = sorted(expected - seen)
            raise InputError(
                report_path,
                f"lacks {len(missing)} of the {len(expected)} lines up to the "
                f"checkpoint's frame {last_frame} (the first: frame {missing[0]}); "
                "run without --resume",
            )

    write_atomic(report_path, kept_lines())
