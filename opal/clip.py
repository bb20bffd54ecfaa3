"""Read and write clips in the ``opal-clip/1`` format (a folder; DESIGN.md).

```
clip.yaml  calibration.yaml  left/000000.png right/000000.png | stereo.mp4
frames.csv (frame,t_s)  odometry.csv (t_s,left_rev,right_rev)  imu.csv (t_s,gx,gy,gz,ax,ay,az)
truth.json (optional, opal-truth/1)
```
Frames are read lazily, one pair at a time. A frame that cannot be read raises
:class:`~opal.status.FrameError` (code 20) for that frame only; every other bad input raises
:class:`~opal.status.InputError`, one line naming the file and the problem.
"""

from __future__ import annotations

import array
import csv
import enum
import hashlib
import json
import math
import os
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from opal import safe_io
from opal.calibration import StereoCalibration, load_calibration, save_calibration
from opal.config import LimitsConfig
from opal.safe_io import describe
from opal.status import FrameError, InputError

CLIP_FORMAT = "opal-clip/1"
TRUTH_FORMAT = "opal-truth/1"
ZONE_NAMES = ("clear", "stop", "danger", "blind", "unknown")
DEFAULT_LIMITS = LimitsConfig()


class StereoLayout(enum.Enum):
    """How a clip stores its stereo pairs."""

    PAIRS = "pairs"  # left/NNNNNN.png and right/NNNNNN.png
    SIDE_BY_SIDE = "side_by_side"  # stereo.mp4, left|right in one frame, as a StereoPi records


def check_image(image: np.ndarray | None, where: Path | str, size: tuple[int, int]) -> np.ndarray:
    """A decoded camera image, checked: 8-bit gray or BGR (BGRA made BGR) of ``size`` (w, h).

    Raises:
        FrameError: Code 20, naming ``where``: undecodable (None), not 8-bit, wrong shape or size.
    """
    if image is None:
        raise FrameError(where, "unreadable or corrupt image")
    if image.dtype != np.uint8:
        raise FrameError(where, f"image must be 8-bit, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise FrameError(where, f"image must be gray or BGR, got shape {image.shape}")
    w, h = size
    if image.shape[:2] != (h, w):
        raise FrameError(where, f"image is {image.shape[1]}x{image.shape[0]}, expected {w}x{h}")
    return image


PNG_SIGNATURE = safe_io.PNG_SIGNATURE
PNG_END = b"IEND\xaeB`\x82"  # the IEND chunk's type and CRC: the last 8 bytes of every PNG


def decode_image(data: bytes | np.ndarray, where: Path | str, size: tuple[int, int]) -> np.ndarray:
    """Decode a PNG or JPEG and check it (:func:`check_image`).

    Its header is read first: a width x height other than ``size`` (a decompression bomb of
    30000 x 30000 is 1.75 MB on the wire and 900 MB decoded) or other than 8 bits is refused
    before anything is decoded, and so is a PNG cut short (libpng would print on stderr).

    Raises:
        FrameError: Code 20, naming ``where``.
    """
    raw = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray)) else data
    if raw.size == 0:
        raise FrameError(where, "empty image file")
    tail = raw[-8:].tobytes()
    try:
        header = safe_io.read_image_header(memoryview(np.ascontiguousarray(raw)))
    except ValueError as exc:
        raise FrameError(where, str(exc)) from None
    w, h = size
    if (header.width_px, header.height_px) != (w, h):
        raise FrameError(
            where,
            f"image is {header.width_px}x{header.height_px}, expected {w}x{h} (read from its header; not decoded)",
        )
    if header.bit_depth != 8:
        raise FrameError(where, f"image must be 8-bit, its header says {header.bit_depth}-bit")
    if header.format == "png" and tail != PNG_END:
        raise FrameError(where, "truncated PNG (no end chunk)")
    return check_image(cv2.imdecode(raw, cv2.IMREAD_UNCHANGED), where, size)


@dataclass(frozen=True, slots=True, kw_only=True)
class ClipInfo:
    """The contents of clip.yaml."""

    name: str
    fps: float
    image_size: tuple[int, int]
    stereo: StereoLayout

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name must not be empty")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number, got {self.fps}")
        w, h = self.image_size
        if not (w > 0 and h > 0):
            raise ValueError(f"image_size must be positive, got {self.image_size}")


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FrameTimes:
    """frames.csv. frame: (N,) int64 strictly increasing; t_s: (N,) float64 strictly increasing."""

    frame: np.ndarray
    t_s: np.ndarray

    def __post_init__(self) -> None:
        if self.frame.shape != self.t_s.shape or self.frame.ndim != 1:
            raise ValueError(f"frame and t_s must be (N,) alike, got {self.frame.shape}, {self.t_s.shape}")
        _readonly(self.frame)
        _readonly(self.t_s)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class OdometryLog:
    """odometry.csv: (N,) float64 each; cumulative leg revolutions of each side's tripod."""

    t_s: np.ndarray
    left_rev: np.ndarray
    right_rev: np.ndarray

    def __post_init__(self) -> None:
        for name in ("t_s", "left_rev", "right_rev"):
            if getattr(self, name).shape != self.t_s.shape or self.t_s.ndim != 1:
                raise ValueError(f"{name} must be (N,) like t_s, got {getattr(self, name).shape}")
            _readonly(getattr(self, name))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ImuLog:
    """imu.csv. t_s: (N,) float64; gyro_rad_s, accel_m_s2: (N, 3) float64, rover frame."""

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        for name in ("gyro_rad_s", "accel_m_s2"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"{name} must be ({n}, 3), got {getattr(self, name).shape}")
        for name in ("t_s", "gyro_rad_s", "accel_m_s2"):
            _readonly(getattr(self, name))


# ---------------------------------------------------------------------------------------------
# CSV logs


CSV_FIELD_BYTES = 40  # a number in a CSV: a float's repr is at most 24 characters, an int64 20


def _read_csv(
    path: Path,
    columns: Sequence[str],
    *,
    integer: Sequence[str] = (),
    max_rows: int,
    limit: str,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Read a CSV of numbers with exactly ``columns`` (their order and plausibility: the caller's).

    The file must be a regular file no bigger than ``max_rows`` rows of such numbers could be,
    and have at most ``max_rows`` rows (``limit`` names that config key). Values are kept as
    float64 (8 bytes each), not as Python lists.

    Returns:
        The columns, and each row's line number (for the caller's own checks' messages).

    Raises:
        InputError: Naming the file and the line, never echoing its text: a wrong header, a
            wrong number of fields, a value that is no number or not finite, too many rows, not
            a regular file, too big.
    """
    max_bytes = (max_rows + 1) * len(columns) * CSV_FIELD_BYTES
    handle = safe_io.open_text(path, max_bytes=max_bytes, limit=f"{limit}: {max_rows} rows")
    values = array.array("d")
    lines = array.array("q")
    with handle:
        reader = csv.reader(handle)
        try:
            header = next(reader, None)
            if header is None:
                raise InputError(path, f"empty file; expected the header {','.join(columns)}")
            if [h.strip() for h in header] != list(columns):
                raise InputError(path, f"line 1: the header must be {','.join(columns)}")
            for row in reader:
                line = reader.line_num
                if not row or all(not v.strip() for v in row):
                    continue
                if len(lines) >= max_rows:
                    raise InputError(path, f"line {line}: more than {max_rows} rows ({limit})")
                if len(row) != len(columns):
                    raise InputError(path, f"line {line}: expected {len(columns)} fields, got {len(row)}")
                for name, text in zip(columns, row):
                    try:
                        value = int(text) if name in integer else float(text)
                    except ValueError:
                        kind = "an integer" if name in integer else "a number"
                        raise InputError(path, f"line {line}: {name} is not {kind}") from None
                    if not math.isfinite(value):
                        raise InputError(path, f"line {line}: {name} is not finite")
                    if name in integer and abs(value) >= 2**53:  # kept as float64: exact below 2^53
                        raise InputError(path, f"line {line}: {name} is beyond 2^53")
                    values.append(value)
                lines.append(line)
        except UnicodeDecodeError:
            raise InputError(path, "not a text file (UTF-8 CSV expected)") from None
        except csv.Error as exc:
            raise InputError(path, f"line {reader.line_num}: malformed CSV ({exc})") from None
        except OverflowError:  # an integer beyond int64
            raise InputError(path, f"line {reader.line_num}: a value is out of range") from None
    table = np.frombuffer(values, dtype=np.float64).reshape(len(lines), len(columns))
    data = {
        name: (table[:, i].astype(np.int64) if name in integer else table[:, i].copy())
        for i, name in enumerate(columns)
    }
    return data, np.frombuffer(lines, dtype=np.int64)


def log_rows_problem(
    kind: str, rows: np.ndarray, *, previous: np.ndarray | None, limits: LimitsConfig
) -> tuple[int, str] | None:
    """The first row of a log no sensor of the rover could give, and why (None: all plausible).

    The bounds are physical (``limits``): times within the clock and strictly increasing, after
    ``previous`` (the last row accepted before these) too; leg revolutions within a mission's and
    changing no faster than a leg turns; gyro and accelerometer within their full scale.

    Args:
        kind: "odometry" (rows t_s, left_rev, right_rev) or "imu" (t_s, gx, gy, gz, ax, ay, az).
        rows: (N, 3) or (N, 7) float64, finite.
        previous: (3,) or (7,) the row before them, or None.
    """
    if rows.shape[0] == 0:
        return None
    every = rows if previous is None else np.vstack([previous, rows])
    offset = 0 if previous is None else 1  # index into ``every`` of rows[0]
    t = every[:, 0]
    checks: list[tuple[np.ndarray, Any]] = [
        (
            np.abs(rows[:, 0]) > limits.max_clock_s,
            lambda i: f"t_s {rows[i, 0]:.6g} is beyond any clock's {limits.max_clock_s:.6g} s (limits.max_clock_s)",
        ),
        (
            np.diff(t, prepend=-np.inf)[offset:] <= 0,
            lambda i: f"t_s {rows[i, 0]:.6g} does not follow the row before ({t[i + offset - 1]:.6g})",
        ),
    ]
    if kind == "odometry":
        revs = rows[:, 1:3]
        step = np.abs(np.diff(every[:, 1:3], axis=0, prepend=every[:1, 1:3]))[offset:]
        dt = np.diff(t, prepend=t[0])[offset:]
        allowed = limits.max_leg_rev_per_s * np.maximum(dt, 0.0) + limits.leg_rev_jitter
        checks += [
            (
                np.any(np.abs(revs) > limits.max_leg_revolutions, axis=1),
                lambda i: (
                    f"{np.abs(revs[i]).max():.6g} leg revolutions are beyond a mission's "
                    f"{limits.max_leg_revolutions:.6g} (limits.max_leg_revolutions)"
                ),
            ),
            (
                np.any(step > allowed[:, None], axis=1),
                lambda i: (
                    f"the legs turned {step[i].max():.6g} revolutions in {dt[i]:.6g} s, faster than "
                    f"{limits.max_leg_rev_per_s:g} rev/s (limits.max_leg_rev_per_s)"
                ),
            ),
        ]
    elif kind == "imu":
        checks += [
            (
                np.any(np.abs(rows[:, 1:4]) > limits.max_gyro_rad_s, axis=1),
                lambda i: (
                    f"a gyro rate of {np.abs(rows[i, 1:4]).max():.6g} rad/s is beyond its full scale "
                    f"{limits.max_gyro_rad_s:g} (limits.max_gyro_rad_s)"
                ),
            ),
            (
                np.any(np.abs(rows[:, 4:7]) > limits.max_accel_m_s2, axis=1),
                lambda i: (
                    f"an acceleration of {np.abs(rows[i, 4:7]).max():.6g} m/s2 is beyond its full scale "
                    f"{limits.max_accel_m_s2:g} (limits.max_accel_m_s2)"
                ),
            ),
        ]
    else:
        raise ValueError(f"kind must be odometry or imu, got {kind!r}")
    found = [(int(np.argmax(bad)), message) for bad, message in checks if np.any(bad)]
    if not found:
        return None
    index, message = min(found, key=lambda item: item[0])
    return index, message(index)


def frame_rows_problem(
    frame: np.ndarray, t_s: np.ndarray, *, previous: tuple[int, float] | None, limits: LimitsConfig
) -> tuple[int, str] | None:
    """The first frame whose number or time no camera could give, and why (None: all plausible).

    Numbers and times strictly increase (after ``previous``: the last frame's (frame, t_s)),
    times stay within the clock, two frames are at most ``limits.max_frame_step_s`` apart and
    numbers advance no faster than the camera's fastest frame rate (a number 10^15 ahead would
    make every later frame "from the past").

    Args:
        frame: (N,) int64; t_s: (N,) float64, finite.
    """
    if frame.size == 0:
        return None
    all_frames = frame if previous is None else np.concatenate([[previous[0]], frame])
    all_t = t_s if previous is None else np.concatenate([[previous[1]], t_s])
    offset = 0 if previous is None else 1
    d_frame = np.diff(all_frames, prepend=all_frames[0] - 1)[offset:]
    d_t = np.diff(all_t, prepend=-np.inf)[offset:]
    if previous is None:
        d_t[0] = 1.0  # the first frame has no step
    checks = [
        (frame < 0, lambda i: f"frame {frame[i]} is negative"),
        (
            np.abs(t_s) > limits.max_clock_s,
            lambda i: f"t_s {t_s[i]:.6g} is beyond any clock's {limits.max_clock_s:.6g} s (limits.max_clock_s)",
        ),
        (d_frame <= 0, lambda i: f"frame {frame[i]} does not follow frame {all_frames[i + offset - 1]}"),
        (d_t <= 0, lambda i: f"t_s {t_s[i]:.6g} does not follow the last frame's {all_t[i + offset - 1]:.6g}"),
        (
            d_t > limits.max_frame_step_s,
            lambda i: (
                f"t_s {t_s[i]:.6g} is {d_t[i]:.6g} s after the last frame's, more than "
                f"{limits.max_frame_step_s:g} s (limits.max_frame_step_s)"
            ),
        ),
        (
            (d_t > 0) & (d_frame > limits.max_camera_fps * np.where(d_t > 0, d_t, 0.0) + 1),
            lambda i: (
                f"frame {frame[i]} is {d_frame[i]} frames after the last in {d_t[i]:.6g} s, faster than "
                f"{limits.max_camera_fps:g} fps (limits.max_camera_fps)"
            ),
        ),
    ]
    found = [(int(np.argmax(bad)), message) for bad, message in checks if np.any(bad)]
    if not found:
        return None
    index, message = min(found, key=lambda item: item[0])
    return index, message(index)


def _write_csv(path: Path, columns: Sequence[str], arrays: Sequence[np.ndarray]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in zip(*arrays):
            # repr of a float round-trips exactly; ints stay ints
            writer.writerow([repr(int(v)) if isinstance(v, np.integer) else repr(float(v)) for v in row])


def read_frame_times(path: str | Path, *, limits: LimitsConfig = DEFAULT_LIMITS) -> FrameTimes:
    """Read frames.csv (frame,t_s): numbers and times strictly increasing and plausible."""
    path = Path(path)
    data, lines = _read_csv(
        path, ("frame", "t_s"), integer=("frame",), max_rows=limits.max_clip_frames, limit="limits.max_clip_frames"
    )
    problem = frame_rows_problem(data["frame"], data["t_s"], previous=None, limits=limits)
    if problem is not None:
        raise InputError(path, f"line {lines[problem[0]]}: {problem[1]}")
    return FrameTimes(frame=data["frame"], t_s=data["t_s"])


def write_frame_times(times: FrameTimes, path: str | Path) -> None:
    """Write frames.csv."""
    _write_csv(Path(path), ("frame", "t_s"), (times.frame, times.t_s))


ODOMETRY_COLUMNS = ("t_s", "left_rev", "right_rev")


def _read_log(path: Path, kind: str, columns: Sequence[str], limits: LimitsConfig) -> dict[str, np.ndarray]:
    data, lines = _read_csv(path, columns, max_rows=limits.max_log_rows, limit="limits.max_log_rows")
    problem = log_rows_problem(kind, np.column_stack([data[c] for c in columns]), previous=None, limits=limits)
    if problem is not None:
        raise InputError(path, f"line {lines[problem[0]]}: {problem[1]}")
    return data


def read_odometry(path: str | Path, *, limits: LimitsConfig = DEFAULT_LIMITS) -> OdometryLog:
    """Read odometry.csv (t_s,left_rev,right_rev), each row checked against the legs' physics."""
    data = _read_log(Path(path), "odometry", ODOMETRY_COLUMNS, limits)
    return OdometryLog(t_s=data["t_s"], left_rev=data["left_rev"], right_rev=data["right_rev"])


def write_odometry(log: OdometryLog, path: str | Path) -> None:
    """Write odometry.csv."""
    _write_csv(Path(path), ODOMETRY_COLUMNS, (log.t_s, log.left_rev, log.right_rev))


IMU_COLUMNS = ("t_s", "gx", "gy", "gz", "ax", "ay", "az")


def read_imu(path: str | Path, *, limits: LimitsConfig = DEFAULT_LIMITS) -> ImuLog:
    """Read imu.csv (t_s,gx,gy,gz,ax,ay,az; rad/s and m/s², rover frame), within the IMU's range."""
    data = _read_log(Path(path), "imu", IMU_COLUMNS, limits)
    gyro = np.stack([data["gx"], data["gy"], data["gz"]], axis=1)
    accel = np.stack([data["ax"], data["ay"], data["az"]], axis=1)
    return ImuLog(t_s=data["t_s"], gyro_rad_s=gyro, accel_m_s2=accel)


def write_imu(log: ImuLog, path: str | Path) -> None:
    """Write imu.csv."""
    columns = [log.t_s, *log.gyro_rad_s.T, *log.accel_m_s2.T]
    _write_csv(Path(path), IMU_COLUMNS, columns)


# ---------------------------------------------------------------------------------------------
# Ground truth (opal-truth/1)


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthRock:
    """A rock of the scene: its box's middle in the world frame, its size and yaw."""

    id: int
    center_m: tuple[float, float, float] | None  # None: not measured (a labelled rock without tape)
    size_m: tuple[float, float, float]  # width, length, height
    yaw_rad: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthFrameRock:
    """A rock within 3 m in one frame; ``box_px`` is None when out of view."""

    id: int
    box_px: tuple[int, int, int, int] | None
    visible_fraction: float
    distance_m: float | None  # None: not measured (labelled truth outside the tape's span)
    lateral_m: float | None


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthClosest:
    """The closest obstacle in the corridor ahead, in view or not."""

    id: int
    distance_m: float


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TruthFrame:
    """One frame's truth. T_world_rover: (4, 4) float64."""

    frame: int
    t_s: float
    T_world_rover: np.ndarray
    rocks: tuple[TruthFrameRock, ...]
    closest: TruthClosest | None
    zone: str
    faults: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        T = np.array(self.T_world_rover, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_world_rover must be a finite 4x4 matrix, got shape {T.shape}")
        object.__setattr__(self, "T_world_rover", _readonly(T))
        if self.zone not in ZONE_NAMES:
            raise ValueError(f"zone must be one of {list(ZONE_NAMES)}, got {describe(self.zone)}")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Truth:
    """A clip's ground truth. ``source`` says how it was made (``synthetic``, ``labelled``)."""

    rocks: tuple[TruthRock, ...]
    frames: tuple[TruthFrame, ...]
    source: str = "synthetic"
    extra: dict[str, Any] = field(default_factory=dict)


def truth_to_dict(truth: Truth) -> dict[str, Any]:
    """Return the truth as the JSON data of truth.json."""

    def frame_rock(r: TruthFrameRock) -> dict[str, Any]:
        return {
            "id": r.id,
            "box_px": None if r.box_px is None else list(r.box_px),
            "visible_fraction": r.visible_fraction,
            "distance_m": r.distance_m,
            "lateral_m": r.lateral_m,
        }

    return {
        "format": TRUTH_FORMAT,
        "source": truth.source,
        **truth.extra,
        "rocks": [
            {
                "id": r.id,
                "center_m": None if r.center_m is None else list(r.center_m),
                "size_m": list(r.size_m),
                "yaw_rad": r.yaw_rad,
            }
            for r in truth.rocks
        ],
        "frames": [
            {
                "frame": f.frame,
                "t_s": f.t_s,
                "T_world_rover": f.T_world_rover.tolist(),
                "rocks": [frame_rock(r) for r in f.rocks],
                "closest": None if f.closest is None else {"id": f.closest.id, "distance_m": f.closest.distance_m},
                "zone": f.zone,
                "faults": list(f.faults),
            }
            for f in truth.frames
        ],
    }


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {describe(value)}")
    return float(value)


def _numbers(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{where} must be a list of {n} numbers, got {describe(value)}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _integer(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where} must be an integer, got {describe(value)}")
    return value


def truth_from_dict(data: Any, *, source: str) -> Truth:
    """Build a Truth from truth.json's data.

    Raises:
        InputError: Naming ``source`` and the entry that is wrong.
    """
    if not isinstance(data, dict):
        raise InputError(source, "truth must be a JSON object")
    if data.get("format") != TRUTH_FORMAT:
        raise InputError(source, f"format must be {TRUTH_FORMAT!r}, got {describe(data.get('format'))}")
    try:
        rocks = []
        for i, r in enumerate(data.get("rocks", [])):
            where = f"rocks[{i}]"
            rocks.append(
                TruthRock(
                    id=_integer(r["id"], f"{where}.id"),
                    center_m=None if r["center_m"] is None else _numbers(r["center_m"], 3, f"{where}.center_m"),
                    size_m=_numbers(r["size_m"], 3, f"{where}.size_m"),
                    yaw_rad=_number(r["yaw_rad"], f"{where}.yaw_rad"),
                )
            )
        frames = []
        for i, f in enumerate(data.get("frames", [])):
            where = f"frames[{i}]"
            frame_rocks = []
            for j, r in enumerate(f["rocks"]):
                w = f"{where}.rocks[{j}]"
                box = r["box_px"]
                if box is not None:
                    box = tuple(int(v) for v in _numbers(box, 4, f"{w}.box_px"))
                    if box[2] <= box[0] or box[3] <= box[1]:
                        raise ValueError(f"{w}.box_px must have x1 > x0 and y1 > y0, got {list(box)}")
                frame_rocks.append(
                    TruthFrameRock(
                        id=_integer(r["id"], f"{w}.id"),
                        box_px=box,
                        visible_fraction=_number(r["visible_fraction"], f"{w}.visible_fraction"),
                        distance_m=None if r["distance_m"] is None else _number(r["distance_m"], f"{w}.distance_m"),
                        lateral_m=None if r["lateral_m"] is None else _number(r["lateral_m"], f"{w}.lateral_m"),
                    )
                )
            closest = f.get("closest")
            if closest is not None:
                closest = TruthClosest(
                    id=_integer(closest["id"], f"{where}.closest.id"),
                    distance_m=_number(closest["distance_m"], f"{where}.closest.distance_m"),
                )
            faults = f.get("faults", [])
            if not isinstance(faults, list) or not all(isinstance(x, str) for x in faults):
                raise ValueError(f"{where}.faults must be a list of names")
            frames.append(
                TruthFrame(
                    frame=_integer(f["frame"], f"{where}.frame"),
                    t_s=_number(f["t_s"], f"{where}.t_s"),
                    T_world_rover=np.array(f["T_world_rover"], dtype=np.float64),
                    rocks=tuple(frame_rocks),
                    closest=closest,
                    zone=f["zone"],
                    faults=tuple(faults),
                )
            )
    except KeyError as exc:
        raise InputError(source, f"missing key {exc.args[0]!r}") from None
    except (ValueError, TypeError) as exc:
        raise InputError(source, str(exc)) from None
    extra = {k: v for k, v in data.items() if k not in ("format", "source", "rocks", "frames")}
    return Truth(rocks=tuple(rocks), frames=tuple(frames), source=str(data.get("source", "synthetic")), extra=extra)


def read_truth(path: str | Path, *, limits: LimitsConfig = DEFAULT_LIMITS) -> Truth:
    """Read truth.json (opal-truth/1), bounded in size, depth and values (``limits``)."""
    path = Path(path)
    data = safe_io.read_json(
        path,
        max_bytes=limits.max_json_bytes,
        max_depth=limits.max_nesting,
        max_elements=limits.max_json_elements,
        limit="limits.max_json_bytes",
    )
    return truth_from_dict(data, source=str(path))


def write_truth(truth: Truth, path: str | Path) -> None:
    """Write truth.json."""
    Path(path).write_text(json.dumps(truth_to_dict(truth), indent=1), encoding="utf-8")


# ---------------------------------------------------------------------------------------------
# The clip


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StereoPair:
    """One frame's raw (unrectified) images: (H, W) or (H, W, 3) uint8 each."""

    frame: int
    t_s: float
    left: np.ndarray
    right: np.ndarray


MAX_NAME_CHARS = 200


def _load_clip_info(path: Path, limits: LimitsConfig) -> ClipInfo:
    data = safe_io.read_yaml(
        path,
        max_bytes=limits.max_yaml_bytes,
        max_depth=limits.max_nesting,
        max_nodes=limits.max_yaml_nodes,
        missing="not found: is this folder an opal-clip/1 clip?",
    )
    if not isinstance(data, dict):
        raise InputError(path, "must be a mapping {format, name, fps, image_size, stereo}")
    if data.get("format") != CLIP_FORMAT:
        raise InputError(path, f"format must be {CLIP_FORMAT!r}, got {describe(data.get('format'))}")
    try:
        size = data["image_size"]
        if not (isinstance(size, list) and len(size) == 2 and all(type(v) is int for v in size)):
            raise ValueError(f"image_size must be [width, height], got {describe(size)}")
        if size[0] * size[1] > limits.max_image_pixels:
            raise ValueError(
                f"image_size {size[0]}x{size[1]} is more than {limits.max_image_pixels} pixels "
                "(limits.max_image_pixels)"
            )
        fps = _number(data["fps"], "fps")
        if fps > limits.max_camera_fps:
            raise ValueError(f"fps {fps:g} is more than the camera's {limits.max_camera_fps:g} (limits.max_camera_fps)")
        name, stereo = data["name"], data["stereo"]
        if not isinstance(name, str | int | float) or isinstance(name, bool) or len(str(name)) > MAX_NAME_CHARS:
            raise ValueError(f"name must be a text of at most {MAX_NAME_CHARS} characters, got {describe(name)}")
        layouts = [layout.value for layout in StereoLayout]
        if stereo not in layouts:
            raise ValueError(f"stereo must be one of {layouts}, got {describe(stereo)}")
        return ClipInfo(name=str(name), fps=fps, image_size=(size[0], size[1]), stereo=StereoLayout(stereo))
    except KeyError as exc:
        raise InputError(path, f"missing key {exc.args[0]!r}") from None
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


INPUT_FILES = ("clip.yaml", "calibration.yaml", "frames.csv", "odometry.csv", "imu.csv")


def content_digest(folder: Path, names: Sequence[str] = INPUT_FILES) -> str:
    """A hash of a clip's small files: which frames, when, the calibration and logs, cheaply."""
    digest = hashlib.sha256()
    for name in names:
        path = Path(folder) / name
        digest.update(name.encode())
        digest.update(path.read_bytes() if path.is_file() else b"-")
    return digest.hexdigest()[:16]


class Clip:
    """An opened clip: metadata, calibration and logs loaded; frames read on demand.

    Use :func:`open_clip`. Reading frames in order is cheapest (a video is decoded
    sequentially); random access works for both layouts.
    """

    def __init__(self, path: Path, limits: LimitsConfig = DEFAULT_LIMITS) -> None:
        self.path = path
        self.limits = limits
        if not path.is_dir():
            raise InputError(path, "clip folder not found")
        self.info = _load_clip_info(path / "clip.yaml", limits)
        self.calibration: StereoCalibration = load_calibration(path / "calibration.yaml", limits=limits)
        if self.calibration.image_size != self.info.image_size:
            raise InputError(
                path / "calibration.yaml",
                f"image_size {list(self.calibration.image_size)} differs from clip.yaml's {list(self.info.image_size)}",
            )
        self.times = read_frame_times(path / "frames.csv", limits=limits)
        self._video: cv2.VideoCapture | None = None
        self._video_next = 0
        if self.info.stereo is StereoLayout.SIDE_BY_SIDE:
            safe_io.check_regular_file(path / "stereo.mp4", missing="not found (clip.yaml says stereo: side_by_side)")

    def __len__(self) -> int:
        return int(self.times.frame.size)

    def __enter__(self) -> Clip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the video decoder, if one is open."""
        if self._video is not None:
            self._video.release()
            self._video = None

    def has(self, name: str) -> bool:
        """Whether the clip has the optional file ``name`` (odometry.csv, imu.csv, truth.json).

        Anything of that name counts (a FIFO, a dangling link): reading it then says what it is.
        """
        return os.path.lexists(self.path / name)

    def read_odometry(self) -> OdometryLog:
        """Read odometry.csv."""
        return read_odometry(self.path / "odometry.csv", limits=self.limits)

    def read_imu(self) -> ImuLog:
        """Read imu.csv."""
        return read_imu(self.path / "imu.csv", limits=self.limits)

    def read_truth(self) -> Truth:
        """Read truth.json."""
        return read_truth(self.path / "truth.json", limits=self.limits)

    def source_of(self, name: str) -> Path:
        """The file ``name`` of the clip, for messages."""
        return self.path / name

    def identity(self) -> str:
        """A digest of what a run reads besides the images (:data:`INPUT_FILES`)."""
        return content_digest(self.path)

    def _read_png(self, side: str, frame: int) -> np.ndarray:
        file = self.path / side / f"{frame:06d}.png"
        try:
            data = safe_io.read_file(
                file,
                max_bytes=self.limits.max_image_bytes,
                limit="limits.max_image_bytes",
                missing="image file missing",
            )
        except InputError as exc:
            raise FrameError(file, exc.problem) from None
        return decode_image(data, file, self.info.image_size)

    def _read_video_frame(self, index: int) -> np.ndarray:
        file = self.path / "stereo.mp4"
        if self._video is None or index != self._video_next:
            if self._video is None:
                self._video = cv2.VideoCapture(str(file))
                if not self._video.isOpened():
                    self._video = None
                    raise FrameError(file, "cannot open the video")
                w, h = self.info.image_size
                size = (int(self._video.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._video.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                if size != (2 * w, h):  # from the container, before any frame is decoded
                    self._video.release()
                    self._video = None
                    raise FrameError(file, f"video is {size[0]}x{size[1]}, expected {2 * w}x{h} (left|right)")
            self._video.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = self._video.read()
        self._video_next = index + 1
        if not ok:
            raise FrameError(file, f"frame {index} cannot be decoded (video too short or corrupt)")
        w, h = self.info.image_size
        if image.shape[:2] != (h, 2 * w):
            raise FrameError(
                file, f"video frame is {image.shape[1]}x{image.shape[0]}, expected {2 * w}x{h} (left|right)"
            )
        return image

    def read_pair(self, index: int) -> StereoPair:
        """Read the ``index``-th frame of frames.csv.

        Raises:
            FrameError: Code 20, when this frame's images are missing, corrupt or malformed.
            IndexError: When ``index`` is outside the clip.
        """
        if not 0 <= index < len(self):
            raise IndexError(f"frame index {index} outside the clip's {len(self)} frames")
        frame = int(self.times.frame[index])
        t_s = float(self.times.t_s[index])
        if self.info.stereo is StereoLayout.PAIRS:
            left, right = self._read_png("left", frame), self._read_png("right", frame)
            if left.shape != right.shape:
                raise FrameError(
                    self.path / "right" / f"{frame:06d}.png", f"right image has shape {right.shape}, left {left.shape}"
                )
        else:
            both = self._read_video_frame(frame)
            w = self.info.image_size[0]
            left, right = both[:, :w], both[:, w:]
        return StereoPair(frame=frame, t_s=t_s, left=left, right=right)

    def iter_pairs(self) -> Iterator[tuple[int, float, StereoPair | FrameError]]:
        """Yield (frame, t_s, pair or the FrameError of that frame) for every frame, in order."""
        for index in range(len(self)):
            frame, t_s = int(self.times.frame[index]), float(self.times.t_s[index])
            try:
                pair = self.read_pair(index)
            except FrameError as exc:  # without its traceback, which holds the frame's arrays
                pair = exc.with_traceback(None)
            yield frame, t_s, pair


def open_clip(path: str | Path, *, bag: Any = None, limits: LimitsConfig = DEFAULT_LIMITS) -> Clip:
    """Open a clip folder, or a ROS bag read as a clip.

    Open a clip folder, checking its metadata, calibration and frames.csv; or a ROS bag,
    read as a clip (:mod:`opal.bag`; ``bag``: its :class:`~opal.bag.reader.BagOptions`).

    Args:
        limits: The bounds every file of it is read within (the config's ``limits``).

    Raises:
        InputError: One line naming the file and the problem.
    """
    from opal.bag import is_bag

    if is_bag(path):
        from opal.bag.reader import open_bag

        return open_bag(path, bag)
    return Clip(Path(path), limits)


class ClipWriter:
    """Write a clip frame by frame; ``close()`` (or leaving the ``with``) writes frames.csv.

    A side-by-side clip's stereo.mp4 is lossless FFV1 by default, so a written clip reads back
    identically; ``video_codec="mp4v"`` writes the small, lossy kind a camera records.

    Example:
        with ClipWriter(out, info, calibration) as writer:
            writer.write_pair(0, 0.0, left, right)
            writer.write_odometry(log)
    """

    def __init__(
        self,
        path: str | Path,
        info: ClipInfo,
        calibration: StereoCalibration,
        *,
        overwrite: bool = False,
        video_codec: str = "FFV1",
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise InputError(self.path, "folder exists and is not empty (use overwrite)")
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        if calibration.image_size != info.image_size:
            raise ValueError("calibration and clip image sizes differ")
        self.info = info
        self._frames: list[int] = []
        self._times: list[float] = []
        self._video: cv2.VideoWriter | None = None
        self._codec = video_codec
        clip_yaml = {
            "format": CLIP_FORMAT,
            "name": info.name,
            "fps": info.fps,
            "image_size": list(info.image_size),
            "stereo": info.stereo.value,
        }
        (self.path / "clip.yaml").write_text(yaml.safe_dump(clip_yaml, sort_keys=False), encoding="utf-8")
        save_calibration(calibration, self.path / "calibration.yaml")
        if info.stereo is StereoLayout.PAIRS:
            (self.path / "left").mkdir()
            (self.path / "right").mkdir()

    def __enter__(self) -> ClipWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write_pair(self, frame: int, t_s: float, left: np.ndarray, right: np.ndarray, *, images: bool = True) -> None:
        """Append a frame; ``images=False`` records the row only (a dropped frame)."""
        if self._frames and (frame <= self._frames[-1] or t_s <= self._times[-1]):
            raise ValueError("frames must be written with increasing frame number and t_s")
        w, h = self.info.image_size
        for image in (left, right):
            if image.dtype != np.uint8 or image.shape[:2] != (h, w):
                raise ValueError(f"images must be uint8 {w}x{h}, got {image.dtype} {image.shape}")
        self._frames.append(int(frame))
        self._times.append(float(t_s))
        if self.info.stereo is StereoLayout.PAIRS:
            if images:
                for side, image in (("left", left), ("right", right)):
                    cv2.imwrite(str(self.path / side / f"{frame:06d}.png"), image)
            return
        both = np.hstack([self._bgr(left), self._bgr(right)])
        if self._video is None:
            if frame != 0:
                raise ValueError("a side-by-side clip's frames must be numbered from 0")
            self._video = cv2.VideoWriter(
                str(self.path / "stereo.mp4"),
                cv2.CAP_FFMPEG,
                cv2.VideoWriter_fourcc(*self._codec),
                self.info.fps,
                (2 * w, h),
            )
            if not self._video.isOpened():
                raise InputError(self.path / "stereo.mp4", f"cannot open a video writer ({self._codec})")
        if frame != len(self._frames) - 1:
            raise ValueError("a side-by-side clip's frames must be consecutive (frame = video index)")
        self._video.write(both)

    @staticmethod
    def _bgr(image: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image

    def write_odometry(self, log: OdometryLog) -> None:
        """Write odometry.csv."""
        write_odometry(log, self.path / "odometry.csv")

    def write_imu(self, log: ImuLog) -> None:
        """Write imu.csv."""
        write_imu(log, self.path / "imu.csv")

    def write_truth(self, truth: Truth) -> None:
        """Write truth.json."""
        write_truth(truth, self.path / "truth.json")

    def close(self) -> None:
        """Finish the video (if any) and write frames.csv."""
        if self._video is not None:
            self._video.release()
            self._video = None
        times = FrameTimes(frame=np.array(self._frames, dtype=np.int64), t_s=np.array(self._times, dtype=np.float64))
        write_frame_times(times, self.path / "frames.csv")


def clip_from_video(
    video: str | Path,
    calibration: str | Path,
    folder: str | Path,
    *,
    odometry: str | Path | None = None,
    imu: str | Path | None = None,
    fps: float | None = None,
    limits: LimitsConfig = DEFAULT_LIMITS,
) -> Path:
    """Make a clip folder around a side-by-side stereo video (as a StereoPi records) and its files.

    The video is linked, not copied; frame times are i / fps (the video's own rate unless given);
    the logs are copied when given (their times must be on the video's clock), once they have
    been read and found sound.

    Raises:
        InputError: Naming the video, calibration or log that cannot be used.
    """
    video, calibration, folder = Path(video), Path(calibration), Path(folder)
    safe_io.check_regular_file(video, missing="video not found")
    capture = cv2.VideoCapture(str(video))
    try:
        if not capture.isOpened():
            raise InputError(video, "cannot be opened as a video")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        rate = fps or float(capture.get(cv2.CAP_PROP_FPS))
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        capture.release()
    if count < 1 or not rate or rate <= 0:
        raise InputError(video, f"has {count} frames at {rate} fps; pass --fps when the container does not say")
    if count > limits.max_clip_frames:
        raise InputError(video, f"has {count} frames, more than {limits.max_clip_frames} (limits.max_clip_frames)")
    cal = load_calibration(calibration, limits=limits)
    if (width // 2, height) != cal.image_size:
        raise InputError(
            calibration, f"image_size {list(cal.image_size)}, but the video's halves are {width // 2}x{height}"
        )
    folder.mkdir(parents=True, exist_ok=True)
    info = {
        "format": CLIP_FORMAT,
        "name": video.stem,
        "fps": rate,
        "image_size": [width // 2, height],
        "stereo": StereoLayout.SIDE_BY_SIDE.value,
    }
    (folder / "clip.yaml").write_text(yaml.safe_dump(info, sort_keys=False), encoding="utf-8")
    shutil.copyfile(calibration, folder / "calibration.yaml")
    target = folder / "stereo.mp4"
    target.unlink(missing_ok=True)
    target.symlink_to(video.resolve())
    frames = np.arange(count, dtype=np.int64)
    write_frame_times(FrameTimes(frame=frames, t_s=frames / rate), folder / "frames.csv")
    for source, name, reader in ((odometry, "odometry.csv", read_odometry), (imu, "imu.csv", read_imu)):
        (folder / name).unlink(missing_ok=True)
        if source is not None:
            reader(source, limits=limits)  # a regular file, within its bounds, every row plausible
            shutil.copyfile(source, folder / name)
    return folder
