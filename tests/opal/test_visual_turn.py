"""The turn the camera sees between two frames (opal.visual_turn), against the renderer's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from opal.app.config import load_config
from opal.clip import open_clip
from opal.detector import Detector
from opal.visual_turn import VisualTurn
from vocab.frames import yaw_of

CONFIG = load_config()


def _measured_turns(clip_path, *, guess_error_rad: float):
    """(seen yaw, true yaw, seen sigma) for each frame after the first, the odometry's guess off by
    ``guess_error_rad`` (a gyro bias over the frame's interval)."""
    with open_clip(clip_path) as clip:
        detector = Detector(clip.calibration, CONFIG.detector_settings())
        turns = VisualTurn(detector.geometry, CONFIG.visual_turn)
        truth = {f.frame: f.T_world_rover for f in clip.read_truth().frames}
        rows, previous = [], None
        for frame, t_s, pair in clip.iter_pairs():
            result = detector.detect(pair.left, pair.right)
            T_now = truth[frame]
            T_true = np.eye(4) if previous is None else np.linalg.inv(previous) @ T_now
            c, s = math.cos(guess_error_rad), math.sin(guess_error_rad)
            guess = T_true @ np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            trusted = result.disparity.confidence >= CONFIG.stereo.wls_min_confidence
            seen = turns.measure(t_s, result.rectified_left, result.disparity.disparity_px, trusted, guess)
            if previous is not None:
                rows.append((seen, yaw_of(T_true)))
            previous = T_now
    return rows


@pytest.mark.slow
def test_a_turn_on_the_spot_is_seen_to_a_tenth_of_a_degree(rendered_clip):
    """15 degrees a frame, the gyro's guess 1 degree off: every turn measured, within 0.1 degree."""
    rows = _measured_turns(rendered_clip("turn_on_spot", frames=8), guess_error_rad=math.radians(1.0))
    assert len(rows) == 7
    for seen, true_yaw in rows:
        assert seen is not None
        assert seen.inliers >= 50
        error = seen.rotation_rad[2] - true_yaw
        sigma = math.sqrt(seen.covariance_rad2[2, 2])
        assert abs(math.degrees(true_yaw)) > 10
        assert abs(math.degrees(error)) < 0.1, (math.degrees(error), math.degrees(sigma))
        assert sigma < math.radians(0.1)


def test_no_turn_without_a_previous_frame_or_without_texture():
    """The first frame gives none; a blank image gives no corners, so none after it either."""
    from tests.helpers import make_calibration

    calibration = make_calibration()
    detector = Detector(calibration, CONFIG.detector_settings())
    turns = VisualTurn(detector.geometry, CONFIG.visual_turn)
    w, h = calibration.image_size
    blank = np.full((h, w), 90, np.uint8)
    disparity = np.full((h, w), 8.0, np.float32)
    assert turns.measure(0.0, blank, disparity, None, np.eye(4)) is None
    assert turns.measure(1.0, blank, disparity, None, np.eye(4)) is None
    rng = np.random.default_rng(0)
    textured = rng.integers(0, 255, (h, w), dtype=np.uint8)
    assert turns.measure(2.0, textured, None, None, np.eye(4)) is None  # after a blank frame: nothing to track
    assert turns.measure(3.0, textured, disparity, None, np.eye(4)) is None  # the previous frame had no disparity


def test_the_frame_remembered_survives_a_checkpoint_and_a_bad_one_is_refused():
    import json

    from tests.helpers import make_calibration

    calibration = make_calibration()
    detector = Detector(calibration, CONFIG.detector_settings())

    def fresh():
        return VisualTurn(detector.geometry, CONFIG.visual_turn)

    w, h = calibration.image_size
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, (h, w), dtype=np.uint8)
    turns = fresh()
    assert turns.to_dict() is None
    turns.measure(0.0, image, np.full((h, w), 8.0, np.float32), None, np.eye(4))
    turns.remember_pose(np.eye(4))
    data = json.loads(json.dumps(turns.to_dict()))
    back = fresh()
    back.restore(data)
    assert back.previous.t_s == 0.0 and np.array_equal(back.previous.image, image)
    assert np.array_equal(back.previous.corners_px, turns.previous.corners_px)
    assert np.array_equal(back.previous.points_m, turns.previous.points_m)
    for bad in ({**data, "image_png": "bm90IGEgcG5n"}, {**data, "points_m": [[0.0, 0.0, 1.0]]}, {"t_s": 0.0}):
        with pytest.raises(ValueError, match="visual_turn"):
            fresh().restore(bad)
