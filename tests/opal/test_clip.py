from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opal.clip import (
    ClipInfo,
    ClipWriter,
    StereoLayout,
    open_clip,
    read_frame_times,
    read_imu,
    read_odometry,
    read_truth,
    truth_to_dict,
)
from opal.status import FrameError, InputError, StatusCode
from tests.helpers import SMALL_SIZE, make_calibration, make_truth, random_images, write_clip


def test_clip_pairs_round_trip_is_identical(tmp_path: Path):
    path = write_clip(tmp_path / "clip", n_frames=4)
    images = random_images(8)
    with open_clip(path) as clip:
        assert len(clip) == 4
        assert clip.info.stereo is StereoLayout.PAIRS
        for i in range(4):
            pair = clip.read_pair(i)
            np.testing.assert_array_equal(pair.left, images[2 * i])
            np.testing.assert_array_equal(pair.right, images[2 * i + 1])
            assert pair.t_s == pytest.approx(0.5 * i)
        np.testing.assert_array_equal(clip.calibration.K_left, make_calibration().K_left)
        odo = clip.read_odometry()
        t = np.arange(0, 2.0, 0.05)
        np.testing.assert_array_equal(odo.t_s, t)
        np.testing.assert_array_equal(odo.left_rev, 0.3 * t)
        imu = clip.read_imu()
        assert imu.gyro_rad_s.shape == (t.size, 3)
        assert truth_to_dict(clip.read_truth()) == truth_to_dict(make_truth(4))


def _write_side_by_side(path: Path, codec: str) -> list[np.ndarray]:
    w, h = SMALL_SIZE
    info = ClipInfo(name="sbs", fps=10.0, image_size=(w, h), stereo=StereoLayout.SIDE_BY_SIDE)
    yy, xx = np.mgrid[0:h, 0:w]
    images = [np.clip(128 + 60 * np.sin(xx / (5 + k)) * np.cos(yy / 7), 0, 255).astype(np.uint8) for k in range(6)]
    with ClipWriter(path, info, make_calibration(), video_codec=codec) as writer:
        for i in range(3):
            writer.write_pair(i, 0.1 * i, images[2 * i], images[2 * i + 1])
    return images


def test_clip_side_by_side_round_trip_is_identical(tmp_path: Path):
    images = _write_side_by_side(tmp_path / "sbs", "FFV1")
    with open_clip(tmp_path / "sbs") as clip:
        assert len(clip) == 3
        for i in (0, 2, 1):  # random access too
            pair = clip.read_pair(i)
            assert pair.left.shape == (48, 64, 3)
            np.testing.assert_array_equal(pair.left[..., 0], images[2 * i])
            np.testing.assert_array_equal(pair.right[..., 2], images[2 * i + 1])


def test_clip_side_by_side_lossy_mp4v_reads_back_close(tmp_path: Path):
    images = _write_side_by_side(tmp_path / "sbs", "mp4v")
    with open_clip(tmp_path / "sbs") as clip:
        pair = clip.read_pair(1)
    error = np.abs(pair.left[..., 0].astype(int) - images[2]).mean()
    assert error < 8.0, f"mean abs error {error:.2f} grey levels"


def test_clip_side_by_side_short_video_is_frame_error(tmp_path: Path):
    _write_side_by_side(tmp_path / "sbs", "FFV1")
    frames = tmp_path / "sbs" / "frames.csv"
    frames.write_text(frames.read_text() + "3,0.3\n")
    with open_clip(tmp_path / "sbs") as clip:
        results = list(clip.iter_pairs())
    assert isinstance(results[3][2], FrameError)
    assert "cannot be decoded" in str(results[3][2])


def test_clip_corrupt_png_is_frame_error_and_clip_goes_on(small_clip: Path):
    png = small_clip / "left" / "000001.png"
    png.write_bytes(png.read_bytes()[:40])  # truncated
    with open_clip(small_clip) as clip:
        results = list(clip.iter_pairs())
    assert [r[0] for r in results] == [0, 1, 2, 3]
    error = results[1][2]
    assert isinstance(error, FrameError)
    assert error.code is StatusCode.BAD_FRAME
    assert str(error) == f"{png}: truncated PNG (no end chunk)"
    assert all(not isinstance(r[2], FrameError) for i, r in enumerate(results) if i != 1)


def test_clip_missing_frame_file_is_frame_error(small_clip: Path):
    (small_clip / "right" / "000002.png").unlink()
    with open_clip(small_clip) as clip:
        with pytest.raises(FrameError, match=r"000002\.png: image file missing"):
            clip.read_pair(2)


def test_clip_wrong_image_size_is_frame_error(small_clip: Path):
    import cv2

    cv2.imwrite(str(small_clip / "left" / "000000.png"), np.zeros((10, 20), np.uint8))
    with open_clip(small_clip) as clip:
        with pytest.raises(FrameError, match=r"000000\.png: image is 20x10, expected 64x48"):
            clip.read_pair(0)


def test_open_clip_missing_folder(tmp_path: Path):
    with pytest.raises(InputError, match="clip folder not found"):
        open_clip(tmp_path / "nothing")


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("clip.yaml", None, r"clip\.yaml: not found"),
        ("clip.yaml", "format: opal-clip/0\n", r"clip\.yaml: format must be 'opal-clip/1'"),
        (
            "clip.yaml",
            "format: opal-clip/1\nname: x\nfps: 2\nimage_size: [64, 48]\nstereo: mono\n",
            r"clip\.yaml: stereo must be one of \['pairs', 'side_by_side'\], got a string of 4 characters",
        ),
        ("calibration.yaml", None, r"calibration\.yaml: calibration file not found"),
        ("frames.csv", None, r"frames\.csv: file not found"),
        (
            "frames.csv",
            "frame,t_s\n0,0.0\n1,0.5\n2,0.4\n",
            r"frames\.csv: line 4: t_s 0\.4 does not follow the last frame's 0\.5",
        ),
        ("frames.csv", "frame,t_s\n0,0.0\n1,nan\n", r"frames\.csv: line 3: t_s is not finite"),
        ("frames.csv", "frame,time\n0,0.0\n", r"frames\.csv: line 1: the header must be frame,t_s$"),
        ("frames.csv", "frame,t_s\n0,0.0,1\n", r"frames\.csv: line 2: expected 2 fields, got 3"),
        ("frames.csv", "frame,t_s\n0.5,0.0\n", r"frames\.csv: line 2: frame is not an integer"),
    ],
)
def test_open_clip_bad_file_gives_one_clear_line(small_clip: Path, name: str, content: str | None, match: str):
    target = small_clip / name
    if content is None:
        target.unlink()
    else:
        target.write_text(content)
    with pytest.raises(InputError, match=match) as info:
        open_clip(small_clip)
    assert "\n" not in str(info.value)


def test_open_clip_calibration_size_mismatch(small_clip: Path):
    path = small_clip / "clip.yaml"
    path.write_text(path.read_text().replace("- 64", "- 128"))
    with pytest.raises(InputError, match="image_size .* differs from clip.yaml"):
        open_clip(small_clip)


@pytest.mark.parametrize(
    ("reader", "text", "match"),
    [
        (read_odometry, "t_s,left_rev,right_rev\n0,0,0\n0.1,0.1,nan\n", r"line 3: right_rev is not finite"),
        (read_odometry, "t_s,left_rev,right_rev\n0.2,0,0\n0.1,0.1,0.1\n", r"line 3: t_s 0\.1 does not follow"),
        (read_odometry, "t_s,left,right\n", r"line 1: the header must be t_s,left_rev,right_rev$"),
        (read_odometry, "", r"empty file"),
        (read_imu, "t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,x\n", r"line 2: az is not a number$"),
        (read_imu, "t_s,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0\n", r"line 2: expected 7 fields, got 6"),
    ],
)
def test_log_readers_bad_rows_name_file_and_line(tmp_path: Path, reader, text: str, match: str):
    path = tmp_path / "log.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        reader(path)
    assert str(info.value).startswith(str(path))


def test_read_odometry_binary_file_is_clear_error(tmp_path: Path):
    path = tmp_path / "odometry.csv"
    path.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(InputError, match="odometry.csv: not a text file"):
        read_odometry(path)


def test_read_frame_times_header_only_gives_empty(tmp_path: Path):
    path = tmp_path / "frames.csv"
    path.write_text("frame,t_s\n")
    times = read_frame_times(path)
    assert times.frame.shape == (0,) and times.t_s.shape == (0,)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            {"format": "opal-truth/2", "rocks": [], "frames": []},
            r"format must be 'opal-truth/1', got a string of 12 characters",
        ),
        ({"rocks": []}, r"format must be 'opal-truth/1', got None"),
        ({"format": "opal-truth/1", "rocks": [{"id": 1}]}, r"missing key 'center_m'"),
        (
            {"format": "opal-truth/1", "rocks": [{"id": 1, "center_m": [0, 0], "size_m": [1, 1, 1], "yaw_rad": 0}]},
            r"rocks\[0\]\.center_m must be a list of 3 numbers",
        ),
        ([1, 2], r"truth must be a JSON object"),
    ],
)
def test_read_truth_bad_content(tmp_path: Path, data, match: str):
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=match):
        read_truth(path)


def test_read_truth_bad_zone_and_box(tmp_path: Path):
    data = truth_to_dict(make_truth(2))
    data["frames"][0]["zone"] = "red"
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="zone must be one of"):
        read_truth(path)
    data = truth_to_dict(make_truth(2))
    data["frames"][0]["rocks"][0]["box_px"] = [30, 20, 10, 40]
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"frames\[0\]\.rocks\[0\]\.box_px must have x1 > x0"):
        read_truth(path)


def test_read_truth_not_json(tmp_path: Path):
    path = tmp_path / "truth.json"
    path.write_text("{nope")
    with pytest.raises(InputError, match=r"truth\.json: not valid JSON \(line 1"):
        read_truth(path)


def test_clip_writer_refuses_non_empty_folder(small_clip: Path):
    info = ClipInfo(name="x", fps=1.0, image_size=SMALL_SIZE, stereo=StereoLayout.PAIRS)
    with pytest.raises(InputError, match="folder exists and is not empty"):
        ClipWriter(small_clip, info, make_calibration())


def test_clip_writer_dropped_frame_row_without_images(tmp_path: Path):
    info = ClipInfo(name="x", fps=1.0, image_size=SMALL_SIZE, stereo=StereoLayout.PAIRS)
    a, b = random_images(2)
    with ClipWriter(tmp_path / "c", info, make_calibration()) as writer:
        writer.write_pair(0, 0.0, a, b)
        writer.write_pair(1, 1.0, a, b, images=False)
    with open_clip(tmp_path / "c") as clip:
        assert len(clip) == 2
        with pytest.raises(FrameError, match="image file missing"):
            clip.read_pair(1)


csv_cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6), st.integers(-5, 5).map(str)
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    rows=st.lists(st.lists(csv_cell, min_size=0, max_size=5), max_size=8),
    header=st.sampled_from(["t_s,left_rev,right_rev", "t_s,left_rev", "frame,t_s", ""]),
)
def test_read_odometry_fuzzed_gives_log_or_input_error(tmp_path: Path, rows, header):
    path = tmp_path / "odometry.csv"
    path.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")
    try:
        log = read_odometry(path)
    except InputError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc)
    else:
        assert np.all(np.diff(log.t_s) > 0)
        assert np.all(np.isfinite(log.left_rev)) and np.all(np.isfinite(log.right_rev))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=300))
def test_read_frame_times_fuzzed_bytes_give_times_or_input_error(tmp_path: Path, data: bytes):
    path = tmp_path / "frames.csv"
    path.write_bytes(b"frame,t_s\n" + data)
    try:
        times = read_frame_times(path)
    except InputError as exc:
        assert str(exc).startswith(str(path))
    else:
        assert np.all(np.diff(times.frame) > 0) and np.all(np.diff(times.t_s) > 0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=0, max_size=400))
def test_read_pair_fuzzed_png_bytes_give_pair_or_frame_error(small_clip: Path, data: bytes):
    (small_clip / "left" / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\n" + data)
    with open_clip(small_clip) as clip:
        try:
            pair = clip.read_pair(0)
        except FrameError as exc:
            assert exc.code is StatusCode.BAD_FRAME
        else:
            assert pair.left.shape[:2] == (48, 64)
