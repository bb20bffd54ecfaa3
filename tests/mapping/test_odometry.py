"""Leg + IMU odometry against the synth generator's exact trajectory (its stated noise and slip)."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from mapping.config import OdometryConfig
from mapping.odometry import Odometry, OdometryState
from opal.synth.config import SynthConfig
from opal.synth.motion import Segment, make_imu, make_odometry, make_trajectory, plan_length_frames
from opal.synth.terrain import TerrainSpec, make_terrain
from vocab.chi2 import chi2_quantile
from vocab.logs import OdometryLog


def _walk(plan, seed, **synth):
    config = dataclasses.replace(SynthConfig(), **synth)
    terrain = make_terrain(TerrainSpec(), np.random.default_rng(seed))
    n = plan_length_frames(plan, config, video_rate=False)
    trajectory = make_trajectory(plan, n, terrain, config, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    return trajectory, make_odometry(trajectory, config, rng), make_imu(trajectory, config, rng)


def _yaw(T):
    return math.atan2(T[1, 0], T[0, 0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_metre_walk_with_a_30_degree_turn_within_5_percent_and_3_degrees(seed):
    plan = [
        Segment(kind="walk", amount=1.5),
        Segment(kind="turn", amount=math.radians(30)),
        Segment(kind="walk", amount=1.5),
    ]
    trajectory, legs, imu = _walk(plan, seed)
    t0, t1 = float(trajectory.frame_t_s[0]), float(trajectory.frame_t_s[-1])
    odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=t0)
    T_world_true = np.linalg.inv(trajectory.pose_at(t0))
    true_end = T_world_true @ trajectory.pose_at(t1)
    start = odometry.pose_at(t0 + 5.0)
    end = odometry.pose_at(t1)
    walked = 3.0
    error = np.linalg.norm(end.pose.T_world_rover[:2, 3] - true_end[:2, 3])
    heading = abs(math.degrees(_yaw(end.pose.T_world_rover) - _yaw(true_end)))
    assert error <= 0.05 * walked, error
    assert heading <= 3.0, heading
    assert not end.stale and end.distance_m == pytest.approx(walked, rel=0.1)
    # the covariance grows with the walk and covers the error it made
    assert np.trace(end.pose.position_covariance_m2) > np.trace(start.pose.position_covariance_m2)
    assert error <= 3 * np.sqrt(np.trace(end.pose.position_covariance_m2))


def test_a_gap_in_the_leg_log_predicts_the_pose_and_says_so():
    trajectory, legs, imu = _walk([Segment(kind="walk", amount=1.0)], 0)
    keep = (legs.t_s < 8.0) | (legs.t_s > 11.0)
    gapped = OdometryLog(t_s=legs.t_s[keep], left_rev=legs.left_rev[keep], right_rev=legs.right_rev[keep])
    odometry = Odometry.from_logs(gapped, imu, OdometryConfig(), t_world_s=2.0)
    before, inside, after = odometry.pose_at(7.9), odometry.pose_at(10.0), odometry.pose_at(12.0)
    assert inside.stale and not after.stale and not before.stale
    assert np.trace(inside.pose.position_covariance_m2) > np.trace(before.pose.position_covariance_m2)


def test_turning_on_the_spot_is_not_taken_for_standing_still():
    plan = [Segment(kind="turn", amount=2 * math.pi), Segment(kind="walk", amount=0.3)]
    trajectory, legs, imu = _walk(plan, 0)
    t0, t1 = float(trajectory.frame_t_s[0]), float(trajectory.frame_t_s[-1])
    odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=t0)
    true_end = np.linalg.inv(trajectory.pose_at(t0)) @ trajectory.pose_at(t1)
    error = math.degrees(_yaw(odometry.pose_at(t1).pose.T_world_rover) - _yaw(true_end))
    assert abs((error + 180) % 360 - 180) <= 3.0


def test_too_short_logs_raise():
    legs = OdometryLog(t_s=np.array([0.0]), left_rev=np.zeros(1), right_rev=np.zeros(1))
    _, _, imu = _walk([Segment(kind="walk", amount=0.2)], 0)
    with pytest.raises(ValueError, match="two rows"):
        Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=0.0)


def test_rows_streamed_in_pieces_give_the_poses_of_the_whole_logs_and_survive_a_checkpoint():
    plan = [
        Segment(kind="walk", amount=0.8),
        Segment(kind="turn", amount=math.radians(20)),
        Segment(kind="walk", amount=0.4),
    ]
    trajectory, legs, imu = _walk(plan, 3)
    frames = trajectory.frame_t_s
    whole = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=float(frames[0]))
    expected = [whole.pose_at(float(t)) for t in frames]

    streamed = Odometry(OdometryConfig())
    got, previous = [], -np.inf
    for k, t in enumerate(frames):
        if k == len(frames) // 2:  # a checkpoint as JSON and a restart in the middle of the walk
            streamed = Odometry(
                OdometryConfig(), OdometryState.from_dict(json.loads(json.dumps(streamed.state.to_dict())))
            )
        # the rows a request carries: those since the last one, some newer than the frame
        horizon = float(t) + 0.07
        legs_rows = (legs.t_s > previous) & (legs.t_s <= horizon)
        imu_rows = (imu.t_s > previous) & (imu.t_s <= horizon)
        streamed.add_legs(legs.t_s[legs_rows], legs.left_rev[legs_rows], legs.right_rev[legs_rows])
        streamed.add_imu(imu.t_s[imu_rows], imu.gyro_rad_s[imu_rows], imu.accel_m_s2[imu_rows])
        previous = horizon
        got.append(streamed.pose_at(float(t)))
    for a, b in zip(expected, got):
        np.testing.assert_allclose(b.pose.T_world_rover, a.pose.T_world_rover, atol=1e-9)
        np.testing.assert_allclose(b.pose.position_covariance_m2, a.pose.position_covariance_m2, atol=1e-12)
        assert b.stale == a.stale and b.distance_m == pytest.approx(a.distance_m)


def test_bad_rows_and_a_pose_back_in_time_are_clear_errors():
    odometry = Odometry(OdometryConfig())
    odometry.add_legs([0.0, 0.05], [0.0, 0.0], [0.0, 0.0])
    odometry.add_imu([0.0, 0.02], [[0, 0, 0]] * 2, [[0, 0, 9.8]] * 2)
    with pytest.raises(ValueError, match="times must increase"):
        odometry.add_legs([0.04], [0.0], [0.0])
    with pytest.raises(ValueError, match="finite"):
        odometry.add_imu([0.1], [[np.nan, 0, 0]], [[0, 0, 9.8]])
    with pytest.raises(ValueError, match="imu rows"):
        odometry.add_imu([0.1, 0.2], [[0, 0, 0]], [[0, 0, 9.8]])
    assert not odometry.pose_at(0.1).stale
    with pytest.raises(ValueError, match="integrated"):
        odometry.pose_at(0.01)
    with pytest.raises(ValueError, match="fields"):
        OdometryState.from_dict({"R": [[1, 0, 0]]})
    state = odometry.state.to_dict()
    with pytest.raises(ValueError, match=r"odometry state P: must be \(11, 11\) finite numbers"):
        OdometryState.from_dict({**state, "P": [[0.0] * 3] * 3})
    with pytest.raises(ValueError, match="odometry state distance: must be a finite number"):
        OdometryState.from_dict({**state, "distance": "far"})
    with pytest.raises(ValueError, match="log_offset_s must be a finite number"):
        Odometry(OdometryConfig(), log_offset_s=math.nan)


# no standstill at all, and a MEMS gyro's bias after its start-up calibration at its worst
NO_STANDSTILL = {"stand_s": 0.0, "gyro_bias_rad_s": math.radians(0.5), "gyro_bias_uniform": True}


def _heading_errors(trajectory, odometry, times):
    T_world_true = np.linalg.inv(trajectory.pose_at(float(times[0])))
    out = []
    for t in times:
        estimate = odometry.pose_at(float(t))
        error = _yaw(estimate.pose.T_world_rover) - _yaw(T_world_true @ trajectory.pose_at(float(t)))
        out.append(((error + math.pi) % (2 * math.pi) - math.pi, estimate.heading_sigma_rad))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pose_at_walk_from_the_first_frame_with_a_biased_gyro_keeps_the_heading(seed):
    # the legs' differential sees the turn without the bias: fused, the heading holds and its
    # reported sigma covers the error (the old gyro-only heading drifted up to 0.5 deg/s x 70 s here)
    plan = [
        Segment(kind="walk", amount=1.5, curvature_per_m=0.4),
        Segment(kind="turn", amount=math.radians(-40)),
        Segment(kind="walk", amount=1.5, curvature_per_m=-0.3),
    ]
    trajectory, legs, imu = _walk(plan, seed, **NO_STANDSTILL)
    times = trajectory.frame_t_s
    odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=float(times[0]))
    errors = _heading_errors(trajectory, odometry, times)
    assert abs(math.degrees(errors[-1, 0])) <= 5.0, math.degrees(errors[-1, 0])  # the worst case
    # one walk's errors are one draw (the share inside 2 sigma over many: benchmarks/odometry_walks.py)
    assert abs(errors[-1, 0]) <= 3 * errors[-1, 1]


def test_pose_at_zero_rate_updates_learn_the_bias_while_standing():
    trajectory, legs, imu = _walk([Segment(kind="stand", amount=20.0)], 0, **NO_STANDSTILL)
    odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=0.0)
    end = odometry.pose_at(float(trajectory.frame_t_s[-1]))
    assert abs(_yaw(end.pose.T_world_rover)) < math.radians(0.1)
    assert end.heading_sigma_rad < math.radians(0.3)  # gyro noise and the first seconds before the bias is known
    assert odometry.state.P[8, 8] < (0.1 * OdometryConfig().gyro_bias_sigma_rad_s) ** 2  # the bias' z learnt


def test_pose_at_one_side_slipping_alone_is_gated_and_barely_counts():
    plan = [Segment(kind="walk", amount=1.0)]
    trajectory, legs, imu = _walk(plan, 0, **NO_STANDSTILL)
    slipped = legs.left_rev + np.clip((legs.t_s - 8.0) * 0.5, 0.0, 0.15)  # the left legs spin 0.15 rev in 0.3 s
    odometry = Odometry.from_logs(
        OdometryLog(t_s=legs.t_s, left_rev=slipped, right_rev=legs.right_rev), imu, OdometryConfig(), t_world_s=0.0
    )
    errors = _heading_errors(trajectory, odometry, trajectory.frame_t_s)
    assert odometry.state.gated_count >= 3
    assert np.max(np.abs(errors[:, 0])) < math.radians(2.0)  # the spin would have turned it 7 degrees


def test_odometry_log_offset_puts_the_logs_on_the_camera_clock():
    plan = [Segment(kind="walk", amount=0.5)]
    trajectory, legs, imu = _walk(plan, 0, **NO_STANDSTILL)
    late = 100.0  # the logs' clock runs 100 s behind the camera's
    shifted = (
        OdometryLog(t_s=legs.t_s - late, left_rev=legs.left_rev, right_rev=legs.right_rev),
        type(imu)(t_s=imu.t_s - late, gyro_rad_s=imu.gyro_rad_s, accel_m_s2=imu.accel_m_s2),
    )
    a = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=0.0)
    b = Odometry.from_logs(*shifted, OdometryConfig(), t_world_s=0.0, log_offset_s=late)
    for t in trajectory.frame_t_s[1:]:
        np.testing.assert_allclose(
            b.pose_at(float(t)).pose.T_world_rover, a.pose_at(float(t)).pose.T_world_rover, atol=1e-9
        )


def test_pose_at_before_the_logs_is_held_and_stale():
    trajectory, legs, imu = _walk([Segment(kind="walk", amount=0.3)], 0, **NO_STANDSTILL)
    odometry = Odometry(OdometryConfig(), log_offset_s=5.0)  # the logs begin 5 s into the clip
    odometry.add_legs(legs.t_s, legs.left_rev, legs.right_rev)
    odometry.add_imu(imu.t_s, imu.gyro_rad_s, imu.accel_m_s2)
    before, after = odometry.pose_at(2.0), odometry.pose_at(9.0)
    assert before.stale and "no odometry" in before.note
    np.testing.assert_array_equal(before.pose.T_world_rover, np.eye(4))
    assert not after.stale and 0.1 < after.distance_m < 0.3


@pytest.mark.parametrize(
    ("dof", "probability", "expected"),
    [(1, 0.99, 6.6349), (2, 0.99, 9.2103), (3, 0.99, 11.3449), (3, 0.999, 16.2662), (1, 0.5, 0.4549)],
)
def test_chi2_quantile_known_values(dof, probability, expected):
    assert chi2_quantile(probability, dof) == pytest.approx(expected, abs=1e-3)


def test_chi2_quantile_bad_arguments_raise():
    with pytest.raises(ValueError, match="dof must be 1, 2 or 3"):
        chi2_quantile(0.99, 4)
    with pytest.raises(ValueError, match=r"probability must be in \(0, 1\)"):
        chi2_quantile(1.0, 2)


def _turns_seen(trajectory, odometry, times, *, sigma_rad, seed):
    """Poses a frame, the turn since the previous frame observed as a camera would: the truth's, noisy."""
    rng = np.random.default_rng(seed)
    T_world_true = np.linalg.inv(trajectory.pose_at(float(times[0])))
    out, previous = [], None
    for t in times:
        odometry.pose_at(float(t))
        T_true = T_world_true @ trajectory.pose_at(float(t))
        if previous is not None:
            relative = np.linalg.inv(previous[1]) @ T_true
            rotation = cv2.Rodrigues(relative[:3, :3])[0].ravel() + rng.normal(0.0, sigma_rad, 3)
            assert odometry.observe_turn(previous[0], rotation, np.eye(3) * sigma_rad**2)
        estimate = odometry.pose_at(float(t))
        error = _yaw(estimate.pose.T_world_rover) - _yaw(T_true)
        out.append(((error + math.pi) % (2 * math.pi) - math.pi, estimate.heading_sigma_rad))
        previous = (float(t), T_true)
    return np.array(out)


def test_observe_turn_the_camera_s_turn_holds_the_heading_where_the_legs_wander():
    # the legs' sides slipping apart (3%) wander the legs' heading; turns seen to 0.05 deg a frame
    # (opal.visual_turn's floor) do not, and the reported sigma says so
    plan = [
        Segment(kind="walk", amount=1.0, curvature_per_m=0.8),
        Segment(kind="turn", amount=math.radians(80)),
        Segment(kind="walk", amount=1.0, curvature_per_m=-0.5),
        Segment(kind="turn", amount=math.radians(-70)),
        Segment(kind="walk", amount=1.0),
    ]
    alone_end, seen_worst, inside = [], [], []
    for seed in (3, 4, 5):
        trajectory, legs, imu = _walk(plan, seed, **NO_STANDSTILL, slip_side_std=0.03)
        times = trajectory.frame_t_s
        start = float(times[0])
        alone = _heading_errors(trajectory, Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=start), times)
        odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=start)
        seen = _turns_seen(trajectory, odometry, times, sigma_rad=math.radians(0.05), seed=seed)
        alone_end.append(abs(math.degrees(alone[-1, 0])))
        seen_worst.append(float(np.max(np.abs(np.degrees(seen[:, 0])))))
        inside.extend(np.abs(seen[1:, 0]) <= 2 * seen[1:, 1])
        assert seen[-1, 1] < alone[-1, 1] / 3
    assert max(alone_end) > 2.0  # the legs' wander, which no fusion of legs and gyro takes out
    assert max(seen_worst) < 1.0, seen_worst
    assert np.mean(inside) >= 0.85  # pooled over the three walks: 0.89 when written


def test_observe_turn_only_from_the_frame_before():
    # a turn seen from a frame the odometry did not pose last (a frame skipped, a restored request) is refused
    trajectory, legs, imu = _walk([Segment(kind="walk", amount=0.5)], 0, **NO_STANDSTILL)
    times = trajectory.frame_t_s
    odometry = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=float(times[0]))
    assert not odometry.observe_turn(float(times[0]), np.zeros(3), np.eye(3) * 1e-6)  # nothing cloned yet
    odometry.pose_at(float(times[1]))
    odometry.pose_at(float(times[2]))
    assert not odometry.observe_turn(float(times[0]), np.zeros(3), np.eye(3) * 1e-6)
    assert not odometry.observe_turn(float(times[1]), np.full(3, np.nan), np.eye(3) * 1e-6)
    assert odometry.observe_turn(float(times[1]), np.zeros(3), np.eye(3) * 1e-6)
    assert not odometry.observe_turn(float(times[1]), np.zeros(3), np.eye(3) * 1e-6)  # used once
    state = OdometryState.from_dict(json.loads(json.dumps(odometry.state.to_dict())))
    assert state.clone_R is None and state.frame_t == pytest.approx(float(times[2]))
