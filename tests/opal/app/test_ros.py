"""A synth clip through a ROS bag: opal export, then opal run / reconstruct / inspect on the bag
give what the clip gives; the Rerun recording holds every entity."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opal.app.cli import main
from opal.app.rerun_log import ENTITIES


def _lines(path: Path) -> list[dict]:
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    for line in lines:
        line.pop("timing_ms")  # the only part that differs between two runs
    return lines


def _close(a, b, tolerance: float = 1e-3) -> bool:
    """Equal report data, numbers within ``tolerance``: the logs come through the messages to the
    last bit or so, and the camera's turn (Lucas-Kanade's fixed-point interpolation, RANSAC's
    consensus) makes a tenth of a millimetre of that in the report."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tolerance) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_close(x, y, tolerance) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, int | float) and isinstance(b, int | float) and abs(a - b) <= tolerance
    return a == b


@pytest.fixture(scope="module")
def exported(rendered_clip, tmp_path_factory):
    clip = rendered_clip("two_rocks_in_line", frames=16, depth=True)  # shared with scoring/test_detection
    out = tmp_path_factory.mktemp("ros")
    assert main(["export", str(clip), "--bag", str(out / "walk"), "--quiet"]) == 0
    assert main(["run", str(clip), "--report", str(out / "clip.jsonl"), "--quiet"]) == 0
    return clip, out


def test_run_on_the_exported_bag_gives_the_clips_report_lines(exported, capsys):
    clip, out = exported
    assert main(["run", str(out / "walk"), "--report", str(out / "bag.jsonl"), "--quiet"]) == 0
    assert "16 frames; status codes 0: 16" in capsys.readouterr().out
    bag, reference = _lines(out / "bag.jsonl"), _lines(out / "clip.jsonl")
    assert [r["zone"] for r in bag] == [r["zone"] for r in reference]
    assert any(r["closest"] is not None for r in reference)
    assert _close(bag, reference)  # whole lines: images bit for bit, calibration and logs through the messages
    assert not _close(bag, [{**r, "zone": "stop"} for r in reference])


def test_reconstruct_bag_writes_a_rerun_recording_with_every_entity(exported):
    from rerun.chunk import RrdReader

    clip, out = exported
    recording = out / "map" / "map.rrd"
    assert (
        main(["reconstruct", str(out / "walk"), "--out", str(out / "map"), "--rerun", str(recording), "--quiet"]) == 0
    )
    assert _close(_lines(out / "map" / "report.jsonl"), _lines(out / "clip.jsonl"))
    store = RrdReader(recording).store()  # Rerun's own reader
    schema = store.schema()
    found = {path.lstrip("/") for path in schema.entity_paths()}
    assert set(ENTITIES) | {"world/map", "world/map/points"} <= found, sorted(set(ENTITIES) - found)
    columns = " ".join(schema.column_names())
    for entity, archetype in (
        ("camera/left", "EncodedImage"),
        ("camera/left/detections", "Boxes2D"),
        ("world/rocks", "Ellipsoids3D"),
        ("world/trajectory", "LineStrips3D"),
        ("plots/zone", "Scalars"),
        ("plots/closest_m", "Scalars"),
        ("world/map", "Boxes3D"),
    ):
        assert f"/{entity}:{archetype}:" in columns, (entity, archetype)
    rows = {str(chunk.entity_path): 0 for chunk in store.stream()}
    for chunk in store.stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    assert rows["/plots/zone"] == 16 and rows["/camera/left"] == 16  # a row a frame


def test_inspect_bag_lists_its_topics_and_the_ones_it_uses(exported, capsys):
    _, out = exported
    assert main(["inspect", str(out / "walk")]) == 0
    printed = capsys.readouterr().out
    for topic, role in (
        ("/camera/left/image_raw", "left images"),
        ("/camera/right/image_raw", "right images"),
        ("/camera/left/camera_info", "left calibration"),
        ("/imu", "IMU"),
        ("/joint_states", "legs (odometry)"),
    ):
        line = next(line for line in printed.splitlines() if line.startswith(topic + " "))
        assert line.rstrip().endswith(role), line
    assert "16 left/right pairs" in printed and "unpaired: 0 left, 0 right" in printed
    assert "sensor_msgs/msg/Image" in printed and "1.00 Hz" in printed
