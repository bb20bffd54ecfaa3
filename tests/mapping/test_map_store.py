"""The rock map's bounds, the zone from the closest rock, and checkpoints that survive a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mapping.config import MapConfig, ZonesConfig
from mapping.rockmap import RockMap
from mapping.store import restore_checkpoint, save_checkpoint
from mapping.zones import closest_in_corridor, zone_of
from tracking.config import TrackerConfig
from tracking.models import Measurement
from tracking.tracker import SensorView, Tracker
from vocab.pose import Pose
from vocab.zones import Zone


def _pose(x=0.0, yaw=0.0, sigma=0.0):
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[0, 3] = x
    return Pose(T_world_rover=T, position_covariance_m2=np.eye(3) * sigma**2)


def _confirmed_tracker(points):
    tracker = Tracker(TrackerConfig(), SensorView())
    for i in range(3):
        tracker.step(
            i,
            float(i),
            _pose(),
            [Measurement(position_m=p, covariance_m2=np.eye(3) * 1e-4, width_m=0.1, height_m=0.1) for p in points],
        )
    return tracker


def test_rock_map_forgets_rocks_far_behind_and_beyond_capacity():
    points = [np.array([x, y, 0.05]) for x in (0.5, 1.0, 1.5, 2.0) for y in (-0.6, -0.2, 0.2, 0.6)]
    tracker = _confirmed_tracker(points)
    rocks = RockMap(MapConfig(capacity=10))
    forgotten = rocks.update(tracker, _pose())
    assert len(rocks.rocks) == 10 == len(tracker.tracks) and len(forgotten) == 6
    kept = max(np.hypot(*r.position_m[:2]) for r in rocks.rocks)
    assert kept <= min(np.hypot(*t[:2]) for t in points if np.hypot(*t[:2]) > kept - 1e-9) + 1e-9
    rocks = RockMap(MapConfig(behind_radius_m=3.0))
    tracker = _confirmed_tracker(points)
    rocks.update(tracker, _pose(x=5.2))  # walked on: everything is more than 3 m behind
    assert rocks.rocks == () and tracker.tracks == []


def test_zone_from_the_near_edge_of_the_closest_rock_in_the_corridor():
    zones = ZonesConfig()
    tracker = _confirmed_tracker([np.array([0.6, 0.0, 0.05]), np.array([0.45, 0.5, 0.05])])
    rocks = RockMap(MapConfig())
    rocks.update(tracker, _pose())
    closest = closest_in_corridor(rocks.rocks, _pose(), camera_x_m=0.0, zones=zones)
    assert closest is not None and closest.distance_m == pytest.approx(0.6, abs=0.01)  # the other is aside
    assert zone_of(closest, zones) is Zone.CLEAR
    doubtful = closest_in_corridor(rocks.rocks, _pose(sigma=0.05), camera_x_m=0.0, zones=zones)
    assert zone_of(doubtful, zones) is Zone.STOP  # 0.6 - 2 sigma <= 0.534: doubt never makes it bolder
    near = closest_in_corridor(rocks.rocks, _pose(x=0.3), camera_x_m=0.0, zones=zones)
    assert zone_of(near, zones) is Zone.BLIND
    assert zone_of(None, zones) is Zone.CLEAR


def test_a_rock_near_the_corridor_edge_counts_when_its_lateral_doubt_reaches_in():
    zones = ZonesConfig()  # corridor half width 0.15 m
    tracker = _confirmed_tracker([np.array([0.8, 0.23, 0.05])])  # 0.1 m wide: inner edge 0.18 m
    rocks = RockMap(MapConfig())
    rocks.update(tracker, _pose())
    assert closest_in_corridor(rocks.rocks, _pose(), camera_x_m=0.0, zones=zones) is None  # surely aside
    # 3 cm of lateral doubt: the inner edge may be at 0.12 m, inside the corridor
    doubtful = closest_in_corridor(rocks.rocks, _pose(sigma=0.03), camera_x_m=0.0, zones=zones)
    assert doubtful is not None and doubtful.lateral_m == pytest.approx(0.23, abs=0.01)


def test_checkpoint_round_trip_restores_the_tracks(tmp_path: Path):
    tracker = _confirmed_tracker([np.array([1.0, 0.1, 0.05]), np.array([1.5, -0.2, 0.05])])
    save_checkpoint(tmp_path / "state.json", tracker, {"frame": 7})
    restored = Tracker(TrackerConfig(), SensorView())
    extra = restore_checkpoint(json.loads((tmp_path / "state.json").read_text()), restored)
    assert extra == {"frame": 7}
    assert [(t.id, t.state) for t in restored.tracks] == [(t.id, t.state) for t in tracker.tracks]
    np.testing.assert_allclose(restored.tracks[0].covariance_m2, tracker.tracks[0].covariance_m2)
    assert restored.next_id == tracker.next_id


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"format": "opal-checkpoint/1", "tracker": {"tracks": [{"id": 1}]}}, "malformed tracker state"),
        ({"format": "opal-checkpoint/0", "tracker": {}}, "format must be"),
        ({"format": "opal-checkpoint/1"}, "has no tracker"),
    ],
)
def test_restore_checkpoint_malformed_raises(data, match):
    with pytest.raises(ValueError, match=match):
        restore_checkpoint(data, Tracker(TrackerConfig(), SensorView()))


def test_restore_checkpoint_a_nan_or_a_negative_size_is_refused_and_the_tracker_kept(tmp_path: Path):
    tracker = _confirmed_tracker([np.array([1.0, 0.1, 0.05])])
    save_checkpoint(tmp_path / "state.json", tracker, {})
    data = json.loads((tmp_path / "state.json").read_text())
    restored = _confirmed_tracker([np.array([2.0, 0.0, 0.05])])
    for field, value in (("height_m", float("nan")), ("width_m", -0.1), ("pending_s", float("inf"))):
        bad = json.loads(json.dumps(data))
        bad["tracker"]["tracks"][0][field] = value
        with pytest.raises(ValueError, match=f"track 0.{field} must be a finite number"):
            restore_checkpoint(bad, restored)
        assert restored.tracks[0].position_m[0] == pytest.approx(2.0, abs=0.01)  # untouched


def test_save_checkpoint_refuses_nan_and_keeps_the_old_one(tmp_path: Path):
    tracker = _confirmed_tracker([np.array([1.0, 0.1, 0.05])])
    save_checkpoint(tmp_path / "state.json", tracker, {"frame": 1})
    with pytest.raises(ValueError, match="Out of range float"):
        save_checkpoint(tmp_path / "state.json", tracker, {"frame": float("nan")})
    assert json.loads((tmp_path / "state.json").read_text())["extra"] == {"frame": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["state.json"]  # no temp file left beside it


WRITER = """
import sys
from mapping.store import write_json_atomic
path = sys.argv[1]
big = list(range(200000))
i = 0
while True:
    write_json_atomic(path, {"version": i, "payload": big})
    i += 1
    print(i, flush=True)
"""


def test_a_writer_killed_mid_save_leaves_the_last_checkpoint_whole(tmp_path: Path):
    path = tmp_path / "state.json"
    process = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        for _ in range(3):
            process.stdout.readline()  # a few saves done; it is in the middle of the next
        time.sleep(0.01)
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    data = json.loads(path.read_text())
    assert data["version"] >= 2 and len(data["payload"]) == 200000
    assert not [p for p in tmp_path.iterdir() if p.name != "state.json" and not p.name.endswith(".tmp")]
