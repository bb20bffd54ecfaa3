"""ROS bags as clips (opal/bag): topics, pairing, calibration, every storage kind, bad bags."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from opal.bag import is_bag
from opal.bag.config import BagConfig
from opal.bag.messages import calibration_from_camera_info
from opal.bag.reader import BagOptions, open_bag
from opal.bag.topics import choose_topics, pair_stamps
from opal.bag.writer import TOPICS, _Messages, export_bag
from opal.calibration import build_rectification
from opal.clip import StereoLayout, open_clip
from opal.status import FrameError, InputError
from tests.helpers import SMALL_SIZE, make_calibration, write_clip

IMAGE, COMPRESSED, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo"
MOUNT = make_calibration().mount


@pytest.mark.parametrize(
    ("storage", "compressed", "name"), [("mcap", False, "bag"), ("sqlite3", True, "bag"), ("ros1", False, "walk.bag")]
)
def test_export_bag_images_logs_and_calibration_read_back(tmp_path: Path, storage, compressed, name):
    clip_path = write_clip(tmp_path / "clip", n_frames=4)
    with open_clip(clip_path) as clip:
        summary = export_bag(clip, tmp_path / name, config=BagConfig(), storage=storage, compressed=compressed)
        assert summary.frames == 4 and summary.skipped_frames == () and summary.imu_rows == summary.legs_rows == 40
        assert is_bag(tmp_path / name)
        with open_bag(tmp_path / name, BagOptions(mount=MOUNT)) as bag:
            assert len(bag) == 4 and bag.info.image_size == SMALL_SIZE and bag.info.fps == pytest.approx(2.0)
            assert bag.info.name == ("walk" if storage == "ros1" else "small")  # rosbag2 keeps the clip's name
            np.testing.assert_array_equal(bag.times.t_s, clip.times.t_s)
            for i in range(4):  # lossless: bit for bit
                ours, theirs = clip.read_pair(i), bag.read_pair(i)
                np.testing.assert_array_equal(theirs.left, ours.left)
                np.testing.assert_array_equal(theirs.right, ours.right)
            for name_ in ("odometry.csv", "imu.csv"):
                assert bag.has(name_)
            legs, imu = bag.read_odometry(), bag.read_imu()
            np.testing.assert_allclose(legs.t_s, clip.read_odometry().t_s, atol=1e-9)
            np.testing.assert_allclose(legs.right_rev, clip.read_odometry().right_rev, rtol=1e-12)
            np.testing.assert_allclose(imu.accel_m_s2, clip.read_imu().accel_m_s2, rtol=0, atol=0)
            ours_cal, theirs_cal = clip.calibration, bag.calibration
            np.testing.assert_array_equal(theirs_cal.K_right, ours_cal.K_right)
            np.testing.assert_array_equal(theirs_cal.dist_left, ours_cal.dist_left)
            np.testing.assert_allclose(theirs_cal.R, ours_cal.R, atol=1e-12)
            np.testing.assert_allclose(theirs_cal.T_m, ours_cal.T_m, atol=1e-12)
            assert bag.identity() == open_bag(tmp_path / name, BagOptions(mount=MOUNT)).identity()


def test_calibration_from_camera_info_recovers_rotation_and_baseline():
    calibration = make_calibration()
    rect = build_rectification(calibration)
    info = {
        side: SimpleNamespace(
            width=64, height=48, distortion_model="plumb_bob", d=d, k=K.ravel(), r=R.ravel(), p=P.ravel()
        )
        for side, (K, d, R, P) in {
            "left": (calibration.K_left, calibration.dist_left, rect.R_left, rect.P_left),
            "right": (calibration.K_right, calibration.dist_right, rect.R_right, rect.P_right),
        }.items()
    }
    got = calibration_from_camera_info(info["left"], info["right"], MOUNT, where="bag")
    np.testing.assert_allclose(got.R, calibration.R, atol=1e-12)
    np.testing.assert_allclose(got.T_m, calibration.T_m, atol=1e-12)  # 40 mm, to the right: T = [-0.04, ...]
    assert got.mount == MOUNT
    info["right"].p = np.zeros(12)
    with pytest.raises(InputError, match=r"P has no baseline .* give --calibration"):
        calibration_from_camera_info(info["left"], info["right"], MOUNT, where="bag")
    info["left"].distortion_model, info["left"].d = "equidistant", np.zeros(4)
    with pytest.raises(InputError, match="distortion model 'equidistant'"):
        calibration_from_camera_info(info["left"], info["right"], MOUNT, where="bag")


def test_pair_stamps_pairs_within_tolerance_and_keeps_the_unpaired():
    left = np.array([0, 1000, 2000, 3000, 4000])
    right = np.array([10, 1005, 3400, 3990, 5000])  # 2000 has no partner; 3400 is the neighbour's
    pairs = pair_stamps(left, right, tolerance_ns=250)
    assert pairs == [(0, 0), (1, 1), (2, None), (3, None), (None, 2), (4, 3), (None, 4)]
    assert pair_stamps(left, np.zeros(0, np.int64), 250) == [(i, None) for i in range(5)]


def test_choose_topics_by_type_and_name():
    types = {
        "/stereo/left/image_raw": IMAGE,
        "/stereo/left/image_raw/compressed": COMPRESSED,
        "/stereo/left/image_rect": IMAGE,
        "/stereo/right/image_raw": IMAGE,
        "/stereo/left/camera_info": INFO,
        "/stereo/right/camera_info": INFO,
        "/imu/data": "sensor_msgs/msg/Imu",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/tf": "tf2_msgs/msg/TFMessage",
    }
    choice = choose_topics(types, BagConfig(), where=Path("bag"))
    assert (choice.left, choice.right) == ("/stereo/left/image_raw", "/stereo/right/image_raw")
    assert (choice.left_info, choice.right_info) == ("/stereo/left/camera_info", "/stereo/right/camera_info")
    assert (choice.imu, choice.legs, choice.stereo) == ("/imu/data", "/joint_states", None)
    chosen = choose_topics(types, BagConfig(left_topic="/stereo/left/image_rect"), where=Path("bag"))
    assert chosen.left == "/stereo/left/image_rect" and chosen.left_info == "/stereo/left/camera_info"
    one = choose_topics({"/camera/image": IMAGE}, BagConfig(), where=Path("bag"))
    assert one.stereo == "/camera/image" and one.imu is None and one.legs is None


def test_choose_topics_ambiguous_or_wrong_names_are_one_line_errors():
    types = {"/a/left/image_raw": IMAGE, "/b/left/image_raw": IMAGE, "/right/image_raw": IMAGE}
    with pytest.raises(
        InputError,
        match=r"several left image topics \(/a/left/image_raw, /b/left/image_raw\): "
        r"choose one with --left-topic",
    ):
        choose_topics(types, BagConfig(), where=Path("bag"))
    with pytest.raises(InputError, match="--left-topic /nope: no such topic"):
        choose_topics(types, BagConfig(left_topic="/nope"), where=Path("bag"))
    with pytest.raises(InputError, match="no right image topic found"):
        choose_topics({"/left/image": IMAGE, "/other": IMAGE}, BagConfig(), where=Path("bag"))


def _write_bag(
    path: Path,
    frames: list[tuple[int | None, int | None]],
    *,
    side_by_side: bool = False,
    joints: tuple[str, str] = ("left_tripod", "right_tripod"),
    rate_rad_s: float = 0.5,
    wrapped: bool = False,
) -> np.ndarray:
    """A rosbag2 with left/right images at the given stamps (ns; None: no image), their camera
    infos, and legs; returns the (H, W) image every message carries."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    w, h = SMALL_SIZE
    image = np.random.default_rng(0).integers(0, 256, (h, 2 * w if side_by_side else w), dtype=np.uint8)
    messages = _Messages(ros1=False)
    calibration = make_calibration()
    rect = build_rectification(calibration)
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        add = lambda topic, kind: writer.add_connection(topic, kind, typestore=messages.store)  # noqa: E731
        topics = {
            "left": add("/cam/image" if side_by_side else TOPICS["left"], IMAGE),
            "left_info": add(TOPICS["left_info"], INFO),
            "right_info": add(TOPICS["right_info"], INFO),
            "legs": add(TOPICS["legs"], "sensor_msgs/msg/JointState"),
        }
        if not side_by_side:
            topics["right"] = add(TOPICS["right"], IMAGE)
        for t in range(0, 4_000_000_000, 100_000_000):
            angle = rate_rad_s * t / 1e9
            angle = math.remainder(angle, 2 * math.pi) if wrapped else angle  # as some drivers publish
            writer.write(topics["legs"], t, messages.serialize(messages.joint_state(t, joints, (angle, angle))))
        for k, (left, right) in enumerate(frames):
            for side, stamp, K, d, R, P in (
                ("left", left, calibration.K_left, calibration.dist_left, rect.R_left, rect.P_left),
                ("right", right, calibration.K_right, calibration.dist_right, rect.R_right, rect.P_right),
            ):
                if k == 0:
                    info = messages.camera_info(0, side, SMALL_SIZE, K, d, R, P)
                    writer.write(topics[f"{side}_info"], 0, messages.serialize(info))
                if stamp is None or (side_by_side and side == "right"):
                    continue
                writer.write(topics[side], stamp, messages.serialize(messages.image(stamp, side, image, False)))
    return image


def test_open_bag_unpaired_images_are_frames_of_code_20(tmp_path: Path):
    s = 1_000_000_000
    _write_bag(tmp_path / "bag", [(0, 0), (s, None), (2 * s, 2 * s + 5_000_000), (None, int(3.5 * s)), (4 * s, 4 * s)])
    with open_bag(tmp_path / "bag", BagOptions(mount=MOUNT)) as bag:
        assert len(bag) == 5 and bag.unpaired == {"left": 1, "right": 1}
        results = [pair for _, _, pair in bag.iter_pairs()]
        assert [isinstance(p, FrameError) for p in results] == [False, True, False, True, False]
        assert results[1].code == 20 and "the left image at 1.000 s has no right image within 250.0 ms" in str(
            results[1]
        )
        assert "the right image at 3.500 s has no left image" in str(results[3])
        assert not bag.has("imu.csv") and bag.has("odometry.csv")
        legs = bag.read_odometry()
        assert legs.left_rev[-1] == pytest.approx(0.5 * 3.9 / (2 * math.pi))


def test_open_bag_side_by_side_topic_splits_each_image(tmp_path: Path):
    image = _write_bag(tmp_path / "bag", [(0, None), (10**9, None)], side_by_side=True)
    with open_bag(tmp_path / "bag", BagOptions(mount=MOUNT)) as bag:
        assert bag.info.stereo is StereoLayout.SIDE_BY_SIDE and bag.info.image_size == SMALL_SIZE
        pair = bag.read_pair(1)
        np.testing.assert_array_equal(pair.left, image[:, : SMALL_SIZE[0]])
        np.testing.assert_array_equal(pair.right, image[:, SMALL_SIZE[0] :])


def test_read_odometry_wrapped_angles_unwrapped_and_missing_joints_named(tmp_path: Path):
    _write_bag(tmp_path / "bag", [(0, 0)], joints=("hip_l", "hip_r"))
    with open_bag(tmp_path / "bag", BagOptions(mount=MOUNT)) as bag:
        with pytest.raises(
            InputError,
            match=r"/joint_states: no JointState names both 'left_tripod' and "
            r"'right_tripod' \(names seen: hip_l, hip_r\)",
        ):
            bag.read_odometry()
    with open_bag(
        tmp_path / "bag", BagOptions(config=BagConfig(left_joint="hip_l", right_joint="hip_r"), mount=MOUNT)
    ) as bag:
        assert bag.read_odometry().t_s.size == 40
    _write_bag(tmp_path / "wrapped", [(0, 0)], rate_rad_s=3.0, wrapped=True)  # 0.3 rad a message, 11.7 in all
    with open_bag(tmp_path / "wrapped", BagOptions(mount=MOUNT)) as bag:
        legs = bag.read_odometry()
        np.testing.assert_allclose(legs.left_rev, 3.0 * legs.t_s / (2 * math.pi), atol=1e-12)
        assert any("unwrapped" in note for note in bag.notes)


def test_open_bag_that_is_no_bag_or_without_rosbags_is_one_line(tmp_path: Path, monkeypatch):
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"not an mcap file")
    with pytest.raises(InputError, match=r"broken.mcap: cannot be read as a ROS bag"):
        open_clip(broken)
    monkeypatch.setitem(sys.modules, "rosbags", None)
    with pytest.raises(InputError, match=r"needs the rosbags library: pip install 'opal-rover\[ros\]'"):
        open_clip(broken)


def test_export_bag_leaves_out_unreadable_frames_and_keeps_an_existing_bag(tmp_path: Path, capsys):
    from opal.app.cli import main

    clip_path = write_clip(tmp_path / "clip", n_frames=4)
    (clip_path / "right" / "000002.png").unlink()  # a dropped frame
    assert main(["export", str(clip_path), "--bag", str(tmp_path / "bag"), "--quiet"]) == 0
    assert "frames 2 unreadable in the clip: not written" in capsys.readouterr().out
    with open_bag(tmp_path / "bag") as bag:
        assert len(bag) == 3 and bag.unpaired == {"left": 0, "right": 0}
    assert main(["export", str(clip_path), "--bag", str(tmp_path / "bag"), "--quiet"]) == 2
    assert "bag: exists (use --force to overwrite)" in capsys.readouterr().err
