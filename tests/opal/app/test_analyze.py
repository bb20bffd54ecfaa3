"""opal analyze on a real run: the metrics a user reads, the HTML with its pictures, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opal.app.cli import main
from opal.app.config import load_config
from opal.app.runtime import run_clip

CONFIG = load_config()


@pytest.mark.slow
def test_analyze_scores_a_glitched_run_and_writes_the_report(rendered_clip, tmp_path: Path, capsys):
    clip = rendered_clip("two_rocks_in_line", ("sky_glitch@10", "sky_glitch@25"))
    run_clip(clip, CONFIG, tmp_path / "report.jsonl")
    out = tmp_path / "analysis"
    assert main(["analyze", str(tmp_path / "report.jsonl"), "--truth", str(clip / "truth.json"),
                 "--out", str(out), "--compare", str(tmp_path / "report.jsonl")]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())["run"]
    assert metrics["frames"] == 42
    assert 0.5 <= metrics["detection"]["precision"] <= 1 and 0.5 <= metrics["detection"]["recall"] <= 1
    assert metrics["safety"]["unsafe_frames"] == 0 and metrics["glitches"]["reached_the_report"] == 0
    assert metrics["distance"]["inside_2_sigma"] >= 0.9
    assert 0 < metrics["tracking"]["MOTA"] <= 1 and metrics["tracking"]["IDSW"] <= 2
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3 and "MOTA" in html and "MOTA" in printed
    for name in ("result_graph.png", "distance_error.png", "zone_confusion.png"):
        assert (out / name).stat().st_size > 1000


def test_analyze_a_file_that_is_no_report_is_a_clear_error(tmp_path: Path, capsys):
    bad = tmp_path / "report.jsonl"
    bad.write_text('{"frame": 0}\nnot json\n')
    truth = tmp_path / "truth.json"
    from tests.helpers import make_truth
    from opal.clip import write_truth

    write_truth(make_truth(2), truth)
    assert main(["analyze", str(bad), "--truth", str(truth), "--out", str(tmp_path / "a")]) == 2
    assert "line 1 is not a report line" in capsys.readouterr().err
