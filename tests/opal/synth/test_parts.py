"""Unit tests of the generator's parts: terrain, rocks, textures, motion, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from opal.synth.config import SynthConfig
from opal.synth.faults import FAULTS, add_dust, add_sky_glitch, parse_faults
from opal.synth.motion import (
    DT_S,
    Segment,
    draw_gyro_bias,
    make_imu,
    make_odometry,
    make_trajectory,
    on_log_clock,
    plan_length_frames,
)
from opal.synth.render import CameraModel, area_mean
from opal.synth.rocks import RockSpec, make_rock_shape, place_rock
from opal.synth.scenarios import PEBBLE_MAX_HEIGHT_M, SCENARIOS, build_scenario
from opal.synth.terrain import Crater, TerrainSpec, make_terrain
from opal.synth.texture import MipTexture, make_fractal_noise

SMALL_TERRAIN = TerrainSpec(x_range_m=(-1.0, 3.0), y_range_m=(-1.5, 1.5), spacing_m=0.02)


def test_make_fractal_noise_zero_mean_unit_std_periodic():
    noise = make_fractal_noise(128, beta=2.0, rng=np.random.default_rng(0))
    assert noise.shape == (128, 128) and noise.dtype == np.float32
    assert abs(float(noise.mean())) < 1e-5 and float(noise.std()) == pytest.approx(1.0, abs=1e-4)
    # periodic: the wrap-around step is no bigger than a typical neighbour step
    assert np.abs(noise[:, 0] - noise[:, -1]).mean() < 2 * np.abs(np.diff(noise, axis=1)).mean()


def test_make_fractal_noise_too_small_raises():
    with pytest.raises(ValueError, match="size_px must be >= 8"):
        make_fractal_noise(4, beta=2.0, rng=np.random.default_rng(0))


def test_mip_texture_sample_fine_footprint_matches_texels():
    image = make_fractal_noise(64, beta=1.0, rng=np.random.default_rng(1))
    texture = MipTexture.from_image(image, texel_m=0.01)
    u = np.array([0.10, 0.33, 0.64 + 0.10])  # the last wraps around to 0.10
    v = np.array([0.20, 0.05, 0.20])
    values = texture.sample(u, v, np.full(3, 1e-4))
    assert values[0] == pytest.approx(image[20, 10], abs=1e-5)
    assert values[1] == pytest.approx(image[5, 33], abs=1e-5)
    assert values[2] == pytest.approx(values[0], abs=1e-4)


def test_mip_texture_large_footprint_averages_out():
    texture = MipTexture.from_image(make_fractal_noise(256, beta=0.5, rng=np.random.default_rng(2)), 0.002)
    rng = np.random.default_rng(3)
    u, v = rng.uniform(0, 1, 5000), rng.uniform(0, 1, 5000)
    near = texture.sample(u, v, np.full(5000, 0.001))
    far = texture.sample(u, v, np.full(5000, 0.05))
    assert far.std() < 0.3 * near.std()  # filtered, not aliased


def test_make_terrain_starts_at_zero_and_mesh_matches_heights():
    terrain = make_terrain(SMALL_TERRAIN, np.random.default_rng(0))
    assert float(terrain.height_at(np.array(0.0), np.array(0.0))) == pytest.approx(0.0, abs=1e-9)
    vertices, triangles = terrain.mesh()
    assert vertices.shape[1] == 3 and triangles.max() < vertices.shape[0]
    sample = vertices[::997]
    np.testing.assert_allclose(terrain.height_at(sample[:, 0], sample[:, 1]), sample[:, 2], atol=1e-6)


def test_make_terrain_crater_rim_rises_above_surroundings():
    crater = Crater(center_m=(1.5, 0.0), radius_m=0.8, rim_height_m=0.1, rim_width_m=0.15, depth_m=0.1)
    flat = TerrainSpec(roughness_m=0.0, craters=(crater,), x_range_m=(-1.0, 3.0), y_range_m=(-1.5, 1.5))
    terrain = make_terrain(flat, np.random.default_rng(0))
    rim, centre, outside = terrain.height_at(np.array([0.7, 1.5, 0.0]), np.array([0.0, 0.0, 1.4]))
    assert rim > outside + 0.08 and centre < outside - 0.05


def test_make_rock_shape_above_ground_extent_is_exact_and_not_a_sphere():
    points, triangles = make_rock_shape((0.28, 0.35, 0.31), np.random.default_rng(4))
    above = points[points[:, 2] >= 0]
    np.testing.assert_allclose(above.max(axis=0) - above.min(axis=0), [0.35, 0.28, 0.31], atol=1e-9)
    assert points[:, 2].min() == pytest.approx(-0.3 * 0.31, rel=1e-6)  # buried part
    radius = np.linalg.norm(points / np.array([0.175, 0.14, 0.31]), axis=1)
    assert radius.std() > 0.05  # lumpy and faceted, not an ellipsoid
    assert triangles.shape[1] == 3


def test_make_rock_shape_rejects_non_positive_size():
    with pytest.raises(ValueError, match="size_m must be positive"):
        make_rock_shape((0.1, 0.0, 0.1), np.random.default_rng(0))


def test_place_rock_sits_on_terrain_with_its_height():
    terrain = make_terrain(SMALL_TERRAIN, np.random.default_rng(0))
    rock = place_rock(
        7, RockSpec(center_xy_m=(1.2, 0.1), size_m=(0.2, 0.25, 0.15), yaw_rad=0.4), terrain, np.random.default_rng(1)
    )
    ground = float(terrain.height_at(np.array(1.2), np.array(0.1)))
    assert rock.id == 7
    assert rock.vertices_m[:, 2].max() - ground == pytest.approx(rock.size_m[2])
    assert rock.size_m[2] == pytest.approx(0.15, abs=0.01)
    assert rock.center_m[2] == pytest.approx(ground + rock.size_m[2] / 2)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_build_scenario_every_scenario_has_a_plan_and_rocks(name):
    scenario = build_scenario(name, np.random.default_rng(0))
    assert scenario.name == name and scenario.plan
    heights = [r.size_m[2] for r in scenario.rocks]
    if name == "walkable_only":
        assert max(heights) <= PEBBLE_MAX_HEIGHT_M  # nothing may be reported
    else:
        assert max(heights) > 0.03


def test_build_scenario_unknown_name_lists_known():
    with pytest.raises(ValueError, match="unknown scenario 'moon' .*two_rocks_in_line"):
        build_scenario("moon", np.random.default_rng(0))


def _walk(plan, frames=None, config=SynthConfig(), seed=0):
    terrain = make_terrain(TerrainSpec(roughness_m=0.0), np.random.default_rng(0))
    n = frames or plan_length_frames(plan, config, video_rate=False)
    return make_trajectory(plan, n, terrain, config, np.random.default_rng(seed)), config


def test_make_trajectory_walks_step_between_frames():
    trajectory, config = _walk([Segment(kind="walk", amount=1.0)])
    assert trajectory.frame_t_s.size == 21
    xs = [trajectory.pose_at(t)[0, 3] for t in trajectory.frame_t_s]
    np.testing.assert_allclose(np.diff(xs), config.step_m, atol=0.004)  # heading drift bends a little


def test_make_trajectory_gait_bobs_pitch_and_roll_within_amplitude():
    trajectory, config = _walk([Segment(kind="walk", amount=1.0)])
    moving = trajectory.v_m_s > 0
    assert np.abs(trajectory.roll_rad[moving]).max() == pytest.approx(config.bob_roll_rad, rel=0.25)
    assert np.abs(trajectory.pitch_rad[moving]).max() == pytest.approx(config.bob_pitch_rad, rel=0.25)


def test_make_trajectory_extends_last_segment_for_more_frames():
    trajectory, config = _walk([Segment(kind="turn", amount=math.pi / 2)], frames=12)
    yaw_last = np.interp(trajectory.frame_t_s[-1], trajectory.t_s, trajectory.yaw_rad)
    assert yaw_last == pytest.approx(11 * config.turn_step_rad, rel=0.02)


def test_make_odometry_counts_slip_and_turns():
    trajectory, config = _walk([Segment(kind="walk", amount=1.4), Segment(kind="turn", amount=math.pi / 2)])
    log = make_odometry(trajectory, config, np.random.default_rng(0))
    assert np.all(np.diff(log.t_s) > 0)
    walk_end = np.searchsorted(log.t_s, config.stand_s + 1.4 / config.speed_m_s)
    revs = (log.left_rev[walk_end] + log.right_rev[walk_end]) / 2
    assert revs * config.stride_m == pytest.approx(1.4 / (1 - config.slip_mean), rel=0.03)
    assert log.right_rev[-1] - log.right_rev[walk_end] > 0 > log.left_rev[-1] - log.left_rev[walk_end]


def test_make_odometry_sides_slip_together_and_differ_by_their_own_part():
    # no heading drift: the true path is straight, so any difference between the sides is slip
    config = SynthConfig(heading_drift_rad_per_m=0.0, slip_std=0.05, slip_side_std=0.0, stand_s=0.0)
    trajectory, _ = _walk([Segment(kind="walk", amount=1.0)], config=config)
    same = make_odometry(trajectory, config, np.random.default_rng(0))
    np.testing.assert_allclose(same.left_rev, same.right_rev, atol=1e-12)
    apart = SynthConfig(heading_drift_rad_per_m=0.0, slip_std=0.05, slip_side_std=0.01, stand_s=0.0)
    log = make_odometry(trajectory, apart, np.random.default_rng(0))
    assert 0 < abs(log.right_rev[-1] - log.left_rev[-1]) * config.stride_m < 0.01  # a few mm over a metre
    clipped = make_odometry(trajectory, SynthConfig(slip_mean=0.3, slip_max=0.1, stand_s=0.0), np.random.default_rng(0))
    assert clipped.left_rev[-1] * config.stride_m <= 1.0 / (1 - 0.1) + 1e-9  # no step slipped more than 10%


def test_draw_gyro_bias_uniform_stays_within_its_bound_and_logs_take_the_clock_offset():
    config = SynthConfig(gyro_bias_rad_s=0.0087, gyro_bias_uniform=True, log_clock_offset_s=100.0)
    biases = np.array([draw_gyro_bias(config, np.random.default_rng(seed)) for seed in range(200)])
    assert np.abs(biases).max() <= 0.0087 and np.abs(biases).max() > 0.008  # every magnitude up to it
    trajectory, _ = _walk([Segment(kind="walk", amount=0.2)])
    log = make_odometry(trajectory, config, np.random.default_rng(0))
    np.testing.assert_allclose(on_log_clock(log, config).t_s, log.t_s - 100.0)
    assert on_log_clock(log, SynthConfig()) is log


def test_make_imu_gyro_integrates_to_the_turn_and_accel_sees_gravity():
    config = SynthConfig(gyro_bias_rad_s=0.0, gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0)
    trajectory, _ = _walk([Segment(kind="turn", amount=math.pi / 2)], config=config)
    imu = make_imu(trajectory, config, np.random.default_rng(0))
    dt = np.diff(imu.t_s, prepend=imu.t_s[0])
    assert float(np.sum(imu.gyro_rad_s[:, 2] * dt)) == pytest.approx(math.pi / 2, rel=0.03)
    standing = imu.t_s < config.stand_s - 0.1
    np.testing.assert_allclose(np.linalg.norm(imu.accel_m_s2[standing], axis=1), config.gravity_m_s2, rtol=1e-3)


def test_trajectory_dense_step():
    trajectory, _ = _walk([Segment(kind="stand", amount=1.0)])
    assert np.allclose(np.diff(trajectory.t_s), DT_S)


def test_parse_faults_named_frames_and_random_frames():
    plan = parse_faults(["sky_glitch@4", "drop", "dust@2"], 10, np.random.default_rng(0))
    onsets = dict(plan.onsets)
    assert onsets["sky_glitch"] == 4 and 3 <= onsets["drop"] < 10
    times = np.arange(10.0)
    assert plan.active(4, 4.0, times) == ("sky_glitch", "dust")
    assert "dust" in plan.active(9, 9.0, times) and "dust" not in plan.active(1, 1.0, times)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("cloud", "unknown fault 'cloud'"),
        ("drop@20", "outside the clip's 10 frames"),
        ("drop@x", "must be an integer"),
    ],
)
def test_parse_faults_bad_spec(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_faults([spec], 10, np.random.default_rng(0))


def test_add_sky_glitch_lights_the_sky_only_with_a_disparity():
    rng = np.random.default_rng(0)
    h, w = 240, 320
    left = np.full((h, w), 5, np.uint8)
    left[120:] = 120
    sky = np.zeros((h, w), bool)
    sky[:120] = True
    out_left, out_right = add_sky_glitch(left, left.copy(), sky, rng)
    changed = np.argwhere(out_left != left)
    assert changed.size and changed[:, 0].max() < 140  # in the sky (the blob's soft edge aside)
    column_left = np.argmax(out_left.astype(int).sum(axis=0))
    column_right = np.argmax(out_right.astype(int).sum(axis=0))
    assert 25 <= column_left - column_right <= 45  # a near, fake disparity


def test_add_dust_darkens_a_spot_only():
    image = np.full((100, 100), 200, np.uint8)
    dusty = add_dust(image, (50, 50), 10)
    assert dusty[50, 50] < 120 and dusty[5, 5] == 200


def test_fault_names_are_the_documented_ones():
    assert FAULTS == ("sky_glitch", "drop", "corrupt", "exposure_jump", "lens_flare", "dust", "odometry_gap")


@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.03, 0.0, 0.0, 0.0, 0.0])])
def test_supersampled_camera_pixels_are_centred_on_the_coarse_pixel(dist):
    # a coarse pixel's block of fine rays averages to the coarse pixel's own ray
    K = np.array([[50.0, 0.0, 19.5], [0.0, 50.0, 14.5], [0.0, 0.0, 1.0]])
    coarse = CameraModel.build(K, dist, (40, 30))
    fine = coarse.supersampled(2)
    assert fine.size == (80, 60) and fine.focal_px == 100.0
    rays = fine.rays_camera.reshape(60, 80, 3).astype(np.float64)
    mean = rays.reshape(30, 2, 40, 2, 3).mean(axis=(1, 3))
    mean /= np.linalg.norm(mean, axis=2, keepdims=True)
    assert np.allclose(mean, coarse.rays_camera.reshape(30, 40, 3), atol=2e-4)


def test_area_mean_averages_blocks():
    image = np.arange(16, dtype=np.float32).reshape(4, 4)
    assert np.array_equal(area_mean(image, 2), np.array([[2.5, 4.5], [10.5, 12.5]], np.float32))
    assert area_mean(image, 1) is image
