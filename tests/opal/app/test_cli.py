from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import yaml

from opal import __version__
from opal.app.cli import main


def test_main_version(capsys):
    with pytest.raises(SystemExit, match="^0$"):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"opal {__version__}"


def test_main_no_command_prints_help(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "usage: opal" in out and "inspect" in out and "config" in out


@pytest.mark.parametrize("command", ["config", "inspect", "synth", "export", "run", "reconstruct"])
def test_every_command_help_has_an_example(capsys, command):
    with pytest.raises(SystemExit, match="^0$"):
        main([command, "--help"])
    assert "example:" in capsys.readouterr().out


def test_config_prints_effective_yaml(capsys):
    assert main(["config", "--set", "stereo.block_size=7"]) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert data["stereo"]["block_size"] == 7
    assert data["zones"]["stop_m"] == pytest.approx(0.534)


def test_config_bad_value_is_one_line_exit_2(capsys, tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("roi:\n  horizon_margin_px: -3\n")
    assert main(["config", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "roi.horizon_margin_px: must be >= 0" in err and "bad.yaml" in err


def test_inspect_good_clip(capsys, small_clip: Path):
    assert main(["inspect", str(small_clip), "--frames"]) == 0
    out = capsys.readouterr().out
    assert "4 frames" in out and "4 readable, 0 unreadable" in out


def test_inspect_corrupt_frame_reports_code_20(capsys, small_clip: Path):
    (small_clip / "right" / "000003.png").write_bytes(b"not a png")
    assert main(["inspect", str(small_clip), "--frames"]) == 1
    out = capsys.readouterr().out
    assert "frame 3: code 20:" in out and "3 readable, 1 unreadable" in out


def test_inspect_unusable_log_reported(capsys, small_clip: Path):
    (small_clip / "imu.csv").write_text("t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n")
    assert main(["inspect", str(small_clip)]) == 1
    assert "imu.csv       UNUSABLE:" in capsys.readouterr().out


def test_inspect_missing_clip_one_line_exit_2(capsys, tmp_path: Path):
    assert main(["inspect", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.strip().endswith("nowhere: clip folder not found") and err.count("\n") == 1
    assert err.count(str(tmp_path / "nowhere")) == 1  # the path said once


def test_console_script_runs():
    exe = shutil.which("opal", path=str(Path(sys.executable).parent))
    assert exe is not None, "the console script 'opal' is not installed beside this python"
    result = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
    assert result.returncode == 0 and result.stdout.startswith("opal ")


def test_synth_list(capsys):
    assert main(["synth", "--list"]) == 0
    out = capsys.readouterr().out
    assert "two_rocks_in_line" in out and "faults: sky_glitch" in out


def test_synth_writes_clip_and_preview(capsys, tmp_path: Path):
    small = ["--set", "camera.image_width_px=160", "--set", "camera.image_height_px=120"]
    out = tmp_path / "clip"
    assert main(["synth", "pass_rock", "--out", str(out), "--frames", "3", "--preview", *small]) == 0
    bar = capsys.readouterr().err
    assert "/3 [" in bar and "0frame [" not in bar  # the bar knows its total from the start
    assert (out / "truth.json").is_file() and (out / "left" / "000002.png").is_file()
    sheet = cv2.imread(str(tmp_path / "clip" / "preview.png"))
    assert sheet is not None and sheet.shape[1] > 4 * 160
    # the folder is not overwritten without --force
    assert main(["synth", "pass_rock", "--out", str(out), "--frames", "3", *small]) == 2
    assert "exists and is not empty (use --force" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["synth", "moonscape", "--out", "x"], "unknown scenario"),
        (["synth", "pass_rock"], "--out DIR is required"),
        (["synth", "pass_rock", "--out", "{tmp}/y", "--faults", "rain"], "unknown fault 'rain'"),
        (["synth", "pass_rock", "--out", "{tmp}/z", "--frames", "0"], "must be >= 1"),
    ],
)
def test_synth_bad_arguments_one_line_exit_2(capsys, tmp_path: Path, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_synth_quiet_shows_no_progress_bar(capsys, tmp_path: Path):
    small = ["--set", "camera.image_width_px=160", "--set", "camera.image_height_px=120"]
    assert main(["synth", "pass_rock", "--out", str(tmp_path / "clip"), "--frames", "1", "--quiet", *small]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "pass_rock: 1 frames" in captured.out


def test_progress_bar_starts_with_its_total(capsys):
    from opal.app.progress import progress_bar

    bar, progress = progress_bar("work")
    with bar:
        for done in range(4):
            progress(done, 3)
    err = capsys.readouterr().err
    assert "| 0/3 [" in err and "0frame [" not in err  # measured before: "work: 0frame [00:00, ?frame/s]"


def test_inspect_frames_csv_shorter_than_the_images(capsys, small_clip: Path):
    lines = (small_clip / "frames.csv").read_text().splitlines()
    (small_clip / "frames.csv").write_text("\n".join(lines[:3]) + "\n")  # frames 0 and 1 of 4
    assert main(["inspect", str(small_clip)]) == 1
    out = capsys.readouterr().out
    assert "frames.csv lists 2 frames; 2 more image pairs are not in it (2, 3): they are never read" in out
