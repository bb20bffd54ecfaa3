"""Leg + IMU odometry against the synth generator's exact trajectory (its stated noise and slip)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mapping.config import OdometryConfig
from mapping.odometry import Odometry, OdometryState
from opal.clip import OdometryLog
from opal.synth.config import SynthConfig
from opal.synth.motion import Segment, make_imu, make_odometry, make_trajectory, plan_length_frames
from opal.synth.terrain import TerrainSpec, make_terrain


def _walk(plan, seed):
    config = SynthConfig()
    terrain = make_terrain(TerrainSpec(), np.random.default_rng(seed))
    n = plan_length_frames(plan, config, video_rate=False)
    trajectory = make_trajectory(plan, n, terrain, config, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    return trajectory, make_odometry(trajectory, config, rng), make_imu(trajectory, config, rng)


def _yaw(T):
    return math.atan2(T[1, 0], T[0, 0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_metre_walk_with_a_30_degree_turn_within_5_percent_and_3_degrees(seed):
    plan = [Segment(kind="walk", amount=1.5), Segment(kind="turn", amount=math.radians(30)),
            Segment(kind="walk", amount=1.5)]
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
    plan = [Segment(kind="walk", amount=0.8), Segment(kind="turn", amount=math.radians(20)),
            Segment(kind="walk", amount=0.4)]
    trajectory, legs, imu = _walk(plan, 3)
    frames = trajectory.frame_t_s
    whole = Odometry.from_logs(legs, imu, OdometryConfig(), t_world_s=float(frames[0]))
    expected = [whole.pose_at(float(t)) for t in frames]

    streamed = Odometry(OdometryConfig())
    got, previous = [], -np.inf
    for k, t in enumerate(frames):
        if k == len(frames) // 2:  # a checkpoint as JSON and a restart in the middle of the walk
            streamed = Odometry(OdometryConfig(), OdometryState.from_dict(
                json.loads(json.dumps(streamed.state.to_dict()))))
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
