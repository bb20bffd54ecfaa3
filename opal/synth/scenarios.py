"""Named scenarios: the thesis' test cases (7.2) and the ones it missed.

Positions are in the scene frame (the rover's start: x forward, y left). The seed varies the
details (terrain, rock shapes, pebbles, small offsets of a few centimetres), never the case.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from opal.synth.motion import Segment
from opal.synth.render import Lighting, Surfaces
from opal.synth.rocks import RockSpec
from opal.synth.terrain import Crater, TerrainSpec

PEBBLE_MAX_HEIGHT_M = 0.025  # below the 3 cm obstacle line with a margin


@dataclass(frozen=True, slots=True, kw_only=True)
class SceneLook:
    """A scene's light, surfaces and camera (the named scenarios take theirs from the config).

    exposure_stops: None for the config's fixed exposure gain; else an automatic exposure
    (``render.auto_exposure_gain``) set this many stops brighter. read_noise_dn: the sensor's
    read noise, grey levels (shot noise on top). vignetting: the corners' light falloff
    (``render.vignetting_falloff``). jpeg_quality: 0 for none. camera_height_m and
    camera_pitch_rad: the left camera's mount (positive pitch looks down), as calibration.yaml
    states it. supersample: rays a pixel per side (as ``synth.supersample``); None: the config's.
    """

    lighting: Lighting
    surfaces: Surfaces
    exposure_stops: float | None
    read_noise_dn: float
    lens_blur_px: float
    vignetting: float
    jpeg_quality: int
    camera_height_m: float
    camera_pitch_rad: float
    supersample: int | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """A scene and a walk through it.

    look: None takes the light, surfaces and camera from the config. factors: what a
    randomized scene drew (JSON-ready, written to truth.json's ``extra["factors"]``).
    """

    name: str
    description: str
    terrain: TerrainSpec
    rocks: tuple[RockSpec, ...]
    plan: tuple[Segment, ...]
    sun_azimuth_rad: float | None = None  # None: the config's
    look: SceneLook | None = None
    factors: dict[str, Any] | None = None


def _jitter(rng: np.random.Generator, xy: tuple[float, float], scale: float = 0.03) -> tuple[float, float]:
    return (xy[0] + float(rng.uniform(-scale, scale)), xy[1] + float(rng.uniform(-scale, scale)))


def scatter_pebbles(rng: np.random.Generator, count: int, keep_out: list[RockSpec],
             x_range: tuple[float, float] = (0.25, 4.0), y_range: tuple[float, float] = (-1.6, 1.6),
             max_height_m: float = PEBBLE_MAX_HEIGHT_M) -> list[RockSpec]:
    """Scatter walkable pebbles (0.8 cm to ``max_height_m`` tall), away from the given rocks."""
    pebbles: list[RockSpec] = []
    while len(pebbles) < count:
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        height = float(rng.uniform(0.008, max_height_m))
        width, length = (float(height * rng.uniform(1.2, 2.2)) for _ in range(2))
        if any(math.hypot(x - r.center_xy_m[0], y - r.center_xy_m[1]) < max(r.size_m[:2]) / 2 + 0.06
               for r in keep_out):
            continue
        pebbles.append(RockSpec(center_xy_m=(float(x), float(y)), size_m=(width, length, height),
                                yaw_rad=float(rng.uniform(0, math.pi))))
    return pebbles


def _rock(rng: np.random.Generator, xy: tuple[float, float], size: tuple[float, float, float]) -> RockSpec:
    return RockSpec(center_xy_m=_jitter(rng, xy), size_m=size, yaw_rad=float(rng.uniform(-0.25, 0.25)))


def _approach_then_turn(walk_m: float, turn_rad: float = math.pi / 2, after_m: float = 0.3) -> tuple[Segment, ...]:
    return (Segment(kind="walk", amount=walk_m), Segment(kind="turn", amount=turn_rad),
            Segment(kind="walk", amount=after_m))


def single_flat_rock(rng: np.random.Generator) -> Scenario:
    """Thesis case 1: a flat, wide rock ahead, a crater ridge behind it."""
    rock = _rock(rng, (2.15, 0.0), (0.50, 0.25, 0.20))
    crater = Crater(center_m=(4.6, 0.2), radius_m=1.1, rim_height_m=0.10, rim_width_m=0.25, depth_m=0.15)
    return Scenario(
        name="single_flat_rock", description="case 1: a 50x25x20 cm rock ahead, a crater ridge behind",
        terrain=TerrainSpec(craters=(crater,)), rocks=(rock, *scatter_pebbles(rng, 35, [rock])),
        plan=_approach_then_turn(1.70),
    )


def deviating_path(rng: np.random.Generator) -> Scenario:
    """Thesis case 2: the path drifts right, so the rock slides out at the left of the view."""
    rock = _rock(rng, (2.2, 0.0), (0.28, 0.35, 0.31))
    return Scenario(
        name="deviating_path",
        description="case 2: a 28x35x31 cm rock; the path bends right and brushes past it, "
                    "which leaves the view while still in the corridor",
        terrain=TerrainSpec(slope=(0.0, 0.02)), rocks=(rock, *scatter_pebbles(rng, 35, [rock])),
        # then on, brushing past: the rock slides out of the view while still in the corridor
        plan=(Segment(kind="walk", amount=1.85, curvature_per_m=-0.115),
              Segment(kind="walk", amount=0.45)),
    )


def two_rocks_in_line(rng: np.random.Generator) -> Scenario:
    """Thesis case 3: a small rock in front of a big one, 64 cm apart, in line."""
    small = _rock(rng, (1.9, 0.0), (0.16, 0.23, 0.13))
    big = _rock(rng, (1.9 + 0.64, 0.02), (0.28, 0.35, 0.31))
    return Scenario(
        name="two_rocks_in_line",
        description="case 3: 16x23x13 cm and 28x35x31 cm rocks 64 cm apart, in line",
        terrain=TerrainSpec(), rocks=(small, big, *scatter_pebbles(rng, 35, [small, big])),
        plan=_approach_then_turn(1.45),
    )


def pass_rock(rng: np.random.Generator) -> Scenario:
    """Rocks beside the path, outside the corridor: walked past, never a stop."""
    left = _rock(rng, (1.4, 0.42), (0.24, 0.26, 0.22))
    right = _rock(rng, (2.6, -0.50), (0.30, 0.30, 0.18))
    return Scenario(
        name="pass_rock", description="two rocks beside the path, outside the corridor, walked past",
        terrain=TerrainSpec(), rocks=(left, right, *scatter_pebbles(rng, 35, [left, right])),
        plan=(Segment(kind="walk", amount=3.0),),
    )


def between_rocks(rng: np.random.Generator) -> Scenario:
    """A gap between two rocks, wide enough to walk through; a third rock far ahead."""
    left = _rock(rng, (1.5, 0.36), (0.22, 0.25, 0.20))
    right = _rock(rng, (1.55, -0.37), (0.24, 0.22, 0.24))
    far = _rock(rng, (3.9, 0.05), (0.30, 0.30, 0.25))
    return Scenario(
        name="between_rocks", description="walk between two rocks; a third rock far ahead",
        terrain=TerrainSpec(), rocks=(left, right, far, *scatter_pebbles(rng, 35, [left, right, far])),
        plan=(Segment(kind="walk", amount=2.4),),
    )


def walkable_only(rng: np.random.Generator) -> Scenario:
    """Rough ground and pebbles, nothing taller than 2.5 cm: nothing may be reported."""
    return Scenario(
        name="walkable_only", description="rough ground and pebbles only (< 2.5 cm): no obstacle",
        terrain=TerrainSpec(roughness_m=0.018), rocks=tuple(scatter_pebbles(rng, 90, [])),
        plan=(Segment(kind="walk", amount=2.5),),
    )


def turn_on_spot(rng: np.random.Generator) -> Scenario:
    """Rocks all around; the rover turns a full circle on the spot, then walks on."""
    placements = [(0.9, 20), (1.2, 100), (0.75, 190), (1.4, 260), (1.0, 320)]
    rocks = [_rock(rng, (r * math.cos(math.radians(b)), r * math.sin(math.radians(b))),
                   (float(rng.uniform(0.15, 0.3)), float(rng.uniform(0.15, 0.3)), float(rng.uniform(0.08, 0.25))))
             for r, b in placements]
    return Scenario(
        name="turn_on_spot", description="five rocks around; a full turn on the spot, then a short walk",
        terrain=TerrainSpec(), rocks=(*rocks, *scatter_pebbles(rng, 40, rocks, x_range=(-1.6, 1.6))),
        plan=(Segment(kind="turn", amount=2 * math.pi), Segment(kind="walk", amount=0.5)),
    )


def rock_field(rng: np.random.Generator) -> Scenario:
    """A random field of rocks of 4-30 cm (power-law sizes) on a gentle slope; a clear lane."""
    walk = 2.5
    rocks: list[RockSpec] = []
    while len(rocks) < 23:
        # N(> h) ~ h^-2 between 4 and 30 cm, as rock size-frequency on the Moon falls
        u = rng.uniform()
        height = float((0.04**-2 - u * (0.04**-2 - 0.30**-2)) ** -0.5)
        width, length = (float(height * rng.uniform(1.1, 2.0)) for _ in range(2))
        x, y = float(rng.uniform(0.6, 5.0)), float(rng.uniform(-2.0, 2.0))
        radius = max(width, length) / 2
        if x < walk + 0.8 and abs(y) - radius < 0.22:
            continue  # keep the walked corridor clear: the rover does not walk into rocks
        if any(math.hypot(x - r.center_xy_m[0], y - r.center_xy_m[1]) < radius + max(r.size_m[:2]) / 2 + 0.05
               for r in rocks):
            continue
        rocks.append(RockSpec(center_xy_m=(x, y), size_m=(width, length, height),
                              yaw_rad=float(rng.uniform(0, math.pi))))
    # and one rock closing the lane, which the walk approaches to the danger line
    rocks.insert(0, _rock(rng, (walk + 0.58, 0.0), (0.22, 0.20, 0.15)))
    return Scenario(
        name="rock_field",
        description="24 random rocks of 4-30 cm on a 3% slope, a clear lane closed by a rock",
        terrain=TerrainSpec(slope=(0.03, 0.0)), rocks=(*rocks, *scatter_pebbles(rng, 40, rocks)),
        plan=(Segment(kind="walk", amount=walk),),
    )


SCENARIOS: dict[str, Callable[[np.random.Generator], Scenario]] = {
    f.__name__: f for f in (single_flat_rock, deviating_path, two_rocks_in_line, pass_rock,
                            between_rocks, walkable_only, turn_on_spot, rock_field)
}


def scenario_builders() -> dict[str, Callable[[np.random.Generator], Scenario]]:
    """Every scenario by name: the 8 named ones (SCENARIOS, what ``opal synth all`` renders),
    then the randomized family."""
    from opal.synth.randomized import randomized  # it builds on this module's helpers

    return {**SCENARIOS, "randomized": randomized}


def build_scenario(name: str, rng: np.random.Generator) -> Scenario:
    """Return the named scenario, its details drawn from ``rng``.

    Raises:
        ValueError: For an unknown name, listing the known ones.
    """
    builders = scenario_builders()
    if name not in builders:
        raise ValueError(f"unknown scenario {name!r} (known: {', '.join(builders)})")
    return builders[name](rng)
