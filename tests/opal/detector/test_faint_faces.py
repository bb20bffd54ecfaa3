"""A found rock's faint far face (opal.faces.grow_faint_faces, the option stereo.faint_faces)."""

from __future__ import annotations

import numpy as np

from opal.config import ClassifyConfig, GroundConfig, RoiConfig, StereoConfig
from opal.faces import grow_faint_faces
from opal.ground import AttitudePrior, expected_plane, fit_ground
from opal.obstacles import measure_points
from opal.roi import select_roi
from opal.stereo import Disparity, StereoMatch
from tests.helpers import rover_geometry

GEOMETRY = rover_geometry()
H, W = 480, 640
CONFIGS = dict(stereo_config=StereoConfig(), classify=ClassifyConfig(), ground_config=GroundConfig())


def _ground():
    alpha, beta, gamma, _ = expected_plane(AttitudePrior(), GEOMETRY)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    d = (alpha * (u - GEOMETRY.cx_px) + beta * (v - GEOMETRY.cy_px) + gamma).astype(np.float32)
    d[d < 1.0] = np.nan
    roi = select_roi(np.zeros((H, W), np.uint8), config=RoiConfig())
    disparity = Disparity(disparity_px=d.copy(), confidence=np.ones_like(d))
    model = fit_ground(
        disparity, roi, GEOMETRY, prior=AttitudePrior(), nominal_height_m=0.1, min_confidence=0.5, config=GroundConfig()
    ).model
    return d, model


def _scene(face_px: float):
    """A rock 1.6 m ahead, 60 rows up from the ground: textured limbs, a face matched at the noise floor."""
    d, ground = _ground()
    d_rock = GEOMETRY.focal_baseline / 1.6
    contact = int(ground.plane_row(320.0, d_rock))
    rows = slice(contact - 60, contact)
    faint = d.copy()  # the matcher's disparity wherever the texture reaches the frame's noise
    faint[rows, 300:360] = face_px
    faint[rows, 300:304] = faint[rows, 356:360] = d_rock  # the limbs against the sky, textured
    textured = np.zeros((H, W), bool)
    textured[contact:] = True  # the near ground's texture
    textured[rows, 300:304] = textured[rows, 356:360] = True
    gated = np.where(textured, faint, np.nan).astype(np.float32)
    stereo = StereoMatch(
        disparity=Disparity(disparity_px=gated, confidence=np.ones_like(gated)),
        obstacle_textured=textured,
        matched_share=1.0,
        ground_disparity_px=faint,
        noise_sigma_dn=1.0,
    )
    return stereo, ground, rows


def _grown(stereo: StereoMatch, ground):
    """The frame's points with the faint faces, and the stereo match, as the detector takes them."""
    points = measure_points(stereo, ground, GEOMETRY, **CONFIGS)
    grown = grow_faint_faces(
        points, stereo, ground, GEOMETRY, stereo_config=CONFIGS["stereo_config"], classify=CONFIGS["classify"]
    )
    if grown is None:
        return points, stereo
    return measure_points(grown, ground, GEOMETRY, **CONFIGS), grown


def _candidates_in_face(points, rows) -> int:
    inside = (points.v_px >= rows.start) & (points.v_px < rows.stop) & (points.u_px >= 304) & (points.u_px < 356)
    return int((inside & points.candidate).sum())


def test_a_faint_face_between_a_rocks_limbs_becomes_its_points():
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    points = measure_points(stereo, ground, GEOMETRY, **CONFIGS)
    assert _candidates_in_face(points, rows) == 0  # the fixed gates: the limbs only
    grown, grown_stereo = _grown(stereo, ground)
    # all of the face's rows above the base line: 52 columns, most of its 60 rows
    assert _candidates_in_face(grown, rows) >= 52 * 50
    assert grown_stereo.obstacle_textured[rows, 330].sum() >= 50


def test_a_faint_face_whose_limbs_are_textured_in_a_few_rows_only_becomes_its_points():
    # dev2 seed 2018: a low-texture pillar 1.65 m off, its face matched at one depth in every row,
    # its limbs textured in a few rows only, never both in more than a few
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    top = rows.start
    textured = stereo.obstacle_textured.copy()
    textured[rows, 300:304] = textured[rows, 356:360] = False
    textured[top + 12 : top + 15, 300:304] = True  # the left limb: 3 rows
    textured[top + 10 : top + 20, 356:360] = True  # the right limb: 10 rows, a 3 cm limb is 9.4
    few = _with(stereo, faint=stereo.ground_disparity_px, textured=textured, matched=textured)
    grown, _ = _grown(few, ground)
    assert _candidates_in_face(grown, rows) >= 52 * 45


def test_a_faint_match_at_another_depth_is_not_the_rocks_face():
    # the face matched 1 px off the limbs' disparity (8 cm at 1.6 m): something else, left alone
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6 + 1.0)
    grown, _ = _grown(stereo, ground)
    assert _candidates_in_face(grown, rows) == 0


def test_a_faint_patch_under_a_sliver_of_points_grows_no_taller_than_the_sliver():
    # mismatches along a skyline: a few rows of points over faint ground at their disparity
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    textured = stereo.obstacle_textured.copy()
    textured[rows] = False
    top = rows.start
    textured[top : top + 3, 300:360] = True  # the sliver
    sliver = StereoMatch(
        disparity=Disparity(
            disparity_px=np.where(textured, stereo.ground_disparity_px, np.nan).astype(np.float32),
            confidence=stereo.disparity.confidence,
        ),
        obstacle_textured=textured,
        matched_share=1.0,
        ground_disparity_px=stereo.ground_disparity_px,
        noise_sigma_dn=1.0,
    )
    grown, _ = _grown(sliver, ground)
    below = (grown.v_px >= top + 3) & (grown.v_px < rows.stop) & grown.candidate
    assert not below.any()


def test_the_ground_between_two_rocks_at_two_depths_is_neither_rocks_face():
    # two rocks side by side in the same rows, 1.6 and 2.1 m off; the faint ground between them
    # matched at depths between theirs joins them, but matches neither's limbs
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    d_far = GEOMETRY.focal_baseline / 2.1
    faint, textured = stereo.ground_disparity_px.copy(), stereo.obstacle_textured.copy()
    faint[rows, 360:420] = np.linspace(GEOMETRY.focal_baseline / 1.6, d_far, 60)  # the ground between
    faint[rows, 420:440] = d_far
    textured[rows, 420:424] = textured[rows, 436:440] = True  # the far rock's limbs
    two = StereoMatch(
        disparity=Disparity(
            disparity_px=np.where(textured, faint, np.nan).astype(np.float32), confidence=stereo.disparity.confidence
        ),
        obstacle_textured=textured,
        matched_share=1.0,
        ground_disparity_px=faint,
        noise_sigma_dn=1.0,
    )
    grown, _ = _grown(two, ground)
    # more than the matcher's 0.5 px from either limb's depth (the ramp: 0.05 px a column)
    gap = (grown.v_px >= rows.start) & (grown.v_px < rows.stop) & (grown.u_px >= 375) & (grown.u_px < 405)
    assert not (gap & grown.candidate).any()
    assert _candidates_in_face(grown, rows) >= 52 * 50  # the near rock's own face still


def _with(stereo: StereoMatch, *, faint: np.ndarray, textured: np.ndarray, matched: np.ndarray) -> StereoMatch:
    """The scene with other faint matches, texture, and matches beyond the texture (``matched``)."""
    disparity = np.where(textured | matched, faint, np.nan).astype(np.float32)
    return StereoMatch(
        disparity=Disparity(disparity_px=disparity, confidence=stereo.disparity.confidence),
        obstacle_textured=textured,
        matched_share=1.0,
        ground_disparity_px=faint,
        noise_sigma_dn=1.0,
    )


def test_a_faint_surface_going_on_beyond_the_points_at_their_depth_is_no_rocks_face():
    # a rise of the ground at a skyline (the named walkable_only): the surface the points lie on
    # goes on to either side at their depth, where a rock's sides give onto farther ground or sky
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    faint = stereo.ground_disparity_px.copy()
    faint[rows, 270:390] = GEOMETRY.focal_baseline / 1.6
    matched = np.zeros((H, W), bool)
    matched[rows, 270:390] = True
    rise = _with(stereo, faint=faint, textured=stereo.obstacle_textured, matched=matched)
    grown, _ = _grown(rise, ground)
    assert _candidates_in_face(grown, rows) == 0
    # the same face with the sky on either side is the rock's
    matched[rows, 270:300] = matched[rows, 360:390] = False
    rock = _with(stereo, faint=faint, textured=stereo.obstacle_textured, matched=matched)
    grown, _ = _grown(rock, ground)
    assert _candidates_in_face(grown, rows) >= 52 * 50


def test_a_strip_of_faint_ground_under_a_skylines_points_is_no_face():
    # the named two_rocks_in_line and walkable_only: mismatched points along a skyline, a few rows,
    # joined to a tall limb; the faint ground between them in those rows is a strip, not a face
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    top = rows.start
    faint, textured = stereo.ground_disparity_px.copy(), stereo.obstacle_textured.copy()
    textured[top + 5 : rows.stop, 300:304] = False  # the left limb: five rows, the right one whole
    strip = slice(top + 5, rows.stop)
    faint[strip, 304:356] = np.nan  # the faint match only in the five rows
    points_strip = _with(stereo, faint=faint, textured=textured, matched=textured)
    grown, _ = _grown(points_strip, ground)
    assert _candidates_in_face(grown, rows) == 0


def test_a_gap_between_two_rocks_at_two_depths_smeared_with_one_of_them_is_neither_rocks_face():
    # the named rock_field: the ground behind a gap between rocks 1.6 and 1.9 m off, matched at the
    # farther rock's disparity (the matcher fattens the nearer surface over the faint ground behind)
    stereo, ground, rows = _scene(face_px=GEOMETRY.focal_baseline / 1.6)
    d_far = GEOMETRY.focal_baseline / 1.9
    faint, textured = stereo.ground_disparity_px.copy(), stereo.obstacle_textured.copy()
    faint[rows, 360:440] = d_far
    textured[rows, 420:424] = textured[rows, 436:440] = True  # the farther rock's limbs
    two = _with(stereo, faint=faint, textured=textured, matched=textured)
    grown, _ = _grown(two, ground)
    gap = (grown.v_px >= rows.start) & (grown.v_px < rows.stop) & (grown.u_px >= 365) & (grown.u_px < 415)
    assert not (gap & grown.candidate).any()
    assert _candidates_in_face(grown, rows) >= 52 * 50  # the near rock's own face still
    face = (grown.v_px >= rows.start) & (grown.v_px < rows.stop) & (grown.u_px >= 424) & (grown.u_px < 436)
    assert (face & grown.candidate).sum() >= 12 * 45  # and the far one's, above its base line
