"""Obstacle classification and measurement of one cluster (thesis 6.8, 6.9, 8.3)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from opal.boxes import base_visibility, box_in_raw_image, box_over_face, rock_box
from opal.calibration import Rectification, StereoCalibration
from opal.cloud import StereoGeometry, distance_sigma_m, stereo_covariance
from opal.cluster import Cluster, faces_meeting, suppress_boxes
from opal.config import ClassifyConfig, StereoErrorConfig
from opal.ground import GroundModel
from opal.roi import Roi


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Detection:
    """A rock seen in one frame.

    box_px: [x0, y0, x1, y1] in the raw (unrectified) left image, x1 and y1 exclusive.
    distance_m: forward distance along rover x from the camera to the rock's nearest part.
    lateral_m: rover-frame y of the rock's middle; width_m: its lateral extent.
    height_m: above the local ground.
    position_rover_m: (3,) the measured point (the front face's middle), rover frame.
    covariance_rover_m2: (3, 3) its stereo covariance (depth error grows as z^2), rover frame.
    points_rover_m: (N, 3) the rock's points (above the base line), rover frame, and
    points_height_m: (N,) their heights above the local ground: for offline reconstruction.
    """

    box_px: tuple[int, int, int, int]
    distance_m: float
    distance_sigma_m: float
    lateral_m: float
    height_m: float
    width_m: float
    position_rover_m: np.ndarray
    covariance_rover_m2: np.ndarray
    n_points: int
    points_rover_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    points_height_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        position = np.asarray(self.position_rover_m, dtype=np.float64)
        covariance = np.asarray(self.covariance_rover_m2, dtype=np.float64)
        if position.shape != (3,) or covariance.shape != (3, 3):
            raise ValueError(
                f"position_rover_m must be (3,) and covariance (3, 3), got {position.shape}, {covariance.shape}"
            )
        position.setflags(write=False)
        covariance.setflags(write=False)
        object.__setattr__(self, "position_rover_m", position)
        object.__setattr__(self, "covariance_rover_m2", covariance)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ClusterPoints:
    """The points of one cluster, each array (N,) or (N, 3).

    u_px, v_px: rectified pixel; disparity_px; points_rover_m (N, 3); points_camera_m (N, 3);
    height_m above the local ground; obstacle: the points above the obstacle line (the
    others are the rock's base, used for its box and width only).
    """

    u_px: np.ndarray
    v_px: np.ndarray
    disparity_px: np.ndarray
    points_camera_m: np.ndarray
    points_rover_m: np.ndarray
    height_m: np.ndarray
    obstacle: np.ndarray


@dataclass(frozen=True, slots=True, kw_only=True)
class ClusterMeasurement:
    """A cluster's measures in the rectified image; ``reason`` says why it is no obstacle."""

    box_rectified_px: tuple[int, int, int, int]
    distance_m: float
    lateral_m: float
    height_m: float
    width_m: float
    point_camera_m: tuple[float, float, float]
    n_points: int
    reason: str = ""


def first_dense_bin(values_m: np.ndarray, *, bin_m: float, min_points: int) -> float:
    """Return the lower edge of the first histogram bin holding ``min_points`` values (thesis 6.9).

    Falls back to the 5th percentile when no bin is that dense (a small or far rock).
    """
    if values_m.size == 0:
        raise ValueError("values_m must not be empty")
    low = float(values_m.min())
    bins = np.floor((values_m - low) / bin_m).astype(np.int64)
    counts = np.bincount(bins)
    dense = np.flatnonzero(counts >= min_points)
    if dense.size == 0:
        return float(np.percentile(values_m, 5))
    return low + float(dense[0]) * bin_m


def measure_cluster(
    points: ClusterPoints,
    *,
    box_rectified_px: tuple[int, int, int, int],
    camera_x_m: float,
    base_hidden: bool,
    config: ClassifyConfig,
) -> ClusterMeasurement:
    """Measure a cluster and judge it: obstacle when taller than the obstacle line and grounded.

    Distance comes from the points above the obstacle line only (walkable points in front of
    a rock drag it short, thesis 8.3); height is a high percentile, not the maximum, so one
    wild point does not make a rock. A cluster whose silhouette ends above the ground in nearly
    every column is no rock (a lit-up sky, a mismatched skyline, a lens flare) unless its base
    is hidden: cut by the image border or behind something nearer (``base_hidden``).
    """
    heights = points.height_m
    obstacle = points.obstacle
    height = float(np.percentile(heights, config.height_percentile))
    lateral = points.points_rover_m[:, 1]
    width = float(np.percentile(lateral, 98) - np.percentile(lateral, 2))
    n = int(obstacle.sum())
    forward = points.points_rover_m[obstacle, 0] - camera_x_m
    min_points = max(3, min(config.histogram_min_points, int(config.histogram_min_fraction * n)))
    distance = first_dense_bin(forward, bin_m=config.histogram_bin_m, min_points=min_points) if n else np.inf
    near = obstacle & (points.points_rover_m[:, 0] - camera_x_m <= distance + config.histogram_bin_m)
    point = np.median(points.points_camera_m[near], axis=0) if near.any() else np.median(points.points_camera_m, axis=0)
    reason = ""
    bottom = _bottom_height(points.u_px, heights)
    if height <= config.obstacle_height_m:
        reason = f"{100 * height:.1f} cm tall: walkable"
    elif bottom > config.max_float_m and not base_hidden:
        reason = f"floats {100 * bottom:.0f} cm above the ground"
    return ClusterMeasurement(
        box_rectified_px=box_rectified_px,
        distance_m=float(distance),
        lateral_m=float(np.median(lateral)),
        height_m=height,
        width_m=width,
        point_camera_m=tuple(float(v) for v in point),
        n_points=n,
        reason=reason,
    )


def _bottom_height(u_px: np.ndarray, heights_m: np.ndarray) -> float:
    """How high a cluster's silhouette ends above the ground.

    How high a cluster's silhouette ends above the ground: the 10th percentile, over its image
    columns, of each column's lowest point.

    A rock resting on the ground reaches down to it in the columns under its middle, however
    tall it is (a percentile of all its points would grow with its height: a 30 cm rock's
    lowest 2 % span its lowest 6 mm); a floating mismatch ends above the ground in every column.
    """
    columns, inverse = np.unique(u_px, return_inverse=True)
    lowest = np.full(columns.size, np.inf)
    np.minimum.at(lowest, inverse, heights_m)
    return float(np.percentile(lowest, 10))


def make_detection(
    measurement: ClusterMeasurement,
    box_raw_px: tuple[int, int, int, int],
    geometry: StereoGeometry,
    *,
    k_px: float,
    point_sigma_m: float,
    points: ClusterPoints | None = None,
) -> Detection:
    """A Detection in the rover frame, with the stereo covariance of its measured point."""
    point_camera = np.array(measurement.point_camera_m)
    R = geometry.T_rover_camera[:3, :3]
    covariance = R @ stereo_covariance(point_camera, geometry, k_px=k_px, point_sigma_m=point_sigma_m) @ R.T
    camera_x = float(geometry.T_rover_camera[0, 3])
    point_rover = geometry.T_rover_camera[:3, :3] @ point_camera + geometry.T_rover_camera[:3, 3]
    position = np.array([camera_x + measurement.distance_m, measurement.lateral_m, point_rover[2]])
    return Detection(
        box_px=box_raw_px,
        distance_m=measurement.distance_m,
        distance_sigma_m=distance_sigma_m(
            max(measurement.distance_m, 0.05), geometry, k_px=k_px, point_sigma_m=point_sigma_m
        ),
        lateral_m=measurement.lateral_m,
        height_m=measurement.height_m,
        width_m=measurement.width_m,
        position_rover_m=position,
        covariance_rover_m2=covariance,
        n_points=measurement.n_points,
        points_rover_m=np.zeros((0, 3)) if points is None else points.points_rover_m,
        points_height_m=np.zeros(0) if points is None else points.height_m,
    )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Classified:
    """The classification stage's result: the obstacles, nearest first, and the clusters judged none."""

    detections: tuple[Detection, ...]
    rejected: tuple[ClusterMeasurement, ...]


def classify_clusters(
    clusters: tuple[Cluster, ...],
    points: ClusterPoints,
    disparity_px: np.ndarray,
    ground: GroundModel,
    roi: Roi,
    geometry: StereoGeometry,
    rectification: Rectification,
    calibration: StereoCalibration,
    *,
    nms_iou: float,
    stereo_error: StereoErrorConfig,
    config: ClassifyConfig,
    face: tuple[np.ndarray, np.ndarray] | None = None,
    image: tuple[np.ndarray, float] | None = None,
) -> Classified:
    """Measure and judge each cluster, box it, suppress duplicate boxes, and make the detections.

    The box is the silhouette's (:func:`opal.boxes.rock_box`); the measures (distance, width,
    height, the float test) are of all the cluster's points, the pieces off the silhouette too:
    they may be the rock's own, and a width short by them can put a rock out of the path.

    Args:
        points: The frame's obstacle points; each cluster's masks select among them.
        disparity_px: (H, W) float32 the frame's disparity, NaN invalid.
        nms_iou: Boxes at a shared depth overlapping more than this are one rock (``cluster.nms_iou``).
        face: (H, W) the matcher's disparity where the texture stands above the frame's noise and
            (H, W) bool where it is trusted: a box grows across its rock's faint face
            (:func:`opal.boxes.box_over_face`); None: it does not.
        image: (H, W) the camera's own grey, rectified, and the frame's noise in grey levels: a
            box's shaded face is told from the sky (:func:`opal.boxes.box_over_shaded_face`).
    """
    measurements, ranges, cluster_points, hidden, silhouettes = [], [], [], [], []
    camera_x = float(geometry.T_rover_camera[0, 3])
    grow = face is not None and config.face_tolerance_px > 0
    if grow:  # each cluster's pixels: a face stops at another's
        owner = np.full(disparity_px.shape, -1, np.int32)
        for k, cluster in enumerate(clusters):
            owner[points.v_px[cluster.members], points.u_px[cluster.members]] = k
    for k, cluster in enumerate(clusters):
        members, silhouette = (_subset(points, mask) for mask in (cluster.members, cluster.silhouette))
        base = base_visibility(
            members.u_px, members.v_px, members.disparity_px, disparity_px, ground, bottom_row=roi.bottom
        )
        box = rock_box(
            silhouette, base, disparity_px, ground, roi, shaded_face_share=config.shaded_face_share, image=image
        )
        silhouettes.append(box)
        if grow:
            box = box_over_face(
                box,
                silhouette,
                *face,
                ground,
                geometry,
                roi,
                base_height_m=config.base_height_m,
                tolerance_px=config.face_tolerance_px,
                owner=owner,
                label=k,
            )
        measurements.append(
            measure_cluster(
                members, box_rectified_px=box, camera_x_m=camera_x, base_hidden=base != "seen", config=config
            )
        )
        cluster_points.append(members)
        ranges.append((float(members.disparity_px.min()), float(members.disparity_px.max())))
        hidden.append(base != "seen")
    if grow:
        _join_faces_that_meet(
            measurements, silhouettes, ranges, cluster_points, hidden, camera_x_m=camera_x, config=config
        )
    accepted = [i for i, m in enumerate(measurements) if not m.reason]
    if accepted:
        boxes = np.array([measurements[i].box_rectified_px for i in accepted], dtype=float)
        order = suppress_boxes(
            boxes,
            np.array([measurements[i].n_points for i in accepted], float),
            iou=nms_iou,
            disparity_ranges=np.array([ranges[i] for i in accepted]),
        )
        accepted = [accepted[i] for i in order]
    detections = tuple(
        make_detection(
            measurements[i],
            box_in_raw_image(measurements[i].box_rectified_px, rectification, calibration),
            geometry,
            k_px=stereo_error.k_px,
            point_sigma_m=stereo_error.point_sigma_m,
            points=cluster_points[i],
        )
        for i in sorted(accepted, key=lambda i: measurements[i].distance_m)
    )
    return Classified(detections=detections, rejected=tuple(m for m in measurements if m.reason))


def _join_faces_that_meet(
    measurements: list[ClusterMeasurement],
    silhouettes: list[tuple[int, int, int, int]],
    ranges: list[tuple[float, float]],
    cluster_points: list[ClusterPoints],
    hidden: list[bool],
    *,
    camera_x_m: float,
    config: ClassifyConfig,
) -> None:
    """Join, in place, the obstacles whose boxes grew into each other at one depth (:func:`faces_meeting`).

    The joined one is measured over all its parts' points and the other parts are kept as
    rejected; nothing is joined when the whole would be judged no obstacle.
    """
    accepted = [i for i, m in enumerate(measurements) if not m.reason]
    if len(accepted) < 2:
        return
    part_of = faces_meeting(
        np.array([measurements[i].box_rectified_px for i in accepted], float),
        np.array([silhouettes[i] for i in accepted], float),
        np.array([ranges[i] for i in accepted]),
    )
    for root in np.unique(part_of):
        parts = [accepted[k] for k in np.flatnonzero(part_of == root)]
        if len(parts) < 2:
            continue
        members = _joined([cluster_points[i] for i in parts])
        box = tuple(
            int(f(measurements[i].box_rectified_px[c] for i in parts)) for c, f in enumerate((min, min, max, max))
        )
        whole = measure_cluster(
            members,
            box_rectified_px=box,
            camera_x_m=camera_x_m,
            base_hidden=all(hidden[i] for i in parts),
            config=config,
        )
        if whole.reason:
            continue
        first, rest = parts[0], parts[1:]
        measurements[first], cluster_points[first] = whole, members
        ranges[first] = (float(members.disparity_px.min()), float(members.disparity_px.max()))
        for i in rest:
            measurements[i] = replace(measurements[i], reason=f"a part of the rock of cluster {first}")


def _joined(parts: list[ClusterPoints]) -> ClusterPoints:
    return ClusterPoints(
        **{name: np.concatenate([getattr(p, name) for p in parts]) for name in (f.name for f in fields(ClusterPoints))}
    )


def _subset(points: ClusterPoints, mask: np.ndarray) -> ClusterPoints:
    return ClusterPoints(
        u_px=points.u_px[mask],
        v_px=points.v_px[mask],
        disparity_px=points.disparity_px[mask],
        points_camera_m=points.points_camera_m[mask],
        points_rover_m=points.points_rover_m[mask],
        height_m=points.height_m[mask],
        obstacle=points.obstacle[mask],
    )
