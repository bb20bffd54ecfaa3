"""The detector's stage functions after matching, each on a synthetic input: a level ground
with one box-shaped rock face standing on it (known answers), and the empty and invalid cases."""

from __future__ import annotations

import numpy as np
import pytest

from opal.classify import ClusterPoints
from opal.cluster import cluster_obstacles, pixel_box
from opal.config import ClassifyConfig, ClusterConfig, GroundConfig, StereoConfig
from opal.obstacles import FramePoints, measure_points, restore_tops, select_obstacle_points
from opal.roi import Roi
from opal.stereo import Disparity, StereoMatch, match_stereo
from tests.helpers import exact_match, level_ground, rover_geometry

H, W = 480, 640
GEOMETRY = rover_geometry()
ROI = Roi(top=200, bottom=470, left=10, right=630, horizon_row=230)
ROCK_D_PX = GEOMETRY.focal_baseline / 1.0  # a face 1 m ahead


def _scene() -> tuple[StereoMatch, object, slice, slice]:
    """A level ground's exact disparity and a rock face 1 m ahead, 50 rows tall, on it."""
    d, ground = level_ground(GEOMETRY, ROI)
    contact = int(ground.plane_row(320.0, ROCK_D_PX))
    rows, columns = slice(contact - 50, contact), slice(300, 340)
    d[rows, columns] = ROCK_D_PX
    stereo = exact_match(d)
    return stereo, ground, rows, columns


def _obstacle_points() -> tuple[ClusterPoints, slice, slice]:
    stereo, ground, rows, columns = _scene()
    points = measure_points(
        stereo, ground, GEOMETRY, stereo_config=StereoConfig(), classify=ClassifyConfig(), ground_config=GroundConfig()
    )
    return (
        select_obstacle_points(
            points,
            stereo.disparity.disparity_px,
            GEOMETRY,
            classify=ClassifyConfig(),
            cluster=ClusterConfig(),
            ground_config=GroundConfig(),
        ),
        rows,
        columns,
    )


def test_pixel_box_is_exclusive_at_the_far_edges():
    assert pixel_box(np.array([3, 7]), np.array([10, 4])) == (3, 4, 8, 11)


def test_match_stereo_keeps_the_roi_and_drops_untextured_pixels():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (H, W), dtype=np.uint8)
    raw = left.copy()
    raw[:, 200:260] = 128  # no texture in the camera's own image there

    class Constant:
        def compute(self, a, b):
            return Disparity(disparity_px=np.full(a.shape, 10.0, np.float32), confidence=np.ones(a.shape, np.float32))

    match = match_stereo(left, left, raw, ROI, Constant(), crop_before_matching=True, config=StereoConfig())
    d = match.disparity.disparity_px
    assert d.shape == (H, W) and match.obstacle_textured.shape == (H, W)
    assert np.isnan(d[: ROI.top]).all() and np.isnan(d[:, : ROI.left]).all()  # outside the ROI
    assert np.isnan(d[300, 215:245]).all()  # untextured
    assert d[300, 400] == 10.0
    assert 0.8 < match.matched_share < 1.0


def test_measure_points_puts_the_rock_face_above_the_ground_and_the_ground_on_it():
    stereo, ground, rows, columns = _scene()
    points = measure_points(
        stereo, ground, GEOMETRY, stereo_config=StereoConfig(), classify=ClassifyConfig(), ground_config=GroundConfig()
    )
    assert isinstance(points, FramePoints) and points.points_rover_m.shape == (points.u_px.size, 3)
    face = (
        (points.v_px >= rows.start + 5)
        & (points.v_px < rows.stop - 15)
        & (points.u_px >= columns.start)
        & (points.u_px < columns.stop)
    )
    assert face.any() and points.candidate[face].all()
    far_ground = points.u_px < 250
    assert np.abs(points.height_m[far_ground]).max() < 0.01 and not points.candidate[far_ground].any()
    # nothing untrusted: no row to restore, the same points back
    assert (
        restore_tops(
            points,
            stereo,
            ground,
            GEOMETRY,
            stereo_config=StereoConfig(),
            classify=ClassifyConfig(),
            ground_config=GroundConfig(),
        )
        is points
    )


def test_select_obstacle_points_keeps_the_face_above_the_obstacle_line():
    obstacle_points, rows, columns = _obstacle_points()
    assert obstacle_points.u_px.size > 0
    assert (obstacle_points.u_px >= columns.start).all() and (obstacle_points.u_px < columns.stop).all()
    assert obstacle_points.obstacle.any()
    assert (obstacle_points.height_m[obstacle_points.obstacle] >= ClassifyConfig().obstacle_height_m).all()


def test_cluster_obstacles_finds_one_rock_and_none_in_an_empty_frame():
    obstacle_points, rows, columns = _obstacle_points()
    clusters = cluster_obstacles(obstacle_points, baseline_m=GEOMETRY.baseline_m, config=ClusterConfig())
    assert len(clusters) == 1
    box = pixel_box(obstacle_points.u_px[clusters[0].silhouette], obstacle_points.v_px[clusters[0].silhouette])
    assert box[0] == columns.start and box[2] == columns.stop
    empty = ClusterPoints(
        u_px=np.zeros(0, int),
        v_px=np.zeros(0, int),
        disparity_px=np.zeros(0),
        points_camera_m=np.zeros((0, 3)),
        points_rover_m=np.zeros((0, 3)),
        height_m=np.zeros(0),
        obstacle=np.zeros(0, bool),
    )
    assert cluster_obstacles(empty, baseline_m=GEOMETRY.baseline_m, config=ClusterConfig()) == ()


def test_select_obstacle_points_rejects_a_disparity_of_another_size():
    stereo, ground, _, _ = _scene()
    points = measure_points(
        stereo, ground, GEOMETRY, stereo_config=StereoConfig(), classify=ClassifyConfig(), ground_config=GroundConfig()
    )
    with pytest.raises(ValueError, match="disparity_px .* and candidates .* differ"):
        select_obstacle_points(
            points,
            stereo.disparity.disparity_px[:10],
            GEOMETRY,
            classify=ClassifyConfig(),
            cluster=ClusterConfig(),
            ground_config=GroundConfig(),
        )
