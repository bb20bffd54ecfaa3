"""The CSV files of a clip: frames.csv, odometry.csv and imu.csv, read within limits."""

from __future__ import annotations

import array
import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from opal import safe_io
from opal.clip.format import DEFAULT_LIMITS, FrameTimes
from opal.config import LimitsConfig
from opal.status import InputError
from vocab.logs import ImuLog, OdometryLog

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
