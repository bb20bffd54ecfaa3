"""opal calibrate on chessboard views rendered through the synthetic pair's known lens model."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from opal.app.cli import main
from opal.app.config import load_config
from opal.calibration import calibrate_chessboard, load_calibration
from opal.synth.chessboard import render_chessboard_views
from opal.synth.generate import stereo_calibration

CONFIG = load_config()
TRUE = stereo_calibration(CONFIG.camera, CONFIG.synth)


@pytest.fixture(scope="module")
def boards(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("boards")
    assert main(["synth", "chessboard", "--out", str(out)]) == 0
    return out


def test_calibrate_recovers_focal_within_1_percent_and_baseline_within_1_mm(boards: Path, tmp_path: Path, capsys):
    out = tmp_path / "calibration.yaml"
    code = main(
        [
            "calibrate",
            "--left",
            str(boards / "left/*.png"),
            "--right",
            str(boards / "right/*.png"),
            "--board",
            "9x6",
            "--square-m",
            "0.025",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    found = load_calibration(out)
    for K, K_true in ((found.K_left, TRUE.K_left), (found.K_right, TRUE.K_right)):
        assert abs(K[0, 0] / K_true[0, 0] - 1) < 0.01 and abs(K[1, 1] / K_true[1, 1] - 1) < 0.01
    assert abs(found.baseline_m - TRUE.baseline_m) < 0.001
    assert abs(found.dist_left[0] - TRUE.dist_left[0]) < 0.01
    assert found.reprojection_error_px <= 0.2 and "RMS" in printed


def test_calibrate_refuses_rms_above_limit_unless_forced(tmp_path: Path):
    pairs = render_chessboard_views(TRUE, views=6, noise=1.0, seed=1)
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    for i, (left, right) in enumerate(pairs):
        # a right camera that moved between views: no single R, T fits them all
        shift = np.float32([[1, 0, rng.uniform(-3, 3)], [0, 1, rng.uniform(-3, 3)]])
        right = cv2.warpAffine(right, shift, (right.shape[1], right.shape[0]), borderMode=cv2.BORDER_REPLICATE)
        cv2.imwrite(str(tmp_path / "left" / f"{i:02d}.png"), left)
        cv2.imwrite(str(tmp_path / "right" / f"{i:02d}.png"), right)
    args = [
        "calibrate",
        "--left",
        str(tmp_path / "left/*.png"),
        "--right",
        str(tmp_path / "right/*.png"),
        "--board",
        "9x6",
        "--square-m",
        "0.025",
        "--out",
        str(tmp_path / "cal.yaml"),
    ]
    assert main(args) == 1 and not (tmp_path / "cal.yaml").exists()
    assert main([*args, "--force"]) == 0 and (tmp_path / "cal.yaml").exists()


def test_calibrate_bad_inputs_are_clear_errors(tmp_path: Path, capsys):
    assert (
        main(
            [
                "calibrate",
                "--left",
                str(tmp_path / "none*.png"),
                "--right",
                "x",
                "--board",
                "9x6",
                "--square-m",
                "0.025",
                "--out",
                str(tmp_path / "c.yaml"),
            ]
        )
        == 2
    )
    assert "no file matches" in capsys.readouterr().err
    assert (
        main(["calibrate", "--left", "a", "--right", "b", "--board", "nine", "--square-m", "0.025", "--out", "c.yaml"])
        == 2
    )
    assert "COLSxROWS" in capsys.readouterr().err


def test_calibrate_chessboard_without_boards_raises():
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(ValueError, match="found in both images of only 0"):
        calibrate_chessboard([(blank, blank)] * 3, board=(9, 6), square_m=0.025, mount=TRUE.mount)
