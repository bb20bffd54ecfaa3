"""What a frame saw of the ground ahead: where it may vouch for a clear path (issue 22, point 4).

A frame that reports the path clear must have seen the ground there. Each pixel whose ray meets
the ground plane within ``corridor.check_m`` is one of:
- seen ground: a trusted match (texture above the frame's own noise, the WLS confidence) whose
  point lies on the local ground (within the obstacle height; the local ground as the obstacle
  stage measures it, ``opal.obstacles.local_ground_offset``);
- an obstacle: inside a detection's box (the zone accounts for it);
- unverified: no trusted match, or a match off the ground that no detection explains.
A patch of unverified pixels is a place a rock could hide only when it is as large as the
smallest obstacle would be there: ``classify.obstacle_height_m`` at that pixel's ground distance
(a 3 cm rock 0.5 m ahead is 30 pixels tall at f = 500 px). Such patches are found by a
morphological opening with that square; smaller ones (specks between matches) hide nothing.
The pixels are then binned on a top-view grid of the rover frame, for the zone rule to read
along the corridor (:func:`verified_distance_m`).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from opal.cloud import StereoGeometry, reproject_points, transform_points
from opal.config import CorridorConfig, GroundConfig
from opal.ground import GroundModel
from opal.obstacles import local_ground_offset
from opal.roi import Roi
from opal.stereo import Disparity
from vocab.arrays import nonzero_rc, readonly

# every second pixel of each second row is judged: the smallest obstacle at check_m (3 cm at 1 m,
# 15 pixels at f = 500 px) still spans 7 samples, and the stage costs a quarter
STRIDE_PX = 2
# window sizes grow by this factor: each row is judged with the largest size not over its own,
# so a window is never larger than the rock it stands for (at most a factor 1.25 smaller)
_SIZE_STEP = 1.25


class Seen(enum.IntEnum):
    """A top-view cell's state; the most severe of its pixels wins."""

    NOTHING = 0  # no pixel's ground ray lands here (out of view, or only small unmatched specks)
    GROUND = 1  # seen: ground where the ground should be
    OBSTACLE = 2  # inside a detection's box
    HIDDEN = 3  # an unverified patch large enough to hide the smallest obstacle


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class GroundSeen:
    """The frame's view of the ground ahead on a top-view grid.

    forward_edges_m: (X + 1,) forward distance from the camera, metres; lateral_edges_m: (Y + 1,)
    rover-frame lateral offset (+ left), metres; state: (X, Y) uint8 of :class:`Seen`.
    """

    forward_edges_m: np.ndarray
    lateral_edges_m: np.ndarray
    state: np.ndarray


def observe_ground(
    disparity: Disparity,
    ground: GroundModel,
    geometry: StereoGeometry,
    roi: Roi,
    boxes_px: Sequence[Sequence[int]],
    *,
    min_confidence: float,
    obstacle_height_m: float,
    base_height_m: float,
    min_disparity_px: float,
    max_disparity_px: float,
    ground_config: GroundConfig,
    config: CorridorConfig,
) -> GroundSeen:
    """Which ground within ``config.check_m`` the frame saw, which it could not, and where rocks were found.

    ``disparity``: the matcher's, gated by texture against the frame's own noise
    (``StereoMatch.ground_disparity_px``), with the WLS confidence. A match under
    ``min_disparity_px`` (beyond the obstacle stage's range, ``classify.max_range_m``) is no view
    of the ground: its point could lie hundreds of metres off (1/16 px is 320 m at this baseline),
    and judging it against a local ground would build a top view that large.

    Only ground the matcher could have matched is judged; the rest is left out (NOTHING), not
    counted as hidden: pixels outside the ROI, ground nearer than the matcher's range (its
    disparity over ``max_disparity_px``), and ground the right camera does not see (a left
    image's column under its disparity from the edge).
    """
    seen = _empty_grid(config)
    h, w = disparity.disparity_px.shape
    g = geometry
    camera_x = float(g.T_rover_camera[0, 3])
    us = np.arange(0, w, STRIDE_PX)
    vs = np.arange(0, h, STRIDE_PX)
    d_ground = ground.plane_disparity(us[None, :].astype(np.float64), vs[:, None].astype(np.float64))
    # forward from the camera is about the depth: rows whose ground is within check_m and matchable
    region = (d_ground >= g.focal_baseline / (config.check_m + 0.05)) & (d_ground < max_disparity_px)
    region &= us[None, :] - d_ground >= 0  # the right camera sees this ground too
    region &= ((vs >= roi.top) & (vs < roi.bottom))[:, None] & ((us >= roi.left) & (us < roi.right))[None, :]
    rows = np.flatnonzero(region.any(axis=1))
    if rows.size == 0:
        return _frozen(seen)
    top, bottom = int(rows[0]), int(rows[-1]) + 1
    v0 = int(vs[top])
    region = region[top:bottom]
    d_ground = d_ground[top:bottom].astype(np.float32)
    measured = disparity.disparity_px[v0 : int(vs[bottom - 1]) + 1 : STRIDE_PX, ::STRIDE_PX]
    confidence = disparity.confidence[v0 : int(vs[bottom - 1]) + 1 : STRIDE_PX, ::STRIDE_PX]
    cols = ((us - g.cx_px) / g.focal_px).astype(np.float32)[None, :]
    lines = ((vs[top:bottom] - g.cy_px) / g.focal_px).astype(np.float32)[:, None]

    # rays through each pixel, (x/z, y/z, 1) in the rectified camera; a point is ray * depth
    def rover(depth: np.ndarray, axis: int) -> np.ndarray:
        R = g.T_rover_camera[axis, :3].astype(np.float32)
        return depth * (R[0] * cols + R[1] * lines + R[2]) + np.float32(g.T_rover_camera[axis, 3])

    with np.errstate(divide="ignore", invalid="ignore"):
        ground_depth = np.float32(g.focal_baseline) / d_ground
        forward = rover(ground_depth, 0) - np.float32(camera_x)
        lateral = rover(ground_depth, 1)
        trusted = np.isfinite(measured) & (measured >= min_disparity_px) & (confidence >= min_confidence) & region
    # the trusted samples' points, judged against the local ground around each, as the obstacle
    # stage judges its points
    tv, tu = nonzero_rc(trusted)
    points = reproject_points(us[tu], vs[top + tv], measured[tv, tu], g)
    points_rover = transform_points(points, g.T_rover_camera)
    plane_heights = ground.height_of(points)
    offset = local_ground_offset(
        points_rover[:, 0], points_rover[:, 1], plane_heights, ground_band_m=base_height_m, config=ground_config
    )
    on_ground = np.zeros_like(trusted)
    on_ground[tv, tu] = np.abs(plane_heights - offset) < obstacle_height_m
    in_box = np.zeros_like(region)
    for x0, y0, x1, y1 in boxes_px:
        r0, r1 = -(-(y0 - v0) // STRIDE_PX), -(-(y1 - v0) // STRIDE_PX)  # the samples inside [y0, y1)
        in_box[max(r0, 0) : max(r1, 0), -(-max(x0, 0) // STRIDE_PX) : -(-x1 // STRIDE_PX)] = True
    unverified = (region & ~on_ground & ~in_box).astype(np.uint8)
    # a lone match inside an unmatched patch is no view of the ground (a 3x3 closing fills it)
    unverified = cv2.morphologyEx(unverified, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    hidden = _hiding_patches(unverified, region, forward, g.focal_px / STRIDE_PX, obstacle_height_m)

    _bin(seen, forward, lateral, region, ((Seen.GROUND, on_ground), (Seen.OBSTACLE, in_box), (Seen.HIDDEN, hidden)))
    return _frozen(seen)


def _empty_grid(config: CorridorConfig) -> GroundSeen:
    cells = int(np.ceil(config.check_m / config.cell_m))
    lateral_cells = int(np.ceil(config.lateral_m / config.cell_m))
    return GroundSeen(
        forward_edges_m=np.arange(cells + 1) * config.cell_m,
        lateral_edges_m=np.arange(-lateral_cells, lateral_cells + 1) * config.cell_m,
        state=np.zeros((cells, 2 * lateral_cells), dtype=np.uint8),
    )


def _bin(seen: GroundSeen, forward: np.ndarray, lateral: np.ndarray, region: np.ndarray, kinds) -> None:
    """Mark each sample's ground cell with its kind; ``kinds`` in order of severity (a later one wins)."""
    state = seen.state
    cell = seen.forward_edges_m[1] - seen.forward_edges_m[0]
    i = np.floor(forward / cell)
    j = np.floor((lateral - seen.lateral_edges_m[0]) / cell)
    inside = region & (i >= 0) & (i < state.shape[0]) & (j >= 0) & (j < state.shape[1])
    flat = state.reshape(-1)
    for kind, mask in kinds:
        keep = inside & mask
        flat[i[keep].astype(np.intp) * state.shape[1] + j[keep].astype(np.intp)] = kind


def _hiding_patches(
    unverified: np.ndarray, region: np.ndarray, forward_m: np.ndarray, focal_px: float, obstacle_height_m: float
) -> np.ndarray:
    """The unverified pixels inside a square as large as the smallest obstacle at their row's distance."""
    hidden = np.zeros(unverified.shape, dtype=bool)
    counts = region.sum(axis=1)
    sums = np.where(region, forward_m, 0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        size = focal_px * obstacle_height_m * counts / sums  # the obstacle's height in pixels on each row
    smallest = 2.0  # samples: the least a patch must span to be told from a speck
    valid = (counts > 0) & np.isfinite(size) & (size >= smallest)
    if not valid.any():
        return hidden
    row_steps = np.full(unverified.shape[0], -1)
    row_steps[valid] = np.floor(np.log(size[valid] / smallest) / np.log(_SIZE_STEP)).astype(int)
    for step in np.unique(row_steps[valid]):
        k = max(2, int(smallest * _SIZE_STEP**step))
        rows = np.flatnonzero(row_steps == step)
        lo, hi = max(int(rows[0]) - k, 0), min(int(rows[-1]) + k + 1, unverified.shape[0])
        opened = cv2.morphologyEx(unverified[lo:hi], cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
        hidden[rows] = opened[rows - lo].astype(bool)
    return hidden & region


def _frozen(seen: GroundSeen) -> GroundSeen:
    for array in (seen.forward_edges_m, seen.lateral_edges_m, seen.state):
        readonly(array)
    return seen


def verified_distance_m(seen: GroundSeen, half_width_m: float) -> float:
    """How far ahead the corridor (lateral within ``half_width_m``) was seen with nothing hidden.

    Walks the corridor's rows from the camera: rows no pixel lands on (under the view, between
    far pixel rows, or only small unmatched specks) say nothing; the first row with a hidden patch
    ends the verified part. 0 when nothing of the corridor was seen.
    """
    centres = 0.5 * (seen.lateral_edges_m[:-1] + seen.lateral_edges_m[1:])
    cell = seen.lateral_edges_m[1] - seen.lateral_edges_m[0]
    rows = seen.state[:, np.abs(centres) <= half_width_m + cell / 2]
    looked = False
    for index, row in enumerate(rows):
        if (row == Seen.HIDDEN).any():
            return float(seen.forward_edges_m[index])
        looked |= bool((row != Seen.NOTHING).any())
    return float(seen.forward_edges_m[-1]) if looked else 0.0
