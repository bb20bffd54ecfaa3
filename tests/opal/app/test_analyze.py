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
    assert html.count("data:image/png;base64,") == 4 and "MOTA" in html and "MOTA" in printed
    for name in ("result_graph.png", "distance_error.png", "zone_confusion.png", "track_timeline.png"):
        assert (out / name).stat().st_size > 1000
    _renders_in_chromium(out / "report.html", tmp_path / "screen.png")


def _renders_in_chromium(html: Path, screenshot: Path) -> None:
    """Open the page in headless Chromium; its pictures must be drawn (coloured plot pixels)."""
    import shutil
    import subprocess

    import cv2
    import numpy as np

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium (bin/ensure-env installs it when it can)")
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1000,3200",
                    f"--screenshot={screenshot}", html.resolve().as_uri()],
                   check=True, capture_output=True, timeout=120)
    image = cv2.imread(str(screenshot))
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    coloured = (hsv[..., 1] > 100) & (hsv[..., 2] > 80)
    assert coloured.mean() > 0.001, "the report's pictures did not render"  # measured: 0.0034 drawn, 0.00004 broken


def test_analyze_a_file_that_is_no_report_is_a_clear_error(tmp_path: Path, capsys):
    bad = tmp_path / "report.jsonl"
    bad.write_text('{"frame": 0}\nnot json\n')
    truth = tmp_path / "truth.json"
    from tests.helpers import make_truth
    from opal.clip import write_truth

    write_truth(make_truth(2), truth)
    assert main(["analyze", str(bad), "--truth", str(truth), "--out", str(tmp_path / "a")]) == 2
    assert "line 1 is not a report line" in capsys.readouterr().err


def test_score_map_cells_and_rock_errors():
    import numpy as np

    from opal.app.analyze import score_map
    from opal.clip import Truth, TruthFrame, TruthRock

    frames = tuple(TruthFrame(frame=i, t_s=float(i), T_world_rover=np.eye(4), rocks=(), closest=None, zone="clear")
                   for i in range(2))
    truth = Truth(rocks=(TruthRock(id=1, center_m=(1.0, 0.0, 0.1), size_m=(0.3, 0.3, 0.2), yaw_rad=0.0),),
                  frames=frames)
    exact = {"rocks": [{"id": 4, "center_m": [1.0, 0.0, 0.1], "size_m": [0.3, 0.3, 0.2], "height_m": 0.21}]}
    scored = score_map(exact, truth, obstacle_height_m=0.03)
    assert scored["rock_cell_f1"] == 1.0 and scored["height_ok_share"] == 1.0
    assert scored["rocks"][0]["track_id"] == 4 and abs(scored["rocks"][0]["height_error_m"] - 0.01) < 1e-9
    moved = {"rocks": [{"id": 4, "center_m": [0.0, 1.0, 0.1], "size_m": [0.3, 0.3, 0.2], "height_m": 0.2}]}
    scored = score_map(moved, truth, obstacle_height_m=0.03)
    assert scored["rock_cell_f1"] == 0.0 and scored["rocks"] == []
