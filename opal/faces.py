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

import numpy as np

from opal.cloud import StereoGeometry, reproject_points
from opal.config import ClassifyConfig
from opal.ground import GroundModel
from opal.roi import Roi
from opal.stereo import StereoMatch
from vocab.arrays import nonzero_rc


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
    :func:`opal.obstacles.grow_faint_faces` joins a face), both ``upright(v, u, d)``. It is a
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
