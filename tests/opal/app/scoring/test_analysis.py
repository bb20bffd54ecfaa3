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
    assert (
        main(
            [
                "analyze",
                str(tmp_path / "report.jsonl"),
                "--truth",
                str(clip / "truth.json"),
                "--out",
                str(out),
                "--compare",
                str(tmp_path / "report.jsonl"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())["run"]
    assert metrics["frames"] == 42
    assert 0.5 <= metrics["detection"]["precision"] <= 1 and 0.5 <= metrics["detection"]["recall"] <= 1
    assert metrics["safety"]["unsafe_frames"] == 0 and metrics["glitches"]["reached_the_report"] == 0
    assert metrics["distance"]["inside_2_sigma"] >= 0.9
    assert 0 < metrics["tracking"]["MOTA"] <= 1 and metrics["tracking"]["IDSW"] <= 2
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4 and "MOTA" in html and "MOTA" in printed
    for name in ("result_graph.png", "distance_error.png", "zone_confusion.png", "track_timeline.png"):
        assert (out / name).stat().st_size > 1000
    _renders_in_chromium(out / "report.html", tmp_path / "screen.png")


def chromium_or_skip() -> str:
    """The headless browser, or skip the test (bin/ensure-env installs it where it can)."""
    import shutil

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium (bin/ensure-env installs it when it can)")
    return browser


def _renders_in_chromium(html: Path, screenshot: Path) -> None:
    """Open the page in headless Chromium; its pictures must be drawn (coloured plot pixels)."""
    import subprocess

    import cv2

    subprocess.run(
        [
            chromium_or_skip(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--window-size=1000,3200",
            f"--screenshot={screenshot}",
            html.resolve().as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    image = cv2.imread(str(screenshot))
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    coloured = (hsv[..., 1] > 100) & (hsv[..., 2] > 80)
    assert coloured.mean() > 0.001, "the report's pictures did not render"  # measured: 0.0034 drawn, 0.00004 broken


def test_analyze_a_file_that_is_no_report_is_a_clear_error(tmp_path: Path, capsys):
    bad = tmp_path / "report.jsonl"
    bad.write_text('{"frame": 0}\nnot json\n')
    truth = tmp_path / "truth.json"
    from opal.clip import write_truth
    from tests.helpers import make_truth

    write_truth(make_truth(2), truth)
    assert main(["analyze", str(bad), "--truth", str(truth), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err == f"opal analyze: error: {bad}: line 1 is not a report line\n"  # the path once


def test_score_map_cells_and_rock_errors():
    import numpy as np

    from opal.app.scoring.analysis import score_map
    from opal.clip import Truth, TruthFrame, TruthRock

    frames = tuple(
        TruthFrame(frame=i, t_s=float(i), T_world_rover=np.eye(4), rocks=(), closest=None, zone="clear")
        for i in range(2)
    )
    truth = Truth(
        rocks=(TruthRock(id=1, center_m=(1.0, 0.0, 0.1), size_m=(0.3, 0.3, 0.2), yaw_rad=0.0),), frames=frames
    )
    exact = {"rocks": [{"id": 4, "center_m": [1.0, 0.0, 0.1], "size_m": [0.3, 0.3, 0.2], "height_m": 0.21}]}
    scored = score_map(exact, truth, obstacle_height_m=0.03)
    assert scored["rock_cell_f1"] == 1.0 and scored["height_ok_share"] == 1.0
    assert scored["rocks"][0]["track_id"] == 4 and abs(scored["rocks"][0]["height_error_m"] - 0.01) < 1e-9
    moved = {"rocks": [{"id": 4, "center_m": [0.0, 1.0, 0.1], "size_m": [0.3, 0.3, 0.2], "height_m": 0.2}]}
    scored = score_map(moved, truth, obstacle_height_m=0.03)
    assert scored["rock_cell_f1"] == 0.0 and scored["rocks"] == []


def test_analyze_without_trackeval_is_one_line_with_the_install_command(tmp_path: Path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "trackeval", None)
    monkeypatch.setitem(sys.modules, "trackeval.metrics", None)
    assert (
        main(["analyze", str(tmp_path / "r.jsonl"), "--truth", str(tmp_path / "t.json"), "--out", str(tmp_path)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs TrackEval" in err
    assert "pip install 'opal-rover[analyze]' && pip install --no-deps trackeval==1.3.0" in err


@pytest.fixture
def small_run(small_clip: Path, tmp_path: Path) -> Path:
    report = tmp_path / "run" / "report.jsonl"
    run_clip(small_clip, CONFIG, report)
    return report


def test_analyze_refuses_the_truth_of_another_clip(small_clip: Path, small_run: Path, tmp_path: Path, capsys):
    import shutil

    from opal.clip import write_truth
    from tests.helpers import make_truth

    assert (
        main(["analyze", str(small_run), "--truth", str(small_clip / "truth.json"), "--out", str(tmp_path / "a")]) == 0
    )
    capsys.readouterr()
    longer = tmp_path / "longer.json"
    write_truth(make_truth(6), longer)
    assert main(["analyze", str(small_run), "--truth", str(longer), "--out", str(tmp_path / "b")]) == 2
    assert (
        "is not the truth of the run" in (err := capsys.readouterr().err) and "the run has 4 frames, the truth 6" in err
    )
    other = tmp_path / "other"
    shutil.copytree(small_clip, other)
    (other / "clip.yaml").write_text((other / "clip.yaml").read_text().replace("name: small", "name: elsewhere"))
    assert main(["analyze", str(small_run), "--truth", str(other / "truth.json"), "--out", str(tmp_path / "c")]) == 2
    assert "the run is of clip 'small', the truth of clip 'elsewhere'" in capsys.readouterr().err


def test_write_html_names_its_inputs_shows_the_map_explains_metrics_and_greys_out_unscored(tmp_path: Path):
    import cv2
    import numpy as np

    from opal.app.report import FrameReport, ReportedDetection, ReportedPose
    from opal.app.scoring.analysis import UNSCORED_COLOUR, analyze
    from opal.app.scoring.html_report import METRICS, write_html
    from opal.clip import Truth, TruthFrame, TruthFrameRock, TruthRock

    rock = TruthRock(id=1, center_m=(2.6, 0.0, 0.1), size_m=(0.3, 0.3, 0.2), yaw_rad=0.0)
    frames = tuple(
        TruthFrame(
            frame=i,
            t_s=float(i),
            T_world_rover=np.eye(4),
            closest=None,
            zone="clear",
            rocks=(
                TruthFrameRock(id=1, box_px=(300, 200, 340, 240), visible_fraction=1.0, distance_m=2.5, lateral_m=0.0),
            ),
        )  # beyond 2 m: not scored
        for i in range(3)
    )
    truth = Truth(rocks=(rock,), frames=frames)
    pose = ReportedPose(x_m=0.0, y_m=0.0, yaw_rad=0.0, x_sigma_m=0.0, y_sigma_m=0.0, yaw_sigma_rad=0.0)
    far = ReportedDetection(box_px=(300, 200, 340, 240), distance_m=2.5, lateral_m=0.0, height_m=0.2, track_id=None)
    reports = [
        FrameReport(
            frame=i,
            t_s=float(i),
            status="ok",
            code=0,
            message="",
            closest=None,
            zone="clear",
            corridor_verified_m=1.0,
            detections=(far,),
            tracks=(),
            pose=pose,
            timing_ms=(),
        )
        for i in range(3)
    ]
    metrics = analyze(reports, truth, CONFIG)
    assert metrics["detection"]["fp"] == 0 and metrics["detection"]["tp"] == 0
    map_png = tmp_path / "map.png"
    cv2.imwrite(str(map_png), np.full((50, 50, 3), 200, np.uint8))
    write_html(
        tmp_path / "report.html",
        metrics,
        reports,
        truth,
        CONFIG,
        sources={"run": "out/run", "truth": "clips/a/truth.json", "clip": "a"},
        map_png=map_png,
    )
    html = (tmp_path / "report.html").read_text()
    for text in (
        "<th>run</th><td>out/run</td>",
        "<th>truth</th><td>clips/a/truth.json</td>",
        "<th>clip</th><td>a</td>",
        'alt="map"',
    ):
        assert text in html, text
    from html import escape

    for name, _, meaning in METRICS:  # each metric with its line of explanation
        assert f"<td>{name}</td>" in html and f"<td>{escape(meaning)}</td>" in html
    graph = cv2.cvtColor(cv2.imread(str(tmp_path / "result_graph.png")), cv2.COLOR_BGR2RGB).reshape(-1, 3).astype(int)
    import matplotlib.colors

    purple = np.array(matplotlib.colors.to_rgb(UNSCORED_COLOUR)) * 255
    shown = int((np.abs(graph - purple).sum(axis=1) < 30).sum())
    assert shown >= 4 * 15  # three detections and the legend's marker in a colour of their own (measured: 83 px)
