"""Each detector stage on synthetic inputs: shape, a known answer, invalid input, an edge case."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from opal.boxes import base_visibility, box_over_face, box_over_shaded_face, box_to_view_edges
from opal.classify import ClusterPoints, first_dense_bin, measure_cluster
from opal.cloud import distance_sigma_m, reproject_points, stereo_covariance, transform_points
from opal.cluster import (
    box_iou,
    cluster_top_view,
    depth_gaps,
    faces_meeting,
    image_silhouette,
    merge_split_clusters,
    suppress_boxes,
)
from opal.config import (
    ClassifyConfig,
    ClusterConfig,
    GroundConfig,
    PreprocessConfig,
    RoiConfig,
    StereoConfig,
)
from opal.ground import (
    AttitudePrior,
    expected_plane,
    fit_ground,
)
from opal.obstacles import local_ground_offset, recover_obstacles
from opal.preprocess import preprocess_image, to_gray
from opal.roi import Roi, find_horizon_row, select_roi
from opal.stereo import (
    Disparity,
    StereoMatcher,
    discontinuity_radius_px,
    restore_rock_tops,
    texture_strength,
    textured_mask,
)
from tests.helpers import rover_geometry

H, W = 480, 640
GEOMETRY = rover_geometry()


def _texture(shape, seed=0, blur=1.0):
    import cv2

    rng = np.random.default_rng(seed)
    noise = rng.normal(128, 50, shape).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), blur), 0, 255).astype(np.uint8)


def _ground_disparity(prior=AttitudePrior(), geometry=GEOMETRY, height_scale=1.0):
    alpha, beta, gamma, _ = expected_plane(prior, geometry)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    d = (alpha * (u - geometry.cx_px) + beta * (v - geometry.cy_px) + gamma) / height_scale
    d[d < 1.0] = np.nan  # beyond 20 m, and the sky
    return d.astype(np.float32)


# --- preprocess -----------------------------------------------------------------------------


def test_preprocess_image_gray_uint8_and_stretches_low_contrast():
    low = (100 + 10 * (_texture((H, W)) / 255.0)).astype(np.uint8)
    out = preprocess_image(np.dstack([low] * 3), config=PreprocessConfig())
    assert out.shape == (H, W) and out.dtype == np.uint8
    assert out.std() > 2 * low.std()  # CLAHE stretches the contrast


def test_to_gray_rejects_other_shapes():
    with pytest.raises(ValueError, match=r"image must be \(H, W\) or \(H, W, 3\), got shape \(4, 4, 2\)"):
        to_gray(np.zeros((4, 4, 2), np.uint8))


# --- ROI ------------------------------------------------------------------------------------


def test_find_horizon_row_at_the_sky_line():
    image = _texture((H, W))
    image[:150] = 5  # black sky
    row = find_horizon_row(image, config=RoiConfig())
    assert 145 <= row <= 152
    roi = select_roi(image, config=RoiConfig())
    assert roi.top == row - RoiConfig().horizon_margin_px and roi.left == RoiConfig().side_margin_px and roi.bottom <= H


def test_find_horizon_row_without_sky_is_the_top():
    assert find_horizon_row(_texture((H, W)), config=RoiConfig()) <= 2


def test_select_roi_horizon_at_the_bottom_keeps_a_strip():
    image = np.full((H, W), 5, np.uint8)
    image[-5:] = _texture((5, W))
    roi = select_roi(image, config=RoiConfig())
    assert roi.bottom - roi.top >= 16


# --- matching -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("left_right", "downscale", "right_downscale"), [("wls", 1, 1), ("wls", 1, 2), ("sgbm", 1, 2), ("wls", 2, 2)]
)
def test_stereo_matcher_recovers_a_known_shift_subpixel(left_right, downscale, right_downscale):
    right = _texture((H, W + 20), seed=1)
    shift = 12
    left = right[:, :W]
    right = right[:, shift : shift + W]
    matcher = StereoMatcher(StereoConfig(left_right=left_right, downscale=downscale, right_downscale=right_downscale))
    disparity = matcher.compute(left, right)
    assert disparity.disparity_px.shape == (H, W)  # full resolution whatever the matching scale
    inner = disparity.disparity_px[50:-50, 150:-50]
    assert np.isfinite(inner).mean() > 0.95
    assert abs(float(np.nanmedian(inner)) - shift) < 0.1 * downscale
    if left_right == "sgbm":  # one matcher, its own left-right check
        assert matcher.right is None and matcher.left.getDisp12MaxDiff() == 1
    trusted = (disparity.confidence[50:-50, 150:-50] >= 0.5).mean()  # a plane: no depth edge
    assert trusted > (0.99 if downscale == 1 else 0.9)


def test_the_one_matchers_confidence_is_zero_at_a_depth_edge():
    wide = _texture((H, W + 30), seed=3)
    right = wide[:, 30 : 30 + W].copy()
    left = wide[:, 22 : 22 + W].copy()  # left(x) = right(x - 8): the background, 8 px
    left[:, 320:] = wide[:, 320 + 6 : 6 + W]  # from column 320 on a nearer plane, 24 px
    disparity = StereoMatcher(StereoConfig(left_right="sgbm")).compute(left, right)
    confidence = disparity.confidence
    assert (confidence[100:-100, 317:324] < 0.5).all()  # round the edge: not trusted
    assert (confidence[100:-100, 200:300] >= 0.5).mean() > 0.99 and (confidence[100:-100, 340:600] >= 0.5).mean() > 0.99


@pytest.mark.parametrize(("left_right", "right_downscale"), [("wls", 1), ("wls", 2), ("sgbm", 1)])
def test_the_left_right_confidence_distrusts_what_the_right_view_cannot_see(left_right, right_downscale):
    wide = _texture((H, W + 12), seed=1)
    left, right = wide[:, :W].copy(), wide[:, 12 : 12 + W].copy()
    right[200:280, 300:380] = _texture((80, 80), seed=7)  # the left's pixels there have no match
    config = StereoConfig(left_right=left_right, right_downscale=right_downscale)
    confidence = StereoMatcher(config).compute(left, right).confidence
    assert (confidence[210:270, 322:382] >= 0.5).mean() < 0.1  # the half-resolution view and SGBM's own check too
    assert (confidence[50:150, 150:550] >= 0.5).mean() > 0.99


def test_stereo_matcher_keeps_untextured_pixels_invalid_not_zero():
    wide = _texture((H, W + 8), seed=2)
    left, right = wide[:, :W].copy(), wide[:, 8:].copy()
    left[200:300, 300:400] = 128
    right[200:300, 292:392] = 128
    disparity = StereoMatcher(StereoConfig()).compute(left, right)
    mask = textured_mask(texture_strength(left, window_px=7), min_gradient=1.5, margin_px=4)
    assert not mask[230:270, 330:370].any() and mask[50:150, 150:250].all()
    d = disparity.disparity_px
    edge = d[50:-50, 12:60]  # the left edge is matched too (the matcher pads its input)
    assert np.isfinite(edge).mean() > 0.9 and abs(float(np.nanmedian(edge)) - 8) < 0.1
    assert np.nanmin(d[:, 100:-20]) > 0.5  # invalid is NaN, never a fake 0 disparity (infinite depth)


def test_stereo_matcher_rejects_mismatched_pair():
    with pytest.raises(ValueError, match=r"right must match left \(10, 10\) uint8, got \(10, 12\) uint8"):
        StereoMatcher(StereoConfig()).compute(np.zeros((10, 10), np.uint8), np.zeros((10, 12), np.uint8))


# --- 3D -------------------------------------------------------------------------------------


def test_reproject_points_known_point_and_invalid_is_nan():
    f, b = GEOMETRY.focal_px, GEOMETRY.baseline_m
    points = reproject_points(
        np.array([GEOMETRY.cx_px + 50.0, 10.0]),
        np.array([GEOMETRY.cy_px, 10.0]),
        np.array([f * b / 2.0, 0.0]),
        GEOMETRY,
    )
    np.testing.assert_allclose(points[0], [50 * 2.0 / f, 0.0, 2.0])
    assert np.isnan(points[1]).all()


def test_points_go_to_the_rover_frame_as_the_transform_says_nan_kept():
    T = GEOMETRY.T_rover_camera
    points = np.array([[0.1, -0.2, 1.5], [np.nan, 0.0, 1.0], [0.0, 0.0, 0.0]])
    rover = transform_points(points, T)
    np.testing.assert_allclose(rover[[0, 2]], points[[0, 2]] @ T[:3, :3].T + T[:3, 3], atol=1e-15)
    assert np.isnan(rover[1]).all()
    assert transform_points(np.zeros((0, 3)), T).shape == (0, 3)


def test_stereo_covariance_depth_error_grows_as_z_squared():
    near = stereo_covariance(np.array([0.0, 0.05, 0.5]), GEOMETRY, k_px=4.0)
    far = stereo_covariance(np.array([0.0, 0.2, 2.0]), GEOMETRY, k_px=4.0)
    assert np.allclose(near, near.T) and np.all(np.linalg.eigvalsh(near) > 0)
    assert np.sqrt(far[2, 2] / near[2, 2]) == pytest.approx(16.0, rel=0.02)
    assert distance_sigma_m(2.0, GEOMETRY, k_px=4.0) == pytest.approx(4.0 * 4.0 / GEOMETRY.focal_baseline)
    floor = stereo_covariance(np.array([0.0, 0.05, 0.5]), GEOMETRY, k_px=4.0, point_sigma_m=0.02)
    np.testing.assert_allclose(floor - near, 0.02**2 * np.eye(3), atol=1e-12)
    assert distance_sigma_m(0.1, GEOMETRY, k_px=1.0, point_sigma_m=0.02) == pytest.approx(0.02, rel=0.01)


# --- ground ---------------------------------------------------------------------------------


def _disparity(d):
    return Disparity(disparity_px=d, confidence=np.where(np.isfinite(d), 1.0, 0.0).astype(np.float32))


def _roi():
    return select_roi(np.zeros((H, W), np.uint8), config=RoiConfig())


def _fit(d, roi=None, *, prior=AttitudePrior()):
    """The ground fitted to disparity ``d`` (confidence 1 where matched) under the nominal mount."""
    return fit_ground(
        _disparity(d),
        _roi() if roi is None else roi,
        GEOMETRY,
        prior=prior,
        nominal_height_m=0.10,
        min_confidence=0.5,
        config=GroundConfig(),
    )


def _flat_ground(roi):
    """The ground fitted to the exact disparity of a level ground under the nominal mount."""
    return _fit(_ground_disparity(), roi).model


@pytest.mark.parametrize("pitch_deg, roll_deg", [(0.0, 0.0), (3.0, -2.0)])
def test_fit_ground_recovers_height_and_attitude(pitch_deg, roll_deg):
    prior = AttitudePrior(pitch_rad=np.radians(pitch_deg), roll_rad=np.radians(roll_deg))
    rng = np.random.default_rng(0)
    d = _ground_disparity(prior) + rng.normal(0, 0.2, (H, W)).astype(np.float32)
    fit = _fit(d)
    assert fit.model is not None, fit.reason
    assert fit.model.height_m == pytest.approx(0.10, abs=0.004)
    assert np.degrees(fit.model.pitch_rad) == pytest.approx(pitch_deg, abs=0.5)
    assert np.degrees(fit.model.roll_rad) == pytest.approx(roll_deg, abs=0.5)


def test_fit_ground_rejects_a_ground_at_the_wrong_height():
    d = _ground_disparity(height_scale=3.0)  # a camera 30 cm up: not our rover on its ground
    fit = _fit(d)
    assert fit.model is None and "expected 0.100 m" in fit.reason


def test_fit_ground_rejects_attitude_far_from_the_imu():
    d = _ground_disparity(AttitudePrior(roll_rad=np.radians(11.0)))
    fit = _fit(d, prior=AttitudePrior(measured=True))
    assert fit.model is None and "roll" in fit.reason


def test_fit_ground_too_few_points_has_no_model():
    d = np.full((H, W), np.nan, np.float32)
    d[400, 300:350] = 10.0
    fit = _fit(d)
    assert fit.model is None and "usable" in fit.reason


def test_fit_ground_with_a_rock_measures_the_rock_not_the_ground():
    d = _ground_disparity()
    d[250:290, 300:360] = 20.0  # a face 1 m away standing 7 cm up from the ground
    fit = _fit(d)
    v, u = np.mgrid[250:290, 300:360]
    points = reproject_points(u.ravel().astype(float), v.ravel().astype(float), np.full(u.size, 20.0), GEOMETRY)
    heights = fit.model.height_of(points)
    assert heights.max() > 0.05  # the rock's top is not absorbed by the profile


def test_fit_ground_profile_of_a_plane_is_flat_however_its_pixels_fall_in_the_bands():
    # the texture mask and the rocks leave some rows of a band matched and others not: on a true
    # plane the profile must stay at zero, not follow the rows the matched pixels happen to be in
    roi = _roi()
    d = _ground_disparity()
    rows = np.arange(H)
    upper = ((rows - roi.horizon_row) % GroundConfig().profile_bin_px) < 4
    d[np.ix_(upper, np.arange(W) % 5 != 0)] = np.nan  # a band's upper rows matched in 1 column of 5
    fit = _fit(d, roi)
    near = fit.model.profile_forward_m <= 2.0
    assert near.sum() >= 10
    assert np.abs(fit.model.profile_height_m[near]).max() < 0.001


def _rising_ground_disparity(start_m=0.8, slope_deg=10.0):
    """The exact disparity of a ground level under the rover that rises at ``slope_deg`` from ``start_m`` ahead."""
    flat = _flat_ground(_roi())
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack(
        [(u - GEOMETRY.cx_px) / GEOMETRY.focal_px, (v - GEOMETRY.cy_px) / GEOMETRY.focal_px, np.ones_like(u)], -1
    )
    down, ahead, rise = rays @ flat.normal_camera, rays @ flat.forward_camera, np.tan(np.radians(slope_deg))
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = flat.height_m / down  # on the level part: height h - t (ray . n) = 0
        on_slope = ~((depth > 0) & (depth * ahead <= start_m))  # a ray above the level horizon meets the slope only
        depth[on_slope] = ((flat.height_m + start_m * rise) / (down + rise * ahead))[on_slope]
        d = GEOMETRY.focal_baseline / depth
    d[~(depth > 0) | (d < 1.0)] = np.nan
    return d.astype(np.float32), flat


def test_fit_ground_follows_a_slope_that_starts_ahead_and_keeps_a_rock_on_it():
    # the plane is the near ground's; from 0.8 m the ground rises at 10 degrees, 12 cm by 1.5 m: a gate
    # about the plane loses it there, and every point beyond stands up as an obstacle
    d, flat = _rising_ground_disparity()
    rock_cols = slice(300, 340)
    ahead = (
        reproject_points(
            np.full(H, GEOMETRY.cx_px), np.arange(H, dtype=float), d[:, int(GEOMETRY.cx_px)].astype(float), GEOMETRY
        )
        @ flat.forward_camera
    )
    base_row = int(np.nanargmin(np.abs(ahead - 1.5)))  # the ground 1.5 m ahead in the middle column
    rock_d = float(d[base_row, int(GEOMETRY.cx_px)])
    rock_rows = slice(base_row - 25, base_row)  # a face standing on it, 25 rows (8 cm at 1.5 m) tall
    d[rock_rows, rock_cols] = rock_d
    fit = _fit(d)
    assert fit.model is not None, fit.reason
    v, u = np.nonzero(np.isfinite(d))
    points = reproject_points(u.astype(float), v.astype(float), d[v, u].astype(float), GEOMETRY)
    forward = points @ flat.forward_camera
    on_rock = (v >= rock_rows.start) & (v < rock_rows.stop) & (u >= rock_cols.start) & (u < rock_cols.stop)
    heights = fit.model.height_of(points)
    ground = ~on_rock & (forward > 1.0) & (forward < 1.8)
    assert np.abs(heights[ground]).max() < 0.015  # the rising ground is ground, not 5-17 cm obstacles
    top = np.nonzero(on_rock)[0][np.argmin(v[on_rock])]
    assert heights[top] == pytest.approx(25 * 1.5 / GEOMETRY.focal_px, abs=0.015)  # the rock keeps its height
    # its base is where it meets the rising ground, not on the plane some 30 rows lower
    assert fit.model.ground_row(GEOMETRY.cx_px, rock_d) == pytest.approx(base_row, abs=2.0)


def test_fit_ground_profile_is_not_lifted_by_textured_rocks_over_a_faint_ground():
    # beyond 1 m the faint ground is matched in one column of sixteen, the rocks' faces in full: most
    # of a band's matches are on rocks, one behind the other, but they cover a few of the view's strips
    d = _ground_disparity()
    ahead = reproject_points(
        np.full(H, GEOMETRY.cx_px), np.arange(H, dtype=float), d[:, int(GEOMETRY.cx_px)].astype(float), GEOMETRY
    )[:, 2]
    rocks = []
    for distance, left in ((1.1, 60), (1.25, 200), (1.4, 340), (1.55, 480)):  # faces 10 cm tall, 20 cm wide
        base_row = int(np.nanargmin(np.abs(ahead - distance)))
        rocks.append(
            (base_row, int(round(0.10 * GEOMETRY.focal_px / distance)), left, float(d[base_row, int(GEOMETRY.cx_px)]))
        )
    d[np.ix_(np.isfinite(ahead) & (ahead > 1.0), np.arange(W) % 16 != 0)] = np.nan
    for base_row, tall, left, rock_d in rocks:
        d[base_row - tall : base_row, left : left + int(round(0.2 * GEOMETRY.focal_px / 1.3))] = rock_d
    fit = _fit(d)
    assert fit.model is not None, fit.reason
    model = fit.model
    for base_row, tall, left, rock_d in rocks:
        top = reproject_points(np.array([left + 5.0]), np.array([float(base_row - tall)]), np.array([rock_d]), GEOMETRY)
        assert float(model.height_of(top)[0]) == pytest.approx(0.10, abs=0.02)


def test_fit_ground_under_a_near_rock_filling_the_view():
    # a 50 cm rock 0.35 m ahead covers three quarters of the view below the horizon (thesis case
    # 1 at its end): the ground left beside and below it is still the ground
    rng = np.random.default_rng(0)
    d = _ground_disparity() + rng.normal(0, 0.2, (H, W)).astype(np.float32)
    d[150:410, 80:560] = 57.0 + rng.normal(0, 0.3, (260, 480))  # the rock's face, 0.35 m away: 20% ground left
    fit = _fit(d)
    assert fit.model is not None, fit.reason
    assert fit.model.inlier_fraction < GroundConfig().suspect_inlier_fraction
    assert fit.model.height_m == pytest.approx(0.10, abs=0.005)


def test_local_ground_offset_follows_broad_slope_not_rocks():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0.3, 2.0, 20000), rng.uniform(-0.5, 0.5, 20000)
    ground = 0.03 * x  # a broad rise
    rock = (np.abs(x - 1.0) < 0.05) & (np.abs(y) < 0.05)
    heights = ground + np.where(rock, 0.08, 0.0)
    offset = local_ground_offset(x, y, heights, ground_band_m=0.015, config=GroundConfig())
    assert np.all(np.abs(offset[~rock] - ground[~rock]) < 0.012)
    assert np.all(heights[rock] - offset[rock] > 0.06)
    assert (
        local_ground_offset(np.zeros(0), np.zeros(0), np.zeros(0), ground_band_m=0.015, config=GroundConfig()).size == 0
    )


def test_local_ground_at_the_edge_of_the_view_is_no_rock_top():
    # a wedge of ground as the camera sees it (65 degrees), a 4 cm rock on its edge: a window
    # that holds little but the rock must not make the rock's top the ground
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0.3, 2.0, 40000), rng.uniform(-1.3, 1.3, 40000)
    inside = np.abs(y) <= 0.637 * x
    x, y = x[inside], y[inside]
    rock = (np.abs(x - 1.1) < 0.03) & (np.abs(y + 0.637 * 1.1 - 0.03) < 0.03)
    heights = np.where(rock, 0.04, 0.0) + rng.normal(0, 0.002, x.size)
    offset = local_ground_offset(x, y, heights, ground_band_m=0.015, config=GroundConfig())
    assert np.all(heights[rock] - offset[rock] > 0.03)


def test_local_ground_on_rough_ground_is_its_middle_not_its_low_envelope():
    # regolith rough by 4 mm from cell to cell, a 4 cm rock: an opening alone runs 9 mm
    # under the ground's middle and lifts every height by that (a 2.4 cm pebble measured 3 cm)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0.3, 2.0, 40000), rng.uniform(-0.6, 0.6, 40000)
    roughness = rng.normal(0, 0.004, (40, 30))
    heights = roughness[(x / 0.05).astype(int), ((y + 0.6) / 0.05).astype(int)]
    rock = (np.abs(x - 1.2) < 0.04) & (np.abs(y) < 0.04)
    heights = heights + np.where(rock, 0.04, 0.0)
    offset = local_ground_offset(x, y, heights, ground_band_m=0.015, config=GroundConfig())
    assert abs(float(np.median(offset[~rock]))) < 0.0015
    assert float(np.median(heights[rock] - offset[rock])) > 0.035


def test_recover_obstacles_keeps_a_face_and_drops_scattered_pixels():
    d = np.full((H, W), np.nan, np.float32)
    candidates = np.zeros((H, W), bool)
    d[250:350, 300:360] = 30.0 + np.linspace(0, 3, 60)[None, :]  # a near face spread over disparities
    candidates[250:350, 300:360] = True
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, H, 30), rng.integers(0, W, 30)
    keep = (rows < 240) | (rows > 360)
    rows, cols = rows[keep], cols[keep]
    d[rows, cols] = rng.uniform(3, 8, rows.size)
    candidates[rows, cols] = True
    kept = recover_obstacles(d, candidates, GEOMETRY, min_area_m2=0.0015, config=GroundConfig())
    assert kept[250:350, 300:360].all()  # the whole near face: not cut in half
    assert not kept[rows, cols].any()
    with pytest.raises(ValueError, match="disparity_px .* and candidates .* differ"):
        recover_obstacles(d[:10], candidates, GEOMETRY, min_area_m2=0.0015, config=GroundConfig())


# --- clusters -------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["grid", "dbscan"])
def test_cluster_top_view_separates_two_rocks(method):
    rng = np.random.default_rng(0)
    lateral = np.concatenate([rng.normal(-0.2, 0.02, 500), rng.normal(0.2, 0.02, 500)])
    disparity = np.concatenate([rng.normal(20, 0.3, 500), rng.normal(10, 0.3, 500)])
    labels = cluster_top_view(lateral, disparity, config=ClusterConfig(method=method))
    found = labels.label_of(lateral, disparity)
    assert len(set(found[:500])) == 1 and len(set(found[500:])) == 1 and found[0] != found[-1]
    empty = cluster_top_view(np.zeros(0), np.zeros(0), config=ClusterConfig(method=method))
    assert empty.grid.max() == 0


def test_the_grid_clusters_and_the_depth_groups_are_scipys():
    """cv2's labels renumbered as scipy.ndimage.label numbers them, and boxes grouped by shared
    depth as a graph's connected components: the same clusters, the same order (scipy itself is
    kept off the rover's path)."""
    from scipy import ndimage
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    from opal.cluster import _label_8_connected, _overlapping_intervals

    rng = np.random.default_rng(2)
    for _ in range(300):
        occupied = rng.random(tuple(rng.integers(1, 60, 2))) < rng.uniform(0.0, 0.5)
        expected, _ = ndimage.label(occupied, structure=np.ones((3, 3), dtype=bool))
        np.testing.assert_array_equal(_label_8_connected(occupied), expected)
        lo = np.round(rng.uniform(2, 40, rng.integers(1, 15)) * 16) / 16  # SGBM's 1/16 px steps
        hi = lo + np.round(rng.exponential(2.0, lo.size) * 16) / 16
        overlap = (lo[:, None] <= hi[None, :] + 0.5) & (lo[None, :] <= hi[:, None] + 0.5)
        graph = connected_components(csr_matrix(overlap), directed=False)[1]
        np.testing.assert_array_equal(_overlapping_intervals(lo - 0.25, hi + 0.25), graph)


def test_points_outside_the_top_view_grid_belong_to_no_cluster():
    # one rock's points make the grid; base points far beside it, or nearer than it, are not its
    # (clipped to the grid's border they were, and stretched its box along the image rows)
    rng = np.random.default_rng(1)
    lateral, disparity = rng.normal(0.1, 0.02, 300), rng.normal(12, 0.2, 300)
    labels = cluster_top_view(lateral, disparity, config=ClusterConfig())
    outside_lateral = np.array([-0.8, 0.9, 0.1, 0.1])
    outside_disparity = np.array([12.0, 12.0, 40.0, 12.0])
    found = labels.label_of(outside_lateral, outside_disparity, grow_cells=1)
    assert found[:3].tolist() == [0, 0, 0]
    assert found[3] == labels.label_of(lateral[:1], disparity[:1])[0] != 0  # inside: the rock's


def test_cluster_top_view_rejects_unequal_inputs():
    with pytest.raises(ValueError, match=r"lateral_m and disparity_px must be \(N,\) alike"):
        cluster_top_view(np.zeros(3), np.zeros(4), config=ClusterConfig())


def test_box_iou_and_suppress_boxes():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30]], float)
    assert box_iou(boxes[:1], boxes[:1])[0, 0] == pytest.approx(1.0)
    assert box_iou(boxes[:1], boxes[2:])[0, 0] == 0.0
    kept = suppress_boxes(boxes, np.array([5.0, 9.0, 1.0]), iou=0.5)
    assert sorted(kept.tolist()) == [1, 2]


def test_depth_gaps_split_two_rocks_in_line_bridged_by_a_rim():
    rng = np.random.default_rng(0)
    far = rng.normal(9.0, 0.3, 1500)  # a far rock's face, 2.2 m
    near = rng.normal(13.0, 0.4, 800)  # a near rock in front of it, 1.5 m
    rim = rng.uniform(9.5, 12.5, 60)  # the near rock's rim, blended with the far rock
    gaps = depth_gaps(np.concatenate([far, near, rim]), bin_px=0.5, valley_fraction=0.15)
    assert len(gaps) == 1
    lo, hi = gaps[0]
    assert 9.5 <= lo < hi <= 12.5


def test_depth_gaps_keep_one_deep_rock_whole():
    rng = np.random.default_rng(1)
    # a near rock 20 cm deep: its front face dense, its top thinning out behind it (0.5 m, d 30-40)
    face = np.concatenate([rng.uniform(38.0, 40.0, 3000), 40.0 - rng.exponential(3.0, 2000)])
    for valley in (0.15, ClusterConfig().split_valley_fraction):
        assert depth_gaps(face[face > 30.0], bin_px=0.5, valley_fraction=valley) == []
    assert depth_gaps(np.zeros(0), bin_px=0.5, valley_fraction=0.15) == []
    bridged = np.concatenate([rng.normal(9.0, 0.3, 1500), rng.normal(13.0, 0.4, 800)])
    assert depth_gaps(bridged, bin_px=0.5, valley_fraction=0.0) == []  # 0: never split


def test_image_silhouette_drops_stray_pixels_the_top_view_joined_to_a_rock():
    v, u = np.mgrid[250:265, 100:124]
    lit = (u + v) % 2 == 0  # the texture mask leaves every other pixel: the face is one piece still
    face_u, face_v = u[lit], v[lit]
    stray_u, stray_v = np.array([160, 190, 230]), np.array([240, 241, 243])  # the skyline behind
    neighbour_v, neighbour_u = (a.ravel() for a in np.mgrid[252:262, 140:150])  # a rock in the same cells
    us = np.concatenate([face_u, stray_u, neighbour_u])
    vs = np.concatenate([face_v, stray_v, neighbour_v])
    kept = image_silhouette(us, vs, min_share=0.1)
    assert kept[: face_u.size].all() and kept[-neighbour_u.size :].all()
    assert not kept[face_u.size : face_u.size + 3].any()
    assert image_silhouette(us, vs, min_share=0.0).all()
    assert image_silhouette(stray_u, stray_v, min_share=0.5).sum() == 1  # the largest piece stays
    assert image_silhouette(np.zeros(0, int), np.zeros(0, int), min_share=0.1).size == 0


def test_base_of_a_backlit_rock_is_its_face_going_on_to_the_ground_not_a_float():
    ground = _flat_ground(_roi())
    v, u = (a.ravel() for a in np.mgrid[240:250, 300:340])  # trusted pixels 10 cm up a rock 1 m away
    contact = int(np.ceil(ground.plane_row(320.0, 20.0)))  # where it meets the ground: row 290

    def base(below, rows=np.s_[250:contact]):
        d = _ground_disparity()
        d[rows, 300:340] = np.nan
        d[rows.start : rows.stop : 2, 300:340] = below  # sparse matches under the trusted pixels
        return base_visibility(u, v, np.full(u.size, 20.0), d, ground, bottom_row=400)

    assert base(20.0) == "unmatched"  # a backlit rock: its untrusted face goes on to the ground
    d = _ground_disparity()
    d[250:262, 300:340] = 20.0  # a face that ends over the ground behind it: a float
    assert base_visibility(u, v, np.full(u.size, 20.0), d, ground, bottom_row=400) == "seen"
    assert base(_ground_disparity()[250:contact:2, 300:340]) == "seen"  # the ground behind a float
    assert base(30.0, rows=np.s_[250:258]) == "occluded"  # a nearer rock in front of its foot
    # a lit-up sky over a rock: the rock behind it under it, however much of the blob's own
    # disparity the filter smeared down
    d = _ground_disparity()
    d[250:contact, 300:340] = 20.0
    d[270:275, 300:340] = 12.0
    assert base_visibility(u, v, np.full(u.size, 20.0), d, ground, bottom_row=400) == "seen"
    # far, the matcher's fronto-parallel steps hold the ground's disparity for rows: within
    # 2 px of the plane the same disparity below is no face
    far_v, far_u = (a.ravel() for a in np.mgrid[249:254, 300:340])
    d = _ground_disparity()
    d[255:261, 300:340] = 8.0  # the plane there: 6.2-8.2 px
    assert base_visibility(far_u, far_v, np.full(far_u.size, 8.0), d, ground, bottom_row=400) == "seen"


def test_merge_split_clusters_joins_a_rock_split_in_two_only():
    # the rim of a rock, split off its body at the same depth; another rock beside, and one behind
    boxes = np.array([[100, 100, 180, 160], [150, 140, 175, 158], [400, 100, 440, 160], [110, 110, 130, 130]], float)
    ranges = np.array([[20, 22], [20.5, 22.5], [20, 22], [10, 11]])
    groups = merge_split_clusters(boxes, ranges, config=ClusterConfig())
    assert groups[0] == groups[1] and len({groups[0], groups[2], groups[3]}) == 3


# --- classification -------------------------------------------------------------------------


def test_first_dense_bin_skips_sparse_outliers():
    values = np.concatenate([[0.2, 0.25], np.full(150, 1.0) + np.linspace(0, 0.02, 150)])
    assert first_dense_bin(values, bin_m=0.02, min_points=100) == pytest.approx(1.0, abs=0.021)
    assert first_dense_bin(np.array([1.0, 2.0]), bin_m=0.02, min_points=100) == pytest.approx(1.05)
    with pytest.raises(ValueError, match="values_m must not be empty"):
        first_dense_bin(np.zeros(0), bin_m=0.02, min_points=1)


def _cluster(heights, forward=1.0):
    n = heights.size
    rng = np.random.default_rng(0)
    rover = np.stack([forward + rng.uniform(0, 0.05, n), rng.uniform(-0.05, 0.05, n), heights], axis=1)
    return ClusterPoints(
        u_px=rng.integers(300, 340, n),
        v_px=rng.integers(200, 260, n),
        disparity_px=np.full(n, 20.0),
        points_camera_m=rover[:, [1, 2, 0]],
        points_rover_m=rover,
        height_m=heights,
        obstacle=heights >= 0.03,
    )


def test_measure_cluster_rock_walkable_and_floating():
    config = ClassifyConfig()
    rock = measure_cluster(
        _cluster(np.linspace(0.0, 0.08, 400)),
        box_rectified_px=(0, 0, 1, 1),
        camera_x_m=0.0,
        base_hidden=False,
        config=config,
    )
    assert rock.reason == "" and rock.height_m == pytest.approx(0.08, abs=0.005)
    assert rock.distance_m == pytest.approx(1.0, abs=0.03)
    pebble = measure_cluster(
        _cluster(np.linspace(0.0, 0.02, 400)),
        box_rectified_px=(0, 0, 1, 1),
        camera_x_m=0.0,
        base_hidden=False,
        config=config,
    )
    assert "walkable" in pebble.reason
    cloud = measure_cluster(
        _cluster(np.linspace(0.2, 0.3, 400)),
        box_rectified_px=(0, 0, 1, 1),
        camera_x_m=0.0,
        base_hidden=False,
        config=config,
    )
    assert "floats" in cloud.reason
    hidden = measure_cluster(
        _cluster(np.linspace(0.2, 0.3, 400)),
        box_rectified_px=(0, 0, 1, 1),
        camera_x_m=0.0,
        base_hidden=True,
        config=config,
    )
    assert hidden.reason == ""


def test_a_tall_rock_resting_on_the_ground_does_not_float():
    # the cluster's points start at the base line; a 30 cm face spreads them so thin that its
    # lowest 2 % span 6 mm: a percentile of all points called this deviating_path rock floating
    heights = np.linspace(0.015, 0.30, 6000)
    tall = measure_cluster(
        _cluster(heights), box_rectified_px=(0, 0, 1, 1), camera_x_m=0.0, base_hidden=False, config=ClassifyConfig()
    )
    assert np.percentile(heights, 2) > ClassifyConfig().max_float_m and tall.reason == ""
    lifted = measure_cluster(
        _cluster(heights + 0.03),
        box_rectified_px=(0, 0, 1, 1),
        camera_x_m=0.0,
        base_hidden=False,
        config=ClassifyConfig(),
    )
    assert "floats" in lifted.reason


def test_a_rock_cut_by_what_stereo_cannot_see_reaches_the_image_edge():
    roi = Roi(top=200, bottom=420, left=8, right=632, horizon_row=230)

    def box_of(u0, u1, d):
        u = np.arange(u0, u1)
        cluster = _cluster(np.linspace(0.0, 0.2, u.size))
        return box_to_view_edges(
            (u0, 150, u1, 300), dataclasses.replace(cluster, u_px=u, disparity_px=np.full(u.size, d)), roi, width=640
        )

    # left of column d a point at disparity d has no match: the rock goes on beyond it
    assert box_of(31, 120, 30.0)[0] == 0
    assert box_of(100, 180, 30.0) == (100, 150, 180, 300)  # a rock inside the view keeps its box
    assert box_of(560, 631, 30.0)[2] == 640  # cut by the unmatched side margin


def test_box_over_shaded_face_takes_the_unmatched_face_not_a_cast_shadow_or_the_sky():
    roi = _roi()
    ground = _flat_ground(roi)

    def grown(box, unmatched):
        d = _ground_disparity()
        d[box[1] : box[3], box[0] : box[2]] = 20.0  # the rock's lit half, matched
        d[unmatched] = np.nan
        return box_over_shaded_face(box, d, ground, roi, unmatched_share=0.8)

    box = (300, 250, 340, 300)
    assert grown(box, np.s_[250:300, 340:360]) == (300, 250, 360, 300)  # the shaded face beside it
    assert grown(box, np.s_[292:300, 340:380]) == box  # a shadow cast on the ground: a few rows
    assert grown(box, np.s_[250:300, 340:420]) == (300, 250, 390, 300)  # at most the box's own height (50)
    rim = (330, 250, 340, 300)  # a backlit rock's lit rim, 10 px wide, its shaded face 40 px beside it
    assert grown(rim, np.s_[250:300, 290:330]) == (290, 250, 340, 300)
    assert grown(rim, np.s_[250:300, 200:330]) == (280, 250, 340, 300)  # not farther than its height
    tall = (300, 100, 340, 260)  # a rock against the sky: unmatched above the horizon beside it
    assert grown(tall, np.s_[0:0, 0:0]) == tall


def test_box_over_shaded_face_beyond_a_crest_takes_a_face_against_the_sky_not_the_sky():
    # a rock 1.6 m ahead on a crest: the terrain ends just behind it, so the black sky comes down
    # under the plane's vanishing line, to its base, beside it; unmatched, like a shaded face
    roi = _roi()
    ground = _flat_ground(roi)
    d_rock = GEOMETRY.focal_baseline / 1.6
    contact = int(ground.plane_row(320.0, d_rock))
    box = (300, contact - 40, 330, contact)
    d = _ground_disparity()
    d[: contact - 3] = np.nan  # the sky, down to the terrain's edge behind the rock
    d[box[1] : box[3], box[0] : box[2]] = d_rock  # the rock's lit half
    gray = np.full((H, W), 120, np.uint8)  # the ground
    gray[: contact - 3] = 3  # the black sky: no light, the sensor's noise
    gray[box[1] : box[3], box[0] : box[2]] = 200

    def grown(image):
        return box_over_shaded_face(box, d, ground, roi, unmatched_share=0.8, rock_px=d_rock, image=image)

    assert box_over_shaded_face(box, d, ground, roi, unmatched_share=0.8)[2] == 370  # without the image: the sky
    assert grown((gray, 2.0)) == box  # the sky beside it is the sky above it
    faced = gray.copy()
    faced[box[1] : box[3], 330:345] = 40  # the face turned from the sun: lit by the ground, not black
    assert grown((faced, 2.0)) == (300, box[1], 345, contact)


def test_box_over_face_takes_a_faint_face_above_the_ground_not_the_ground_a_neighbour_or_a_rock_behind():
    roi = _roi()
    ground = _flat_ground(roi)
    d = 20.0  # a rock's face 1 m ahead, 120 px wide, 60 rows (12 cm) up from where it meets the ground
    contact = int(ground.plane_row(320.0, d))
    top = contact - 60
    face = _ground_disparity()
    face[top:contact, 280:400] = d  # matched, but too faint for the obstacle gates: no points
    u = np.arange(280, 300)  # the points: its lit left limb only
    limb = dataclasses.replace(_cluster(np.linspace(0.02, 0.12, u.size)), u_px=u, disparity_px=np.full(u.size, d))

    def grown(box, disparity=face, **kw):
        trusted = np.isfinite(disparity)
        return box_over_face(box, limb, disparity, trusted, ground, GEOMETRY, roi, base_height_m=0.015, **kw)

    assert grown((280, top, 300, contact)) == (280, top, 320, contact)  # by its own width at most
    assert grown((280, top, 340, contact)) == (280, top, 400, contact)  # to the face's edge, not over the ground
    owner = np.full((H, W), -1, np.int32)
    owner[top + 10, 370] = 1  # another cluster's point: a rock beside this one
    assert grown((280, top, 340, contact), owner=owner, label=0) == (280, top, 370, contact)
    behind = face.copy()
    behind[top:contact, 350:400] = d - 1.5  # 8 cm farther than the limb: another rock's face
    assert grown((280, top, 340, contact), disparity=behind) == (280, top, 350, contact)
    ground_only = _ground_disparity()  # no face beside the box: the ground stops it at once
    assert grown((280, top, 300, contact), disparity=ground_only) == (280, top, 300, contact)


def test_stereo_matcher_keeps_the_configured_checks_despite_the_wls_filter():
    config = StereoConfig(uniqueness_ratio=15, speckle_window_size=100, speckle_range=2, disp12_max_diff=1)
    matcher = StereoMatcher(config)
    assert matcher.left.getUniquenessRatio() == 15 and matcher.left.getSpeckleWindowSize() == 100
    assert matcher.left.getDisp12MaxDiff() == 1


def test_stereo_matcher_sets_the_wls_discontinuity_radius():
    # the filter's confidence is zero this far round a depth edge: by default OpenCV's own choice
    # for the block, otherwise the configured radius
    assert StereoMatcher(StereoConfig()).wls.getDepthDiscontinuityRadius() == 3
    assert StereoMatcher(StereoConfig(block_size=7)).wls.getDepthDiscontinuityRadius() == 4
    assert StereoMatcher(StereoConfig(wls_discontinuity_radius_px=1)).wls.getDepthDiscontinuityRadius() == 1


@pytest.mark.parametrize("block", [3, 5, 7, 9, 11])
def test_discontinuity_radius_is_the_wls_filters_own(block):
    # the rows restored on a rock's top are those the filter zeroes: its own radius, not a guess
    config = StereoConfig(block_size=block)
    assert discontinuity_radius_px(config) == StereoMatcher(config).wls.getDepthDiscontinuityRadius()
    assert discontinuity_radius_px(dataclasses.replace(config, downscale=2)) == 2 * discontinuity_radius_px(config)
    assert discontinuity_radius_px(dataclasses.replace(config, wls_discontinuity_radius_px=1)) == 1


def test_restore_rock_tops_continues_the_face_upward_only():
    disparity = np.full((12, 6), 5.0, np.float32)  # the ground behind: 5 px
    disparity[4:12, 1:4] = 12.0  # a rock's face, rows 4-11, columns 1-3
    disparity[4:7, 3] = 5.0  # column 3: the face's top is row 7, the ground over it
    disparity[8:12, 3] = 12.6  # and it leans (0.6 px a row is a face still)
    seed = np.zeros(disparity.shape, bool)
    seed[8:12, 1:4] = True  # trusted below row 8; rows 4-7 untrusted
    restorable = ~seed
    restorable[6, 2] = False  # a pixel the matcher did not match
    restored = restore_rock_tops(disparity, seed, restorable, rows=3)
    assert np.array_equal(np.flatnonzero(restored[:, 1]), [5, 6, 7])  # at most 3 rows above the seed
    assert np.array_equal(np.flatnonzero(restored[:, 2]), [7])  # a gap stops the column
    assert np.array_equal(np.flatnonzero(restored[:, 3]), [7])  # 12.6 -> 12 is taken, 12 -> 5 is not
    assert not restored[:, [0, 4, 5]].any() and not (restored & seed).any()  # never sideways, never the seed
    disparity[7, 1] = 10.5  # a 1.5 px step: the ground seen over the top
    assert not restore_rock_tops(disparity, seed, restorable, rows=3)[:, 1].any()
    with pytest.raises(ValueError, match="must be alike"):
        restore_rock_tops(disparity, seed[:-1], restorable, rows=3)


def test_faces_meeting_joins_a_rock_whose_box_grew_into_its_other_part_only():
    # the named turn_on_spot's backlit rock: its left part's box, and its lit limb's box grown left
    # over the face into it; beside them a rock at the same depth whose box only touches, and one
    # farther off whose box the growth overlaps
    own = np.array([[311, 185, 396, 274], [393, 238, 413, 276], [396, 185, 450, 274], [200, 185, 300, 274]], float)
    grown = own.copy()
    grown[1, 0] = 373
    grown[3, 2] = 330  # grown into the left part's box, but 1.5 px of disparity farther
    ranges = np.array([[16.2, 17.5], [15.6, 17.5], [16.2, 17.5], [13.0, 14.0]])
    groups = faces_meeting(grown, own, ranges)
    assert groups[0] == groups[1] and len({groups[0], groups[2], groups[3]}) == 3
    assert len(set(faces_meeting(own, own, ranges))) == 4  # no growth, nothing joined
