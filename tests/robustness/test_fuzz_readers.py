"""Fuzzed inputs to every reader: a clear error naming the file, or a result, never anything else."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opal.app.config import load_config
from opal.app.report import read_reports
from opal.app.runtime import Runtime
from opal.calibration import load_calibration
from opal.clip import open_clip, read_imu, read_odometry, read_truth
from opal.config_loader import ConfigError
from opal.status import FrameError, InputError
from tests.helpers import make_calibration, write_clip

RUNTIME = Runtime(make_calibration(), load_config())
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
text = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=400)
json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=30,
)
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**6), 10**6), st.text(max_size=6))


def _csv_text(header: str, rows: list[list]) -> str:
    return header + "\n" + "\n".join(",".join(str(v) for v in row) for row in rows) + "\n"


@FUZZ
@given(
    rows=st.lists(st.lists(numbers, min_size=0, max_size=4), max_size=12),
    header=st.sampled_from(["t_s,left_rev,right_rev", "t_s,left_rev", "x,y,z", ""]),
)
def test_odometry_csv(tmp_path: Path, rows, header):
    path = tmp_path / "odometry.csv"
    path.write_text(_csv_text(header, rows))
    try:
        log = read_odometry(path)
    except InputError as exc:
        assert str(path) in str(exc)
        return
    assert np.all(np.diff(log.t_s) > 0) and np.all(np.isfinite(log.left_rev))


@FUZZ
@given(rows=st.lists(st.lists(numbers, min_size=7, max_size=7), max_size=8))
def test_imu_csv(tmp_path: Path, rows):
    path = tmp_path / "imu.csv"
    path.write_text(_csv_text("t_s,gx,gy,gz,ax,ay,az", rows))
    try:
        read_imu(path)
    except InputError as exc:
        assert str(path) in str(exc)


@FUZZ
@given(content=text)
def test_calibration_yaml_text(tmp_path: Path, content):
    path = tmp_path / "calibration.yaml"
    path.write_text(content)
    with pytest.raises(InputError, match="calibration.yaml"):
        load_calibration(path)


@FUZZ
@given(data=json_values)
def test_truth_json(tmp_path: Path, data):
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="truth.json"):
        read_truth(path)


@FUZZ
@given(content=text)
def test_config_yaml(tmp_path: Path, content):
    path = tmp_path / "site.yaml"
    path.write_text(content)
    try:
        load_config(path)
    except ConfigError as exc:
        assert "site.yaml" in str(exc) or "--set" in str(exc)


@FUZZ
@given(data=json_values)
def test_checkpoint_json(tmp_path: Path, data):
    path = tmp_path / "state.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="state.json"):
        RUNTIME.load(path)


@FUZZ
@given(lines=st.lists(text, min_size=1, max_size=4))
def test_report_jsonl(tmp_path: Path, lines):
    path = tmp_path / "report.jsonl"
    path.write_text("\n".join(line.replace("\n", " ") for line in lines))
    try:
        read_reports(path)
    except ValueError as exc:
        assert "report.jsonl" in str(exc)


@pytest.fixture(scope="module")
def clip_template(tmp_path_factory) -> Path:
    return write_clip(tmp_path_factory.mktemp("fuzz") / "clip")


@FUZZ
@given(data=st.binary(max_size=300), keep=st.integers(0, 2000))
def test_png_bytes_give_a_frame_error(tmp_path: Path, clip_template: Path, data, keep):
    clip = tmp_path / "clip"
    if clip.exists():
        shutil.rmtree(clip)
    shutil.copytree(clip_template, clip)
    png = clip / "left" / "000001.png"
    png.write_bytes(png.read_bytes()[:keep] + data if keep else data)
    with open_clip(clip) as opened:
        try:
            pair = opened.read_pair(1)
        except FrameError as exc:
            assert exc.code == 20 and "000001.png" in str(exc)
            return
        assert pair.left.dtype == np.uint8
