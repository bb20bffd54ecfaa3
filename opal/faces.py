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
    rows, cols = np.indices(outline.shape)
    behind = ground.plane_disparity(cols + left, rows + top) >= geometry.focal_baseline / classify.max_range_m
    face = _face_pixels(
        outline,
        measured,
        np.isnan(outline) & behind,
        tolerance_px=tolerance_px,
        focal_px=geometry.focal_px,
        min_disparity_px=geometry.focal_baseline / classify.max_range_m,
    )
    if face is None:
        return None
    v, u, ends, d = face
    heights = [_height(ground, geometry, top + pv, left + pu, outline[pv, pu]) for pv, pu in ends]
    own = _height(ground, geometry, top + v, left + u, d)
    keep = np.logical_and.reduce([hh >= classify.obstacle_height_m for hh in heights])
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
    tolerance_px: float,
    focal_px: float,
    min_disparity_px: float,
):
    """The pixels of faces between outline pixels, their outline pixels, and their disparities.

    A run is the ``open_`` pixels of a row between two outline pixels within ``tolerance_px`` of
    one disparity (two limbs of one depth: the matcher's error twice, as
    :func:`opal.obstacles.grow_faint_faces` joins a face). It is a face when every match in it
    (``measured``: a faint one) lies between the outline's depth and the nearest a face can come
    (else it is a gap onto something behind), and when the outline closes at least half of its
    unmatched width above or below, at the outline's depth (something nearer may hide the outline
    over part of it; a gap between two rocks is open above and below). A face's unmatched pixels
    are put at the nearest it can come: a rock as deep as it is wide, round in the row (a dome,
    a boulder; a slab is nearer its limbs), for the safety margins (a dome's front is a radius
    nearer than its limbs); its matched ones keep their own disparity.

    Returns:
        (v, u, ends, d): the pixels, [(v, u)] of each one's left limb, right limb and closing
        pixel (its left limb again where it has its own match), and their disparities; or None.
    """
    h, w = outline.shape
    v, u = np.nonzero(open_)
    lo_u = _nearest(open_, axis=1, before=True)[v, u]
    hi_u = _nearest(open_, axis=1, before=False)[v, u]
    # up and down, the outline is looked for over the sky too
    lo_v = _nearest(np.isnan(outline), axis=0, before=True)[v, u]
    hi_v = _nearest(np.isnan(outline), axis=0, before=False)[v, u]
    ends = (lo_u >= 0) & (hi_u < w)
    v, u, lo_u, hi_u, lo_v, hi_v = (a[ends] for a in (v, u, lo_u, hi_u, lo_v, hi_v))
    d_lo, d_hi = outline[v, lo_u], outline[v, hi_u]
    with np.errstate(invalid="ignore"):
        one_depth = np.abs(d_lo - d_hi) <= tolerance_px
    v, u, lo_u, hi_u, lo_v, hi_v, d_lo, d_hi = (a[one_depth] for a in (v, u, lo_u, hi_u, lo_v, hi_v, d_lo, d_hi))
    if v.size == 0:
        return None
    radius, offset = (hi_u - lo_u) / 2.0, u - (lo_u + hi_u) / 2.0
    bulge = np.sqrt(np.maximum(radius * radius - offset * offset, 0.0)) / focal_px
    silhouette = d_lo + (d_hi - d_lo) * (u - lo_u) / (hi_u - lo_u)  # the outline's depth there
    nearest = np.maximum(d_lo, d_hi) / np.maximum(1.0 - bulge, 0.5)
    m = measured[v, u]
    hollow = np.isnan(m)
    run = v * w + lo_u
    with np.errstate(invalid="ignore"):
        elsewhere = ~hollow & ~((m >= silhouette - tolerance_px) & (m <= nearest + tolerance_px))
        above = np.abs(_at(outline, lo_v, u) - silhouette) <= tolerance_px
        closed = above | (np.abs(_at(outline, hi_v, u) - silhouette) <= tolerance_px)
    ids, run_of = np.unique(run, return_inverse=True)
    share = np.bincount(run_of, weights=hollow & closed, minlength=ids.size) / np.maximum(
        np.bincount(run_of, weights=hollow, minlength=ids.size), 1
    )
    keep = ~np.isin(run, run[elsewhere]) & (share[run_of] >= 0.5) & (silhouette >= min_disparity_px)
    closing = hollow & closed
    end_v = np.where(closing, np.where(above, lo_v, hi_v), v)
    end_u = np.where(closing, u, lo_u)
    d = np.where(hollow, nearest, m)
    v, u, lo_u, hi_u, end_v, end_u, d = (a[keep] for a in (v, u, lo_u, hi_u, end_v, end_u, d))
    if v.size == 0:
        return None
    return v, u, [(v, lo_u), (v, hi_u), (end_v, end_u)], d


def _nearest(open_: np.ndarray, *, axis: int, before: bool) -> np.ndarray:
    """The index along ``axis`` of the nearest pixel not ``open_`` before (or after) each pixel.

    -1 (or the size along ``axis``) where there is none.
    """
    size = open_.shape[axis]
    index = np.indices(open_.shape)[axis]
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
