"""A rock's face the matcher could not measure, given the depth of its outline (``stereo.hollow_faces``).

A dark, shaded or smooth face has no texture to match, and no gate relative to the noise can
give it one. What the matcher does measure of such a rock is its outline, where the face meets
a brighter or darker background: the limbs, and the top against the sky or the ground beyond.
An occluding contour moves with the rock, so the outline is at the rock's depth (fattened by the
block on the background's side, at the same depth). Between two outline pixels of a row at one
depth, a run with no match at another depth, which the outline closes above or below, is the
rock's face; a gap onto what lies behind the rock (ground, sky, another rock) is matched at that
depth in the run, or is open above and below (development split: 76 of the 126 misses with no
detection near them were rocks seen by their outline only, e.g. seed 1000's 28 cm dark rock under a
cloudy sky and seed 1017's saturated white dome; benchmarks/RESULTS.md).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from opal.cloud import StereoGeometry, reproject_points
from opal.config import ClassifyConfig, StereoConfig
from opal.ground import GroundModel
from opal.roi import Roi
from opal.stereo import StereoMatch, discontinuity_radius_px
from vocab.arrays import nonzero_rc

if TYPE_CHECKING:
    from opal.obstacles import FramePoints


def fill_hollow_faces(
    stereo: StereoMatch,
    ground: GroundModel,
    geometry: StereoGeometry,
    roi: Roi,
    *,
    classify: ClassifyConfig,
    tolerance_px: float = 1.0,
) -> StereoMatch | None:
    """Give the face inside a rock's matched outline the depth it can have (:func:`_face_pixels`).

    The outline is the matched pixels over the obstacle texture gate (noise matched over a black
    sky, the filter's fill under that gate, closes no face). Only where the ground plane lies within
    ``classify.max_range_m`` behind a pixel would a gap there show matched ground; farther up it
    shows far ground or the sky, black on the Moon and as unmatched as a dark face, so nothing is
    filled there. The two limbs of a filled pixel and its closing pixel stand over
    ``classify.obstacle_height_m`` (an upright outline, not the ground model's error over far
    ridges), the pixel itself between ``classify.base_height_m`` and ``classify.max_height_m``.

    Returns:
        The stereo match with the face's pixels matched, textured and trusted (their depth is
        the outline's, or their own faint match's), or None when nothing is filled.
    """
    top, bottom, left, right = roi.top, roi.bottom, roi.left, roi.right
    window = np.s_[top:bottom, left:right]
    matched = stereo.disparity.disparity_px[window]
    outline = np.where(stereo.obstacle_textured[window], matched, np.nan)
    measured = np.where(np.isfinite(matched), matched, stereo.ground_disparity_px[window])
    rows = np.arange(top, bottom, dtype=np.float64)[:, None]
    cols = np.arange(left, right, dtype=np.float64)[None, :]
    in_range_px = geometry.focal_baseline / classify.max_range_m
    behind = ground.plane_disparity(cols, rows) >= in_range_px

    def upright(v: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        return _height(ground, geometry, top + v, left + u, d) >= classify.obstacle_height_m

    face = _face_pixels(
        outline,
        measured,
        np.isnan(outline) & behind,
        upright=upright,
        tolerance_px=tolerance_px,
        focal_px=geometry.focal_px,
        min_disparity_px=in_range_px,
    )
    if face is None:
        return None
    v, u, (end_v, end_u), d = face
    own = _height(ground, geometry, top + v, left + u, d)
    keep = upright(end_v, end_u, outline[end_v, end_u])
    keep &= (own >= classify.base_height_m) & (own <= classify.max_height_m)
    if not keep.any():
        return None
    fv, fu = top + v[keep], left + u[keep]
    disparity = stereo.disparity.disparity_px.copy()
    disparity[fv, fu] = d[keep]
    confidence = stereo.disparity.confidence.copy()
    confidence[fv, fu] = 1.0
    obstacle_textured = stereo.obstacle_textured.copy()
    obstacle_textured[fv, fu] = True
    return replace(
        stereo,
        disparity=replace(stereo.disparity, disparity_px=disparity, confidence=confidence),
        obstacle_textured=obstacle_textured,
    )


def _face_pixels(
    outline: np.ndarray,
    measured: np.ndarray,
    open_: np.ndarray,
    *,
    upright,
    tolerance_px: float,
    focal_px: float,
    min_disparity_px: float,
):
    """The pixels of faces between outline pixels, each one's closing pixel, and their disparities.

    A run is the ``open_`` pixels of a row between two outline pixels within ``tolerance_px`` of
    one disparity (two limbs of one depth: the matcher's error twice, as
    the faint faces (:func:`grow_faint_faces`) join a face), both ``upright(v, u, d)``. It is a
    face when every match in it (``measured``: a faint one) lies between the outline's depth and
    the nearest a face can come (else it is a gap onto something behind), and when the outline
    closes at least half of its unmatched width above or below, at the outline's depth (something
    nearer may hide the outline over part of it; a gap between two rocks is open above and
    below). A face's unmatched pixels are put at the nearest it can come
    (:func:`_nearest_face_disparity`), for the safety margins; its matched ones keep their own.

    Returns:
        (v, u, (end_v, end_u), d): the pixels, each one's closing pixel (its left limb where it
        has its own match), and their disparities; or None.
    """
    h, w = outline.shape
    step = np.diff(np.pad(open_, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    row, first = nonzero_rc(step == 1)  # the runs in raster order: first open column, and past the last
    lo_u, hi_u = first - 1, nonzero_rc(step == -1)[1]
    d_lo, d_hi = outline[row, np.maximum(lo_u, 0)], outline[row, np.minimum(hi_u, w - 1)]
    with np.errstate(invalid="ignore"):
        runs = (lo_u >= 0) & (hi_u < w) & (np.abs(d_lo - d_hi) <= tolerance_px)
    row, lo_u, hi_u, d_lo, d_hi = (a[runs] for a in (row, lo_u, hi_u, d_lo, d_hi))
    runs = upright(row, lo_u, d_lo) & upright(row, hi_u, d_hi)
    row, lo_u, hi_u, d_lo, d_hi = (a[runs] for a in (row, lo_u, hi_u, d_lo, d_hi))
    if row.size == 0:
        return None
    length = hi_u - lo_u - 1
    run = np.repeat(np.arange(row.size), length)
    u = lo_u[run] + 1 + np.arange(run.size) - np.repeat(np.cumsum(length) - length, length)
    v, lo_u, hi_u, d_lo, d_hi = row[run], lo_u[run], hi_u[run], d_lo[run], d_hi[run]
    silhouette = d_lo + (d_hi - d_lo) * (u - lo_u) / (hi_u - lo_u)  # the outline's depth there
    nearest = _nearest_face_disparity(np.maximum(d_lo, d_hi), lo_u, hi_u, u, focal_px=focal_px)
    m = measured[v, u]
    hollow = np.isnan(m)
    # up and down, the outline is looked for over the sky too
    no_outline = np.isnan(outline)
    lo_v = _nearest(no_outline, axis=0, before=True)[v, u]
    hi_v = _nearest(no_outline, axis=0, before=False)[v, u]
    with np.errstate(invalid="ignore"):
        elsewhere = ~hollow & ~((m >= silhouette - tolerance_px) & (m <= nearest + tolerance_px))
        above = np.abs(_at(outline, lo_v, u) - silhouette) <= tolerance_px
        closed = above | (np.abs(_at(outline, hi_v, u) - silhouette) <= tolerance_px)
    closing = hollow & closed
    share = np.bincount(run, weights=closing, minlength=row.size) / np.maximum(
        np.bincount(run, weights=hollow, minlength=row.size), 1
    )
    gap = np.bincount(run, weights=elsewhere, minlength=row.size) > 0
    keep = ~gap[run] & (share[run] >= 0.5) & (silhouette >= min_disparity_px)
    end_v = np.where(closing, np.where(above, lo_v, hi_v), v)
    end_u = np.where(closing, u, lo_u)
    d = np.where(hollow, nearest, m)
    v, u, end_v, end_u, d = (a[keep] for a in (v, u, end_v, end_u, d))
    if v.size == 0:
        return None
    return v, u, (end_v, end_u), d


def _nearest_face_disparity(
    limbs_px: np.ndarray, lo_u: np.ndarray, hi_u: np.ndarray, u: np.ndarray, *, focal_px: float
) -> np.ndarray:
    """The largest disparity a face can have at column ``u`` between limbs at ``lo_u`` and ``hi_u``.

    A rock as deep as it is wide, round in the row (a dome, a boulder; a slab is nearer its
    limbs): a radius of half the span, so at most ``sqrt(r^2 - x^2)`` pixels' worth of depth
    nearer than limbs at ``limbs_px``, x off the middle (a dome's front is a radius nearer).
    """
    radius, offset = (hi_u - lo_u) / 2.0, u - (lo_u + hi_u) / 2.0
    bulge = np.sqrt(np.maximum(radius * radius - offset * offset, 0.0)) / focal_px
    return limbs_px / np.maximum(1.0 - bulge, 0.5)


def _nearest(open_: np.ndarray, *, axis: int, before: bool) -> np.ndarray:
    """The index along ``axis`` of the nearest pixel not ``open_`` before (or after) each pixel.

    -1 (or the size along ``axis``) where there is none.
    """
    size = open_.shape[axis]
    index = np.arange(size).reshape((-1, 1) if axis == 0 else (1, -1))
    if before:
        return np.maximum.accumulate(np.where(open_, -1, index), axis=axis)
    flipped = np.flip(np.where(open_, size, index), axis=axis)
    return np.flip(np.minimum.accumulate(flipped, axis=axis), axis=axis)


def _at(values: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``values[v, u]``, NaN where ``v`` is off the array (no pixel there)."""
    inside = (v >= 0) & (v < values.shape[0])
    return np.where(inside, values[np.clip(v, 0, values.shape[0] - 1), u], np.nan)


def _height(ground: GroundModel, geometry: StereoGeometry, v: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Heights above the local ground of rectified pixels at disparity ``d`` (NaN: no height)."""
    return ground.height_of(reproject_points(u, v, d.astype(np.float64), geometry))


def grow_faint_faces(
    points: FramePoints,
    stereo: StereoMatch,
    ground: GroundModel,
    geometry: StereoGeometry,
    *,
    stereo_config: StereoConfig,
    classify: ClassifyConfig,
    tolerance_px: float = 0.5,
) -> StereoMatch | None:
    """Give a found rock its faint face beyond ``stereo.faint_texture_range_m`` (``stereo.faint_faces``).

    Farther than that range only texture over the fixed gates makes obstacle points, so a dark
    or smooth rock is its limbs and lit rim (development split, seed 1000: a 28 cm rock 1.1-1.95 m
    ahead, 47 such points where its area needs 81, while SGBM matched its face at the frame's
    noise floor, within 0.5 px of one disparity over 60 rows). A match at the noise floor
    (``StereoMatch.ground_disparity_px``, WLS-trusted, in range) standing between the base line
    and ``classify.max_height_m`` is given to a rock when it is joined (8-connected, through such
    matches) to the rock's points above the obstacle line and lies between two of them in its row,
    both within ``tolerance_px`` (the matcher's error) of its disparity; where beyond the row's
    outermost points the scene is not at that depth or nearer (:func:`_rows_bounded`); and where
    those points, and the face with them, stand the obstacle line tall in some column: a face
    between the rock's limbs. In the rows without a limb point on each side, :func:`_level_with_limbs`.

    Returns:
        The stereo match with those matches in its disparity and its obstacle texture (the points
        measured from it see them as the rock's), or None when no face grows.
    """
    G = stereo.ground_disparity_px
    D = stereo.disparity.disparity_px
    trusted = stereo.disparity.confidence >= stereo_config.wls_min_confidence
    with np.errstate(invalid="ignore"):
        faint = (
            np.isfinite(G) & ~stereo.obstacle_textured & trusted & (G >= geometry.focal_baseline / classify.max_range_m)
        )
    v, u = nonzero_rc(faint)
    seeds = points.candidate & (points.height_m >= classify.obstacle_height_m)  # a rock's, not a pebble's
    if v.size == 0 or seeds.sum() < 2:
        return None
    heights = ground.height_of(reproject_points(u, v, G[v, u].astype(np.float64), geometry))
    upright = (heights >= classify.base_height_m) & (heights <= classify.max_height_m)
    mask = np.zeros(D.shape, np.uint8)
    mask[v[upright], u[upright]] = 1
    sv, su = points.v_px[seeds], points.u_px[seeds]
    mask[sv, su] = 1
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    seed_labels = labels[sv, su]
    sd = points.disparity_px[seeds]
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, seed_labels, sd)
    np.maximum.at(hi, seed_labels, sd)
    fv, fu = v[upright], u[upright]
    lab = labels[fv, fu]
    g = G[fv, fu]
    # between two of the rock's points in its row, at their disparity: a face between its limbs,
    # not the ground their disparity spills onto beside them
    h, w = D.shape
    seed_key = (seed_labels * h + sv) * w + su
    order = np.argsort(seed_key)
    seed_key, seed_d = seed_key[order], sd[order]
    key = (lab * h + fv) * w + fu
    right = np.clip(np.searchsorted(seed_key, key), 1, seed_key.size - 1)
    left = right - 1
    same_row = (seed_key[left] // w == key // w) & (seed_key[right] // w == key // w)
    between = same_row & (seed_key[left] < key) & (seed_key[right] > key)
    # and a face lies between its own limbs, at their depth: a gap between two rocks at two depths
    # holds the ground behind them, which the matcher smears over with the nearer one's disparity
    one_depth = np.abs(seed_d[left] - seed_d[right]) <= 2 * tolerance_px
    keep = between & one_depth & (np.abs(g - seed_d[left]) <= tolerance_px)
    keep &= _rows_bounded(seed_key, seed_d, key // w, D, stereo_config, tolerance_px)
    # and a rock's points stand the obstacle line tall in some column (a limb, an edge), and so does
    # its face with them: a skyline's mismatches and the strip of ground they join are a few rows
    with np.errstate(invalid="ignore"):  # a component without points: inf - inf, no face
        rows_3cm = classify.obstacle_height_m * (lo + hi) / 2.0 / geometry.baseline_m
    seed_column = np.bincount(seed_labels * w + su, minlength=n * w).reshape(n, w)
    face = _face_columns(lab[keep], fu[keep], seed_column)
    keep &= (seed_column.max(axis=1) >= rows_3cm)[lab] & (face.max(axis=1) >= rows_3cm)[lab]
    faint_face = (lab, key, fu, g)
    limbs = (seed_key, seed_d, seed_labels, sv, su, lo, hi, seed_column, rows_3cm)
    keep |= _level_with_limbs(faint_face, limbs, D, stereo_config, tolerance_px)
    if not keep.any():
        return None
    disparity = D.copy()
    disparity[fv[keep], fu[keep]] = g[keep]
    textured = stereo.obstacle_textured.copy()
    textured[fv[keep], fu[keep]] = True
    return replace(stereo, disparity=replace(stereo.disparity, disparity_px=disparity), obstacle_textured=textured)


def _level_with_limbs(faint_face, limbs, disparity_px, stereo_config, tolerance_px):
    """The faint matches of a rock's face in the rows where its limbs are not both textured.

    A low-texture rock far off has texture on its limbs in a few rows only (the second development
    split, seed 2018: a 10 cm pillar at 1.65 m, its face matched at one depth in every row, its limbs
    textured in 3 and 8 rows), so few rows hold a limb point on each side. Such a match is its face
    when its component's points lie at one depth (within twice the matcher's ``tolerance_px``) and
    so does the match; it lies inside their columns; those points stand at least half the obstacle
    line tall (a skyline's mismatches are a band of a few rows: a choice); beyond the row's outermost
    face or points the scene is not at that depth or nearer (:func:`_rows_bounded`); and its own
    column of face and points stands the obstacle line tall.
    """
    lab, key, fu, g = faint_face
    seed_key, seed_d, seed_labels, sv, su, lo, hi, seed_column, rows_3cm = limbs
    n, w = seed_column.shape
    h = disparity_px.shape[0]
    first_col, last_col = np.full(n, w), np.full(n, -1)
    first_row, last_row = np.full(n, h), np.full(n, -1)
    np.minimum.at(first_col, seed_labels, su)
    np.maximum.at(last_col, seed_labels, su)
    np.minimum.at(first_row, seed_labels, sv)
    np.maximum.at(last_row, seed_labels, sv)
    with np.errstate(invalid="ignore"):  # a component without points: no depth
        level = (hi - lo <= 2 * tolerance_px)[lab] & (g >= lo[lab] - tolerance_px) & (g <= hi[lab] + tolerance_px)
        level &= (last_row - first_row + 1 >= rows_3cm / 2)[lab]
    level &= (fu >= first_col[lab]) & (fu <= last_col[lab])
    if not level.any():
        return level
    union_key = np.concatenate([seed_key, key[level]])
    order = np.argsort(union_key, kind="stable")
    union_d = np.concatenate([seed_d, g[level]])[order]
    level[level] = _rows_bounded(union_key[order], union_d, key[level] // w, disparity_px, stereo_config, tolerance_px)
    tall = _face_columns(lab[level], fu[level], seed_column)
    with np.errstate(invalid="ignore"):
        return level & (tall[lab, fu] >= rows_3cm[lab])


def _face_columns(lab: np.ndarray, fu: np.ndarray, seed_column: np.ndarray) -> np.ndarray:
    """(n, W) rows of face and points in each component's columns that hold some face (0 elsewhere)."""
    n, w = seed_column.shape
    face = np.bincount(lab * w + fu, minlength=n * w).reshape(n, w)
    return np.where(face > 0, face + seed_column, 0)


def _rows_bounded(
    seed_key: np.ndarray,
    seed_d: np.ndarray,
    row_key: np.ndarray,
    disparity_px: np.ndarray,
    stereo_config: StereoConfig,
    tolerance_px: float,
) -> np.ndarray:
    """Whether each ``row_key`` (component x row) has its rock's points ending on both sides of it.

    A rock's face is bounded: beyond its outermost points in a row (past the matcher's
    depth-discontinuity radius, where it fattens the nearer depth) the scene is farther or
    unmatched, except in the row or two of its base. A surface that goes on at the same depth or
    nearer there (a rise of the ground, a skyline's edge: the named walkable_only and rock_field)
    is no rock's face. ``seed_key`` is sorted (component, row, column); the flanks are read in every
    match, trusted or not (the WLS confidence is low along depth edges).
    """
    h, w = disparity_px.shape
    rows_of_seeds = seed_key // w
    groups, first = np.unique(rows_of_seeds, return_index=True)
    last = np.append(first[1:], seed_key.size) - 1
    radius = discontinuity_radius_px(stereo_config)
    steps = np.arange(radius + 1, 3 * radius + 1)
    row = groups % h
    same = np.zeros(groups.size, dtype=int)
    for end, sign in ((first, -1), (last, 1)):
        cols = (seed_key[end] % w)[:, None] + sign * steps[None, :]
        inside = (cols >= 0) & (cols < w)
        flank = np.where(inside, disparity_px[row[:, None], np.clip(cols, 0, w - 1)], np.nan)
        with np.errstate(invalid="ignore"):
            goes_on = flank >= seed_d[end][:, None] - tolerance_px
        same += 2 * goes_on.sum(axis=1) >= steps.size
    where = np.clip(np.searchsorted(groups, row_key), 0, groups.size - 1)
    return (groups[where] == row_key) & (same[where] == 0)
