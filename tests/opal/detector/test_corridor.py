"""How far a frame saw the corridor's ground (opal.corridor.verify_corridor)."""

from __future__ import annotations

import numpy as np
import pytest

from opal.config import GroundConfig
from opal.corridor import CorridorView, verify_corridor
from opal.ground import AttitudePrior, fit_ground
from opal.roi import Roi
from tests.opal.detector.test_stages import GEOMETRY, H, W, _disparity, _ground_disparity

ROI = Roi(top=200, bottom=420, left=8, right=632, horizon_row=230)
KW = dict(half_width_m=0.15, min_obstacle_m=0.03, max_range_m=2.5, hide_share=0.5)


@pytest.fixture(scope="module")
def ground():
    fit = fit_ground(_disparity(_ground_disparity()), ROI, GEOMETRY, prior=AttitudePrior(), nominal_height_m=0.10,
                     min_confidence=0.5, config=GroundConfig())
    assert fit.model is not None, fit.reason
    return fit.model


def _row_of(ground, forward_m: float) -> int:
    """The image row of the corridor's ground at a forward distance (level camera, centre column)."""
    return int(round(ground.plane_row(GEOMETRY.cx_px, GEOMETRY.focal_baseline / forward_m)))


def test_verify_corridor_all_ground_seen_reaches_the_range(ground):
    view = verify_corridor(np.ones((H, W), bool), ground, GEOMETRY, ROI, **KW)
    assert isinstance(view, CorridorView)
    assert 0.25 < view.near_m < 0.35  # the view's bottom row: nearer ground is under the view
    assert view.verified_m == pytest.approx(2.5)


def test_verify_corridor_an_unmatched_patch_big_enough_for_a_rock_stops_it_there(ground):
    # 6 cm x 6 cm of unmatched face standing at 0.50 m in the path (a dark rock with no texture)
    observed = np.ones((H, W), bool)
    row, size = _row_of(ground, 0.50), int(round(0.06 * GEOMETRY.focal_px / 0.50))
    observed[row - size:row, int(GEOMETRY.cx_px) - size // 2:int(GEOMETRY.cx_px) + size // 2] = False
    view = verify_corridor(observed, ground, GEOMETRY, ROI, **KW)
    # the patch could be the face of a rock there, or the top of a nearer one's: verified short
    # of both, and of the 0.58 m that `clear` needs
    assert view.near_m < view.verified_m < 0.45


def test_verify_corridor_speckles_smaller_than_a_rock_do_not_stop_it(ground):
    observed = np.ones((H, W), bool)
    observed[ROI.top::9, ::9] = False  # single unmatched pixels, one in 81
    assert verify_corridor(observed, ground, GEOMETRY, ROI, **KW).verified_m == pytest.approx(2.5)


def test_verify_corridor_unseen_ground_beside_the_corridor_does_not_count(ground):
    observed = np.ones((H, W), bool)
    observed[:, :30] = False  # beside the path at every distance in view
    observed[:, -30:] = False
    assert verify_corridor(observed, ground, GEOMETRY, ROI, **KW).verified_m > 2.0


def test_verify_corridor_nothing_is_seen_behind_a_detected_rock(ground):
    view = verify_corridor(np.ones((H, W), bool), ground, GEOMETRY, ROI, obstacle_m=1.2, **KW)
    assert view.verified_m == pytest.approx(1.2)


def test_verify_corridor_nothing_observed_is_verified_no_farther_than_its_nearest_ground(ground):
    view = verify_corridor(np.zeros((H, W), bool), ground, GEOMETRY, ROI, **KW)
    assert view.verified_m == pytest.approx(view.near_m)


def test_verify_corridor_rejects_a_mask_that_is_not_boolean(ground):
    with pytest.raises(ValueError, match="observed must be \\(H, W\\) bool"):
        verify_corridor(np.ones((H, W), np.uint8), ground, GEOMETRY, ROI, **KW)
