"""A rock's box in the image, and how its base shows (the float test's evidence).

DESIGN.md's box is of the cluster's points; a rock's silhouette goes on where stereo has none:
down to the ground under its base (:func:`box_to_ground`), to the image's side where stereo
cannot see (:func:`box_to_view_edges`), and across its shaded face (:func:`box_over_shaded_face`).
:func:`rock_box` applies them in order; :func:`box_over_face` carries it across a faint face
that stereo matched; :func:`box_in_raw_image` maps a box to the raw image.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np

from opal.calibration import Rectification, StereoCalibration, rectified_to_raw_pixels
from opal.cloud import StereoGeometry, reproject_points
from opal.cluster import pixel_box
from opal.ground import GroundModel
from opal.roi import Roi
from vocab.arrays import median

if TYPE_CHECKING:
    from opal.classify import ClusterPoints

BaseView = Literal["seen", "cut", "occluded", "unmatched"]  # how a cluster's base shows (base_visibility)


def rock_box(
    silhouette: ClusterPoints,
    base: BaseView,
    disparity_px: np.ndarray,
    ground: GroundModel,
    roi: Roi,
    *,
    shaded_face_share: float,
    image: tuple[np.ndarray, float] | None = None,
) -> tuple[int, int, int, int]:
    """The rectified box of a rock's silhouette, grown to the view's edges, the ground and its shaded face.

    It reaches the ground only where the base is seen or unmatched, not where a nearer rock hides it.
    ``image``: the camera's own grey and the frame's noise (:func:`box_over_shaded_face`).
    """
    box = box_to_view_edges(pixel_box(silhouette.u_px, silhouette.v_px), silhouette, roi, width=disparity_px.shape[1])
    if base in ("seen", "unmatched"):  # the silhouette reaches the ground, not a nearer rock
        box = box_to_ground(box, silhouette, ground, roi)
    front_px = float(silhouette.disparity_px.max())
    return box_over_shaded_face(
        box, disparity_px, ground, roi, unmatched_share=shaded_face_share, rock_px=front_px, image=image
    )


def box_over_face(
    box: tuple[int, int, int, int],
    silhouette: ClusterPoints,
    faint_disparity_px: np.ndarray,
    trusted: np.ndarray,
    ground: GroundModel,
    geometry: StereoGeometry,
    roi: Roi,
    *,
    base_height_m: float,
    tolerance_px: float = 0.5,
    owner: np.ndarray | None = None,
    label: int = -1,
) -> tuple[int, int, int, int]:
    """Carry a found rock's box across the columns of its face that stand above the ground.

    A faint or dark face is matched (SGBM finds its disparity) but its texture is under the
    obstacle gates, so the rock's points, and its box, are its limbs or its lit edge (on the
    development split two of three false positives were such a piece inside a true rock's box,
    a third of its width). ``faint_disparity_px`` is the matcher's disparity wherever the texture
    stands above the frame's own noise (``StereoMatch.ground_disparity_px``: under it, SGBM's
    smoothness carries a neighbour's disparity into a shadow), ``trusted`` the pixels of
    WLS-confidence enough. A column beside the box whose trusted matches in the box's rows are
    mostly at the rock's own disparity (within ``tolerance_px`` of its points') and above the base
    line (``base_height_m`` over the ground) is the rock's face: the box grows over such columns,
    from each side, by at most its own width. The ground beside a rock is at its height 0 there,
    so it stops the growth, and so does a column holding another cluster's points (``owner``:
    (H, W) each pixel's cluster, -1 none; this box's is ``label``), a rock beside it.
    """
    x0, y0, x1, y1 = box
    width = x1 - x0
    lo_col, hi_col = max(roi.left, x0 - width), min(roi.right, x1 + width)
    rows = slice(max(y0, roi.top), min(y1, roi.bottom))
    window = faint_disparity_px[rows, lo_col:hi_col]
    if window.size == 0:
        return box
    seen = np.isfinite(window) & trusted[rows, lo_col:hi_col]
    d_lo = float(silhouette.disparity_px.min()) - tolerance_px
    d_hi = float(silhouette.disparity_px.max()) + tolerance_px
    with np.errstate(invalid="ignore"):
        own = seen & (window >= d_lo) & (window <= d_hi)
    v, u = np.nonzero(own)
    face = np.zeros(own.shape, bool)
    if v.size:
        points = reproject_points(u + lo_col, v + rows.start, window[v, u].astype(np.float64), geometry)
        face[v, u] = ground.height_of(points) >= base_height_m
    # a column of the face stands above the ground over half the box's rows at least, and most of
    # what is matched there is the face's (beside a rock, the ground: height 0)
    on_face = face.sum(axis=0)
    is_face = (on_face >= max(3.0, 0.5 * window.shape[0])) & (on_face >= 0.5 * seen.sum(axis=0))
    if owner is not None:
        near = owner[rows, lo_col:hi_col]
        is_face &= ~((near >= 0) & (near != label)).any(axis=0)
    right = x1
    while right < hi_col and is_face[right - lo_col]:
        right += 1
    left = x0
    while left > lo_col and is_face[left - 1 - lo_col]:
        left -= 1
    return int(left), y0, int(right), y1


def box_in_raw_image(
    box: tuple[int, int, int, int], rectification: Rectification, calibration: StereoCalibration
) -> tuple[int, int, int, int]:
    """The rectified box's outline mapped into the raw left image, clipped to it."""
    x0, y0, x1, y1 = box
    xs = np.linspace(x0, x1, 5)
    ys = np.linspace(y0, y1, 5)
    outline = np.array([(x, y) for x in xs for y in (y0, y1)] + [(x, y) for y in ys for x in (x0, x1)], float)
    raw = rectified_to_raw_pixels(outline, rectification, calibration)
    w, h = calibration.image_size
    bx0, by0 = np.clip(np.floor(raw.min(axis=0)), 0, [w - 1, h - 1]).astype(int)
    bx1, by1 = np.clip(np.ceil(raw.max(axis=0)), 1, [w, h]).astype(int)
    return int(bx0), int(by0), int(max(bx1, bx0 + 1)), int(max(by1, by0 + 1))


def box_to_ground(
    box: tuple[int, int, int, int], points: ClusterPoints, ground: GroundModel, roi: Roi
) -> tuple[int, int, int, int]:
    """The box grown down to where the rock meets the ground.

    The points lower than the base line are not the obstacle's, but the rock's silhouette goes
    down to the ground: the row where the ground's disparity equals the rock's front's. The
    ground there is the local ground the points' heights were measured from (plane, profile and
    the offset of the ground around them): on undulating ground the profile is a row's middle.
    """
    x0, y0, x1, y1 = box
    front_d = float(np.percentile(points.disparity_px, 95))
    u = float(np.median(points.u_px))
    offset = float(median(ground.height_of(points.points_camera_m) - points.height_m))
    contact = ground.ground_row(u, front_d, offset_m=offset)
    if not np.isfinite(contact):
        return box
    bottom = int(np.clip(np.ceil(contact), y1, roi.bottom))
    return x0, y0, x1, bottom


def box_to_view_edges(
    box: tuple[int, int, int, int], points: ClusterPoints, roi: Roi, *, width: int
) -> tuple[int, int, int, int]:
    """The box grown to the image's side when the rock runs into what stereo cannot see.

    Left of column d a point at disparity d is outside the right camera's view, and the side
    margins are not matched: a cluster that reaches either limit is a rock cut by it, whose
    silhouette goes on to the image's edge (the left camera sees it; stereo cannot).
    """
    x0, y0, x1, y1 = box
    if x0 <= max(roi.left, float(np.percentile(points.disparity_px, 95))) + 2:
        x0 = 0
    if x1 >= roi.right - 2:
        x1 = width
    return x0, y0, x1, y1


def box_over_shaded_face(
    box: tuple[int, int, int, int],
    disparity_px: np.ndarray,
    ground: GroundModel,
    roi: Roi,
    *,
    unmatched_share: float,
    rock_px: float = np.inf,
    image: tuple[np.ndarray, float] | None = None,
    seen_behind_px: int = 3,
) -> tuple[int, int, int, int]:
    """Carry a rock's box across the unmatched columns beside it: the face turned from the sun.

    A rock's shaded side has no texture and no disparity, so its points, and its box, end at
    the lit half. Beside a rock the ground is matched, except in a cast shadow, which is a few
    rows of the rock's height at most. So a column whose pixels are unmatched in at least
    ``unmatched_share`` of the box's rows is taken as the rock's own face, and the box grows
    over such columns, from each side, by at most its own width or height, whichever is more,
    and within the ROI: a backlit rock's lit part is a rim a few pixels wide beside a shaded face
    as wide as the rock (seed 2008 of the second development split). Only rows
    under the ground plane's vanishing line count: above it a rock stands against the sky,
    which is unmatched too.

    Beyond a crest the sky comes down under the plane's vanishing line, to the terrain's edge
    at the rock's base. So with ``image`` ((H, W) the camera's own grey and the frame's noise
    in grey levels) and ``rock_px`` (the rock's front disparity) a column counts only when its
    face hides something: at or behind the rock (disparity up to ``rock_px`` + 1) is matched
    above its unmatched rows (``seen_behind_px`` pixels of it: a speck in the sky is one or
    two), or its unmatched rows are unlike what is above the box in the column
    (:func:`_unlike_above`), as a face is unlike the sky behind it.
    """
    x0, y0, x1, y1 = box
    if ground.beta <= 0:
        return box
    top = max(y0, roi.horizon_row, int(np.ceil(ground.plane_row((x0 + x1) / 2.0, 0.0))) + 2)
    if y1 - top < 3:
        return box
    reach = max(x1 - x0, y1 - y0)
    lo, hi = max(roi.left, x0 - reach), min(roi.right, x1 + reach)  # the columns it may grow over
    face = (~np.isfinite(disparity_px[top:y1, lo:hi])).mean(axis=0) >= unmatched_share
    if image is not None and np.isfinite(rock_px):
        with np.errstate(invalid="ignore"):  # NaN: unmatched, nothing seen
            behind = np.cumsum(disparity_px[roi.top : y1, lo:hi] <= rock_px + 1.0, axis=0) >= seen_behind_px
        edge = np.where(behind.any(axis=0), roi.top + behind.argmax(axis=0), y1)  # each column's first seen row
        hides = edge <= top + (1.0 - unmatched_share) * (y1 - top)
        gray, noise_sigma_dn = image
        face &= hides | _unlike_above(gray[:, lo:hi], noise_sigma_dn, y0=y0, top=top, bottom=y1)
    right = x1
    while right < hi and face[right - lo]:
        right += 1
    left = x0
    while left > lo and face[left - 1 - lo]:
        left -= 1
    return int(left), y0, int(right), y1


def _unlike_above(gray: np.ndarray, noise_sigma_dn: float, *, y0: int, top: int, bottom: int) -> np.ndarray:
    """(W,) whether each column's grey in rows [top, bottom) differs from as many rows above row y0.

    The medians differ by more than the 8-bit step plus 3 sigma of a difference of two medians
    under the frame's noise (a median's sigma is 1.25 sigma / sqrt(n)). A column with no rows above
    the box (it starts at the image's top) cannot be judged: it differs.
    """
    n = bottom - top
    above = gray[max(0, y0 - n) : y0]
    if above.shape[0] == 0:
        return np.ones(gray.shape[1], bool)
    below = gray[top:bottom]
    limit = 1.0 + 3.0 * 1.2533 * noise_sigma_dn * np.sqrt(1.0 / below.shape[0] + 1.0 / above.shape[0])
    return np.abs(np.median(below, axis=0) - np.median(above, axis=0)) > limit


def base_visibility(
    u_px: np.ndarray,
    v_px: np.ndarray,
    d_px: np.ndarray,
    disparity_px: np.ndarray,
    ground: GroundModel,
    *,
    bottom_row: int,
    face_margin_px: float = 2.0,
) -> BaseView:
    """How a cluster's base shows: seen, or why not.

    How a cluster's base shows: "seen", or why not: "cut" by the ROI's bottom, "occluded" by
    something nearer, "unmatched" (the rock's foot in dark shade, or its face going on down to
    the ground without trusted points).

    Judged column by column, just below the cluster's lowest pixel in that column: something
    nearer there has a larger disparity than the cluster's in that column; the ground behind a
    floating mismatch a smaller one. A rock seen over a nearer rock is occluded in some columns
    only, so a quarter of the judged columns is enough.

    A column is not judged when the rock's face goes on down to the ground: from its lowest
    pixel to the row where the ground plane has the column's disparity, nothing matched lies
    behind it, and at least 3 pixels are at its disparity where the plane's is
    ``face_margin_px`` or more smaller (so that far ground, which the matcher holds at one
    disparity for rows, is no face). Only the rim of a rock with the sun behind it is trusted;
    a lit-up sky has the sky or the rocks behind under it.
    """
    if int(v_px.max()) >= bottom_row - 3:
        return "cut"
    columns = np.unique(u_px)
    sample_columns = columns[:: max(1, columns.size // 24)]
    occluded = judged = 0
    for c in sample_columns:
        in_column = u_px == c
        row = int(v_px[in_column].max())
        own = float(median(d_px[in_column]))
        if _face_reaches_ground(
            disparity_px[:, c], c, row, own, ground, bottom_row=bottom_row, margin_px=face_margin_px
        ):
            continue
        strip = disparity_px[row + 2 : min(row + 8, disparity_px.shape[0]), c]
        strip = strip[np.isfinite(strip)]
        if strip.size < 3:
            continue
        judged += 1
        occluded += float(median(strip)) > own + 1.0
    if judged < 0.5 * sample_columns.size:  # mostly unmatched below: no evidence of floating
        return "unmatched"
    return "occluded" if occluded >= 0.25 * judged else "seen"


def _face_reaches_ground(
    column_px: np.ndarray, u: int, row: int, own_px: float, ground: GroundModel, *, bottom_row: int, margin_px: float
) -> bool:
    """Whether a column's pixels under ``row`` continue a face at ``own_px`` down to the ground."""
    contact = ground.ground_row(float(u), own_px)
    if not np.isfinite(contact):
        return False
    rows = np.arange(row + 2, int(np.clip(np.ceil(contact), row + 2, bottom_row)))
    values = column_px[rows]
    matched = np.isfinite(values)
    rows, values = rows[matched], values[matched]
    if np.any(values < own_px - 1.0):
        return False
    plane = ground.plane_disparity(np.full(rows.size, float(u)), rows.astype(np.float64))
    return int(np.sum((np.abs(values - own_px) <= 1.0) & (own_px - plane >= margin_px))) >= 3
