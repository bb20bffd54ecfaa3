"""Ground truth (truth.json, ``opal-truth/1``): its types, reading and writing."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from opal import safe_io
from opal.clip.format import DEFAULT_LIMITS, TRUTH_FORMAT, finite_number
from opal.config import LimitsConfig
from opal.safe_io import describe
from opal.status import InputError
from vocab.arrays import readonly
from vocab.zones import Zone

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
    zone: Zone
    faults: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        T = np.array(self.T_world_rover, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_world_rover must be a finite 4x4 matrix, got shape {T.shape}")
        object.__setattr__(self, "T_world_rover", readonly(T))
        if self.zone not in tuple(Zone):
            raise ValueError(f"zone must be one of {[z.value for z in Zone]}, got {describe(self.zone)}")
        object.__setattr__(self, "zone", Zone(self.zone))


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


def _numbers(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{where} must be a list of {n} numbers, got {describe(value)}")
    return tuple(finite_number(v, f"{where}[{i}]") for i, v in enumerate(value))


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
                    yaw_rad=finite_number(r["yaw_rad"], f"{where}.yaw_rad"),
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
                        visible_fraction=finite_number(r["visible_fraction"], f"{w}.visible_fraction"),
                        distance_m=None
                        if r["distance_m"] is None
                        else finite_number(r["distance_m"], f"{w}.distance_m"),
                        lateral_m=None if r["lateral_m"] is None else finite_number(r["lateral_m"], f"{w}.lateral_m"),
                    )
                )
            closest = f.get("closest")
            if closest is not None:
                closest = TruthClosest(
                    id=_integer(closest["id"], f"{where}.closest.id"),
                    distance_m=finite_number(closest["distance_m"], f"{where}.closest.distance_m"),
                )
            faults = f.get("faults", [])
            if not isinstance(faults, list) or not all(isinstance(x, str) for x in faults):
                raise ValueError(f"{where}.faults must be a list of names")
            frames.append(
                TruthFrame(
                    frame=_integer(f["frame"], f"{where}.frame"),
                    t_s=finite_number(f["t_s"], f"{where}.t_s"),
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
