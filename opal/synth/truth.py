"""Exact per-frame ground truth from the scene geometry and the renderer's own visibility."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import find_objects

from mapping.config import ZonesConfig
from vocab.frames import invert_transform, transform_points
from mapping.zones import in_corridor, zone_of_distance
from vocab.zones import Zone
from opal.clip import TruthClosest, TruthFrame, TruthFrameRock
from opal.synth.render import CameraModel, Rendering, Scene

LIST_RADIUS_M = 3.0  # per-frame truth lists every rock within this distance (DESIGN.md)
CANVAS_MARGIN = 1.0  # the unclipped view extends this many image sizes beyond each border


def _unoccluded_pixels(scene: Scene, index: int, T_scene_camera: np.ndarray, camera: CameraModel) -> int:
    """Count the pixels rock ``index`` would cover alone, above ground, on an unbounded image.

    Pinhole rays over the rock's projected bounding rectangle (on a canvas that extends past
    the image borders), cast against a scene holding that rock only.
    """
    rock = scene.rocks[index]
    points = transform_points(invert_transform(T_scene_camera), rock.vertices_m[rock.above_ground])
    if np.all(points[:, 2] <= 0.0):
        return 0
    w, h = camera.size
    K = camera.K
    front = points[points[:, 2] > 1e-3]
    u = K[0, 0] * front[:, 0] / front[:, 2] + K[0, 2]
    v = K[1, 1] * front[:, 1] / front[:, 2] + K[1, 2]
    if front.shape[0] < points.shape[0]:  # straddles the camera plane: take the whole canvas
        u0, u1, v0, v1 = -CANVAS_MARGIN * w, (1 + CANVAS_MARGIN) * w, -CANVAS_MARGIN * h, (1 + CANVAS_MARGIN) * h
    else:
        u0, u1, v0, v1 = u.min() - 1, u.max() + 2, v.min() - 1, v.max() + 2
    u0, u1 = max(u0, -CANVAS_MARGIN * w), min(u1, (1 + CANVAS_MARGIN) * w)
    v0, v1 = max(v0, -CANVAS_MARGIN * h), min(v1, (1 + CANVAS_MARGIN) * h)
    if u1 <= u0 or v1 <= v0:
        return 0
    uu, vv = np.meshgrid(np.arange(np.floor(u0), np.ceil(u1)), np.arange(np.floor(v0), np.ceil(v1)))
    rays = np.stack([(uu.ravel() - K[0, 2]) / K[0, 0], (vv.ravel() - K[1, 2]) / K[1, 1],
                     np.ones(uu.size)], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    directions = rays @ T_scene_camera[:3, :3].T
    origins = np.broadcast_to(T_scene_camera[:3, 3], directions.shape)
    t_hit = scene.cast(origins, directions, scene.rock_scene(index))["t_hit"]
    hit = np.isfinite(t_hit)
    points_hit = origins[hit] + directions[hit] * t_hit[hit, None]
    above = points_hit[:, 2] >= scene.terrain.height_at(points_hit[:, 0], points_hit[:, 1]) - 1e-4
    return int(above.sum())


def compute_frame_truth(
    *,
    frame: int,
    t_s: float,
    scene: Scene,
    T_scene_rover: np.ndarray,
    T_world_scene: np.ndarray,
    T_rover_camera: np.ndarray,
    camera: CameraModel,
    rendering: Rendering,
    zones: ZonesConfig,
    obstacle_height_m: float,
    faults: tuple[str, ...] = (),
) -> TruthFrame:
    """Return one frame's truth (DESIGN.md truth format).

    Args:
        T_scene_rover: (4, 4) the true rover pose.
        T_world_scene: (4, 4) scene to world (world = the rover frame at the first frame).
        T_rover_camera: (4, 4) the left camera on the rover.
        camera: The left camera's model; ``rendering`` is its view of this frame.
        obstacle_height_m: Rocks taller than this are obstacles (count for closest and zone).
    """
    T_rover_scene = invert_transform(T_scene_rover)
    T_scene_camera = T_scene_rover @ T_rover_camera
    camera_x = T_rover_camera[0, 3]
    labels = rendering.rock_index.astype(np.int32) + 1  # 0: ground/sky, k+1: rock k
    labels[labels < 0] = 0
    counts = np.bincount(labels.ravel(), minlength=len(scene.rocks) + 1)
    slices = find_objects(labels, max_label=len(scene.rocks))
    listed = []
    closest: TruthClosest | None = None
    for index, rock in enumerate(scene.rocks):
        vertices = transform_points(T_rover_scene, rock.vertices_m[rock.above_ground])
        centre = transform_points(T_rover_scene, rock.center_m[None, :])[0]
        distance = float(vertices[:, 0].min() - camera_x)
        ahead = float(vertices[:, 0].max() - camera_x) > 0.0
        lateral = float(centre[1])
        half_width = float(vertices[:, 1].max() - vertices[:, 1].min()) / 2.0
        if rock.size_m[2] > obstacle_height_m and ahead and in_corridor(lateral, half_width, zones):
            if closest is None or distance < closest.distance_m:
                closest = TruthClosest(id=rock.id, distance_m=distance)
        if np.hypot(centre[0], centre[1]) > LIST_RADIUS_M:
            continue
        visible = int(counts[index + 1])
        box = None
        fraction = 0.0
        if visible > 0:
            rows, cols = slices[index]
            box = (int(cols.start), int(rows.start), int(cols.stop), int(rows.stop))
            total = _unoccluded_pixels(scene, index, T_scene_camera, camera)
            fraction = min(visible / total, 1.0) if total > 0 else 1.0
        listed.append(TruthFrameRock(id=rock.id, box_px=box, visible_fraction=round(fraction, 4),
                                     distance_m=round(distance, 5), lateral_m=round(lateral, 5)))
    zone = Zone.CLEAR if closest is None else zone_of_distance(closest.distance_m, zones)
    if closest is not None:
        closest = TruthClosest(id=closest.id, distance_m=round(closest.distance_m, 5))
    return TruthFrame(frame=frame, t_s=t_s, T_world_rover=T_world_scene @ T_scene_rover,
                      rocks=tuple(listed), closest=closest, zone=zone.value, faults=faults)
