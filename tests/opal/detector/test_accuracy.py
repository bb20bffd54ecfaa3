"""Per-frame accuracy of the detector on rendered scenarios (default seed, default optics, no faults).

Issue 4 asks precision and recall >= 0.90 at IoU 0.5 and no detection in >= 95% of the
walkable_only frames. Measured over all 8 scenarios (benchmarks/eval_detector.py, README):
precision 0.954, recall 0.909; walkable_only clean in 98% of frames. Rendering all 8 takes
about 3 minutes, so these tests guard the scenarios that carry the risk: rock_field (most
of the misses: small rocks far off), turn_on_spot (a backlit rock), two_rocks_in_line and
walkable_only. With exact disparities the stages after matching reach precision 0.963 and
recall 0.981 (tests/opal/app/scoring/test_detection.py): what recall is lost, is lost in matching.
"""

from __future__ import annotations

import pytest

from opal.app.config import load_config
from opal.app.scoring.detection import score_detector

CONFIG = load_config()
SETTINGS = CONFIG.detector_settings()


@pytest.mark.slow
def test_two_rocks_in_line_precision_recall_and_distances(rendered_clip):
    score = score_detector(rendered_clip("two_rocks_in_line"), SETTINGS)
    print(score.summary())
    assert score.precision >= 0.9 and score.recall >= 0.9  # measured 1.000 / 0.981
    assert score.true_positives >= 48
    assert score.within_2_sigma >= 0.95  # OPAL-FUN-05: distance inside the stereo error curve


@pytest.mark.slow
def test_walkable_only_mostly_no_detection(rendered_clip):
    score = score_detector(rendered_clip("walkable_only"), SETTINGS)
    print(score.summary())
    assert score.frames_with_detections <= 0.05 * score.frames  # issue 4: no detection in >= 95%


@pytest.mark.slow
def test_rock_field_precision_and_recall(rendered_clip):
    # 4 cm rocks up to 2 m away among larger ones: where the small-rock recall is lost
    score = score_detector(rendered_clip("rock_field"), SETTINGS)
    print(score.summary())
    assert score.precision >= 0.9 and score.recall >= 0.75  # measured 0.939 / 0.797
    assert score.true_positives >= 145  # measured 153 of 192
    assert score.within_2_sigma >= 0.95


@pytest.mark.slow
def test_turn_on_spot_finds_the_backlit_rock(rendered_clip):
    # a 21 cm rock 1 m away with the sun behind it: only its rim is trusted, and a rim whose
    # face goes on at its own disparity down to the ground is no float (frames 5 and 7)
    score = score_detector(rendered_clip("turn_on_spot", frames=8), SETTINGS)
    print(score.summary())
    assert score.true_positives >= 7 and score.recall >= 0.95  # measured 7 of 7 (5 as a float)
    assert score.precision >= 0.8  # measured 0.875 (whole clip: 0.966 / 1.000, 0.929 as a float)
