"""Leg + IMU odometry against the synth generator's exact trajectory (its stated noise and slip)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping.config import OdometryConfig
from mapping.odometry import Odometry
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
    odometry = Odometry(legs, imu, OdometryConfig(), t_world_s=t0)
    T_world_true = np.linalg.inv(trajectory.pose_at(t0))
    true_end = T_world_true @ trajectory.pose_at(t1)
    end = odometry.pose_at(t1)
    walked = 3.0
    error = np.linalg.norm(end.pose.T_world_rover[:2, 3] - true_end[:2, 3])
    heading = abs(math.degrees(_yaw(end.pose.T_world_rover) - _yaw(true_end)))
    assert error <= 0.05 * walked, error
    assert heading <= 3.0, heading
    assert not end.stale and end.distance_m == pytest.approx(walked, rel=0.1)
    # the covariance grows with the walk and covers the error it made
    start = odometry.pose_at(t0 + 5.0)
    assert np.trace(end.pose.position_covariance_m2) > np.trace(start.pose.position_covariance_m2)
    assert error <= 3 * np.sqrt(np.trace(end.pose.position_covariance_m2))


def test_a_gap_in_the_leg_log_predicts_the_pose_and_says_so():
    trajectory, legs, imu = _walk([Segment(kind="walk", amount=1.0)], 0)
    keep = (legs.t_s < 8.0) | (legs.t_s > 11.0)
    gapped = OdometryLog(t_s=legs.t_s[keep], left_rev=legs.left_rev[keep], right_rev=legs.right_rev[keep])
    odometry = Odometry(gapped, imu, OdometryConfig(), t_world_s=2.0)
    inside, after = odometry.pose_at(10.0), odometry.pose_at(12.0)
    assert inside.stale and not after.stale
    assert np.trace(inside.pose.position_covariance_m2) > np.trace(odometry.pose_at(7.9).pose.position_covariance_m2)


def test_turning_on_the_spot_is_not_taken_for_standing_still():
    plan = [Segment(kind="turn", amount=2 * math.pi), Segment(kind="walk", amount=0.3)]
    trajectory, legs, imu = _walk(plan, 0)
    t0, t1 = float(trajectory.frame_t_s[0]), float(trajectory.frame_t_s[-1])
    odometry = Odometry(legs, imu, OdometryConfig(), t_world_s=t0)
    true_end = np.linalg.inv(trajectory.pose_at(t0)) @ trajectory.pose_at(t1)
    error = math.degrees(_yaw(odometry.pose_at(t1).pose.T_world_rover) - _yaw(true_end))
    assert abs((error + 180) % 360 - 180) <= 3.0


def test_too_short_logs_raise():
    legs = OdometryLog(t_s=np.array([0.0]), left_rev=np.zeros(1), right_rev=np.zeros(1))
    _, _, imu = _walk([Segment(kind="walk", amount=0.2)], 0)
    with pytest.raises(ValueError, match="two rows"):
        Odometry(legs, imu, OdometryConfig(), t_world_s=0.0)
