"""The per-frame detector: chains the stages, times them, and never raises out of ``detect``.

preprocess -> rectify -> ROI -> SGBM + WLS -> ground -> 3D + heights -> V-disparity obstacle
recovery -> top-view clusters -> classification -> Detections (DESIGN.md data flow).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from opal.calibration import (
    Rectification,
    StereoCalibration,
    build_rectification,
    mount_transform,
    rectified_to_raw_pixels,
    rectify_pair,
)
from opal.classify import ClusterPoints, Detection, Measurement, make_detection, measure_cluster
from opal.cloud import StereoGeometry, reproject_points
from opal.cluster import (
    cluster_top_view,
    depth_gaps,
    image_silhouette,
    merge_split_clusters,
    suppress_boxes,
)
from opal.config import (
    ClassifyConfig,
    ClusterConfig,
    GroundConfig,
    PreprocessConfig,
    RoiConfig,
    StereoConfig,
    StereoErrorConfig,
)
from opal.ground import (
    AttitudePrior,
    GroundModel,
    fit_ground,
    local_ground_offset,
    recover_obstacles,
)
from opal.preprocess import preprocess_image, to_gray
from opal.roi import Roi, select_roi
from opal.status import StatusCode
from opal.stereo import (
    Disparity,
    StereoMatcher,
    discontinuity_radius_px,
    restore_rock_tops,
    texture_strength,
    textured_mask,
)

log = logging.getLogger(__name__)

STAGES = ("preprocess", "rectify", "roi", "stereo", "ground", "cloud", "cluster", "classify")


@dataclass(frozen=True, slots=True, kw_only=True)
class DetectorSettings:
    """The config sections the detector's stages use."""

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    roi: RoiConfig = field(default_factory=RoiConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    stereo_error: StereoErrorConfig = field(default_factory=StereoErrorConfig)


@dataclass(frozen=True, slots=True, kw_only=True)
class StageTimings:
    """Milliseconds each stage took in one frame (0 for a stage not reached)."""

    preprocess: float = 0.0
    rectify: float = 0.0
    roi: float = 0.0
    stereo: float = 0.0
    ground: float = 0.0
    cloud: float = 0.0
    cluster: float = 0.0
    classify: float = 0.0

    @property
    def total(self) -> float:
        """Sum over the stages."""
        return sum(getattr(self, name) for name in STAGES)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class DetectionResult:
    """One frame's outcome: the obstacles seen, and why the frame is what it is.

    rejected: clusters measured but judged no obstacle (walkable, floating), for analysis.
    disparity, ground, roi: the intermediate results, for pictures; None when not reached.
    """

    detections: tuple[Detection, ...]
    status: StatusCode
    message: str
    timings_ms: StageTimings
    rejected: tuple[Measurement, ...] = ()
    disparity: Disparity | None = None
    ground: GroundModel | None = None
    roi: Roi | None = None


class Matcher(Protocol):
    """What the detector matches with: a rectified, pre-processed pair in, a disparity out."""

    def compute(self, left: np.ndarray, right: np.ndarray) -> Disparity:
        """Match a rectified pair: (H, W) uint8 each in, the left image's disparity out."""
        ...


class _Clock:
    """Collects stage durations."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._start = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = self.ms.get(stage, 0.0) + 1000.0 * (now - self._start)
        self._start = now

    def timings(self) -> StageTimings:
        return StageTimings(**self.ms)


class Detector:
    """The per-frame obstacle detector of one calibration; rectification maps built once.

    Example:
        detector = Detector(calibration, DetectorSettings())
        result = detector.detect(left, right)
    """

    def __init__(self, calibration: StereoCalibration, settings: DetectorSettings, *,
                 matcher: Matcher | None = None) -> None:
        """``matcher`` replaces SGBM + WLS (an evaluation feeds exact disparities through it)."""
        self.calibration = calibration
        self.settings = settings
        # set deliberately: the configured count, or the cores this process may run on
        cv2.setNumThreads(settings.stereo.threads or len(os.sched_getaffinity(0)))
        self.failure = ""
        self.rectification: Rectification | None = None
        try:
            self.rectification = build_rectification(calibration)
            maps = (*self.rectification.map_left, *self.rectification.map_right)
            if not all(np.all(np.isfinite(m)) for m in (self.rectification.P_left, self.rectification.P_right)):
                raise ValueError("rectified projections are not finite")
            if any(m.size == 0 for m in maps):
                raise ValueError("empty rectification maps")
            T_rover_raw = mount_transform(calibration.mount)
            T_raw_rect = np.eye(4)
            T_raw_rect[:3, :3] = self.rectification.R_left.T
            self.geometry = StereoGeometry(
                focal_px=self.rectification.focal_px, cx_px=self.rectification.cx_px,
                cy_px=self.rectification.cy_px, baseline_m=self.rectification.baseline_m,
                T_rover_camera=T_rover_raw @ T_raw_rect, image_size=calibration.image_size,
            )
        except (cv2.error, ValueError) as exc:
            self.failure = f"calibration unusable: {exc}"
            return
        self.matcher = matcher or StereoMatcher(settings.stereo)

    def detect(self, left: np.ndarray, right: np.ndarray, *, prior: AttitudePrior | None = None) -> DetectionResult:
        """Detect the rocks in one raw stereo pair. Never raises: failures are status codes.

        Args:
            left, right: (H, W) or (H, W, 3) uint8 raw images of the calibration's size.
            prior: The rover's attitude from the IMU, when known.
        """
        clock = _Clock()
        if self.failure:
            return DetectionResult(detections=(), status=StatusCode.BAD_CALIBRATION, message=self.failure,
                                   timings_ms=clock.timings())
        problem = self._check_input(left, right)
        if problem:
            return DetectionResult(detections=(), status=StatusCode.BAD_FRAME, message=problem,
                                   timings_ms=clock.timings())
        try:
            return self._detect(left, right, prior or AttitudePrior(), clock)
        except Exception as exc:  # noqa: BLE001 - the rover must get a report, whatever happened
            log.exception("detect failed")
            return DetectionResult(detections=(), status=StatusCode.INTERNAL_ERROR,
                                   message=f"internal error: {type(exc).__name__}: {exc}", timings_ms=clock.timings())

    def _check_input(self, left: np.ndarray, right: np.ndarray) -> str:
        w, h = self.calibration.image_size
        for name, image in (("left", left), ("right", right)):
            if not isinstance(image, np.ndarray) or image.size == 0:
                return f"{name} image is empty"
            if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
                return f"{name} image must be 8-bit gray or BGR, got {image.dtype} {image.shape}"
            if image.shape[:2] != (h, w):
                return f"{name} image is {image.shape[1]}x{image.shape[0]}, the calibration is for {w}x{h}"
        return ""

    def _detect(self, left: np.ndarray, right: np.ndarray, prior: AttitudePrior, clock: _Clock) -> DetectionResult:
        s = self.settings
        gray_left = preprocess_image(left, config=s.preprocess)
        gray_right = preprocess_image(right, config=s.preprocess)
        clock.lap("preprocess")
        rect_left, rect_right = rectify_pair(gray_left, gray_right, self.rectification)
        # texture is judged on the camera's own image: CLAHE makes sensor noise look like texture
        raw_left = cv2.remap(to_gray(left), *self.rectification.map_left, cv2.INTER_LINEAR)
        clock.lap("rectify")
        if _std(rect_left) < 2.0 or _std(rect_right) < 2.0:
            return DetectionResult(detections=(), status=StatusCode.LOW_TEXTURE,
                                   message="image is uniform: nothing to match", timings_ms=clock.timings())
        roi = select_roi(rect_left, config=s.roi)
        clock.lap("roi")
        if s.roi.crop_before_matching:
            crop = self.matcher.compute(rect_left[roi.top:roi.bottom], rect_right[roi.top:roi.bottom])
        else:  # the whole pair matched, the ROI's rows cut afterwards (the speed option's baseline)
            full = self.matcher.compute(rect_left, rect_right)
            crop = Disparity(disparity_px=full.disparity_px[roi.top:roi.bottom],
                             confidence=full.confidence[roi.top:roi.bottom])
        h, w = rect_left.shape
        disparity_px = np.full((h, w), np.nan, np.float32)
        confidence = np.zeros((h, w), np.float32)
        disparity_px[roi.top:roi.bottom, roi.left:roi.right] = crop.disparity_px[:, roi.left:roi.right]
        strength = np.zeros((h, w), np.float32)
        strength[roi.top:roi.bottom] = texture_strength(raw_left[roi.top:roi.bottom],
                                                        window_px=s.stereo.texture_window_px)
        margin = s.stereo.block_size // 2 + 1
        disparity_px[~textured_mask(strength, min_gradient=s.stereo.min_gradient, margin_px=margin)] = np.nan
        obstacle_textured = textured_mask(strength, min_gradient=s.stereo.obstacle_min_gradient, margin_px=margin)
        confidence[roi.top:roi.bottom, roi.left:roi.right] = crop.confidence[:, roi.left:roi.right]
        disparity = Disparity(disparity_px=disparity_px, confidence=confidence)
        clock.lap("stereo")
        below = disparity_px[roi.horizon_row:roi.bottom, roi.left:roi.right]
        valid_share = float(np.isfinite(below).mean()) if below.size else 0.0
        if valid_share < 0.05:
            swapped = self._looks_swapped(rect_left, rect_right)
            status = StatusCode.BAD_FRAME if swapped else StatusCode.LOW_TEXTURE
            message = ("left and right images look swapped" if swapped else
                       f"too little texture: {100 * valid_share:.1f}% of the pixels matched")
            return DetectionResult(detections=(), status=status, message=message, timings_ms=clock.timings(),
                                   disparity=disparity, roi=roi)
        fit = fit_ground(disparity, roi, self.geometry, prior=prior,
                         nominal_height_m=float(self.calibration.mount.height_m),
                         min_confidence=s.stereo.wls_min_confidence, config=s.ground)
        clock.lap("ground")
        # a swapped pair matches mostly nothing, and what it matches is no ground, or a plane of
        # few inliers by chance: a frame with little ground is checked before its ground is used
        suspect = fit.model is None or fit.model.inlier_fraction < s.ground.suspect_inlier_fraction
        if suspect and self._looks_swapped(rect_left, rect_right):
            return DetectionResult(detections=(), status=StatusCode.BAD_FRAME,
                                   message="left and right images look swapped", timings_ms=clock.timings(),
                                   disparity=disparity, roi=roi)
        if fit.model is None:
            return DetectionResult(detections=(), status=StatusCode.NO_GROUND, message=f"no ground: {fit.reason}",
                                   timings_ms=clock.timings(), disparity=disparity, roi=roi)
        detections, rejected = self._obstacles(disparity, obstacle_textured, fit.model, roi, clock)
        return DetectionResult(detections=detections, status=StatusCode.OK, message="", timings_ms=clock.timings(),
                               rejected=rejected, disparity=disparity, ground=fit.model, roi=roi)

    def _points(self, disparity: Disparity, usable: np.ndarray, ground: GroundModel) -> tuple[np.ndarray, ...]:
        """The usable pixels' u, v, disparity, camera and rover points, height above the local ground,
        and whether each is an obstacle candidate (between the base line and the highest rock).
        """
        v, u = np.nonzero(usable)
        d = disparity.disparity_px[v, u].astype(np.float64)
        points_camera = reproject_points(u.astype(np.float64), v.astype(np.float64), d, self.geometry)
        T = self.geometry.T_rover_camera
        points_rover = points_camera @ T[:3, :3].T + T[:3, 3]
        heights = ground.height_of(points_camera)
        heights = heights - local_ground_offset(points_rover[:, 0], points_rover[:, 1], heights,
                                                ground_band_m=self.settings.classify.base_height_m,
                                                config=self.settings.ground)
        classify = self.settings.classify
        candidate = (heights >= classify.base_height_m) & (heights <= classify.max_height_m)
        return u, v, d, points_camera, points_rover, heights, candidate

    def _obstacles(self, disparity: Disparity, textured: np.ndarray, ground: GroundModel, roi: Roi,
                   clock: _Clock) -> tuple[tuple[Detection, ...], tuple[Measurement, ...]]:
        s, geometry = self.settings, self.geometry
        matched = np.isfinite(disparity.disparity_px) & (disparity.disparity_px > 0) & textured
        # beyond max_range_m (a minimum disparity) the stereo error is larger than any rock
        matched &= disparity.disparity_px >= geometry.focal_baseline / s.classify.max_range_m
        usable = matched & (disparity.confidence >= s.stereo.wls_min_confidence)
        u, v, d, points_camera, points_rover, heights, candidate = self._points(disparity, usable, ground)
        if s.stereo.restore_rock_tops:
            seed = np.zeros(usable.shape, dtype=bool)
            seed[v[candidate], u[candidate]] = True
            restored = restore_rock_tops(disparity.disparity_px, seed, matched & ~usable,
                                         rows=discontinuity_radius_px(s.stereo))
            if restored.any():  # the local ground is measured again, over every point
                usable |= restored
                u, v, d, points_camera, points_rover, heights, candidate = self._points(disparity, usable, ground)
        mask = np.zeros(usable.shape, dtype=bool)
        mask[v[candidate], u[candidate]] = True
        kept = recover_obstacles(disparity.disparity_px, mask, geometry, min_area_m2=s.cluster.min_area_m2,
                                 config=s.ground)[v, u] & candidate
        u, v, d, heights = u[kept], v[kept], d[kept], heights[kept]
        points_camera, points_rover = points_camera[kept], points_rover[kept]
        obstacle = heights >= s.classify.obstacle_height_m
        clock.lap("cloud")
        labels_grid = cluster_top_view(points_rover[obstacle, 1], d[obstacle], config=s.cluster)
        labels = labels_grid.label_of(points_rover[:, 1], d, grow_cells=1)
        labels[obstacle] = labels_grid.label_of(points_rover[obstacle, 1], d[obstacle])
        clock.lap("cluster")
        ids = np.flatnonzero(np.bincount(labels[obstacle], minlength=labels_grid.grid.max() + 1)[1:]) + 1
        # a cluster thinning out between two depths is two rocks in line, bridged by the near one's rim
        parts = []
        for k in ids:
            members = labels == k
            gaps = depth_gaps(d[members & obstacle], bin_px=s.cluster.cell_disparity_px,
                              valley_fraction=s.cluster.split_valley_fraction)
            if not gaps:
                parts.append(members)
                continue
            edges = [-np.inf, *(edge for gap in gaps for edge in gap), np.inf]
            parts += [members & (d >= lo) & (d < hi) for lo, hi in zip(edges[::2], edges[1::2])]
        clusters = []
        # each part is cut to its silhouette, its pieces in the image; a face of area A at
        # disparity d covers A * (d / b)^2 pixels: the silhouette's above the base line, and
        # enough of it above the obstacle line (a small rock's cap is all there is above it; a
        # few noisy points there do not make a pebble a rock)
        for members in parts:
            in_part = np.flatnonzero(members)
            kept = np.zeros_like(members)
            kept[in_part[image_silhouette(u[in_part], v[in_part], min_share=s.cluster.silhouette_min_share)]] = True
            above_line = kept & obstacle
            if not above_line.any():
                continue
            pixels_per_m2 = (float(np.median(d[above_line])) / geometry.baseline_m) ** 2
            if (kept.sum() < s.cluster.min_area_m2 * pixels_per_m2
                    or above_line.sum() < s.cluster.min_obstacle_area_m2 * pixels_per_m2):
                continue
            clusters.append((members, kept))
        if clusters:
            boxes = np.array([_pixel_box(u[k], v[k]) for _, k in clusters], float)
            ranges = np.array([[d[k].min(), d[k].max()] for _, k in clusters])
            groups = merge_split_clusters(boxes, ranges, config=s.cluster)
            clusters = [tuple(np.logical_or.reduce([clusters[i][j] for i in np.flatnonzero(groups == g)]) for j in (0, 1))
                        for g in range(groups.max() + 1)]
        measurements, ranges, cluster_points = [], [], []
        camera_x = float(geometry.T_rover_camera[0, 3])
        # the box is the silhouette's; the measures (distance, width, height, the float test) are
        # of all the cluster's points, the dropped pieces too: they may be the rock's own, and a
        # width short by them can put a rock out of the path (README: an unsafe frame on seed 7)
        for members, kept in clusters:
            points, silhouette = (ClusterPoints(u_px=u[m], v_px=v[m], disparity_px=d[m], points_camera_m=points_camera[m],
                                                points_rover_m=points_rover[m], height_m=heights[m], obstacle=obstacle[m])
                                  for m in (members, kept))
            base = _base_visibility(points.u_px, points.v_px, points.disparity_px, disparity.disparity_px, ground,
                                    bottom_row=roi.bottom)
            measurement = measure_cluster(points, camera_x_m=camera_x, base_hidden=base != "seen",
                                          config=s.classify)
            box = _box_to_view_edges(_pixel_box(silhouette.u_px, silhouette.v_px), silhouette, roi,
                                     width=disparity.disparity_px.shape[1])
            if base in ("seen", "unmatched"):  # the silhouette reaches the ground, not a nearer rock
                box = _box_to_ground(box, silhouette, ground, roi)
            box = _box_over_shaded_face(box, disparity.disparity_px, ground, roi,
                                        unmatched_share=s.classify.shaded_face_share)
            measurement = dataclasses.replace(measurement, box_rectified_px=box)
            measurements.append(measurement)
            cluster_points.append(points)
            ranges.append((float(points.disparity_px.min()), float(points.disparity_px.max())))
        accepted = [i for i, m in enumerate(measurements) if not m.reason]
        rejected = tuple(m for m in measurements if m.reason)
        if accepted:
            boxes = np.array([measurements[i].box_rectified_px for i in accepted], dtype=float)
            order = suppress_boxes(boxes, np.array([measurements[i].n_points for i in accepted], float),
                                   iou=s.cluster.nms_iou, disparity_ranges=np.array([ranges[i] for i in accepted]))
            accepted = [accepted[i] for i in order]
        detections = tuple(
            make_detection(measurements[i], self._raw_box(measurements[i].box_rectified_px), geometry,
                           k_px=s.stereo_error.k_px, point_sigma_m=s.stereo_error.point_sigma_m,
                           points=cluster_points[i])
            for i in sorted(accepted, key=lambda i: measurements[i].distance_m)
        )
        clock.lap("classify")
        return detections, rejected

    def _raw_box(self, box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """The rectified box's outline mapped into the raw left image, clipped to it."""
        x0, y0, x1, y1 = box
        xs = np.linspace(x0, x1, 5)
        ys = np.linspace(y0, y1, 5)
        outline = np.array([(x, y) for x in xs for y in (y0, y1)] + [(x, y) for y in ys for x in (x0, x1)], float)
        raw = rectified_to_raw_pixels(outline, self.rectification, self.calibration)
        w, h = self.calibration.image_size
        bx0, by0 = np.clip(np.floor(raw.min(axis=0)), 0, [w - 1, h - 1]).astype(int)
        bx1, by1 = np.clip(np.ceil(raw.max(axis=0)), 1, [w, h]).astype(int)
        return int(bx0), int(by0), int(max(bx1, bx0 + 1)), int(max(by1, by0 + 1))

    def _looks_swapped(self, left: np.ndarray, right: np.ndarray) -> bool:
        """Whether the pair is far more consistent read the other way round (quarter size, cheap).

        Mirrored, a swapped pair is a true pair again: (flip(right), flip(left)) ~ (left, right).
        Density alone does not tell (SGBM fills any search range with something); the share of
        pixels passing the left-right check does.
        """
        small_left, small_right = (cv2.pyrDown(cv2.pyrDown(img)) for img in (left, right))
        forward = _consistent_share(small_left, small_right)
        backward = _consistent_share(cv2.flip(small_left, 1), cv2.flip(small_right, 1))
        return backward > 1.3 * forward and backward > 0.2


def _consistent_share(left: np.ndarray, right: np.ndarray) -> float:
    """Share of pixels whose left and right disparities agree within 1 px (32-disparity SGBM)."""
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=32, blockSize=5)
    d_left = matcher.compute(left, right).astype(np.float32) / 16.0
    d_right = -cv2.ximgproc.createRightMatcher(matcher).compute(right, left).astype(np.float32) / 16.0
    h, w = d_left.shape
    columns = np.clip(np.round(np.arange(w)[None, :] - d_left).astype(np.int64), 0, w - 1)
    back = np.take_along_axis(d_right, columns, axis=1)
    return float(((d_left >= 0) & (np.abs(back - d_left) <= 1.0)).mean())


def _pixel_box(u_px: np.ndarray, v_px: np.ndarray) -> tuple[int, int, int, int]:
    """[x0, y0, x1, y1] of pixels, x1 and y1 exclusive."""
    return int(u_px.min()), int(v_px.min()), int(u_px.max()) + 1, int(v_px.max()) + 1


def _box_to_ground(box: tuple[int, int, int, int], points: ClusterPoints, ground: GroundModel, roi: Roi
                   ) -> tuple[int, int, int, int]:
    """The box grown down to where the rock meets the ground.

    The points lower than the base line are not the obstacle's, but the rock's silhouette goes
    down to the ground: the row where the ground's disparity equals the rock's front's.
    """
    x0, y0, x1, y1 = box
    front_d = float(np.percentile(points.disparity_px, 95))
    u = float(np.median(points.u_px))
    contact = ground.plane_row(u, front_d)
    if not np.isfinite(contact):
        return box
    bottom = int(np.clip(np.ceil(contact), y1, roi.bottom))
    return x0, y0, x1, bottom


def _box_to_view_edges(box: tuple[int, int, int, int], points: ClusterPoints, roi: Roi, *, width: int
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


def _box_over_shaded_face(box: tuple[int, int, int, int], disparity_px: np.ndarray, ground: GroundModel, roi: Roi,
                          *, unmatched_share: float) -> tuple[int, int, int, int]:
    """Carry a rock's box across the unmatched columns beside it: the face turned from the sun.

    A rock's shaded side has no texture and no disparity, so its points, and its box, end at
    the lit half. Beside a rock the ground is matched, except in a cast shadow, which is a few
    rows of the rock's height at most. So a column whose pixels are unmatched in at least
    ``unmatched_share`` of the box's rows is taken as the rock's own face, and the box grows
    over such columns, from each side, by at most its own width and within the ROI. Only rows
    under the ground plane's vanishing line count: above it a rock stands against the sky,
    which is unmatched too.
    """
    x0, y0, x1, y1 = box
    if ground.beta <= 0:
        return box
    top = max(y0, roi.horizon_row, int(np.ceil(ground.plane_row((x0 + x1) / 2.0, 0.0))) + 2)
    if y1 - top < 3:
        return box
    face = (~np.isfinite(disparity_px[top:y1])).mean(axis=0) >= unmatched_share
    width = x1 - x0
    right = x1
    while right < min(roi.right, x1 + width) and face[right]:
        right += 1
    left = x0
    while left > max(roi.left, x0 - width) and face[left - 1]:
        left -= 1
    return int(left), y0, int(right), y1


def _base_visibility(u_px: np.ndarray, v_px: np.ndarray, d_px: np.ndarray, disparity_px: np.ndarray,
                     ground: GroundModel, *, bottom_row: int, face_margin_px: float = 2.0) -> str:
    """How a cluster's base shows: "seen", or why not: "cut" by the ROI's bottom, "occluded" by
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
        own = float(np.median(d_px[in_column]))
        if _face_reaches_ground(disparity_px[:, c], c, row, own, ground, bottom_row=bottom_row,
                                margin_px=face_margin_px):
            continue
        strip = disparity_px[row + 2:min(row + 8, disparity_px.shape[0]), c]
        strip = strip[np.isfinite(strip)]
        if strip.size < 3:
            continue
        judged += 1
        occluded += float(np.median(strip)) > own + 1.0
    if judged < 0.5 * sample_columns.size:  # mostly unmatched below: no evidence of floating
        return "unmatched"
    return "occluded" if occluded >= 0.25 * judged else "seen"


def _face_reaches_ground(column_px: np.ndarray, u: int, row: int, own_px: float, ground: GroundModel, *,
                         bottom_row: int, margin_px: float) -> bool:
    """Whether a column's pixels under ``row`` continue a face at ``own_px`` down to the ground."""
    contact = ground.plane_row(float(u), own_px)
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


def _std(image: np.ndarray) -> float:
    """Standard deviation of a grey image (OpenCV's: 30x faster than numpy's float64 pass here)."""
    return float(cv2.meanStdDev(image)[1][0, 0])
