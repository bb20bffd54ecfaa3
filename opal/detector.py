"""The per-frame detector: chains the stages, times them, and never raises out of ``detect``.

preprocess -> rectify -> ROI -> SGBM + WLS (``opal.stereo.match_stereo``) -> ground
(``opal.ground.fit_ground``) -> 3D + heights (``opal.obstacles.measure_points``) -> rock tops
restored (``restore_tops``) -> V-disparity obstacle recovery (``select_obstacle_points``) ->
top-view clusters (``opal.cluster.cluster_obstacles``) -> classification and boxes
(``opal.classify.classify_clusters``) -> Detections (DESIGN.md data flow).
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
    rectify_pair,
)
from opal.classify import ClusterMeasurement, ClusterPoints, Detection, classify_clusters
from opal.cloud import StereoGeometry
from opal.cluster import Cluster, cluster_obstacles
from opal.config import (
    ClassifyConfig,
    ClusterConfig,
    CorridorConfig,
    GroundConfig,
    PreprocessConfig,
    RoiConfig,
    StereoConfig,
    StereoErrorConfig,
)
from opal.corridor import GroundSeen, observe_ground
from opal.faces import fill_hollow_faces, grow_faint_faces
from opal.ground import AttitudePrior, GroundModel, fit_ground
from opal.obstacles import FramePoints, measure_points, restore_tops, select_obstacle_points
from opal.preprocess import preprocess_image, to_gray
from opal.roi import Roi, select_roi
from opal.status import StatusCode
from opal.stereo import Disparity, StereoMatch, StereoMatcher, faint_min_disparity_px, match_stereo

log = logging.getLogger(__name__)

STAGES = ("preprocess", "rectify", "roi", "stereo", "ground", "cloud", "restore", "cluster", "classify", "corridor")


@dataclass(frozen=True, slots=True, kw_only=True)
class DetectorSettings:
    """The config sections the detector's stages use."""

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    roi: RoiConfig = field(default_factory=RoiConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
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
    restore: float = 0.0  # stereo.restore_rock_tops (0 when off)
    cluster: float = 0.0
    classify: float = 0.0
    corridor: float = 0.0

    @property
    def total(self) -> float:
        """Sum over the stages."""
        return sum(getattr(self, name) for name in STAGES)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class DetectionResult:
    """One frame's outcome: the obstacles seen, and why the frame is what it is.

    rejected: clusters measured but judged no obstacle (walkable, floating), for analysis.
    disparity, ground, roi: the intermediate results, for pictures; None when not reached.
    ground_seen: what the frame saw of the ground ahead (``opal.corridor``); None when not reached.
    rectified_left: the camera's own grey left image, rectified (``opal.visual_turn`` tracks its
        corners); None when not reached.
    """

    detections: tuple[Detection, ...]
    status: StatusCode
    message: str
    timings_ms: StageTimings
    rejected: tuple[ClusterMeasurement, ...] = ()
    disparity: Disparity | None = None
    ground: GroundModel | None = None
    roi: Roi | None = None
    ground_seen: GroundSeen | None = None
    rectified_left: np.ndarray | None = None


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

    def __init__(
        self, calibration: StereoCalibration, settings: DetectorSettings, *, matcher: Matcher | None = None
    ) -> None:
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
                focal_px=self.rectification.focal_px,
                cx_px=self.rectification.cx_px,
                cy_px=self.rectification.cy_px,
                baseline_m=self.rectification.baseline_m,
                T_rover_camera=T_rover_raw @ T_raw_rect,
                image_size=calibration.image_size,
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
            return DetectionResult(
                detections=(), status=StatusCode.BAD_CALIBRATION, message=self.failure, timings_ms=clock.timings()
            )
        problem = self._check_input(left, right)
        if problem:
            return DetectionResult(
                detections=(), status=StatusCode.BAD_FRAME, message=problem, timings_ms=clock.timings()
            )
        try:
            return self._detect(left, right, prior or AttitudePrior(), clock)
        except Exception as exc:  # noqa: BLE001 - the rover must get a report, whatever happened
            log.exception("detect failed")
            return DetectionResult(
                detections=(),
                status=StatusCode.INTERNAL_ERROR,
                message=f"internal error: {type(exc).__name__}: {exc}",
                timings_ms=clock.timings(),
            )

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
        """The stages in order, each timed; a frame that cannot go on returns its status there."""
        s = self.settings
        gray_left, gray_right = (preprocess_image(image, config=s.preprocess) for image in (left, right))
        clock.lap("preprocess")
        rect_left, rect_right = rectify_pair(gray_left, gray_right, self.rectification)
        # texture is judged on the camera's own image: CLAHE makes sensor noise look like texture
        raw_left = cv2.remap(to_gray(left), *self.rectification.map_left, cv2.INTER_LINEAR)
        clock.lap("rectify")
        return dataclasses.replace(self._match(rect_left, rect_right, raw_left, prior, clock), rectified_left=raw_left)

    def _match(
        self, rect_left: np.ndarray, rect_right: np.ndarray, raw_left: np.ndarray, prior: AttitudePrior, clock: _Clock
    ) -> DetectionResult:
        """The stages from matching to the ground; then :meth:`_find_obstacles`."""
        s, geometry = self.settings, self.geometry
        if _std(rect_left) < 2.0 or _std(rect_right) < 2.0:
            return _stopped(StatusCode.LOW_TEXTURE, "image is uniform: nothing to match", clock)
        roi = select_roi(rect_left, config=s.roi)
        clock.lap("roi")
        stereo = match_stereo(
            rect_left,
            rect_right,
            raw_left,
            roi,
            self.matcher,
            crop_before_matching=s.roi.crop_before_matching,
            faint_min_disparity_px=faint_min_disparity_px(s.stereo, geometry.focal_baseline),
            config=s.stereo,
        )
        clock.lap("stereo")
        if stereo.matched_share < 0.05:
            if self._looks_swapped(rect_left, rect_right):
                return _stopped(StatusCode.BAD_FRAME, "left and right images look swapped", clock, stereo, roi)
            return _stopped(
                StatusCode.LOW_TEXTURE,
                f"too little texture: {100 * stereo.matched_share:.1f}% of the pixels matched",
                clock,
                stereo,
                roi,
            )
        fit = fit_ground(
            stereo.disparity,
            roi,
            geometry,
            prior=prior,
            nominal_height_m=float(self.calibration.mount.height_m),
            min_confidence=s.stereo.wls_min_confidence,
            config=s.ground,
        )
        clock.lap("ground")
        # a swapped pair matches mostly nothing, and what it matches is no ground, or a plane of
        # few inliers by chance: a frame with little ground is checked before its ground is used
        suspect = fit.model is None or fit.model.inlier_fraction < s.ground.suspect_inlier_fraction
        if suspect and self._looks_swapped(rect_left, rect_right):
            return _stopped(StatusCode.BAD_FRAME, "left and right images look swapped", clock, stereo, roi)
        if fit.model is None:
            return _stopped(StatusCode.NO_GROUND, f"no ground: {fit.reason}", clock, stereo, roi)
        return self._find_obstacles(stereo, fit.model, roi, raw_left, clock)

    def _find_obstacles(
        self, stereo: StereoMatch, ground: GroundModel, roi: Roi, raw_left: np.ndarray, clock: _Clock
    ) -> DetectionResult:
        """The stages after the ground, each timed: points, rock tops, obstacle points, clusters, classification."""
        s, geometry = self.settings, self.geometry

        def measure(match: StereoMatch) -> FramePoints:
            return measure_points(
                match, ground, geometry, stereo_config=s.stereo, classify=s.classify, ground_config=s.ground
            )

        points = measure(stereo)
        clock.lap("cloud")
        grown = None
        if s.stereo.faint_faces:
            grown = grow_faint_faces(points, stereo, ground, geometry, stereo_config=s.stereo, classify=s.classify)
        if s.stereo.hollow_faces:
            filled = fill_hollow_faces(stereo if grown is None else grown, ground, geometry, roi, classify=s.classify)
            grown = grown if filled is None else filled
        if grown is not None:  # measured again, the first points let go first: one set at a time
            stereo, points = grown, None
            points = measure(stereo)
        if s.stereo.restore_rock_tops:
            points = restore_tops(
                points, stereo, ground, geometry, stereo_config=s.stereo, classify=s.classify, ground_config=s.ground
            )
            clock.lap("restore")
        obstacle_points, clusters = self._cluster(points, stereo.disparity.disparity_px, clock)
        classified = classify_clusters(
            clusters,
            obstacle_points,
            stereo.disparity.disparity_px,
            ground,
            roi,
            geometry,
            self.rectification,
            self.calibration,
            nms_iou=s.cluster.nms_iou,
            stereo_error=s.stereo_error,
            config=s.classify,
            face=(stereo.ground_disparity_px, stereo.disparity.confidence >= s.stereo.wls_min_confidence),
            image=(raw_left, stereo.noise_sigma_dn),
        )
        clock.lap("classify")
        ground_seen = observe_ground(
            Disparity(disparity_px=stereo.ground_disparity_px, confidence=stereo.disparity.confidence),
            ground,
            geometry,
            roi,
            [d.box_px for d in classified.detections],
            min_confidence=s.stereo.wls_min_confidence,
            obstacle_height_m=s.classify.obstacle_height_m,
            base_height_m=s.classify.base_height_m,
            min_disparity_px=geometry.focal_baseline / s.classify.max_range_m,
            max_disparity_px=s.stereo.min_disparity + s.stereo.num_disparities - 1,
            ground_config=s.ground,
            config=s.corridor,
        )
        clock.lap("corridor")
        return DetectionResult(
            detections=classified.detections,
            status=StatusCode.OK,
            message="",
            timings_ms=clock.timings(),
            rejected=classified.rejected,
            disparity=stereo.disparity,
            ground=ground,
            roi=roi,
            ground_seen=ground_seen,
        )

    def _cluster(
        self, points: FramePoints, disparity_px: np.ndarray, clock: _Clock
    ) -> tuple[ClusterPoints, tuple[Cluster, ...]]:
        """The obstacle points and their clusters, each timed.

        Nearer than the checked corridor, where a clear frame vouches for the ground, a rock just
        over the obstacle line must be found: its face need only be a dome's of its own height.
        """
        s, geometry = self.settings, self.geometry
        near_px = geometry.focal_baseline / s.corridor.check_m
        obstacle_points = select_obstacle_points(
            points,
            disparity_px,
            geometry,
            classify=s.classify,
            cluster=s.cluster,
            ground_config=s.ground,
            near_disparity_px=near_px,
        )
        clock.lap("cloud")
        clusters = cluster_obstacles(
            obstacle_points, baseline_m=geometry.baseline_m, config=s.cluster, near=(near_px, s.classify)
        )
        clock.lap("cluster")
        return obstacle_points, clusters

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


def _stopped(
    status: StatusCode, message: str, clock: _Clock, stereo: StereoMatch | None = None, roi: Roi | None = None
) -> DetectionResult:
    """The result of a frame that stopped at a stage: no detections, its status and message."""
    return DetectionResult(
        detections=(),
        status=status,
        message=message,
        timings_ms=clock.timings(),
        disparity=None if stereo is None else stereo.disparity,
        roi=roi,
    )


def _consistent_share(left: np.ndarray, right: np.ndarray) -> float:
    """Share of pixels whose left and right disparities agree within 1 px (32-disparity SGBM)."""
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=32, blockSize=5)
    d_left = matcher.compute(left, right).astype(np.float32) / 16.0
    d_right = -cv2.ximgproc.createRightMatcher(matcher).compute(right, left).astype(np.float32) / 16.0
    h, w = d_left.shape
    columns = np.clip(np.round(np.arange(w)[None, :] - d_left).astype(np.int64), 0, w - 1)
    back = np.take_along_axis(d_right, columns, axis=1)
    return float(((d_left >= 0) & (np.abs(back - d_left) <= 1.0)).mean())


def _std(image: np.ndarray) -> float:
    """Standard deviation of a grey image (OpenCV's: 30x faster than numpy's float64 pass here)."""
    return float(cv2.meanStdDev(image)[1][0, 0])
