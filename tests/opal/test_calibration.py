from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from opal.calibration import (
    Mount,
    StereoCalibration,
    build_rectification,
    ideal_calibration,
    load_calibration,
    rectify_pair,
    save_calibration,
)
from opal.config import CameraConfig
from opal.status import InputError
from tests.helpers import make_calibration


def test_save_then_load_calibration_round_trips(tmp_path: Path):
    calibration = make_calibration()
    save_calibration(calibration, tmp_path / "calibration.yaml")
    loaded = load_calibration(tmp_path / "calibration.yaml")
    for name in ("K_left", "dist_left", "K_right", "dist_right", "R", "T_m"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(calibration, name))
    assert loaded.mount == calibration.mount
    assert loaded.image_size == calibration.image_size
    assert loaded.reprojection_error_px == calibration.reprojection_error_px


def test_ideal_calibration_focal_from_hfov():
    calibration = ideal_calibration(CameraConfig())
    assert calibration.K_left[0, 0] == pytest.approx(640 / (2 * np.tan(np.radians(32.5))))
    assert calibration.baseline_m == pytest.approx(0.040)


def test_build_rectification_ideal_pair_is_identity_like():
    rect = build_rectification(ideal_calibration(CameraConfig()))
    assert rect.baseline_m == pytest.approx(0.040, rel=1e-6)
    assert rect.focal_px == pytest.approx(501.8, abs=0.5)
    map_xy = rect.map_left[0]
    assert map_xy.shape == (480, 640, 2)
    assert abs(int(map_xy[240, 320, 0]) - 320) <= 1 and abs(int(map_xy[240, 320, 1]) - 240) <= 1


def test_rectify_pair_aligns_rows_of_misaligned_pair():
    calibration = make_calibration((320, 240))
    rect = build_rectification(calibration)
    # a point 1 m ahead projected into both raw images lands on the same rectified row
    import cv2

    point = np.array([[0.05, 0.02, 1.0]])
    left_px, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), calibration.K_left, calibration.dist_left)
    rvec, _ = cv2.Rodrigues(calibration.R)
    right_px, _ = cv2.projectPoints(point, rvec, calibration.T_m, calibration.K_right, calibration.dist_right)
    rl = cv2.undistortPoints(left_px, calibration.K_left, calibration.dist_left, R=rect.R_left, P=rect.P_left)
    rr = cv2.undistortPoints(right_px, calibration.K_right, calibration.dist_right, R=rect.R_right, P=rect.P_right)
    assert rl[0, 0, 1] == pytest.approx(rr[0, 0, 1], abs=0.01)
    disparity = rl[0, 0, 0] - rr[0, 0, 0]
    assert disparity == pytest.approx(rect.focal_px * rect.baseline_m / 1.0, rel=0.02)


def test_rectify_pair_wrong_size_raises():
    rect = build_rectification(make_calibration())
    image = np.zeros((10, 10), np.uint8)
    with pytest.raises(ValueError, match="images must be 64x48"):
        rectify_pair(image, image, rect)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("R"), "missing key 'R'"),
        (lambda d: d.update(R=[[1, 0], [0, 1]]), r"R must have shape \(3, 3\)"),
        (lambda d: d["left"].update(K=[[float("nan")] * 3] * 3), "K_left must be finite"),
        (lambda d: d.update(T_m=[0, 0, 0]), "T_m must be a baseline"),
        (lambda d: d.update(R=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), "R must be a rotation"),
        (lambda d: d["mount"].update(height_m=-1), "mount.height_m must be in"),
        (lambda d: d.update(image_size=[64]), "image_size must be"),
        (lambda d: d.update(extra=1), "unknown key 'extra'"),
    ],
)
def test_load_calibration_bad_content_names_file_and_key(tmp_path: Path, edit, match: str):
    import yaml

    from opal.calibration import calibration_to_dict

    data = calibration_to_dict(make_calibration())
    edit(data)
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError, match=match) as info:
        load_calibration(path)
    assert str(info.value).startswith(str(path))


def test_load_calibration_missing_file(tmp_path: Path):
    with pytest.raises(InputError, match="calibration.yaml: calibration file not found"):
        load_calibration(tmp_path / "calibration.yaml")


def test_load_calibration_nan_text_rejected(tmp_path: Path):
    path = tmp_path / "calibration.yaml"
    save_calibration(make_calibration(), path)
    path.write_text(path.read_text().replace("0.12", ".nan"))
    with pytest.raises(InputError, match="reprojection_error_px must be a number"):
        load_calibration(path)


def test_mount_rejects_nan():
    with pytest.raises(ValueError, match="mount.pitch_rad must be a finite number"):
        Mount(height_m=0.1, pitch_rad=float("nan"))


def test_stereo_calibration_arrays_are_read_only():
    calibration = make_calibration()
    with pytest.raises(ValueError, match="read-only"):
        calibration.K_left[0, 0] = 1.0
    assert isinstance(calibration, StereoCalibration)
