"""Per-frame matching of detections to the truth, by height class; the zone outcomes of a frame."""

from __future__ import annotations

import numpy as np
import pytest

from opal.app.scoring.analysis import is_false_stop, is_unsafe
from opal.app.scoring.matching import CountRule, match_frame
from opal.clip import TruthFrame, TruthFrameRock

# rock 1: 4 cm high at 1 m; rock 2: 12 cm at 1.5 m; rock 3: a 2 cm pebble
FRAME = TruthFrame(
    frame=0,
    t_s=0.0,
    T_world_rover=np.eye(4),
    closest=None,
    zone="clear",
    rocks=(
        TruthFrameRock(id=1, box_px=(100, 200, 140, 230), visible_fraction=1.0, distance_m=1.0, lateral_m=0.0),
        TruthFrameRock(id=2, box_px=(300, 180, 380, 240), visible_fraction=1.0, distance_m=1.5, lateral_m=0.3),
        TruthFrameRock(id=3, box_px=(500, 300, 520, 310), visible_fraction=1.0, distance_m=0.8, lateral_m=-0.4),
    ),
)
HEIGHTS = {1: 0.04, 2: 0.12, 3: 0.02}
BOXES = np.array([[101, 200, 140, 231], [300, 181, 379, 240], [500, 300, 520, 310], [10, 10, 40, 40]], float)


def test_match_frame_default_rule_counts_every_obstacle():
    match = match_frame(BOXES, FRAME, HEIGHTS, CountRule())
    assert sorted(rock for _, rock in match.true_positives) == [1, 2]
    assert match.false_positives == (2, 3) and match.missed == ()  # the pebble's box and the sky's


@pytest.mark.parametrize(
    ("rule", "hit", "ignored"),
    [
        (CountRule(min_height_m=0.05), 2, 0),  # a detection on the 4 cm rock is neither hit nor false
        (CountRule(max_height_m=0.05), 1, 1),
    ],
)
def test_match_frame_height_class_ignores_the_other_class(rule, hit, ignored):
    match = match_frame(BOXES, FRAME, HEIGHTS, rule)
    assert [rock for _, rock in match.true_positives] == [hit]
    assert ignored not in match.false_positives and match.false_positives == (2, 3)
    assert match_frame(BOXES[[ignored]], FRAME, HEIGHTS, rule).missed == (hit,)


@pytest.mark.parametrize(
    ("true", "reported", "unsafe", "false_stop"),
    [
        ("stop", "clear", True, False),
        ("blind", "danger", True, False),
        ("danger", "blind", False, False),
        ("clear", "stop", False, True),
        ("clear", "unknown", False, False),
        ("blind", "unknown", False, False),
        ("clear", "clear", False, False),
    ],
)
def test_is_unsafe_and_is_false_stop_follow_the_zone_order(true, reported, unsafe, false_stop):
    assert is_unsafe(true, reported) is unsafe
    assert is_false_stop(true, reported) is false_stop
