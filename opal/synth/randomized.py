"""The randomized scene family (``opal synth randomized --seed N``): scenes no one tuned to.

Each seed draws its light, its surfaces, its camera, its terrain and its rocks from the ranges
below, and lays a walk of 1.5-2.2 m through them; the draws go to truth.json's
``extra["factors"]`` (scene-level factors under ``scene``, per-rock ones under ``rocks``, keyed
by rock id). A quarter of the seeds, drawn, have no obstacle in the walked corridor at all; the
others have one across the walk's end, which the walk approaches to about the blind line and
stops short of, and maybe more in line behind it or beside the corridor.

The ranges are part of the family's definition: changing one changes every seed's scene (and
the frozen test split, benchmarks/splits.py), so change them only with FAMILY_VERSION.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from mapping.config import ZonesConfig
from mapping.zones import in_corridor
from opal.synth.motion import Segment
from opal.synth.render import Lighting, Sky, Surfaces
from opal.synth.rocks import RockShape, RockSpec
from opal.synth.scenarios import PEBBLE_MAX_HEIGHT_M, Scenario, SceneLook, scatter_pebbles
from opal.synth.terrain import Crater, TerrainSpec

FAMILY_VERSION = 2  # 2: every pixel's area integrated (PIXEL_AREA_RAYS)
DESCRIPTION = ("randomized family: light, sky, exposure, camera mount, surfaces, terrain and 1-6 rocks "
               "of 3-40 cm drawn per seed (truth extra: factors)")

# a sensor integrates its pixel's area: 2 x 2 rays a pixel, averaged. One ray through the centre
# aliases far shading and outlines differently in the two views (the right camera is rolled and
# yawed), and SGBM builds fronto-parallel walls of it on far ground that no real camera shows
# (docs/measurements.md); 2 costs about 4.5x the rendering
PIXEL_AREA_RAYS = 2

# -- the ranges (uniform unless said; "log": uniform in the logarithm) -----------------------------
ROCK_ALBEDO = (0.15, 0.9)  # dark basalt to bright anorthosite or a white test-bed stone
ROCK_TEXTURE_CONTRAST = (0.02, 0.8)  # log: from strong to almost none (relative albedo amplitude)
REGOLITH_ALBEDO = (0.08, 0.40)  # lunar maria to highlands, and a bright sand test bed
REGOLITH_CONTRAST = (0.12, 0.45)
GRAIN_SCALE = (0.5, 3.0)  # log: the ground texture's texel size, times the named scenes'
GROUND_RELIEF_DEG = (3.0, 15.0)  # rms slope of the regolith's fine relief (clods, grains), at its texel
ROCK_TEXTURE_SCALE = (0.5, 3.0)  # log
SUN_ELEVATION_DEG = (3.0, 70.0)  # any azimuth
CLOUDY_SHARE = 0.35  # a bright terrestrial sky (the thesis' yard), else the Moon's black one
AMBIENT_BLACK = (0.005, 0.08)  # earthshine and the regolith's glow
AMBIENT_CLOUDY = (0.15, 0.45)  # skylight under clouds
# a cloudy sky's radiance over the ambient light it gives: a uniform overcast sky of radiance L
# lights a white surface to radiance L (1 in these units: the sunlit white surface), sunlit clouds
# are brighter than the sky's average
SKY_OVER_AMBIENT = (1.0, 3.0)
SKY_PATTERN_MEAN = 0.65  # the renderer's cloudy pattern near the horizon at sky_brightness 1
EXPOSURE_STOPS = (-1.0, 1.0)  # on top of the automatic exposure
READ_NOISE_DN = (1.0, 4.0)
LENS_BLUR_PX = (0.4, 1.0)
VIGNETTING = (0.0, 0.5)
JPEG_SHARE = 0.6  # of the seeds filmed through a JPEG camera...
JPEG_QUALITY = (40, 95)  # ...at this quality
CAMERA_HEIGHT_M = (0.08, 0.12)  # the 10 cm mount, +-2 cm
MOUNT_PITCH_DEG = (-5.0, 5.0)  # positive looks down
OBSTACLES = (1, 6)
OBSTACLE_HEIGHT_M = (0.032, 0.40)  # log: 3-40 cm, a little over the 3 cm line...
SLAB_HEIGHT_M = (0.032, 0.15)  # ...a slab up to 15 cm (wider than 4 times that would be no rock of 40 cm)
SHAPES = {RockShape.ROUNDED: 0.35, RockShape.SLAB: 0.2, RockShape.TALL: 0.2, RockShape.HALF_BURIED: 0.25}
# footprint (width and length) over height, per shape class; footprints capped at MAX_FOOTPRINT_M
FOOTPRINT_OVER_HEIGHT = {RockShape.ROUNDED: (1.0, 2.0), RockShape.SLAB: (2.2, 4.0),
                         RockShape.TALL: (0.5, 0.9), RockShape.HALF_BURIED: (1.6, 3.0)}
MAX_FOOTPRINT_M = 0.6
PEBBLES = (20, 60)  # walkable, under 2.5 cm
ROUGHNESS_M = (0.006, 0.02)
SLOPE_ALONG_DEG = (-12.0, 12.0)  # along the walk's start heading; negative falls away
SLOPE_SIDE_DEG = (-8.0, 8.0)
SLOPE_AHEAD_SHARE = 0.5  # of the seeds, the slope begins ahead (a rise or a fall), else under the rover
SLOPE_START_M = (0.4, 1.5)
# of the seeds, a crater beside the walk or past its end, never under the feet: its rim (out to
# this many rim widths) would roll the rover by 20 degrees over its 16 cm track
CRATER_SHARE = 0.3
CRATER_RIM_REACH = 2.5
WALK_M = (1.5, 2.2)  # 31-45 frames at 5 cm a frame
CURVED_SHARE = 0.5
CURVATURE_PER_M = (-0.2, 0.2)  # radius 5 m or more: a gentle bend
CLEAR_SHARE = 0.25  # of the seeds, nothing in the corridor: false stops can be counted
# the walk ends when the first rock in the corridor is this far ahead (its near face): about
# the blind line (0.346 m), so the last frames see it leave the view, never touched
END_DISTANCE_M = (0.22, 0.36)
EDGE_SHARE = 0.3  # of the blocking rocks, at the corridor's edge (its inner edge 2-10 cm inside)
LINE_SHARE = 0.25  # of the other rocks of a seed with a blocker, in line behind it; the rest beside
# a rock beside the corridor never comes nearer than this in it (the stop line 0.534 m and a
# margin), and is judged against a corridor this much wider, for the walk's heading drift
BESIDE_CLEAR_M = 0.8
DRIFT_MARGIN_M = 0.05
ZONES = ZonesConfig()  # the family is laid out for the default corridor and zone lines


def randomized(rng: np.random.Generator) -> Scenario:
    """Draw one scene of the randomized family (a pure function of the generator's state)."""
    look, scene_factors = _draw_look(rng)
    walk_m = float(rng.uniform(*WALK_M))
    curvature = float(rng.uniform(*CURVATURE_PER_M)) if rng.uniform() < CURVED_SHARE else 0.0
    clear = bool(rng.uniform() < CLEAR_SHARE)
    end_distance = float(rng.uniform(*END_DISTANCE_M))
    terrain, terrain_factors = _draw_terrain(rng, walk_m, curvature)
    rocks, placements = _place_obstacles(rng, walk_m, curvature, clear, end_distance)
    rocks = [_sink_compensated(r, terrain.slope) for r in rocks]
    walk = _walk_until_blocked(rocks, walk_m, curvature, end_distance)
    pebbles = [dataclasses.replace(p, albedo=float(rng.uniform(*ROCK_ALBEDO)),
                                   texture_contrast=_log_uniform(rng, ROCK_TEXTURE_CONTRAST))
               for p in scatter_pebbles(rng, int(rng.integers(PEBBLES[0], PEBBLES[1] + 1)), rocks,
                                        x_range=(0.25, 4.5), y_range=(-1.8, 1.8), max_height_m=PEBBLE_MAX_HEIGHT_M)]
    all_rocks = (*rocks, *pebbles)
    factors = {
        "family_version": FAMILY_VERSION,
        "scene": {**scene_factors, **terrain_factors, "walk_m": round(walk, 4),
                  "curvature_per_m": round(curvature, 4),
                  "corridor_obstacle": not clear, "end_distance_m": round(end_distance, 4),
                  "obstacles": len(rocks), "pebbles": len(pebbles)},
        "rocks": {str(i + 1): {"placement": placements[i] if i < len(rocks) else "pebble",
                               "shape": r.shape.value,
                               "albedo": round(r.albedo, 4), "texture_contrast": round(r.texture_contrast, 4)}
                  for i, r in enumerate(all_rocks)},
    }
    in_path = sum(p != "beside" for p in placements)
    sky = look.lighting.sky.value
    description = (f"randomized: {len(rocks)} obstacles ({in_path} in the corridor), sun "
                   f"{scene_factors['sun_elevation_deg']:.0f} deg {scene_factors['lighting']}, {sky} sky, "
                   f"walk {walk:.2f} m")
    return Scenario(name="randomized", description=description, terrain=terrain, rocks=all_rocks,
                    plan=(Segment(kind="walk", amount=walk, curvature_per_m=curvature),
                          Segment(kind="stand", amount=0.0)),  # --frames beyond the walk: it stands
                    look=look, factors=factors)


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(math.exp(rng.uniform(math.log(bounds[0]), math.log(bounds[1]))))


def _draw_look(rng: np.random.Generator) -> tuple[SceneLook, dict[str, Any]]:
    """Light, sky, surfaces and camera, and their record."""
    elevation = math.radians(rng.uniform(*SUN_ELEVATION_DEG))
    azimuth = float(rng.uniform(-math.pi, math.pi))  # scene frame: 0 is straight ahead at the start
    sky = Sky.CLOUDY if rng.uniform() < CLOUDY_SHARE else Sky.BLACK
    ambient = float(rng.uniform(*(AMBIENT_CLOUDY if sky is Sky.CLOUDY else AMBIENT_BLACK)))
    sky_brightness = float(rng.uniform(*SKY_OVER_AMBIENT)) * ambient / SKY_PATTERN_MEAN
    surfaces = Surfaces(regolith_albedo=float(rng.uniform(*REGOLITH_ALBEDO)),
                        regolith_contrast=float(rng.uniform(*REGOLITH_CONTRAST)),
                        grain_scale=_log_uniform(rng, GRAIN_SCALE),
                        rock_texture_scale=_log_uniform(rng, ROCK_TEXTURE_SCALE),
                        ground_relief_rad=math.radians(rng.uniform(*GROUND_RELIEF_DEG)))
    jpeg = int(rng.integers(JPEG_QUALITY[0], JPEG_QUALITY[1] + 1)) if rng.uniform() < JPEG_SHARE else 0
    look = SceneLook(
        lighting=Lighting(sun_elevation_rad=elevation, sun_azimuth_rad=azimuth, ambient=ambient, sky=sky,
                          sky_brightness=sky_brightness),
        surfaces=surfaces, exposure_stops=float(rng.uniform(*EXPOSURE_STOPS)),
        read_noise_dn=float(rng.uniform(*READ_NOISE_DN)), lens_blur_px=float(rng.uniform(*LENS_BLUR_PX)),
        vignetting=float(rng.uniform(*VIGNETTING)), jpeg_quality=jpeg,
        camera_height_m=float(rng.uniform(*CAMERA_HEIGHT_M)),
        camera_pitch_rad=math.radians(rng.uniform(*MOUNT_PITCH_DEG)), supersample=PIXEL_AREA_RAYS,
    )
    relative = math.degrees(azimuth)  # the sun's bearing from the walk's start heading
    lighting = "backlit" if abs(relative) < 45 else ("front-lit" if abs(relative) > 135 else "side-lit")
    factors = {
        "sun_elevation_deg": round(math.degrees(elevation), 3), "sun_azimuth_deg": round(relative, 3),
        "lighting": lighting, "sky": sky.value, "ambient": round(ambient, 4),
        "sky_brightness": round(sky_brightness, 4),
        "regolith_albedo": round(surfaces.regolith_albedo, 4),
        "regolith_contrast": round(surfaces.regolith_contrast, 4),
        "grain_scale": round(surfaces.grain_scale, 4), "rock_texture_scale": round(surfaces.rock_texture_scale, 4),
        "ground_relief_deg": round(math.degrees(surfaces.ground_relief_rad), 3),
        "exposure_stops": round(look.exposure_stops, 4), "read_noise_dn": round(look.read_noise_dn, 4),
        "lens_blur_px": round(look.lens_blur_px, 4), "vignetting": round(look.vignetting, 4),
        "jpeg_quality": jpeg, "camera_height_m": round(look.camera_height_m, 4),
        "mount_pitch_deg": round(math.degrees(look.camera_pitch_rad), 3),
    }
    return look, factors


def _draw_rock(rng: np.random.Generator) -> RockSpec:
    """An obstacle's shape, size and surface, at the origin (placed afterwards)."""
    shapes = list(SHAPES)
    shape = shapes[int(rng.choice(len(shapes), p=list(SHAPES.values())))]
    height = _log_uniform(rng, SLAB_HEIGHT_M if shape is RockShape.SLAB else OBSTACLE_HEIGHT_M)
    lo, hi = FOOTPRINT_OVER_HEIGHT[shape]
    width, length = (min(height * float(rng.uniform(lo, hi)), MAX_FOOTPRINT_M) for _ in range(2))
    return RockSpec(center_xy_m=(0.0, 0.0), size_m=(width, length, height), yaw_rad=float(rng.uniform(0, math.pi)),
                    shape=shape, albedo=float(rng.uniform(*ROCK_ALBEDO)),
                    texture_contrast=_log_uniform(rng, ROCK_TEXTURE_CONTRAST))


def path_poses(s_m: np.ndarray, curvature_per_m: float) -> np.ndarray:
    """Poses (N, 3) [x, y, heading] of the planned walk after ``s_m`` (N,) metres, scene frame."""
    s_m = np.asarray(s_m, dtype=np.float64)
    heading = curvature_per_m * s_m
    if curvature_per_m == 0.0:
        return np.stack([s_m, np.zeros_like(s_m), heading], axis=1)
    return np.stack([np.sin(heading) / curvature_per_m, (1.0 - np.cos(heading)) / curvature_per_m, heading], axis=1)


def _footprint_corners(rock: RockSpec) -> np.ndarray:
    """(4, 2) scene-frame corners of the box the rock's above-ground part fills."""
    width, length = rock.size_m[0], rock.size_m[1]
    local = np.array([[length, width], [length, -width], [-length, width], [-length, -width]]) / 2.0
    c, s = math.cos(rock.yaw_rad), math.sin(rock.yaw_rad)
    return local @ np.array([[c, s], [-s, c]]) + np.array(rock.center_xy_m)


def corridor_distances(rock: RockSpec, poses: np.ndarray, *, margin_m: float = 0.0) -> np.ndarray:
    """The rock's forward distance from each pose where it is ahead in the corridor, else inf.

    The truth's rule (``compute_frame_truth``): in the corridor by its centre's lateral and its
    lateral half extent, ahead while its far edge is; the distance is to its near edge. Judged
    on its footprint box (the mesh is inside it) with the corridor ``margin_m`` wider.

    Args:
        poses: (N, 3) [x, y, heading], scene frame (the camera is at the rover's origin).

    Returns:
        (N,) metres.
    """
    corners = _footprint_corners(rock)
    dx = corners[None, :, 0] - poses[:, None, 0]
    dy = corners[None, :, 1] - poses[:, None, 1]
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    forward, left = c * dx + s * dy, -s * dx + c * dy
    cx, cy = rock.center_xy_m[0] - poses[:, 0], rock.center_xy_m[1] - poses[:, 1]
    lateral = -np.sin(poses[:, 2]) * cx + np.cos(poses[:, 2]) * cy
    half_width = (left.max(axis=1) - left.min(axis=1)) / 2.0
    zones = dataclasses.replace(ZONES, corridor_half_width_m=ZONES.corridor_half_width_m + margin_m)
    inside = np.array([in_corridor(float(lat), float(hw), zones) for lat, hw in zip(lateral, half_width)])
    ahead = forward.max(axis=1) > 0.0
    return np.where(inside & ahead, forward.min(axis=1), np.inf)


def _walk_until_blocked(rocks: list[RockSpec], walk_m: float, curvature: float, end_distance: float) -> float:
    """The planned walk, shortened where a rock in the corridor comes within ``end_distance``."""
    s = np.arange(0.0, walk_m + 1e-9, 0.01)
    poses = path_poses(s, curvature)
    walk = walk_m
    for rock in rocks:
        blocked = np.flatnonzero(corridor_distances(rock, poses) <= end_distance)
        if blocked.size:
            walk = min(walk, float(s[blocked[0]]))
    return walk


def _place_obstacles(rng: np.random.Generator, walk_m: float, curvature: float, clear: bool,
                     end_distance: float) -> tuple[list[RockSpec], list[str]]:
    """Obstacles and where each is: ``path`` / ``edge`` (the blocker), ``line`` or ``beside``."""
    count = int(rng.integers(OBSTACLES[0], OBSTACLES[1] + 1))
    end = path_poses(np.array([walk_m]), curvature)[0]
    forward = np.array([math.cos(end[2]), math.sin(end[2])])
    normal = np.array([-math.sin(end[2]), math.cos(end[2])])
    walked = path_poses(np.arange(0.0, walk_m + 1e-9, 0.02), curvature)
    rocks: list[RockSpec] = []
    placements: list[str] = []
    behind_m = end_distance  # where the next rock in line may begin, from the walk's end
    for index in range(count):
        rock = _draw_rock(rng)
        kind = "beside" if clear else ("path" if index == 0 else ("line" if rng.uniform() < LINE_SHARE else "beside"))
        if kind == "path" and rng.uniform() < EDGE_SHARE:
            kind = "edge"
        for _attempt in range(40):
            yaw = float(rng.uniform(0, math.pi))
            trial = dataclasses.replace(rock, yaw_rad=yaw)
            extent = _extent_about(trial, end[2])
            if kind in ("path", "edge", "line"):
                gap = 0.0 if kind != "line" else float(rng.uniform(0.3, 1.0))
                along = behind_m + gap + extent[0]
                if kind == "edge":
                    inside = float(rng.uniform(0.02, 0.10))
                    offset = math.copysign(ZONES.corridor_half_width_m - inside + extent[1], rng.uniform(-1, 1))
                else:
                    offset = float(rng.uniform(-0.08, 0.08))
                centre = end[:2] + along * forward + offset * normal
            else:
                s_rock = float(rng.uniform(0.3, walk_m + 2.0))
                pose = path_poses(np.array([s_rock]), curvature)[0]
                extent = _extent_about(trial, pose[2])
                gap = float(rng.uniform(0.15 if clear else 0.05, 0.9))
                offset = math.copysign(ZONES.corridor_half_width_m + gap + extent[1], rng.uniform(-1, 1))
                centre = pose[:2] + offset * np.array([-math.sin(pose[2]), math.cos(pose[2])])
            trial = dataclasses.replace(trial, center_xy_m=(float(centre[0]), float(centre[1])))
            if _overlaps(trial, rocks):
                continue
            nearest = np.min(corridor_distances(trial, walked, margin_m=DRIFT_MARGIN_M))
            if kind == "beside" and nearest <= BESIDE_CLEAR_M:
                continue  # it would come into the corridor ahead (the walk bends toward it)
            break
        else:
            continue  # no room for it: the scene has one rock fewer
        if kind in ("path", "edge", "line"):
            behind_m = along + extent[0]
        rocks.append(trial)
        placements.append(kind)
    return rocks, placements


def _extent_about(rock: RockSpec, heading_rad: float) -> tuple[float, float]:
    """Half the rock's footprint box along and across a heading, metres."""
    width, length = rock.size_m[0], rock.size_m[1]
    angle = rock.yaw_rad - heading_rad
    c, s = abs(math.cos(angle)), abs(math.sin(angle))
    return (length * c + width * s) / 2.0, (width * c + length * s) / 2.0


def _sink_compensated(rock: RockSpec, slope: tuple[float, float]) -> RockSpec:
    """The rock a little taller by what it sinks into a slope (``place_rock`` sets it on the lowest
    ground under its footprint and measures its height from the ground at its centre)."""
    gradient = math.hypot(*slope)
    if gradient == 0.0:
        return rock
    along, _ = _extent_about(rock, math.atan2(slope[1], slope[0]))
    width, length, height = rock.size_m
    return dataclasses.replace(rock, size_m=(width, length, height + gradient * along))


def _overlaps(rock: RockSpec, others: list[RockSpec]) -> bool:
    radius = math.hypot(rock.size_m[0], rock.size_m[1]) / 2.0
    return any(math.hypot(rock.center_xy_m[0] - o.center_xy_m[0], rock.center_xy_m[1] - o.center_xy_m[1])
               < radius + math.hypot(o.size_m[0], o.size_m[1]) / 2.0 + 0.05 for o in others)


def _draw_terrain(rng: np.random.Generator, walk_m: float, curvature: float
                  ) -> tuple[TerrainSpec, dict[str, Any]]:
    """Undulation, slopes (along the walk and across it), maybe a crater; and their record."""
    roughness = float(rng.uniform(*ROUGHNESS_M))
    along = math.radians(rng.uniform(*SLOPE_ALONG_DEG))
    side = math.radians(rng.uniform(*SLOPE_SIDE_DEG))
    start = float(rng.uniform(*SLOPE_START_M)) if rng.uniform() < SLOPE_AHEAD_SHARE else None
    craters: tuple[Crater, ...] = ()
    if rng.uniform() < CRATER_SHARE:
        walked = path_poses(np.arange(0.0, walk_m + 1e-9, 0.05), curvature)
        for _attempt in range(20):
            radius, rim_width = float(rng.uniform(0.4, 1.2)), float(rng.uniform(0.15, 0.3))
            reach = radius + CRATER_RIM_REACH * rim_width  # where the rim has fallen to nothing
            if rng.uniform() < 0.6:  # beside the walk
                pose = path_poses(np.array([rng.uniform(0.3, walk_m + 1.5)]), curvature)[0]
                offset = math.copysign(reach + float(rng.uniform(0.25, 1.2)), rng.uniform(-1, 1))
            else:  # ahead, past the walk's end
                pose = path_poses(np.array([walk_m + reach + rng.uniform(0.3, 1.5)]), curvature)[0]
                offset = float(rng.uniform(-0.5, 0.5))
            centre = (float(pose[0] - offset * math.sin(pose[2])), float(pose[1] + offset * math.cos(pose[2])))
            if np.min(np.hypot(walked[:, 0] - centre[0], walked[:, 1] - centre[1])) < reach + 0.15:
                continue  # its rim would be under the feet
            craters = (Crater(center_m=centre, radius_m=radius, rim_height_m=float(rng.uniform(0.02, 0.06)),
                              rim_width_m=rim_width, depth_m=float(rng.uniform(0.03, 0.12))),)
            break
    spec = TerrainSpec(roughness_m=roughness, slope=(math.tan(along), math.tan(side)), slope_start_m=start,
                       craters=craters)
    factors = {"roughness_m": round(roughness, 4), "slope_along_deg": round(math.degrees(along), 3),
               "slope_side_deg": round(math.degrees(side), 3),
               "slope_start_m": None if start is None else round(start, 3), "crater": bool(craters)}
    if craters:
        c = craters[0]
        factors["crater_m"] = {"center": [round(v, 3) for v in c.center_m], "radius": round(c.radius_m, 3),
                               "rim_height": round(c.rim_height_m, 3)}
    return spec, factors
