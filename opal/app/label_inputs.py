"""opal label's inputs: the seeds (keyframe boxes a person drew) and the tape (measured distances), checked."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from opal.status import InputError

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (x1, y1 exclusive), left image pixels


@dataclass(frozen=True, slots=True, kw_only=True)
class Seed:
    """A rock to label: its keyframe boxes (sorted by frame) and what a person measured."""

    id: int
    description: str
    keyframes: tuple[tuple[int, Box], ...]
    height_m: float | None


def read_seeds(path: Path, frames: list[int], size: tuple[int, int]) -> list[Seed]:
    """Read and check seeds.yaml against the clip's frame numbers and image size (w, h).

    Raises:
        InputError: Naming the file and the entry: unknown frame, a box outside the image or
            empty, a repeated id or keyframe, a missing field.
    """
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    except yaml.YAMLError:
        raise InputError(path, "not valid YAML") from None
    if not isinstance(data, dict) or not isinstance(data.get("rocks"), list) or not data["rocks"]:
        raise InputError(path, "must be a mapping with a non-empty list 'rocks'")
    known, w, h = set(frames), size[0], size[1]
    seeds, ids = [], set()
    for i, item in enumerate(data["rocks"]):
        where = f"rocks[{i}]"
        if not isinstance(item, dict):
            raise InputError(path, f"{where}: must be a mapping with id and keyframes")
        rock_id = item.get("id")
        if not isinstance(rock_id, int) or isinstance(rock_id, bool) or rock_id < 1:
            raise InputError(path, f"{where}.id: must be an integer >= 1, got {rock_id!r}")
        if rock_id in ids:
            raise InputError(path, f"{where}.id: rock {rock_id} is given twice")
        ids.add(rock_id)
        height = item.get("height_m")
        if height is not None and (
            not isinstance(height, (int, float)) or isinstance(height, bool) or not 0 < height < 5
        ):
            raise InputError(path, f"{where}.height_m: must be a number of metres, got {height!r}")
        keyframes = item.get("keyframes")
        if not isinstance(keyframes, list) or not keyframes:
            raise InputError(path, f"{where}.keyframes: must be a non-empty list of {{frame, box_px}}")
        boxes: dict[int, Box] = {}
        for k, key in enumerate(keyframes):
            kwhere = f"{where}.keyframes[{k}]"
            frame = key.get("frame") if isinstance(key, dict) else None
            if not isinstance(frame, int) or isinstance(frame, bool) or frame not in known:
                raise InputError(path, f"{kwhere}.frame: {frame!r} is no frame of the clip")
            if frame in boxes:
                raise InputError(path, f"{kwhere}.frame: rock {rock_id} has two keyframes at frame {frame}")
            box = key.get("box_px")
            if (
                not isinstance(box, list)
                or len(box) != 4
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in box)
            ):
                raise InputError(path, f"{kwhere}.box_px: must be [x0, y0, x1, y1], got {box!r}")
            x0, y0, x1, y1 = (int(round(v)) for v in box)
            if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
                raise InputError(path, f"{kwhere}.box_px: {box} is not a box inside the {w}x{h} image")
            if x1 - x0 < 4 or y1 - y0 < 4:
                raise InputError(path, f"{kwhere}.box_px: {box} is smaller than 4x4 pixels")
            boxes[frame] = (x0, y0, x1, y1)
        seeds.append(
            Seed(
                id=rock_id,
                description=str(item.get("description", "")),
                keyframes=tuple(sorted(boxes.items())),
                height_m=None if height is None else float(height),
            )
        )
    return seeds


def read_tape(path: Path, rock_ids: set[int], frames: list[int]) -> dict[int, list[tuple[int, float]]]:
    """Read tape.csv (frame,rock_id,distance_m): each rock's measured (frame, distance), by frame.

    Raises:
        InputError: Naming the file and the line: a wrong header, an unknown rock or frame, a
            distance that is no positive number, a frame measured twice for one rock.
    """
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    known = set(frames)
    tape: dict[int, dict[int, float]] = {}
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or [c.strip() for c in header] != ["frame", "rock_id", "distance_m"]:
            raise InputError(path, f"line 1: header must be frame,rock_id,distance_m, got {header}")
        for line, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != 3:
                raise InputError(path, f"line {line}: expected 3 fields, got {len(row)}")
            try:
                frame, rock_id, distance = int(row[0]), int(row[1]), float(row[2])
            except ValueError:
                raise InputError(path, f"line {line}: {','.join(row)!r} is not frame,rock_id,distance_m") from None
            if rock_id not in rock_ids:
                raise InputError(
                    path,
                    f"line {line}: rock {rock_id} is not in the seeds (known: {', '.join(map(str, sorted(rock_ids)))})",
                )
            if frame not in known:
                raise InputError(path, f"line {line}: frame {frame} is no frame of the clip")
            if not (math.isfinite(distance) and distance > 0):
                raise InputError(path, f"line {line}: distance_m must be a positive number, got {row[2]!r}")
            if frame in tape.setdefault(rock_id, {}):
                raise InputError(path, f"line {line}: rock {rock_id} at frame {frame} is measured twice")
            tape[rock_id][frame] = distance
    return {rock_id: sorted(points.items()) for rock_id, points in tape.items()}
