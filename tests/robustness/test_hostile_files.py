"""Hostile files given to the commands, on real files (issue 26): every one a clear line naming
the file and the problem, never its contents, never a traceback, within a bounded time and
memory; and a resume that loses no report line whatever the moment it is killed."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opal.app.cli import main
from opal.app.config import load_config
from opal.app.runtime import run_clip
from opal.clip import decode_image, open_clip, read_frame_times, read_imu, read_odometry, read_truth
from opal.config_loader import ConfigError
from opal.safe_io import json_shape, loads_json, loads_yaml
from opal.status import FrameError, InputError
from tests.helpers import SMALL_SIZE, write_clip
from tests.robustness.attacks import (
    BILLION_LAUGHS,
    KILL_AT_FIRST_WRITE,
    billion_laughs_value,
    png_bomb,
)

CONFIG = load_config()
SECRET = "root:x:0:0:THE-SECRET-LINE:/root:/bin/bash"
CLIP_FILES = ("clip.yaml", "calibration.yaml", "frames.csv", "odometry.csv", "imu.csv", "truth.json", "left/000000.png")
MEMORY_MARGIN_KB = 50 * 1024


@contextmanager
def deadline(seconds: int):
    """Turn a hang (a FIFO read) into a failure instead of a stuck test run."""

    def expire(*_):
        raise TimeoutError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _inspect(clip: Path, capsys, *extra: str) -> tuple[int, str]:
    with deadline(20):
        code = main(["inspect", str(clip), "--frames", *extra])
    out, err = capsys.readouterr()
    return code, out + err


@pytest.mark.parametrize("name", CLIP_FILES)
@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "link_to_a_secret", "folder"])
def test_inspect_a_clip_file_that_is_no_regular_file_or_another_file_says_so_in_one_line(
    small_clip: Path, tmp_path: Path, capsys, name: str, kind: str
):
    target = small_clip / name
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "dev_zero":
        target.symlink_to("/dev/zero")
    elif kind == "link_to_a_secret":
        secret = tmp_path / "passwd"
        secret.write_text(SECRET + "\n" + SECRET + "\n")
        target.symlink_to(secret)
    else:
        target.mkdir()
    code, printed = _inspect(small_clip, capsys)
    assert code in (1, 2), printed
    problem = next(
        line
        for line in printed.splitlines()
        if name in line and ("error" in line or "UNUSABLE" in line or "code 20" in line)
    )
    assert "THE-SECRET-LINE" not in printed and "Traceback" not in printed
    if kind in ("fifo", "dev_zero", "folder"):
        assert "not a regular file" in problem or "is a folder" in problem, problem


@pytest.mark.parametrize("where", ["clip.yaml", "calibration.yaml", "config"])
def test_a_billion_laughs_is_refused_before_it_is_expanded(small_clip: Path, tmp_path: Path, capsys, where: str):
    extra: list[str] = []
    if where == "clip.yaml":
        text = (small_clip / "clip.yaml").read_text().replace("name: small", "name: *i")
        (small_clip / "clip.yaml").write_text(BILLION_LAUGHS + text)
    elif where == "calibration.yaml":
        with open(small_clip / "calibration.yaml", "a") as handle:
            handle.write(f"reprojection_error_px: {billion_laughs_value()}\n")
    else:
        config = tmp_path / "site.yaml"
        config.write_text(f"camera:\n  image_width_px: {billion_laughs_value()}\n")
        extra = ["--config", str(config)]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    code, printed = _inspect(small_clip, capsys, *extra)
    assert code == 2 and "more than 10000 YAML values once aliases are expanded" in printed, printed
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < MEMORY_MARGIN_KB


def test_a_clip_over_its_row_limit_is_refused_naming_the_limit(small_clip: Path, capsys):
    rows = "".join(f"{i},{0.5 * i}\n" for i in range(20))
    (small_clip / "frames.csv").write_text("frame,t_s\n" + rows)
    code, printed = _inspect(small_clip, capsys, "--set", "limits.max_clip_frames=10")
    assert code == 2 and "frames.csv: line 12: more than 10 rows (limits.max_clip_frames)" in printed, printed
    (small_clip / "frames.csv").write_text("frame,t_s\n" + rows * 50)  # over the bytes 10 rows can take
    code, printed = _inspect(small_clip, capsys, "--set", "limits.max_clip_frames=10")
    assert code == 2 and "over the limit of 880 (limits.max_clip_frames: 10 rows)" in printed, printed


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[" * 100_000 + "]" * 100_000, r"JSON nested 100000 deep, the limit is 32"),
        ('{"format": "opal-truth/1", "rocks": [], "frames": [], "x": NaN}', r"NaN is not a number JSON may hold"),
        ('{"format": "opal-truth/1", "rocks": [], "frames": [], "x": 1e999}', r"number 1e999 is beyond a float"),
    ],
)
def test_read_truth_deep_or_unstorable_json_names_the_file(tmp_path: Path, text: str, match: str):
    path = tmp_path / "truth.json"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_truth(path)
    assert str(info.value).startswith(str(path))


@pytest.mark.parametrize(
    ("name", "reader", "rows", "match"),
    [
        ("odometry.csv", read_odometry, "0,0,0\n0.05,1e300,0\n", r"line 3: 1e\+300 leg revolutions are beyond"),
        ("odometry.csv", read_odometry, "0,0,0\n0.05,3,0\n", r"line 3: the legs turned 3 revolutions in 0.05 s"),
        ("odometry.csv", read_odometry, "1e300,0,0\n", r"line 2: t_s 1e\+300 is beyond any clock"),
        ("imu.csv", read_imu, "0,100,0,0,0,0,1.62\n", r"line 2: a gyro rate of 100 rad/s is beyond its full scale"),
        ("imu.csv", read_imu, "0,0,0,0,0,0,1e4\n", r"line 2: an acceleration of 10000 m/s2 is beyond"),
        ("frames.csv", read_frame_times, "0,0.0\n1000000,1.0\n", r"line 3: frame 1000000 is 1000000 frames after"),
        ("frames.csv", read_frame_times, "0,0.0\n1,100000.0\n", r"line 3: t_s 100000 is 100000 s after the last"),
    ],
)
def test_log_readers_refuse_rows_no_sensor_gives(tmp_path: Path, name: str, reader, rows: str, match: str):
    header = {"odometry.csv": "t_s,left_rev,right_rev", "imu.csv": "t_s,gx,gy,gz,ax,ay,az", "frames.csv": "frame,t_s"}[
        name
    ]
    path = tmp_path / name
    path.write_text(f"{header}\n{rows}")
    with pytest.raises(InputError, match=match):
        reader(path)


def test_decode_image_refuses_a_bomb_from_its_header_without_decoding_it():
    bomb = png_bomb(8000, 8000, level=1)  # 64 MB decoded
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(
        FrameError, match=r"image is 8000x8000, expected 64x48 \(read from its header; not decoded\)"
    ) as info:
        decode_image(bomb, "bomb.png", SMALL_SIZE)
    assert info.value.code == 20
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 32 * 1024


def test_a_frame_error_keeps_no_decoded_array_alive(small_clip: Path):
    # a gray + alpha PNG of the right size passes its header and is refused once decoded: the
    # error handed on holds no traceback (whose frames hold the decoded array)
    (small_clip / "left" / "000001.png").write_bytes(png_bomb(*SMALL_SIZE, channels=2))
    with open_clip(small_clip) as clip:
        errors = [pair for _, _, pair in clip.iter_pairs() if isinstance(pair, FrameError)]
    assert len(errors) == 1 and errors[0].__traceback__ is None


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(alphabet='[]{}",\\ab', max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=40,
)


def _depth(value) -> int:
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    return 0


def _values(value) -> int:
    if isinstance(value, list):
        return 1 + sum(_values(v) for v in value)
    if isinstance(value, dict):
        return 1 + sum(_values(v) for v in value.values())
    return 1


@FUZZ
@given(value=json_values)
def test_json_shape_is_the_true_depth_and_bounds_the_values(value):
    depth, elements = json_shape(json.dumps(value).encode())
    assert depth == _depth(value)
    assert elements >= _values(value)


@FUZZ
@given(data=st.binary(max_size=300))
def test_loaders_of_any_bytes_give_a_value_or_one_clear_error(data):
    for load in (
        lambda d: loads_json(d, source="x.json", max_depth=32, max_elements=1000),
        lambda d: loads_yaml(d, source="x.yaml", max_depth=32, max_nodes=1000),
    ):
        try:
            load(data)
        except InputError as exc:
            assert str(exc).startswith("x.") and "\n" not in str(exc)
    try:
        decode_image(data, "x.png", SMALL_SIZE)
    except FrameError as exc:
        assert exc.code == 20 and str(exc).startswith("x.png")


@FUZZ
@given(text=st.text(alphabet="&*ab:[]{}, \n-", max_size=120))
def test_yaml_anchors_and_aliases_in_any_arrangement_give_a_value_or_one_clear_error(text):
    try:
        loads_yaml(text, source="x.yaml", max_depth=8, max_nodes=200)
    except InputError as exc:
        assert str(exc).startswith("x.yaml")


# -- resume ------------------------------------------------------------------------------------


@pytest.fixture
def finished_run(tmp_path: Path) -> dict:
    clip = write_clip(tmp_path / "clip", n_frames=12)
    out = tmp_path / "out"
    report = out / "report.jsonl"
    run_clip(clip, CONFIG, report)
    return {"clip": clip, "out": out, "report": report, "lines": report.read_text().splitlines()}


def _frames(report: Path) -> list[int]:
    return [json.loads(line)["frame"] for line in report.read_text().splitlines()]


def test_resume_killed_while_it_rewrites_the_report_loses_no_line(finished_run: dict, tmp_path: Path):
    killer = tmp_path / "kill_at_first_write.py"
    killer.write_text(KILL_AT_FIRST_WRITE)
    report = finished_run["report"]
    killed = subprocess.run(
        [
            sys.executable,
            str(killer),
            str(finished_run["out"]),
            "run",
            str(finished_run["clip"]),
            "--report",
            str(report),
            "--quiet",
            "--resume",
        ],
        capture_output=True,
        timeout=120,
    )
    assert killed.returncode == -signal.SIGKILL  # killed at its first write beside the report
    assert report.read_text().splitlines() == finished_run["lines"]  # the old report, whole
    run_clip(finished_run["clip"], CONFIG, report, resume=True)
    assert _frames(report) == list(range(12))


def test_resume_with_a_torn_checkpoint_gives_one_clear_line(finished_run: dict, capsys):
    state = finished_run["out"] / "report.jsonl.state.json"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    code = main(["run", str(finished_run["clip"]), "--report", str(finished_run["report"]), "--quiet", "--resume"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "report.jsonl.state.json: cannot resume from this checkpoint (not valid JSON" in err[0]
    assert finished_run["report"].read_text().splitlines() == finished_run["lines"]


def test_resume_refuses_a_report_missing_lines_the_checkpoint_counts(finished_run: dict):
    report = finished_run["report"]
    report.write_text("\n".join(finished_run["lines"][1:]) + "\n")  # frame 0's line lost
    with pytest.raises(
        InputError,
        match=r"report\.jsonl: lacks 1 of the 12 lines up to the checkpoint's frame 11 "
        r"\(the first: frame 0\); run without --resume",
    ):
        run_clip(finished_run["clip"], CONFIG, report, resume=True)
    assert report.read_text().splitlines() == finished_run["lines"][1:]  # left as it was


def test_load_config_that_is_a_fifo_is_one_clear_error(tmp_path: Path):
    path = tmp_path / "site.yaml"
    os.mkfifo(path)
    with deadline(10), pytest.raises(ConfigError, match=r"site\.yaml: not a regular file \(a FIFO\)"):
        load_config(path)


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("- 64\n- 48", "- 30000\n- 30000", r"clip\.yaml: image_size 30000x30000 is more than 8388608 pixels"),
        ("fps: 2.0", "fps: 1000000.0", r"clip\.yaml: fps 1e\+06 is more than the camera's 120"),
    ],
)
def test_open_clip_metadata_no_camera_has_names_the_limit(small_clip: Path, old: str, new: str, match: str):
    path = small_clip / "clip.yaml"
    assert old in path.read_text()
    path.write_text(path.read_text().replace(old, new))
    with pytest.raises(InputError, match=match):
        open_clip(small_clip)
