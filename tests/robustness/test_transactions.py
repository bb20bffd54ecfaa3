"""A frame request is a transaction (issue 26): whatever fails, wherever, the memory is exactly as
it was before the request, the checkpoint on disk too, and the frame sent again is answered as
if the failure had never been."""

from __future__ import annotations

import dataclasses
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapping.odometry import Odometry
from mapping.rockmap import RockMap
from opal.app.client import clip_requests
from opal.app.config import load_config
from opal.app.runtime import Runtime
from opal.app.selftest import compare_reports
from opal.app.serve import Service
from tests.helpers import make_calibration, write_clip
from tracking.state import tracker_from_dict
from tracking.tracker import Tracker

CONFIG = load_config()
FAIL_AT = {  # where a failure is injected: after the real call has changed what it changes
    "odometry.add_imu": (Odometry, "add_imu"),
    "odometry.pose_at": (Odometry, "pose_at"),
    "tracker.step": (Tracker, "step"),
    "map.update": (RockMap, "update"),
    "runtime.process": (Runtime, "process"),
    "service.save": (Service, "save"),
}
ERRORS = (OverflowError, MemoryError, RuntimeError, KeyError, ZeroDivisionError, RecursionError)


@pytest.fixture(scope="module")
def requests(tmp_path_factory) -> list[tuple[dict, bytes]]:
    clip = write_clip(tmp_path_factory.mktemp("transactions") / "clip", n_frames=5, size=(160, 120))
    split = []
    for _, message in clip_requests(clip):
        header_bytes, _ = struct.unpack("!II", message[:8])
        split.append((json.loads(message[8 : 8 + header_bytes]), message[8 + header_bytes :]))
    return split


def _service(tmp_path: Path, requests, frames: int) -> Service:
    """A service that has answered ``frames`` frames, remembering three rocks ahead."""
    state = tmp_path / "serve.state.json"
    state.unlink(missing_ok=True)
    service = Service(make_calibration((160, 120)), CONFIG, state_path=state, resume=False)
    tracks = [
        {
            "id": i + 1,
            "state": "confirmed",
            "x": [0.6 + 0.3 * i, 0.05 * i, 0.05],
            "P": (np.eye(3) * 1e-3).tolist(),
            "born_frame": 0,
            "window": [True, True],
            "misses": 0,
            "height_m": 0.06,
            "width_m": 0.1,
            "box_px": [10, 10, 20, 20],
            "in_view": True,
            "pending_s": 0.0,
            "view_xy": [1.0, 0.0],
            "stats": {
                "born_t_s": 0.0,
                "last_hit_t_s": 0.0,
                "hits": 3,
                "expected_misses": 0,
                "unseen_frames": 0,
                "nis": [1.0, 2.5],
            },
        }
        for i in range(3)
    ]
    tracker_from_dict(service.runtime.tracker, {"next_id": 4, "t_s": None, "tracks": tracks})
    for header, payload in requests[:frames]:
        reply, _ = service.handle(header, payload)
        assert reply["type"] == "report", reply
    return service


def _memory(service: Service) -> dict:
    """Everything a request may change, as plain data (every field of every track)."""
    runtime = service.runtime
    tracks = [
        {
            **{f.name: getattr(t, f.name) for f in dataclasses.fields(t) if f.name not in ("kf", "stats")},
            "x": t.kf.x.tolist(),
            "P": t.kf.P.tolist(),
            "stats": dataclasses.asdict(t.stats),
        }
        for t in runtime.tracker.tracks
    ]
    state_file = service.state_path.read_bytes() if service.state_path.exists() else None
    return {
        "tracks": tracks,
        "next_id": runtime.tracker.next_id,
        "t_s": runtime.tracker.last_t_s,
        "rocks": [(r.id, r.position_m.tolist(), r.state) for r in runtime.map.rocks],
        "state": dataclasses.asdict(runtime.state),
        "odometry": json.dumps(service.odometry.state.to_dict()),
        "frames": service.frames,
        "last_t_s": service.last_t_s,
        "last_rows": {k: None if v is None else v.tolist() for k, v in service.last_rows.items()},
        "checkpoint": state_file,
    }


SETTINGS = settings(max_examples=24, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(where=st.sampled_from(sorted(FAIL_AT)), error=st.sampled_from(ERRORS), frames=st.integers(1, 3))
def test_a_frame_failing_anywhere_changes_nothing_and_is_answered_as_before_when_sent_again(
    tmp_path: Path, requests, monkeypatch, where: str, error: type, frames: int
):
    control = _service(tmp_path / "control", requests, frames)
    expected = control.handle(*requests[frames])[0]["report"]  # the same frame, nothing failing
    service = _service(tmp_path / "failing", requests, frames)
    before = _memory(service)
    owner, name = FAIL_AT[where]
    real = getattr(owner, name)

    def fails_after(*args, **kwargs):
        real(*args, **kwargs)
        raise error("injected")

    monkeypatch.setattr(owner, name, fails_after)
    reply, keep_open = service.handle(*requests[frames])
    monkeypatch.setattr(owner, name, real)
    assert reply["type"] == "error" and reply["code"] == 30 and not keep_open, reply
    assert f"internal error: {error.__name__}" in reply["message"]
    assert _memory(service) == before
    again, _ = service.handle(*requests[frames])
    assert compare_reports([again["report"]], [expected]) == []


def test_a_refused_frame_changes_nothing(tmp_path: Path, requests):
    service = _service(tmp_path, requests, 2)
    before = _memory(service)
    header, payload = requests[2]
    bad = {**header, "imu": header["imu"] + [[header["t_s"] + 0.01, 1e4, 0, 0, 0, 0, 1.62]]}
    reply, keep_open = service.handle(bad, payload)
    assert reply["code"] == 20 and not keep_open and "gyro rate of 10000 rad/s" in reply["message"]
    assert _memory(service) == before
