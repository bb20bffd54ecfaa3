"""A rock's unmatched face inside its matched outline (opal.faces.fill_hollow_faces, stereo.hollow_faces)."""

from __future__ import annotations

import numpy as np

from opal.config import ClassifyConfig, RoiConfig
from opal.faces import fill_hollow_faces
from opal.obstacles import measure_points
from opal.roi import select_roi
from opal.stereo import Disparity, StereoMatch
from tests.helpers import rover_geometry
from tests.opal.detector.test_faint_faces import CONFIGS, H, W, _ground

GEOMETRY = rover_geometry()
ROI = select_roi(np.zeros((H, W), np.uint8), config=RoiConfig())
D_ROCK = GEOMETRY.focal_baseline / 0.8  # a dark rock 0.8 m ahead, 60 columns (10 cm) wide
COLUMNS = slice(300, 360)


def _scene(*, top_outline: bool = True, inside: float | None = None):
    """The rock's outline matched (its limbs and its top, textured), its face matched nowhere."""
    ground_d, ground = _ground()
    contact = int(ground.plane_row(330.0, D_ROCK))
    rows = slice(contact - 40, contact)
    faint = ground_d.copy()
    faint[rows, COLUMNS] = np.nan if inside is None else inside  # the face: no match at any texture
    outline = np.zeros((H, W), bool)
    outline[rows, 300:303] = outline[rows, 357:360] = True  # the limbs
    if top_outline:
        outline[rows.start : rows.start + 3, COLUMNS] = True  # its top against the ground beyond
    faint[outline] = D_ROCK
    textured = outline.copy()
    textured[contact:] = True  # the near ground's texture
    disparity = np.where(textured, faint, np.nan).astype(np.float32)
    stereo = StereoMatch(
        disparity=Disparity(disparity_px=disparity, confidence=np.where(outline, 0.0, 1.0).astype(np.float32)),
        obstacle_textured=textured,
        matched_share=1.0,
        ground_disparity_px=faint,
        noise_sigma_dn=1.0,
    )
    return stereo, ground, rows


def _face_candidates(stereo: StereoMatch, ground, rows: slice) -> np.ndarray:
    points = measure_points(stereo, ground, GEOMETRY, **CONFIGS)
    inside = (points.v_px >= rows.start + 3) & (points.v_px < rows.stop) & (points.u_px >= 303) & (points.u_px < 357)
    return points.disparity_px[inside & points.candidate]


def test_an_unmatched_face_inside_a_rocks_outline_becomes_its_points_no_farther_than_the_outline():
    stereo, ground, rows = _scene()
    assert _face_candidates(stereo, ground, rows).size == 0  # the outline only: too few for a rock
    filled = fill_hollow_faces(stereo, ground, GEOMETRY, ROI, classify=ClassifyConfig())
    assert filled is not None
    face = _face_candidates(filled, ground, rows)
    # the face where its limbs stand over the obstacle line: the upper 22 of its 40 rows (6.7 cm),
    # its top outline's 3 rows aside
    assert face.size >= 54 * 18
    # never farther than the outline; nearer by at most a radius of the rock (a dome's front)
    radius_px = 30.0
    assert face.min() >= D_ROCK - 1e-3
    assert face.max() <= D_ROCK / (1.0 - radius_px / GEOMETRY.focal_px) + 1e-3
    # the nearest in the middle, where a round rock's front is
    row = filled.disparity.disparity_px[rows.start + 10, 303:357]
    assert np.argmax(row) in (26, 27) and row[26] == face.max()


def test_a_gap_between_two_rocks_open_above_is_no_face():
    # two limbs at one depth with nothing over the gap between them: the unmatched sky or a black
    # shadow between two rocks, not one rock's face
    stereo, ground, rows = _scene(top_outline=False)
    filled = fill_hollow_faces(stereo, ground, GEOMETRY, ROI, classify=ClassifyConfig())
    assert filled is None or _face_candidates(filled, ground, rows).size == 0


def test_a_gap_showing_the_ground_behind_is_no_face():
    # the same outline round a gap matched at the ground's depth behind (farther than the limbs)
    stereo, ground, rows = _scene(inside=GEOMETRY.focal_baseline / 2.0)
    filled = fill_hollow_faces(stereo, ground, GEOMETRY, ROI, classify=ClassifyConfig())
    assert filled is None or _face_candidates(filled, ground, rows).size == 0
