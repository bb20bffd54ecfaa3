"""The tracker on synthetic measurement streams: outliers rejected, ids stable, memory kept."""

from __future__ import annotations

import numpy as np
import pytest

from tracking.association import assign, implausible, mahalanobis_sq
from tracking.config import TrackerConfig
from tracking.models import (
    LandmarkFilter,
    Measurement,
    PoseDoubt,
    doubt_grown,
    world_measurements,
)
from tracking.quality import average_nis, nis_band
from tracking.tracker import SensorView, Tracker, TrackState
from vocab.chi2 import chi2_quantile
from vocab.pose import Pose

FB = 502.0 * 0.04  # focal * baseline, pixel-metres
K_PX = 4.08


def stereo_cov(p: np.ndarray, k_px: float = K_PX) -> np.ndarray:
    """Rover-frame covariance of a point at forward distance x: depth sigma k x^2 / (f b)."""
    x = float(p[0])
    sigma_depth = k_px * x * x / FB
    sigma_side = max(0.5 * x / 502.0 * 4, 0.003)
    return np.diag([sigma_depth**2, sigma_side**2, sigma_side**2])


def pose_at(x: float, y: float = 0.0, yaw: float = 0.0) -> Pose:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return Pose(T_world_rover=T)


def seen(rock_world: np.ndarray, pose: Pose, rng=None, k_px: float = K_PX) -> Measurement:
    """The rock's measurement from ``pose``: exact, or noisy with the stated covariance."""
    p = pose.to_rover(rock_world[None])[0]
    cov = stereo_cov(p, k_px)
    if rng is not None:
        p = rng.multivariate_normal(p, cov)
    return Measurement(position_m=p, covariance_m2=cov, box_px=(10, 10, 20, 20), height_m=0.12, width_m=0.2)


def test_mahalanobis_sq_matches_the_formula_before_the_update():
    kf = LandmarkFilter(np.array([1.0, 0.0, 0.05]), np.diag([0.01, 0.001, 0.001]))
    z, R = np.array([1.1, 0.02, 0.05]), np.diag([0.02, 0.001, 0.001])
    got = mahalanobis_sq(kf.x.T, kf.P[None], z[None], R[None])[0, 0]
    y = z - kf.x[:, 0]
    assert got == pytest.approx(y @ np.linalg.inv(kf.P + R) @ y)
    assert chi2_quantile(0.99, 3) == pytest.approx(11.34, abs=0.01)


def test_the_landmark_filter_computes_what_filterpys_kalman_filter_does():
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(3)
    x0, P0 = np.array([1.2, -0.1, 0.04]), stereo_cov(np.array([1.2, -0.1, 0.04]), K_PX)
    ours = LandmarkFilter(x0, P0)
    theirs = KalmanFilter(dim_x=3, dim_z=3)
    theirs.x, theirs.P, theirs.F, theirs.H = x0.reshape(3, 1).copy(), P0.copy(), np.eye(3), np.eye(3)
    for _ in range(20):
        Q = np.eye(3) * rng.uniform(0, 1e-4)
        z = x0 + rng.normal(0, 0.02, 3)
        R = stereo_cov(z, K_PX)
        ours.predict(Q)
        theirs.predict(Q=Q)
        ours.update(z.reshape(3, 1), R)
        theirs.update(z.reshape(3, 1), R=R)
        np.testing.assert_allclose(ours.x, theirs.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ours.P, theirs.P, rtol=1e-10, atol=1e-15)
        assert ours.mahalanobis == pytest.approx(theirs.mahalanobis, rel=1e-9)
    twin = ours.copy()
    twin.update(x0.reshape(3, 1), R)
    assert not np.array_equal(twin.x, ours.x)  # the copy is its own


def test_assign_one_to_one_within_the_gate():
    costs = np.array([[1.0, 2.0], [0.5, 30.0], [40.0, 50.0]])
    result = assign(costs, gate=11.34)
    assert set(result.pairs) == {(0, 1), (1, 0)} and result.unassigned_tracks == (2,)
    assert assign(np.zeros((0, 3)), 11.34).unassigned_detections == (0, 1, 2)


def test_assign_finds_what_scipys_linear_sum_assignment_finds():
    """The most pairs inside the gate, then the least cost: scipy's answer on random problems."""
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(0)
    gate = 11.34
    for _ in range(2000):
        costs = rng.exponential(5.0, tuple(rng.integers(1, 12, 2)))
        gated = np.where(costs <= gate, costs, 1e12)
        rows, cols = linear_sum_assignment(gated)
        expected = {(int(r), int(c)) for r, c in zip(rows, cols) if gated[r, c] < 1e12}
        assert set(assign(costs, gate).pairs) == expected


def test_implausible_floating_and_buried_points():
    config = TrackerConfig()
    cov = np.eye(3) * 1e-4
    assert "above the ground" in implausible(Measurement(position_m=[1.0, 0, 0.9], covariance_m2=cov), config)
    assert "below" in implausible(Measurement(position_m=[1.0, 0, -0.5], covariance_m2=cov), config)
    assert implausible(Measurement(position_m=[1.0, 0, 0.05], covariance_m2=cov), config) == ""


def test_world_measurements_rotate_the_stereo_covariance_and_add_no_pose_doubt():
    m = Measurement(position_m=[2.0, 0.0, 0.05], covariance_m2=np.diag([4e-4, 1e-6, 1e-6]))
    pose = Pose(
        T_world_rover=pose_at(0.0, yaw=np.pi / 2).T_world_rover,
        position_covariance_m2=np.eye(3) * 0.01,
        yaw_variance_rad2=0.01**2,
    )
    (position,), (cov,) = world_measurements([m], pose)
    np.testing.assert_allclose(position, [0.0, 2.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(cov, np.diag([1e-6, 4e-4, 1e-6]), atol=1e-15)  # depth now along world y


def test_doubt_grown_puts_the_heading_growth_through_the_lever_arm_and_is_never_negative():
    mark = PoseDoubt(position_covariance_m2=np.eye(3) * 1e-4, yaw_variance_rad2=0.01**2)
    pose = Pose(
        T_world_rover=pose_at(1.0).T_world_rover,
        position_covariance_m2=np.diag([4e-4, 1e-4, 1e-4]),
        yaw_variance_rad2=0.02**2,
    )
    ahead, aside = doubt_grown([mark, mark], pose, np.array([[3.0, 0.0, 0.05], [1.0, 1.0, 0.05]]))
    grown_yaw = 0.02**2 - 0.01**2
    assert ahead[0, 0] == pytest.approx(3e-4) and ahead[1, 1] == pytest.approx(grown_yaw * 2.0**2)  # sideways
    assert aside[0, 0] == pytest.approx(3e-4 + grown_yaw * 1.0**2) and aside[1, 1] == pytest.approx(0.0, abs=1e-15)
    surer = Pose(T_world_rover=np.eye(4))  # the pose got surer since: the rock does not
    np.testing.assert_allclose(doubt_grown([mark], surer, np.array([[3.0, 0.0, 0.05]])), 0.0, atol=1e-15)
    assert doubt_grown([], surer, np.zeros((0, 3))).shape == (0, 3, 3)


def test_tracker_follows_a_drifting_heading_while_the_rock_is_in_view():
    # the rover walks straight at a rock 0.12 m left of its path; the odometry's heading drifts
    # 0.3 degrees a frame to the right, its reported sigma growing alike. The measurements are
    # exact relative to the rover: the rock's lateral offset now must follow them, not the
    # average of where the drifting poses put it
    rock = np.array([2.2, 0.12, 0.05])
    tracker = Tracker(TrackerConfig(), SensorView())
    errors = []
    for i in range(30):
        x = 0.05 * i
        drift = -np.radians(0.3) * i
        true_pose = pose_at(x)
        estimated = Pose(
            T_world_rover=pose_at(x, yaw=drift).T_world_rover, yaw_variance_rad2=(1.5 * drift) ** 2
        )  # the odometry's reported doubt
        p = true_pose.to_rover(rock[None])[0]
        m = Measurement(position_m=p, covariance_m2=stereo_cov(p, 1.0), height_m=0.1, width_m=0.1)
        tracker.step(i, float(i), estimated, [m])
        (track,) = tracker.tracks
        told = estimated.to_rover(track.position_m[None])[0]  # where the map puts it, rover frame now
        errors.append(told[1] - p[1])
    errors = np.abs(errors)
    assert np.median(errors[5:]) <= 0.005 and errors.max() <= 0.01, errors  # issue 23: it lagged 11 cm


def _run(tracker: Tracker, frames: int, make, start: float = 0.0, step_m: float = 0.05):
    """Walk forward ``step_m`` a frame; ``make(i, pose)`` returns that frame's measurements."""
    results = []
    for i in range(frames):
        pose = pose_at(start + step_m * i)
        results.append(tracker.step(i, float(i), pose, make(i, pose)))
    return results


ROCK = np.array([1.5, 0.0, 0.06])


def test_single_frame_glitch_is_never_confirmed():
    tracker = Tracker(TrackerConfig(), SensorView())
    glitch = np.array([0.9, 0.3, 0.2])
    _run(tracker, 12, lambda i, pose: [seen(glitch, pose)] if i == 3 else [])
    assert not tracker.tracks
    tracker = Tracker(TrackerConfig(), SensorView())
    confirmed_ever = set()
    for i in range(12):
        tracker.step(i, float(i), pose_at(0.05 * i), [seen(glitch, pose_at(0.05 * i))] if i in (3, 5) else [])
        confirmed_ever |= {t.id for t in tracker.tracks if t.believed}
    assert not confirmed_ever  # 2 of 5 frames is not enough


def test_three_of_five_confirms_and_not_before():
    tracker = Tracker(TrackerConfig(), SensorView())
    states = []
    for i in range(6):
        pose = pose_at(0.05 * i)
        tracker.step(i, float(i), pose, [seen(ROCK, pose)] if i in (0, 2, 4) else [])
        states.append(tracker.tracks[0].state)
    assert states[:4] == [TrackState.TENTATIVE] * 4 and states[4] is TrackState.CONFIRMED


def test_two_rocks_in_line_reported_alternately_stay_two_tracks():
    near, far = np.array([1.1, 0.0, 0.06]), np.array([1.74, 0.02, 0.1])
    rng = np.random.default_rng(0)
    tracker = Tracker(TrackerConfig(), SensorView())

    def make(i, pose):
        if i < 4:
            return [seen(near, pose, rng), seen(far, pose, rng)]
        return [seen(near if i % 2 else far, pose, rng)]

    results = _run(tracker, 16, make)
    assert len(tracker.tracks) == 2 and all(t.state is TrackState.CONFIRMED for t in tracker.tracks)
    near_id = min(tracker.tracks, key=lambda t: t.position_m[0]).id
    far_id = max(tracker.tracks, key=lambda t: t.position_m[0]).id
    assert (
        np.linalg.norm(tracker.tracks[0].position_m - near) < 0.1
        or np.linalg.norm(tracker.tracks[1].position_m - near) < 0.1
    )
    assert results[3].track_ids == (near_id, far_id)
    for i, r in enumerate(results[4:], start=4):
        expected = near_id if i % 2 else far_id
        assert r.track_ids == (expected,), i


def test_rock_out_of_view_stays_confirmed_and_follows_odometry():
    rock = np.array([1.0, 0.0, 0.06])
    tracker = Tracker(TrackerConfig(), SensorView())
    _run(tracker, 6, lambda i, pose: [seen(rock, pose)])
    track = tracker.tracks[0]
    assert track.state is TrackState.CONFIRMED
    # the rover turns away 90 degrees: out of view for 30 frames, nothing detected
    for i in range(6, 36):
        pose = pose_at(0.25, yaw=np.radians(90))
        tracker.step(i, float(i), pose, [])
    assert tracker.tracks == [track] and track.state is TrackState.CONFIRMED and not track.in_view
    in_rover = pose_at(0.25, yaw=np.radians(90)).to_rover(track.position_m[None])[0]
    assert in_rover[0] == pytest.approx(0.0, abs=0.02) and in_rover[1] == pytest.approx(-0.75, abs=0.02)
    # back facing it: deleted only after K expected-but-missed frames
    K = TrackerConfig().delete_after_misses
    for n, i in enumerate(range(36, 36 + K), start=1):
        tracker.step(i, float(i), pose_at(0.25), [])
        assert (track in tracker.tracks) == (n < K)
        if n >= TrackerConfig().lost_after_misses and n < K:
            assert track.state is TrackState.LOST


def test_failed_frames_count_no_misses():
    tracker = Tracker(TrackerConfig(), SensorView())
    _run(tracker, 5, lambda i, pose: [seen(ROCK, pose)])
    for i in range(5, 20):
        tracker.step(i, float(i), pose_at(0.2), [], frame_usable=False)
    assert tracker.tracks[0].state is TrackState.CONFIRMED and tracker.tracks[0].misses == 0


def test_rock_behind_a_nearer_one_counts_no_miss():
    near, far = np.array([0.8, 0.0, 0.1]), np.array([1.6, 0.0, 0.05])
    tracker = Tracker(TrackerConfig(), SensorView())
    _run(tracker, 5, lambda i, pose: [seen(near, pose), seen(far, pose)])
    far_track = max(tracker.tracks, key=lambda t: t.position_m[0])
    for i in range(5, 15):
        pose = pose_at(0.25)
        tracker.step(i, float(i), pose, [seen(near, pose)])
    assert far_track in tracker.tracks and far_track.misses == 0


def test_duplicate_tracks_on_one_rock_merge_into_the_older():
    tracker = Tracker(TrackerConfig(), SensorView())

    # two detections of one rock in a frame, offset by a centimetre
    def make(i, pose):
        a = seen(ROCK, pose)
        b = Measurement(
            position_m=a.position_m + [0.0, 0.01, 0.0], covariance_m2=a.covariance_m2, height_m=0.12, width_m=0.2
        )
        return [a, b] if i == 0 else [a]

    _run(tracker, 6, make)
    assert [t.id for t in tracker.tracks] == [1]


def test_filter_is_consistent_nis_inside_the_95_percent_band():
    rng = np.random.default_rng(3)
    rocks = [np.array([1.2 + 0.3 * k, -0.4 + 0.25 * k, 0.05]) for k in range(4)]
    tracker = Tracker(TrackerConfig(process_noise_m_per_sqrt_s=0.0), SensorView())
    _run(tracker, 16, lambda i, pose: [seen(r, pose, rng) for r in rocks])
    nis = [v for t in tracker.tracks for v in t.stats.nis]
    low, high = nis_band(3, len(nis))
    assert len(tracker.tracks) == 4 and len(nis) >= 50
    assert low <= average_nis(nis) <= high
