"""A rock just over the obstacle line is found near the rover, where a clear frame vouches for the
ground (``corridor.check_m``); a sliver of a tall rock with as little face is not."""

from __future__ import annotations

import numpy as np
import pytest

from opal.cluster import cluster_obstacles, dome_face_m2
from opal.config import ClassifyConfig, ClusterConfig, CorridorConfig, GroundConfig, StereoConfig
from opal.obstacles import measure_points, select_obstacle_points
from opal.roi import Roi
from tests.helpers import exact_match, level_ground, rover_geometry

GEOMETRY = rover_geometry()
ROI = Roi(top=200, bottom=470, left=10, right=630, horizon_row=230)
NEAR_PX = GEOMETRY.focal_baseline / CorridorConfig().check_m


def _clusters(distance_m: float, height_m: float, width_m: float, *, near: bool = True) -> int:
    """How many rocks the cluster stage finds in a half-ellipse face ``height_m`` x ``width_m`` on a level ground."""
    d, ground = level_ground(GEOMETRY, ROI)
    face_d = GEOMETRY.focal_baseline / distance_m
    contact = int(ground.plane_row(320.0, face_d))
    px_per_m = GEOMETRY.focal_px / distance_m
    half = width_m * px_per_m / 2
    for u in range(int(320 - half), int(320 + half) + 1):
        rows = round(height_m * px_per_m * np.sqrt(max(0.0, 1 - ((u - 320) / half) ** 2)))
        d[contact - rows : contact, u] = face_d
    stereo = exact_match(d)
    classify = ClassifyConfig()
    points = measure_points(
        stereo, ground, GEOMETRY, stereo_config=StereoConfig(), classify=classify, ground_config=GroundConfig()
    )
    near_px = NEAR_PX if near else np.inf
    obstacle_points = select_obstacle_points(
        points,
        d,
        GEOMETRY,
        classify=classify,
        cluster=ClusterConfig(),
        ground_config=GroundConfig(),
        near_disparity_px=near_px,
    )
    clusters = cluster_obstacles(
        obstacle_points, baseline_m=GEOMETRY.baseline_m, config=ClusterConfig(), near=(near_px, classify)
    )
    return len(clusters)


def test_the_least_face_is_a_domes():
    assert dome_face_m2(0.03, 0.015) == pytest.approx(9 * 1e-4 * (np.pi / 3 - np.sqrt(3) / 4))  # 5.5 cm2
    assert dome_face_m2(0.02, 0.03) == 0.0
    assert dome_face_m2(0.034, 0.015) < ClusterConfig().min_area_m2 < dome_face_m2(0.035, 0.015)  # 3.5 cm: 9 cm2


def test_a_rock_just_over_the_line_is_found_near_and_only_near():
    # 3.2 cm tall, 7.7 cm wide: about 8 cm2 of face over the base line, under the 9 cm2 asked farther
    assert _clusters(0.5, 0.032, 0.077) == 1
    assert _clusters(0.5, 0.032, 0.077, near=False) == 0  # beyond the checked corridor: the 9 cm2 floor


def test_a_tall_sliver_with_as_little_face_is_no_rock_near_either():
    # 15 cm tall, 7 mm wide: about 8 cm2 of face, as much as the small rock's, under the 9 cm2 floor
    assert _clusters(0.5, 0.15, 0.007) == 0
    assert _clusters(0.5, 0.15, 0.03) == 1  # a wider face of it
