"""Zones from remembered rocks: the pose's doubt grown since a rock was measured widens the margin."""

from __future__ import annotations

import numpy as np
import pytest

from mapping.config import ZonesConfig
from mapping.rockmap import MapRock
from mapping.zones import closest_in_corridor, zone_of
from tracking.models import PoseDoubt
from vocab.pose import Pose
from vocab.zones import Zone

ORDER = [Zone.CLEAR, Zone.STOP, Zone.DANGER, Zone.BLIND]


def _rock(x: float, y: float, doubt: PoseDoubt) -> MapRock:
    return MapRock(
        id=1,
        state="confirmed",
        position_m=np.array([x, y, 0.05]),
        covariance_m2=np.eye(3) * 1e-4,
        width_m=0.1,
        height_m=0.1,
        first_seen_t_s=0.0,
        last_seen_t_s=0.0,
        hits=5,
        misses=0,
        in_view=False,
        doubt=doubt,
    )


def _zone(rock: MapRock, yaw_sigma_rad: float) -> Zone:
    pose = Pose(T_world_rover=np.eye(4), yaw_variance_rad2=yaw_sigma_rad**2)
    return zone_of(closest_in_corridor([rock], pose, camera_x_m=0.0, zones=ZonesConfig()), ZonesConfig())


@pytest.mark.parametrize("where", [(0.6, 0.0), (0.56, 0.1), (0.8, 0.25), (0.5, 0.3), (0.45, -0.22), (1.5, 0.4)])
def test_closest_in_corridor_a_larger_heading_sigma_never_makes_the_zone_less_severe(where):
    rock = _rock(*where, PoseDoubt())  # measured from a pose of no doubt
    zones = [_zone(rock, sigma) for sigma in (0.0, 0.01, 0.02, 0.047, 0.1, 0.2, 0.4)]
    severity = [ORDER.index(z) for z in zones]
    assert severity == sorted(severity), list(zip(zones, severity))


def test_closest_in_corridor_heading_doubt_reaches_sideways_and_along_the_track():
    # a rock 0.8 m ahead, its inner edge 0.2 m aside: beside the corridor while the heading is sure;
    # 6 degrees of heading doubt since it was seen may swing it 8 cm in (2 sigma): in the corridor
    aside = _rock(0.8, 0.25, PoseDoubt())
    assert (
        _zone(aside, 0.0) is Zone.CLEAR
        and closest_in_corridor([aside], Pose(T_world_rover=np.eye(4)), camera_x_m=0.0, zones=ZonesConfig()) is None
    )
    pose = Pose(T_world_rover=np.eye(4), yaw_variance_rad2=0.1**2)
    swung = closest_in_corridor([aside], pose, camera_x_m=0.0, zones=ZonesConfig())
    assert swung is not None
    # a rock 0.14 m aside, 0.6 m ahead: the heading's doubt moves it along the track by 0.14 x dpsi
    ahead = closest_in_corridor([_rock(0.6, 0.14, PoseDoubt())], pose, camera_x_m=0.0, zones=ZonesConfig())
    assert ahead.distance_sigma_m == pytest.approx(np.hypot(0.01, 0.14 * 0.1), rel=1e-3)


def test_closest_in_corridor_only_the_doubt_grown_since_the_rock_was_measured_counts():
    # measured from a pose already 0.1 rad unsure: relative to the rover it is where it was seen
    pose = Pose(T_world_rover=np.eye(4), yaw_variance_rad2=0.1**2, position_covariance_m2=np.eye(3) * 0.02**2)
    seen_now = _rock(0.8, 0.25, PoseDoubt.of(pose))
    assert closest_in_corridor([seen_now], pose, camera_x_m=0.0, zones=ZonesConfig()) is None
    closest = closest_in_corridor([_rock(0.7, 0.0, PoseDoubt.of(pose))], pose, camera_x_m=0.0, zones=ZonesConfig())
    assert closest.distance_sigma_m == pytest.approx(0.01)  # the rock's own 1 cm
    assert closest_in_corridor([], pose, camera_x_m=0.0, zones=ZonesConfig()) is None
