"""opal run: a report a frame, bad frames reported and passed over, lean imports, resumable."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from opal.app.cli import main
from opal.app.config import load_config
from opal.app.runtime import run_clip
from opal.clip import read_truth

CONFIG = load_config()
REPORT_KEYS = {"frame", "t_s", "status", "code", "message", "closest", "zone", "corridor_verified_m", "detections",
               "tracks", "pose", "timing_ms"}
SEVERITY = {"clear": 0, "stop": 1, "danger": 2, "blind": 3}


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def faulty(rendered_clip):
    return rendered_clip("two_rocks_in_line", ("drop@3", "corrupt@5", "sky_glitch@7", "odometry_gap@9"), 14)


def test_run_reports_every_frame_with_the_design_fields(faulty, tmp_path: Path, capsys):
    report = tmp_path / "report.jsonl"
    assert main(["run", str(faulty), "--report", str(report), "--quiet"]) == 0
    lines = _lines(report)
    assert [r["frame"] for r in lines] == list(range(14))
    assert all(set(r) == REPORT_KEYS for r in lines)
    by_frame = {r["frame"]: r for r in lines}
    assert by_frame[3]["code"] == 20 and by_frame[3]["status"] == "error"  # dropped
    assert by_frame[5]["code"] == 20 and by_frame[5]["message"]  # truncated PNG
    assert by_frame[9]["code"] == 12 and by_frame[9]["status"] == "degraded"  # no odometry
    assert by_frame[0]["zone"] in SEVERITY  # a usable first frame: not unknown
    assert all(r["closest"] is None or r["closest"]["track_id"] in {t["id"] for t in r["tracks"]} for r in lines)
    assert "14 frames" in capsys.readouterr().out


def test_run_zone_is_unknown_until_a_usable_frame(tmp_path: Path, faulty):
    import shutil

    clip = tmp_path / "clip"
    shutil.copytree(faulty, clip)
    for side in ("left", "right"):
        (clip / side / "000000.png").unlink()
    report = tmp_path / "r.jsonl"
    run_clip(clip, CONFIG, report)
    assert _lines(report)[0]["zone"] == "unknown"


def test_run_imports_none_of_the_offline_libraries(faulty, tmp_path: Path):
    code = ("import sys; from opal.app.cli import main; "
            f"main(['run', {str(faulty)!r}, '--report', {str(tmp_path / 'r.jsonl')!r}, '--quiet']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('open3d', 'matplotlib', 'av', 'rosbags', 'rerun')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


@pytest.mark.slow
def test_run_killed_mid_clip_resumes_with_the_same_confirmed_rocks(rendered_clip, tmp_path: Path):
    clip = rendered_clip("two_rocks_in_line")
    whole = tmp_path / "whole.jsonl"
    run_clip(clip, CONFIG, whole)
    report = tmp_path / "killed.jsonl"
    args = [sys.executable, "-m", "opal.app.cli", "run", str(clip), "--report", str(report), "--quiet",
            "--set", "map.checkpoint_every_frames=3"]
    process = subprocess.Popen(args)
    deadline = time.time() + 300
    while time.time() < deadline and (not report.exists() or len(report.read_text().splitlines()) < 20):
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert main(["run", str(clip), "--report", str(report), "--resume", "--quiet",
                 "--set", "map.checkpoint_every_frames=3"]) == 0
    resumed, reference = _lines(report), _lines(whole)
    assert [r["frame"] for r in resumed] == [r["frame"] for r in reference]

    def confirmed(lines):
        return [sorted((t["id"], tuple(round(v, 2) for v in t["position_m"])) for t in r["tracks"]
                       if t["state"] != "tentative") for r in lines]

    assert confirmed(resumed)[-1] == confirmed(reference)[-1]


@pytest.mark.slow
def test_deviating_path_rock_out_of_view_keeps_the_zone(rendered_clip, tmp_path: Path):
    clip = rendered_clip("deviating_path")
    report = tmp_path / "dev.jsonl"
    run_clip(clip, CONFIG, report)
    truth = read_truth(clip / "truth.json")
    lines = _lines(report)
    out_of_view = [r for r in lines if r["closest"] is not None and not r["closest"]["in_view"]]
    assert out_of_view, "the rock never left the view"
    for frame, r in zip(truth.frames, lines):
        if frame.zone in ("danger", "blind"):
            assert r["zone"] != "clear" and SEVERITY[r["zone"]] >= SEVERITY["danger"], (frame.frame, r["zone"])


def test_run_a_side_by_side_video_with_its_calibration_and_logs(tmp_path: Path, capsys):
    from opal.clip import StereoLayout
    from opal.synth.generate import SynthSettings, synthesize_clip

    clip = tmp_path / "recorded"
    synthesize_clip("two_rocks_in_line", clip, SynthSettings(frames=4, layout=StereoLayout.SIDE_BY_SIDE),
                    camera=CONFIG.camera, synth=CONFIG.synth, zones=CONFIG.zones,
                    obstacle_height_m=CONFIG.classify.obstacle_height_m)
    video, calibration = clip / "stereo.mp4", clip / "calibration.yaml"
    report = tmp_path / "video.jsonl"
    assert main(["run", str(video), "--calibration", str(calibration), "--odometry", str(clip / "odometry.csv"),
                 "--imu", str(clip / "imu.csv"), "--report", str(report), "--quiet"]) == 0
    assert [r["code"] for r in _lines(report)] == [0, 0, 0, 0]
    bare = tmp_path / "bare.jsonl"
    assert main(["run", str(video), "--calibration", str(calibration), "--report", str(bare), "--quiet"]) == 0
    lines = _lines(bare)
    assert all(r["code"] == 12 and "no odometry" in r["message"] for r in lines)
    assert main(["run", str(video), "--report", str(bare), "--quiet"]) == 2
    assert "needs --calibration" in capsys.readouterr().err


def test_run_without_tracking_is_the_memoryless_baseline(faulty, tmp_path: Path):
    report = tmp_path / "baseline.jsonl"
    assert main(["run", str(faulty), "--report", str(report), "--no-tracking", "--quiet"]) == 0
    lines = _lines(report)
    assert len(lines) == 14 and all(r["tracks"] == [] for r in lines)
    assert all(d["track_id"] is None for r in lines for d in r["detections"])
    assert any(r["closest"] is not None and r["closest"]["track_id"] is None for r in lines)


def test_run_resume_refuses_the_checkpoint_of_another_clip(small_clip: Path, tmp_path: Path, capsys):
    from tests.helpers import write_clip

    report = tmp_path / "r.jsonl"
    assert main(["run", str(small_clip), "--report", str(report), "--quiet"]) == 0
    assert main(["run", str(small_clip), "--report", str(report), "--resume", "--quiet"]) == 0  # its own: fine
    assert "(resumed after frame 3)" in capsys.readouterr().out
    other = write_clip(tmp_path / "other", n_frames=5)  # also named "small": its content differs
    assert main(["run", str(other), "--report", str(report), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{report}.state.json: is the checkpoint of clip 'small' (" in err
    assert "not of 'small' (" in err and "run without --resume" in err


def test_run_without_odometry_csv_says_so_in_every_report_line(faulty, tmp_path: Path, capsys):
    import shutil

    clip = tmp_path / "clip"
    shutil.copytree(faulty, clip)
    (clip / "odometry.csv").unlink()
    (clip / "frames.csv").write_text("\n".join((clip / "frames.csv").read_text().splitlines()[:4]) + "\n")  # 3 frames
    report = tmp_path / "r.jsonl"
    assert main(["run", str(clip), "--report", str(report), "--quiet"]) == 0
    printed = capsys.readouterr().out
    note = f"no odometry ({clip / 'odometry.csv'} absent): tracking in the rover frame, the pose held at the start"
    assert f"{note}; every frame reports code 12" in printed
    assert [(r["code"], r["message"]) for r in _lines(report)] == [(12, note)] * 3
