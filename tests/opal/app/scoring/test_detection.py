"""Scoring the detector: exact disparities from the renderer's depth, recall by band."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from opal.app.config import load_config
from opal.app.scoring.detection import DetectorScore, exact_disparity, score_detector
from opal.calibration import build_rectification
from opal.status import InputError
from tests.helpers import make_calibration, write_clip


def _rotation_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_exact_disparity_of_a_plane_facing_the_rectified_camera():
    # a distorted pair turned 4 degrees: rectification rotates the left camera by about half of it
    calibration = dataclasses.replace(make_calibration((160, 120)), R=_rotation_y(np.radians(4.0)))
    rectification = build_rectification(calibration)
    w, h = calibration.image_size
    z_m = 1.5
    # the raw left camera's depth of the plane z = 1.5 m of the rectified frame
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = cv2.undistortPoints(
        np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2), calibration.K_left, calibration.dist_left
    ).reshape(-1, 2)
    rays = np.column_stack([rays, np.ones(len(rays))])
    depth = (z_m / (rays @ rectification.R_left[2])).reshape(h, w).astype(np.float32)
    depth[:10, :10] = np.nan  # nothing hit (sky)

    disparity = exact_disparity(depth, rectification)

    expected = rectification.focal_px * rectification.baseline_m / z_m
    seen = np.isfinite(disparity)
    assert seen.mean() > 0.9
    np.testing.assert_allclose(disparity[seen], expected, rtol=2e-3)
    assert not seen[:3, :3].any()


def test_score_counts_recall_by_height_and_distance_band():
    score, other = DetectorScore(), DetectorScore()
    score.count(0.04, 0.7, found=True)  # a band holds its lower bound
    score.count(0.049, 1.8, found=False)
    other.count(0.05, 2.0, found=True)  # band edges: 5 cm is the next band, 2 m the last
    other.count(0.30, 0.3, found=True)
    score.merge(other)
    assert score.by_height == {"3-5 cm": [1, 2], "5-10 cm": [1, 1], ">=10 cm": [1, 1]}
    assert score.by_distance == {"0.7-1.2 m": [1, 1], "1.2-2 m": [1, 2], "0.3-0.7 m": [1, 1]}
    assert score.bands() == (
        "recall by height: 3-5 cm 0.50 (1/2), 5-10 cm 1.00 (1/1), >=10 cm 1.00 (1/1); "
        "by distance: 0.3-0.7 m 1.00 (1/1), 0.7-1.2 m 1.00 (1/1), 1.2-2 m 0.50 (1/2)"
    )


def test_exact_disparity_needs_the_clips_depth_maps(tmp_path: Path):
    clip = tmp_path / "clip"
    write_clip(clip)
    with pytest.raises(InputError, match=r"depth: no depth maps: synthesize the clip with `opal synth"):
        score_detector(clip, load_config().detector_settings(), exact_disparity_maps=True)


@pytest.mark.slow
def test_the_stages_after_matching_meet_the_targets_on_exact_disparity(rendered_clip):
    # what the detector loses with exact matching is the stages' own loss; on the approach to
    # two rocks in line it is small (all 8 scenarios: precision 0.963, recall 0.981, README)
    clip = rendered_clip("two_rocks_in_line", frames=16, depth=True)
    settings = load_config().detector_settings()
    exact = score_detector(clip, settings, exact_disparity_maps=True)
    print(exact.summary(), exact.bands())
    assert exact.true_positives >= 20
    assert exact.precision >= 0.9 and exact.recall >= 0.9
    assert exact.within_2_sigma >= 0.95
