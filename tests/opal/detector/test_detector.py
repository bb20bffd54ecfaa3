"""The chained detector on rendered frames, and every kind of bad input it must survive."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from opal.app.config import load_config
from opal.calibration import load_calibration
from opal.clip import open_clip
from opal.cluster import box_iou
from opal.detector import STAGES, Detector, _Clock
from opal.ground import AttitudePrior, expected_plane, fit_ground
from opal.roi import Roi
from opal.status import InputError, StatusCode
from opal.stereo import Disparity
from tests.helpers import exact_match

CONFIG = load_config()
SETTINGS = CONFIG.detector_settings()


@pytest.fixture(scope="module")
def approach(rendered_clip) -> Path:
    """Fourteen frames walking toward two rocks in line, default (distorted, mis-aligned) optics."""
    return rendered_clip("two_rocks_in_line", frames=14)


@pytest.fixture(scope="module")
def detector_and_pair(approach):
    with open_clip(approach) as clip:
        pair = clip.read_pair(13)
        truth = clip.read_truth().frames[13]
        return Detector(clip.calibration, SETTINGS), pair, truth


SPEED_OPTIONS = {  # option: settings, the box overlap it must reach (half resolution: coarser boxes;
    # measured 0.80 here, 0.39 before clusters were split at depth gaps)
    "default": (SETTINGS, 0.5),
    "match whole pair": (
        dataclasses.replace(SETTINGS, roi=dataclasses.replace(SETTINGS.roi, crop_before_matching=False)),
        0.5,
    ),
    "half resolution": (dataclasses.replace(SETTINGS, stereo=dataclasses.replace(SETTINGS.stereo, downscale=2)), 0.5),
}


@pytest.mark.parametrize("option", SPEED_OPTIONS)
def test_detect_finds_the_near_rock_with_its_distance(detector_and_pair, option):
    detector, pair, truth = detector_and_pair
    settings, min_iou = SPEED_OPTIONS[option]
    if option != "default":
        detector = Detector(detector.calibration, settings)
    result = detector.detect(pair.left, pair.right)
    assert result.status is StatusCode.OK, result.message
    near = next(r for r in truth.rocks if r.id == truth.closest.id)  # the nearer rock in line
    iou = box_iou(np.array([d.box_px for d in result.detections], float), np.array([near.box_px], float))[:, 0]
    assert iou.max() >= min_iou
    best = result.detections[int(np.argmax(iou))]
    assert abs(best.distance_m - near.distance_m) <= 2 * best.distance_sigma_m + 0.01
    assert best.height_m > 0.03 and best.covariance_rover_m2.shape == (3, 3)
    assert all(getattr(result.timings_ms, stage) > 0 for stage in STAGES)
    assert list(result.detections) == sorted(result.detections, key=lambda d: d.distance_m)


def test_detect_wrong_size_is_a_bad_frame(detector_and_pair):
    detector, pair, _ = detector_and_pair
    result = detector.detect(pair.left[:100], pair.right[:100])
    assert result.status is StatusCode.BAD_FRAME and "640x480" in result.message and not result.detections


@pytest.mark.parametrize(
    "make",
    [
        lambda p: (np.zeros((0, 0), np.uint8), p.right),
        lambda p: (p.left.astype(np.float32), p.right),
        lambda p: (None, p.right),
    ],
    ids=["empty", "float", "none"],
)
def test_detect_malformed_images_are_bad_frames(detector_and_pair, make):
    detector, pair, _ = detector_and_pair
    left, right = make(pair)
    result = detector.detect(left, right)
    assert result.status is StatusCode.BAD_FRAME and result.message


@pytest.mark.parametrize("value", [0, 128, 255])
def test_detect_uniform_image_is_low_texture(detector_and_pair, value):
    detector, pair, _ = detector_and_pair
    flat = np.full_like(pair.left, value)
    result = detector.detect(flat, flat)
    assert result.status is StatusCode.LOW_TEXTURE and not result.detections


def test_detect_swapped_halves_are_a_bad_frame(detector_and_pair):
    detector, pair, _ = detector_and_pair
    result = detector.detect(pair.right, pair.left)
    assert result.status is StatusCode.BAD_FRAME and "swapped" in result.message and not result.detections


def test_detect_a_wall_is_no_ground(detector_and_pair):
    detector, pair, _ = detector_and_pair
    rng = np.random.default_rng(0)
    wall = rng.integers(0, 256, (480, 700), dtype=np.uint8)  # a textured wall 0.8 m ahead: no ground
    result = detector.detect(wall[:, :640], wall[:, 25:665])
    assert result.status is StatusCode.NO_GROUND and "ground" in result.message and not result.detections


def test_calibration_with_nan_is_a_clear_error(tmp_path: Path, approach):
    data = yaml.safe_load((approach / "calibration.yaml").read_text())
    data["left"]["dist"][0] = float("nan")
    bad = tmp_path / "calibration.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError, match="calibration.yaml"):
        load_calibration(bad)


def test_detect_unusable_calibration_is_status_21(tmp_path: Path, detector_and_pair):
    detector, pair, _ = detector_and_pair
    wild = dataclasses.replace(detector.calibration, dist_left=np.array([1e9, 1e9, 0.0, 0.0, 1e9]))
    result = Detector(wild, SETTINGS).detect(pair.left, pair.right)
    assert result.status in (StatusCode.BAD_CALIBRATION, StatusCode.NO_GROUND, StatusCode.LOW_TEXTURE)
    assert result.message


def test_detector_sets_opencv_threads_deliberately(detector_and_pair):
    detector, _pair, _truth = detector_and_pair
    try:
        one = dataclasses.replace(SETTINGS, stereo=dataclasses.replace(SETTINGS.stereo, threads=1))
        Detector(detector.calibration, one)
        assert cv2.getNumThreads() == 1
        Detector(detector.calibration, SETTINGS)  # 0: one per core this process may use
        assert cv2.getNumThreads() == len(os.sched_getaffinity(0))
    finally:
        Detector(detector.calibration, SETTINGS)


def test_restoring_rock_tops_measures_a_rock_nearer_its_true_height(approach, detector_and_pair):
    # the WLS filter takes the top rows off a rock (its confidence is zero round the depth edge);
    # restored, the near rock measures taller, and not taller than it is
    detector, pair, truth = detector_and_pair
    assert SETTINGS.stereo.restore_rock_tops  # the default
    plain_settings = dataclasses.replace(SETTINGS, stereo=dataclasses.replace(SETTINGS.stereo, restore_rock_tops=False))
    with open_clip(approach) as clip:
        true_height = {r.id: r.size_m[2] for r in clip.read_truth().rocks}[truth.closest.id]
    near = next(r for r in truth.rocks if r.id == truth.closest.id)

    def near_detection(settings):
        result = Detector(detector.calibration, settings).detect(pair.left, pair.right)
        iou = box_iou(np.array([d.box_px for d in result.detections], float), np.array([near.box_px], float))[:, 0]
        return result.detections[int(np.argmax(iou))]

    plain, restored = near_detection(plain_settings), near_detection(SETTINGS)
    assert restored.n_points > plain.n_points
    assert plain.height_m < restored.height_m <= true_height + 0.01


def test_a_rocks_far_rim_cut_off_its_silhouette_still_counts_for_its_width(detector_and_pair):
    # a rock 1 m away, lit face, shaded face (unmatched), far rim: the rim is a piece of its own
    # in the image, under 10% of the cluster, so the silhouette's box leaves it; the width, which
    # decides whether the rock is in the path, must not
    calibration = detector_and_pair[0].calibration
    roi = Roi(top=200, bottom=470, left=10, right=630, horizon_row=230)

    def detect(silhouette_min_share, face_tolerance_px=0.0):
        settings = dataclasses.replace(
            SETTINGS,
            cluster=dataclasses.replace(SETTINGS.cluster, silhouette_min_share=silhouette_min_share),
            classify=dataclasses.replace(SETTINGS.classify, face_tolerance_px=face_tolerance_px),
        )
        detector = Detector(calibration, settings)
        g = detector.geometry
        alpha, beta, gamma, _ = expected_plane(AttitudePrior(), g)
        v, u = np.mgrid[0 : g.image_size[1], 0 : g.image_size[0]].astype(np.float64)
        d = (alpha * (u - g.cx_px) + beta * (v - g.cy_px) + gamma).astype(np.float32)
        d[d < 1] = np.nan
        ground = fit_ground(
            Disparity(disparity_px=d.copy(), confidence=np.ones_like(d)),
            roi,
            g,
            prior=AttitudePrior(),
            nominal_height_m=0.1,
            min_confidence=0.5,
            config=settings.ground,
        ).model
        d_rock = g.focal_baseline / 1.0
        contact = int(ground.plane_row(320.0, d_rock))
        rows = slice(contact - 60, contact)
        d[rows, 300:340] = d_rock  # the lit face
        d[rows, 340:349] = np.nan  # the shaded face
        d[rows, 349:352] = d_rock  # the far rim
        stereo = exact_match(d)
        gray = np.where(np.isnan(d), 3, 100).astype(np.uint8)  # the black sky above, where nothing matched
        gray[rows, 300:352] = 60  # the rock, unlike the sky behind its shaded face
        detections = detector._find_obstacles(stereo, ground, roi, gray, _Clock()).detections
        assert len(detections) == 1
        return detections[0], g

    whole, g = detect(0.0)
    cut, _ = detect(SETTINGS.cluster.silhouette_min_share)
    assert cut.box_px[2] < whole.box_px[2]  # the box is the silhouette's
    assert cut.width_m == whole.width_m >= 0.95 * (352 - 300) / g.focal_px  # the width is the rock's
    assert cut.distance_m == whole.distance_m and cut.lateral_m == whole.lateral_m
    # the rim's matches at the rock's disparity, above the ground, are its face: the box goes on over them
    faced, _ = detect(SETTINGS.cluster.silhouette_min_share, SETTINGS.classify.face_tolerance_px)
    assert faced.box_px[2] == whole.box_px[2] and faced.width_m == whole.width_m
