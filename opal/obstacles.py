"""The obstacle points of a frame: 3D points and heights, rock tops restored, V-disparity recovery.

The pixels matched and trusted become rover-frame points with their height above the local
ground (:func:`measure_points`, :func:`local_ground_offset`); the untrusted rows of a rock's top are given back
(:func:`restore_tops`); of the points standing above the base line, those in an obstacle's
column of V-disparity are kept (:func:`select_obstacle_points`, thesis 8.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from opal.classify import ClusterPoints
from opal.cloud import StereoGeometry, reproject_points, transform_points
from opal.cluster import dome_face_m2
from opal.config import ClassifyConfig, ClusterConfig, GroundConfig, StereoConfig
from opal.ground import GroundModel
from opal.stereo import StereoMatch, discontinuity_radius_px, restore_rock_tops
from vocab.arrays import nonzero_rc


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FramePoints:
    """The frame's usable pixels as points, each array (N,) or (N, 3).

    u_px, v_px: rectified pixel; disparity_px; points_camera_m, points_rover_m (N, 3);
    height_m above the local ground; candidate: between the base line and the highest rock.
    matched, usable: (H, W) bool, the pixels matched (textured, in range) and those trusted
    too (the points are the usable pixels').
    """

    u_px: np.ndarray
    v_px: np.ndarray
    disparity_px: np.ndarray
    points_camera_m: np.ndarray
    points_rover_m: np.ndarray
    height_m: np.ndarray
    candidate: np.ndarray
    matched: np.ndarray
    usable: np.ndarray


def measure_points(
    stereo: StereoMatch,
    ground: GroundModel,
    geometry: StereoGeometry,
    *,
    stereo_config: StereoConfig,
    classify: ClassifyConfig,
    ground_config: GroundConfig,
) -> FramePoints:
    """The matched, trusted pixels in range as rover-frame points with their height above the local ground.

    Beyond ``classify.max_range_m`` (a minimum disparity) the stereo error is larger than any rock.
    """
    disparity = stereo.disparity
    matched = np.isfinite(disparity.disparity_px) & (disparity.disparity_px > 0) & stereo.obstacle_textured
    matched &= disparity.disparity_px >= geometry.focal_baseline / classify.max_range_m
    usable = matched & (disparity.confidence >= stereo_config.wls_min_confidence)
    return _points_of(
        disparity.disparity_px, matched, usable, ground, geometry, classify=classify, ground_config=ground_config
    )


def restore_tops(
    points: FramePoints,
    stereo: StereoMatch,
    ground: GroundModel,
    geometry: StereoGeometry,
    *,
    stereo_config: StereoConfig,
    classify: ClassifyConfig,
    ground_config: GroundConfig,
) -> FramePoints:
    """Give back the untrusted rows over the candidates (:func:`opal.stereo.restore_rock_tops`).

    When any is restored, the local ground is measured again, over every point.
    """
    disparity_px = stereo.disparity.disparity_px
    seed = np.zeros(points.usable.shape, dtype=bool)
    seed[points.v_px[points.candidate], points.u_px[points.candidate]] = True
    restored = restore_rock_tops(
        disparity_px, seed, points.matched & ~points.usable, rows=discontinuity_radius_px(stereo_config)
    )
    if not restored.any():
        return points
    return _points_of(
        disparity_px,
        points.matched,
        points.usable | restored,
        ground,
        geometry,
        classify=classify,
        ground_config=ground_config,
    )


def near_face_m2(cluster: ClusterConfig, classify: ClassifyConfig) -> float:
    """The smallest face V-disparity asks near the rover: a 3 cm dome's (:func:`opal.cluster.dome_face_m2`)."""
    return min(cluster.min_area_m2, dome_face_m2(classify.obstacle_height_m, classify.base_height_m))


def select_obstacle_points(
    points: FramePoints,
    disparity_px: np.ndarray,
    geometry: StereoGeometry,
    *,
    classify: ClassifyConfig,
    cluster: ClusterConfig,
    ground_config: GroundConfig,
    near_disparity_px: float = np.inf,
) -> ClusterPoints:
    """The candidates in an obstacle's V-disparity band (:func:`recover_obstacles`).

    ``obstacle`` marks the points above the obstacle line; the others are the rocks' bases. At
    ``near_disparity_px`` and nearer, a 3 cm dome's face is enough (:func:`opal.cluster.dome_face_m2`).
    """
    mask = np.zeros(points.usable.shape, dtype=bool)
    mask[points.v_px[points.candidate], points.u_px[points.candidate]] = True
    kept = (
        recover_obstacles(
            disparity_px,
            mask,
            geometry,
            min_area_m2=cluster.min_area_m2,
            config=ground_config,
            near=(near_disparity_px, near_face_m2(cluster, classify)),
        )[points.v_px, points.u_px]
        & points.candidate
    )
    heights = points.height_m[kept]
    return ClusterPoints(
        u_px=points.u_px[kept],
        v_px=points.v_px[kept],
        disparity_px=points.disparity_px[kept],
        points_camera_m=points.points_camera_m[kept],
        points_rover_m=points.points_rover_m[kept],
        height_m=heights,
        obstacle=heights >= classify.obstacle_height_m,
    )


def _points_of(
    disparity_px: np.ndarray,
    matched: np.ndarray,
    usable: np.ndarray,
    ground: GroundModel,
    geometry: StereoGeometry,
    *,
    classify: ClassifyConfig,
    ground_config: GroundConfig,
) -> FramePoints:
    v, u = nonzero_rc(usable)
    d = disparity_px[v, u].astype(np.float64)
    points_camera = reproject_points(u, v, d, geometry)
    points_rover = transform_points(points_camera, geometry.T_rover_camera)
    heights = ground.height_of(points_camera)
    heights = heights - local_ground_offset(
        points_rover[:, 0], points_rover[:, 1], heights, ground_band_m=classify.base_height_m, config=ground_config
    )
    candidate = (heights >= classify.base_height_m) & (heights <= classify.max_height_m)
    return FramePoints(
        u_px=u,
        v_px=v,
        disparity_px=d,
        points_camera_m=points_camera,
        points_rover_m=points_rover,
        height_m=heights,
        candidate=candidate,
        matched=matched,
        usable=usable,
    )


def recover_obstacles(
    disparity_px: np.ndarray,
    candidates: np.ndarray,
    geometry: StereoGeometry,
    *,
    min_area_m2: float,
    config: GroundConfig,
    near: tuple[float, float] = (np.inf, 0.0),
) -> np.ndarray:
    """Keep the candidate pixels that belong to an obstacle's column in V-disparity.

    An obstacle stands upright, so in V-disparity it is a vertical run at its disparity; a
    rock's own depth spreads that run over a band which widens as the rock comes closer
    (thesis 8.2: a fixed band cut near rocks in half). The band of a peak at disparity d is
    the spread of a rock ``max_rock_depth_m`` deep: d^2 L / (f b + L d).

    Args:
        disparity_px: (H, W) float32 disparity, NaN invalid.
        candidates: (H, W) bool, pixels standing above the ground.
        min_area_m2: Smallest obstacle face; at disparity d it covers area * (d / b)^2 pixels.
        near: (disparity, area): at that disparity and nearer, the smallest face is at most this area.

    Returns:
        (H, W) bool: the candidates inside some obstacle's band.
    """
    if disparity_px.shape != candidates.shape:
        raise ValueError(f"disparity_px {disparity_px.shape} and candidates {candidates.shape} differ")
    d = disparity_px[candidates]
    if d.size == 0:
        return np.zeros_like(candidates)
    max_d = int(np.ceil(d.max())) + 2
    bins = np.clip(d.astype(np.int64), 0, max_d)
    counts = np.bincount(bins, minlength=max_d + 1).astype(np.float64)
    centres = np.arange(counts.size) + 0.5
    fb, depth = geometry.focal_baseline, config.max_rock_depth_m
    bands = np.maximum(config.min_band_px, centres**2 * depth / (fb + depth * centres))
    # a peak's support: the candidates within its band (an obstacle spread over many bins)
    cumulative = np.concatenate([[0.0], np.cumsum(counts)])
    lo = np.clip(np.floor(centres - bands).astype(np.int64), 0, counts.size)
    hi = np.clip(np.ceil(centres + bands).astype(np.int64), 0, counts.size)
    support = cumulative[hi] - cumulative[lo]
    needed = (
        np.where(centres >= near[0], np.minimum(near[1], min_area_m2), min_area_m2)
        * (centres / geometry.baseline_m) ** 2
    )
    keep_bin = np.zeros(counts.size, dtype=bool)
    for k in np.flatnonzero((support >= needed) & (counts > 0)):
        keep_bin[lo[k] : hi[k]] = True
    kept = np.zeros_like(candidates)
    kept[candidates] = keep_bin[bins]
    return kept


def local_ground_offset(
    forward_m: np.ndarray, lateral_m: np.ndarray, heights_m: np.ndarray, *, ground_band_m: float, config: GroundConfig
) -> np.ndarray:
    """The local ground's height around each point, from a morphological opening of the top view.

    Mean height per top-view cell, then a grey opening (erosion, then dilation) with a window
    wider than any rock: it removes what stands up narrower than the window (rocks) and keeps
    the ground's broad undulations, so a point's height is judged against the ground around
    it, not against a plane (the progressive morphological filter of LiDAR ground filtering).
    Only windows with enough cells seen count: at the edge of the view a window can hold
    nothing but a rock, whose top would become the ground.

    The opening is a lower envelope: on noisy ground it runs under the ground's middle (the
    maximum of minima of noisy cells), which lifts every height above it. So the cells within
    ``ground_band_m`` of the envelope are taken as the ground, and the local ground is their
    mean over the window (a normalised box filter): the envelope picks the ground, the mean
    measures it.

    Args:
        forward_m, lateral_m: (N,) top-view coordinates of the points (rover x, y), metres.
        heights_m: (N,) their heights above the plane and profile.
        ground_band_m: A cell no higher than this above the envelope is ground (the detector's
            base line: what is lower is no obstacle).

    Returns:
        (N,) the local ground under each point, within +-``local_max_offset_m``.
    """
    if heights_m.size == 0:
        return np.zeros(0)
    cell = config.local_cell_m
    # cells fixed in the rover frame: a place's local ground does not move with the other points
    ix = np.floor(forward_m / cell).astype(np.int64)
    iy = np.floor(lateral_m / cell).astype(np.int64)
    ix -= ix.min()
    iy -= iy.min()
    shape = (int(ix.max()) + 1, int(iy.max()) + 1)
    flat = ix * shape[1] + iy
    count = np.bincount(flat, minlength=shape[0] * shape[1])
    total = np.bincount(flat, weights=heights_m, minlength=shape[0] * shape[1])
    seen_cell = (count > 0).reshape(shape)
    mean = np.where(seen_cell, total.reshape(shape) / np.maximum(count, 1).reshape(shape), np.inf)
    size = max(int(round(config.local_window_m / cell)) | 1, 3)
    window = np.ones((size, size), np.uint8)

    def window_mean(values: np.ndarray) -> np.ndarray:  # outside the grid counts as 0
        return cv2.boxFilter(values, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT) / size**2

    eroded = cv2.erode(mean, window, borderType=cv2.BORDER_REPLICATE)
    # a window that saw little (at the edge of the view, in a rock's shadow) may hold nothing but
    # the rock: its minimum is no ground, and the dilation must fill it from its neighbours
    support = window_mean(seen_cell.astype(np.float64))
    eroded[~np.isfinite(eroded) | (support < config.local_min_support)] = -np.inf
    envelope = cv2.dilate(eroded, window, borderType=cv2.BORDER_REPLICATE)
    envelope[~np.isfinite(envelope)] = 0.0
    ground = seen_cell & (mean - envelope <= ground_band_m)
    share = window_mean(ground.astype(np.float64))
    ground_sum = window_mean(np.where(ground, mean, 0.0))
    has_ground = share > 0.5 / size**2  # at least one ground cell in the window (not filter round-off)
    level = np.where(has_ground, ground_sum / np.where(has_ground, share, 1.0), envelope)
    return np.clip(level.ravel()[flat], -config.local_max_offset_m, config.local_max_offset_m)
