"""The report line: written and read back by opal.app.report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opal.app.report import FrameReport, read_reports
from opal.status import InputError

LINE = (
    '{"frame": 3, "t_s": 5.0, "status": "ok", "code": 0, "message": "", "closest": {"track_id": 1, '
    '"distance_m": 0.8252, "distance_sigma_m": 0.0162, "lateral_m": 0.0023, "height_m": 0.1121, '
    '"width_m": 0.1583, "in_view": true}, "zone": "clear", "corridor_verified_m": 1.0, '
    '"detections": [{"box_px": [274, 242, 373, 308], '
    '"distance_m": 0.8184, "lateral_m": 0.0058, "height_m": 0.1123, "track_id": 1}, {"box_px": [1, 2, 3, 4], '
    '"distance_m": 1.5, "lateral_m": -0.2, "height_m": 0.04, "track_id": null}], "tracks": [{"id": 1, '
    '"state": "confirmed", "position_m": [1.7671, 0.0358, 0.0969], "sigma_m": [0.0121, 0.0054, 0.0054], '
    '"hits": 12, "misses": 0}], "pose": {"x_m": 0.99, "y_m": 0.0012, "yaw_rad": 0.00267, "x_sigma_m": 0.0035, '
    '"y_sigma_m": 0.0002, "yaw_sigma_rad": 0.00093}, "timing_ms": {"preprocess": 20.1, "rectify": 40.0, '
    '"total": 700.5}}'
)


def test_frame_report_round_trips_a_line_byte_for_byte():
    report = FrameReport.from_dict(json.loads(LINE))
    assert report.to_json() == LINE
    assert report.closest.distance_m == 0.8252 and report.detections[1].track_id is None
    assert report.tracks[0].position_m == (1.7671, 0.0358, 0.0969)
    assert report.timing_ms[-1] == ("total", 700.5)


def test_frame_report_round_trips_a_line_without_closest_or_detections():
    data = json.loads(LINE) | {"closest": None, "detections": [], "tracks": [], "zone": "unknown", "code": 12}
    data["corridor_verified_m"] = None
    assert FrameReport.from_dict(data).to_dict() == data


def test_a_line_from_before_the_corridor_field_reads_without_it():
    data = json.loads(LINE)
    del data["corridor_verified_m"]
    assert FrameReport.from_dict(data).corridor_verified_m is None


def test_read_reports_reads_a_run_and_names_the_line_that_is_no_report(tmp_path: Path):
    good = tmp_path / "report.jsonl"
    good.write_text(LINE + "\n" + LINE.replace('"frame": 3', '"frame": 4') + "\n")
    assert [r.frame for r in read_reports(tmp_path)] == [3, 4]  # a folder: its report.jsonl
    bad = tmp_path / "bad.jsonl"
    bad.write_text(LINE + "\n" + '{"frame": 5, "t_s": 6.0}\n')
    with pytest.raises(InputError, match=r"bad.jsonl.*line 2 is not a report line"):
        read_reports(bad)
    with pytest.raises(InputError, match="not found"):
        read_reports(tmp_path / "missing.jsonl")
