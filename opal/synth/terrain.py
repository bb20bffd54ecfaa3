"""Regolith terrain: an undulating heightfield with optional slope and crater rim.

The scene frame is the rover's starting pose: x forward, y left, z up, origin on the ground
under the left camera at the first frame (before the gait moves it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import map_coordinates

from opal.synth.texture import make_fractal_noise

RAMP_BEND_M = 0.3  # a slope that begins ahead bends in over about this length (a softplus of it)


@dataclass(frozen=True, slots=True, kw_only=True)
class Crater:
    """A crater: bowl of ``depth_m`` inside ``radius_m``, raised rim of ``rim_height_m``."""

    center_m: tuple[float, float]
    radius_m: float
    rim_height_m: float
    rim_width_m: float
    depth_m: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TerrainSpec:
    """How the ground undulates.

    roughness_m: std of the long-wavelength undulation (metres of height).
    slope: (dz/dx, dz/dy) of an overall tilt of the ground.
    slope_start_m: None: the tilt is everywhere; else its x part begins at this x (the ground
    is level before it, bending into the slope over about RAMP_BEND_M), a rise or a fall ahead.
    """

    roughness_m: float = 0.012
    slope: tuple[float, float] = (0.0, 0.0)
    slope_start_m: float | None = None
    craters: tuple[Crater, ...] = ()
    x_range_m: tuple[float, float] = (-4.0, 10.0)
    y_range_m: tuple[float, float] = (-7.0, 7.0)
    spacing_m: float = 0.02


@dataclass(frozen=True, slots=True, eq=False)
class Terrain:
    """A heightfield on a regular grid. heights_m: (NY, NX) float64, z of each grid node.

    slopes: (2, NY, NX) float64 [dz/dy, dz/dx] at each node (central differences), computed.
    """

    heights_m: np.ndarray
    x0_m: float
    y0_m: float
    spacing_m: float
    slopes: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        slopes = np.stack(np.gradient(self.heights_m, self.spacing_m))
        slopes.setflags(write=False)
        object.__setattr__(self, "slopes", slopes)

    def height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Return the ground height (bilinear) at scene coordinates; same shape as x_m."""
        x_m = np.asarray(x_m, dtype=np.float64)
        y_m = np.asarray(y_m, dtype=np.float64)
        cols = (x_m - self.x0_m) / self.spacing_m
        rows = (y_m - self.y0_m) / self.spacing_m
        coords = np.stack([rows.ravel(), cols.ravel()])
        return map_coordinates(self.heights_m, coords, order=1, mode="nearest").reshape(x_m.shape)

    def slope_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Return the ground's slopes (N, 2) [dz/dx, dz/dy] at (N,) scene points (bilinear)."""
        x_m = np.asarray(x_m, dtype=np.float64).ravel()
        y_m = np.asarray(y_m, dtype=np.float64).ravel()
        coords = np.stack([(y_m - self.y0_m) / self.spacing_m, (x_m - self.x0_m) / self.spacing_m])
        dz_dy, dz_dx = self.slopes
        return np.stack([map_coordinates(dz_dx, coords, order=1, mode="nearest"),
                         map_coordinates(dz_dy, coords, order=1, mode="nearest")], axis=1)

    def normal_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Return the unit up normals (N, 3) of the heightfield at (N,) scene points, its slopes interpolated."""
        slopes = self.slope_at(x_m, y_m)
        normals = np.stack([-slopes[:, 0], -slopes[:, 1], np.ones(slopes.shape[0])], axis=1)
        return normals / np.linalg.norm(normals, axis=1, keepdims=True)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (vertices (V, 3) float32, triangles (F, 3) uint32) of the heightfield."""
        ny, nx = self.heights_m.shape
        xs = self.x0_m + self.spacing_m * np.arange(nx)
        ys = self.y0_m + self.spacing_m * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys)
        vertices = np.stack([gx, gy, self.heights_m], axis=-1).reshape(-1, 3).astype(np.float32)
        index = np.arange(nx * ny, dtype=np.uint32).reshape(ny, nx)
        a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
        c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
        # counter-clockwise seen from above, so normals point up
        triangles = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
        return vertices, triangles


def make_terrain(spec: TerrainSpec, rng: np.random.Generator) -> Terrain:
    """Build the heightfield of ``spec`` (deterministic for the generator's state)."""
    x0, x1 = spec.x_range_m
    y0, y1 = spec.y_range_m
    nx = int(round((x1 - x0) / spec.spacing_m)) + 1
    ny = int(round((y1 - y0) / spec.spacing_m)) + 1
    size = 1 << int(np.ceil(np.log2(max(nx, ny))))
    # long waves (metres) and short bumps (centimetres): two spectra, cropped from periodic noise
    long_waves = make_fractal_noise(size, beta=3.6, rng=rng)[:ny, :nx].astype(np.float64)
    bumps = make_fractal_noise(size, beta=2.2, rng=rng)[:ny, :nx].astype(np.float64)
    heights = spec.roughness_m * long_waves + 0.12 * spec.roughness_m * bumps
    xs = x0 + spec.spacing_m * np.arange(nx)
    ys = y0 + spec.spacing_m * np.arange(ny)
    gx, gy = np.meshgrid(xs, ys)
    if spec.slope_start_m is None:
        heights += spec.slope[0] * gx + spec.slope[1] * gy
    else:
        along = RAMP_BEND_M * np.logaddexp(0.0, (gx - spec.slope_start_m) / RAMP_BEND_M)
        heights += spec.slope[0] * along + spec.slope[1] * gy
    for crater in spec.craters:
        r = np.hypot(gx - crater.center_m[0], gy - crater.center_m[1])
        rim = crater.rim_height_m * np.exp(-(((r - crater.radius_m) / crater.rim_width_m) ** 2))
        bowl = crater.depth_m * np.clip(1.0 - (r / crater.radius_m) ** 2, 0.0, None)
        heights += rim - bowl
    # the rover starts on the ground: put the origin there
    start = Terrain(heights_m=heights, x0_m=x0, y0_m=y0, spacing_m=spec.spacing_m)
    heights = heights - float(start.height_at(np.array(0.0), np.array(0.0)))
    heights.setflags(write=False)
    return Terrain(heights_m=heights, x0_m=x0, y0_m=y0, spacing_m=spec.spacing_m)
