"""Irregular rock meshes: deformed, faceted, partly buried domes (not spheres), of a few shape classes."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from vocab.frames import rotation_z
from opal.synth.terrain import Terrain


class RockShape(enum.Enum):
    """How a rock's above-ground part is shaped (its extent is the spec's size either way)."""

    ROUNDED = "rounded"  # a lumpy dome cut at its equator, with a few facets (the named scenarios')
    SLAB = "slab"  # fractured: many facets and a flat top; its size makes it wide and flat
    TALL = "tall"  # an angular block, its widest part a quarter of its height up (undercut)
    HALF_BURIED = "half_buried"  # the cap of a boulder sunk in the regolith: sides that flare out into it


@dataclass(frozen=True, slots=True, kw_only=True)
class RockSpec:
    """A rock to place: above-ground size [width (lateral at yaw 0), length, height], metres.

    albedo and texture_contrast: the rock's mean albedo and the relative amplitude of its
    surface texture; None leaves them to the scene (``Scene``'s defaults).
    """

    center_xy_m: tuple[float, float]
    size_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    shape: RockShape = RockShape.ROUNDED
    albedo: float | None = None
    texture_contrast: float | None = None


@dataclass(frozen=True, slots=True, eq=False)
class PlacedRock:
    """A rock in the scene.

    vertices_m: (V, 3) float64 scene frame; triangles: (F, 3) uint32.
    center_m: middle of the above-ground bounding box (scene frame); size_m: its extent in the
    rock's own axes [width, length, height], height measured from the ground at the rock.
    above_ground: (V,) bool, the vertices not buried.
    """

    id: int
    vertices_m: np.ndarray
    triangles: np.ndarray
    center_m: np.ndarray
    size_m: np.ndarray
    yaw_rad: float
    ground_z_m: float
    above_ground: np.ndarray
    albedo: float | None = None
    texture_contrast: float | None = None


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Return a unit icosphere: vertices (V, 3) and outward-wound triangles (F, 3)."""
    t = (1.0 + 5**0.5) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
             (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    vertices = [np.array(v, dtype=np.float64) / np.linalg.norm(v) for v in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def midpoint(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = vertices[i] + vertices[j]
                vertices.append(m / np.linalg.norm(m))
                cache[key] = len(vertices) - 1
            return cache[key]

        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    return np.array(vertices), np.array(faces, dtype=np.uint32)


_SPHERES = {k: _icosphere(k) for k in (1, 2, 3)}


# per shape class: (facet cuts [min, max), facet plane offsets, the unit sphere's level that
# becomes the ground, a flat top's level or None); ROUNDED is the named scenarios' rock as it was
_SHAPES = {
    RockShape.ROUNDED: ((5, 10), (0.55, 0.85), 0.0, None),
    RockShape.SLAB: ((8, 14), (0.45, 0.8), 0.0, 0.55),
    RockShape.TALL: ((8, 14), (0.5, 0.8), -0.35, None),
    RockShape.HALF_BURIED: ((3, 7), (0.6, 0.9), 0.35, None),
}


def make_rock_shape(size_m: tuple[float, float, float], rng: np.random.Generator,
                    shape: RockShape = RockShape.ROUNDED) -> tuple[np.ndarray, np.ndarray]:
    """Return an irregular rock in its own frame: (vertices (V, 3), triangles (F, 3)).

    Own frame: origin on the ground at the rock's middle, x along its length, y along its
    width, z up. Above z = 0 it spans exactly [-l/2, l/2] x [-w/2, w/2] x [0, h]; below, it
    is buried down to -0.3 h. The shape class sets how it is cut from a lumpy sphere: where
    the ground meets it (at the equator; below it for a block whose widest part is above the
    ground; above it for a sunk boulder's cap) and how many flat fracture facets it has.
    """
    width, length, height = size_m
    if min(size_m) <= 0:
        raise ValueError(f"size_m must be positive, got {size_m}")
    subdivisions = 1 if max(size_m) < 0.04 else (2 if max(size_m) < 0.15 else 3)
    unit, triangles = _SPHERES[subdivisions]
    # lumpy radius: a few broad bumps and dents in random directions
    directions = rng.normal(size=(7, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    amplitudes = rng.uniform(-0.18, 0.22, size=7)
    sharpness = rng.uniform(2.0, 6.0, size=7)
    radius = 1.0 + (amplitudes * np.exp(sharpness * (unit @ directions.T - 1.0))).sum(axis=1)
    points = unit * radius[:, None]
    cuts, offsets, ground_level, flat_top = _SHAPES[shape]
    # flat facets: cut by a few random planes, as fractured rock is
    for _ in range(rng.integers(*cuts)):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        offset = rng.uniform(*offsets)
        depth = points @ normal - offset
        points -= np.clip(depth, 0.0, None)[:, None] * normal
    if flat_top is not None:  # a slab's top: one gently tilted cleavage plane
        normal = np.array([*rng.normal(0.0, 0.12, size=2), 1.0])
        normal /= np.linalg.norm(normal)
        depth = points @ normal - flat_top
        points -= np.clip(depth, 0.0, None)[:, None] * normal
    if ground_level != 0.0:
        points[:, 2] -= ground_level
    above = points[:, 2] >= 0.0
    lo = points[above].min(axis=0)
    hi = points[above].max(axis=0)
    # stretch so the above-ground part has exactly the asked extent, centred on the origin
    centre_xy = (lo[:2] + hi[:2]) / 2.0
    points[:, :2] = (points[:, :2] - centre_xy) / (hi[:2] - lo[:2]) * np.array([length, width])
    points[:, 2] = np.maximum(points[:, 2] / hi[2] * height, -0.3 * height)  # buried, flat bottom
    return points, triangles


def place_rock(rock_id: int, spec: RockSpec, terrain: Terrain, rng: np.random.Generator) -> PlacedRock:
    """Shape a rock and set it on the terrain at ``spec.center_xy_m`` with ``spec.yaw_rad``."""
    local, triangles = make_rock_shape(spec.size_m, rng, spec.shape)
    width, length, height = spec.size_m
    cx, cy = spec.center_xy_m
    # sit on the lowest ground under the footprint, so no side floats above a dip
    fx, fy = np.meshgrid(np.linspace(-length / 2, length / 2, 5), np.linspace(-width / 2, width / 2, 5))
    R = rotation_z(spec.yaw_rad)
    foot = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], 1) @ R.T
    ground_z = float(terrain.height_at(foot[:, 0] + cx, foot[:, 1] + cy).min())
    vertices = local @ R.T + np.array([cx, cy, ground_z])
    centre_ground = float(terrain.height_at(np.array(cx), np.array(cy)))
    top = float(vertices[:, 2].max())
    true_height = top - centre_ground
    center = np.array([cx, cy, centre_ground + true_height / 2.0])
    size = np.array([width, length, true_height])
    above = local[:, 2] >= 0.0
    for array in (vertices, triangles, center, size, above):
        array.setflags(write=False)
    return PlacedRock(id=rock_id, vertices_m=vertices, triangles=triangles, center_m=center,
                      size_m=size, yaw_rad=spec.yaw_rad, ground_z_m=centre_ground, above_ground=above,
                      albedo=spec.albedo, texture_contrast=spec.texture_contrast)
