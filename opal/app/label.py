"""``opal label``: ground truth for real footage, as the thesis made it (sections 3.5 and 7.2).

A person places a box on each rock at one or more keyframes (``seeds.yaml``); OpenCV's CSRT
tracker carries each box forward and backward between keyframes, and where two keyframes
bracket a span the two passes are blended so the result agrees with both ends. Distances come
from a few tape-measured points (``tape.csv``), interpolated between them: when the clip has logs,
each tape point places the rock in the world and the odometry carries it to the other frames
(turns included); else at constant speed (linear in time), as the thesis did.

seeds.yaml::

    rocks:
      - id: 1
        description: flat rock left of the path
        height_m: 0.13            # optional, tape-measured; else estimated from the box
        keyframes:
          - {frame: 0, box_px: [312, 250, 371, 290]}   # x0, y0, x1, y1 in the left image
          - {frame: 30, box_px: [280, 262, 372, 318]}  # a correction

tape.csv::

    frame,rock_id,distance_m
    0,1,1.45
    30,1,0.62
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mapping.config import ZonesConfig
from mapping.zones import in_corridor, zone_of_distance
from opal.app.config import Config, LabelConfig
from opal.app.label_inputs import Box, Seed, read_seeds, read_tape
from opal.calibration import StereoCalibration, mount_transform
from opal.clip import Clip, Truth, TruthClosest, TruthFrame, TruthFrameRock, TruthRock, open_clip
from opal.status import FrameError, InputError
from vocab.zones import Zone

# -- boxes ----------------------------------------------------------------------------------


class _Frames:
    """The clip's left images as BGR, read lazily with a small cache (passes go both ways)."""

    def __init__(self, clip: Clip, keep: int = 64) -> None:
        self.clip, self.keep = clip, keep
        self._cache: dict[int, np.ndarray | None] = {}

    def __call__(self, index: int) -> np.ndarray | None:
        if index not in self._cache:
            try:
                left = self.clip.read_pair(index).left
                image = cv2.cvtColor(left, cv2.COLOR_GRAY2BGR) if left.ndim == 2 else left
            except FrameError:
                image = None  # a dropped or corrupt frame: the tracker skips it
            if len(self._cache) >= self.keep:
                self._cache.pop(next(iter(self._cache)))
            self._cache[index] = image
        return self._cache[index]


def _track(
    frames: _Frames, start: int, box: Box, indices: range, size: tuple[int, int], config: LabelConfig
) -> dict[int, Box]:
    """CSRT from ``box`` at index ``start`` over ``indices`` (in order); stops when lost."""
    params = cv2.TrackerCSRT_Params()
    params.psr_threshold = config.psr_threshold
    tracker = cv2.TrackerCSRT.create(params)
    first = frames(start)
    if first is None:
        return {}
    x0, y0, x1, y1 = box
    tracker.init(first, (x0, y0, x1 - x0, y1 - y0))
    out: dict[int, Box] = {}
    w, h = size
    for index in indices:
        image = frames(index)
        if image is None:
            continue
        ok, (x, y, bw, bh) = tracker.update(image)
        if not ok:
            break  # the tracker's confidence (PSR) fell below psr_threshold
        inside = (max(0, min(x + bw, w) - max(x, 0)) * max(0, min(y + bh, h) - max(y, 0))) / max(bw * bh, 1)
        if inside < config.min_inside_fraction:
            break  # the box left the view
        out[index] = (max(int(x), 0), max(int(y), 0), min(int(x + bw), w), min(int(y + bh), h))
    return out


def label_boxes(
    frames: _Frames, seed: Seed, index_of: dict[int, int], n: int, size: tuple[int, int], config: LabelConfig
) -> dict[int, Box]:
    """The rock's box at every clip index where it is tracked (keyframes exact, spans blended)."""
    keys = [(index_of[frame], box) for frame, box in seed.keyframes]
    boxes: dict[int, Box] = {index: box for index, box in keys}
    first, first_box = keys[0]
    boxes.update(_track(frames, first, first_box, range(first - 1, -1, -1), size, config))
    last, last_box = keys[-1]
    boxes.update(_track(frames, last, last_box, range(last + 1, n), size, config))
    for (a, box_a), (b, box_b) in zip(keys, keys[1:]):
        forward = _track(frames, a, box_a, range(a + 1, b), size, config)
        backward = _track(frames, b, box_b, range(b - 1, a, -1), size, config)
        for index in range(a + 1, b):
            f, g = forward.get(index), backward.get(index)
            if f is not None and g is not None:
                weight = (index - a) / (b - a)  # trust the nearer keyframe's pass more
                boxes[index] = tuple(int(round((1 - weight) * p + weight * q)) for p, q in zip(f, g))
            elif f is not None or g is not None:
                boxes[index] = f if f is not None else g
    return boxes


# -- distances ------------------------------------------------------------------------------


def interpolate_distances(
    points: list[tuple[int, float]], index_of: dict[int, int], times: np.ndarray, predict=None
) -> dict[int, float]:
    """Distances at the indices from the first to the last tape point; none outside.

    Between two tape points a and b, each predicts the distance at index i (``predict(a, d_a,
    i)``: by the odometry's motion; without it, the distance stays as measured) and the two are
    blended by time, so the result agrees with both ends; with constant predictions this is
    linear in time: constant speed, as the thesis assumed.
    """
    predict = predict or (lambda anchor, distance, index: distance)
    measured = [(index_of[frame], distance) for frame, distance in points]
    out = {index: distance for index, distance in measured}
    for (a, da), (b, db) in zip(measured, measured[1:]):
        span = times[b] - times[a]
        for index in range(a + 1, b):
            weight = (times[index] - times[a]) / span if span > 0 else (index - a) / (b - a)
            out[index] = (1 - weight) * predict(a, da, index) + weight * predict(b, db, index)
    return out


class _Camera:
    """The left camera's pixel rays in the rover frame, and what a box at a distance measures."""

    def __init__(self, calibration: StereoCalibration) -> None:
        self.T_rover_camera = mount_transform(calibration.mount)
        self.K, self.dist = calibration.K_left, calibration.dist_left
        self.focal_px = float(self.K[0, 0])
        self.x_m = float(self.T_rover_camera[0, 3])

    def ray(self, u: float, v: float) -> np.ndarray:
        """The pixel's ray direction in the rover frame (distortion undone)."""
        xn, yn = cv2.undistortPoints(np.array([[[u, v]]], dtype=np.float64), self.K, self.dist).ravel()
        return self.T_rover_camera[:3, :3] @ np.array([xn, yn, 1.0])

    def at_distance(self, box: Box, distance: float) -> tuple[float, float]:
        """The box's lateral offset (rover y of its middle) and width at a forward distance."""
        points = []
        for u in (box[0], 0.5 * (box[0] + box[2]), box[2]):
            direction = self.ray(u, 0.5 * (box[1] + box[3]))
            points.append(self.T_rover_camera[:3, 3] + direction * (distance / max(direction[0], 1e-6)))
        return float(points[1][1]), float(abs(points[0][1] - points[2][1]))


def pose_prediction(poses: list[np.ndarray], camera: _Camera, boxes: dict[int, Box]):
    """``predict(a, d_a, i)`` by the odometry: the rock stays put in the world.

    ``predict(a, d_a, i)`` by the odometry: the rock measured at index a (its box gives the
    bearing) stays put in the world; its forward distance at i follows the rover's motion,
    turns included.
    """

    def predict(anchor: int, distance: float, index: int) -> float:
        box = boxes.get(anchor)
        lateral = camera.at_distance(box, distance)[0] if box is not None else 0.0
        point = poses[anchor] @ np.array([camera.x_m + distance, lateral, 0.0, 1.0])
        return float((np.linalg.inv(poses[index]) @ point)[0] - camera.x_m)

    return predict


# -- the whole label ------------------------------------------------------------------------


def label_clip(
    clip_path: str | Path, seeds_path: Path, tape_path: Path | None, config: Config, *, progress=None
) -> Truth:
    """Make an ``opal-truth/1`` truth for a clip (or a ROS bag) from hand seeds and tape points."""
    from opal.app.source import open_source

    with open_source(clip_path, config) as clip:
        frames = [int(f) for f in clip.times.frame]
        times = [float(t) for t in clip.times.t_s]
        index_of = {frame: i for i, frame in enumerate(frames)}
        size = clip.info.image_size
        seeds = read_seeds(Path(seeds_path), frames, size)
        tape = read_tape(Path(tape_path), {s.id for s in seeds}, frames) if tape_path else {}
        for seed in seeds:
            if seed.id not in tape and seed.height_m is None:
                raise InputError(
                    seeds_path,
                    f"rock {seed.id}: no tape distance and no height_m, so its height "
                    "(obstacle or not) cannot be known; give either",
                )
        poses, odometry = _poses(clip, config, times)
        camera = _Camera(clip.calibration)
        reader = _Frames(clip)
        boxes, distances = {}, {}
        for done, seed in enumerate(seeds, start=1):
            boxes[seed.id] = label_boxes(reader, seed, index_of, len(frames), size, config.label)
            predict = pose_prediction(poses, camera, boxes[seed.id]) if odometry else None
            distances[seed.id] = interpolate_distances(tape.get(seed.id, []), index_of, np.array(times), predict)
            if progress is not None:
                progress(done, len(seeds))
    return _truth(
        seeds,
        boxes,
        distances,
        frames,
        times,
        poses,
        camera,
        size,
        config.zones,
        config.classify.obstacle_height_m,
        seeds_path=seeds_path,
        tape_path=tape_path,
        odometry=odometry,
    )


def _poses(clip: Clip, config: Config, times: list[float]) -> tuple[list[np.ndarray], bool]:
    """The odometry's pose at each frame and whether there is odometry (else identity poses)."""
    from opal.app.runtime import open_odometry

    odometry = open_odometry(clip, config)
    if odometry is None:
        return [np.eye(4) for _ in times], False
    return [odometry.pose_at(t).pose.T_world_rover for t in times], True


def _truth(
    seeds,
    boxes,
    distances,
    frames,
    times,
    poses,
    camera: _Camera,
    size: tuple[int, int],
    zones: ZonesConfig,
    obstacle_height_m: float,
    *,
    seeds_path,
    tape_path,
    odometry: bool,
) -> Truth:
    at_distance = camera.at_distance
    w, h = size
    heights, widths, centres = _rock_sizes(seeds, boxes, distances, poses, camera)
    truth_frames = []
    for index, (frame, t_s) in enumerate(zip(frames, times)):
        listed, closest = [], None
        for seed in seeds:
            box, distance = boxes[seed.id].get(index), distances[seed.id].get(index)
            if box is None and distance is None:
                continue
            lateral = None
            if distance is not None and box is not None:
                lateral, _ = at_distance(box, distance)
                height = heights.get(seed.id, 0.0)
                if height > obstacle_height_m and in_corridor(lateral, widths[seed.id] / 2, zones):
                    if closest is None or distance < closest.distance_m:
                        closest = TruthClosest(id=seed.id, distance_m=round(distance, 5))
            touches = box is not None and (box[0] <= 0 or box[1] <= 0 or box[2] >= w or box[3] >= h)
            listed.append(
                TruthFrameRock(
                    id=seed.id,
                    box_px=box,
                    visible_fraction=0.0 if box is None else (0.5 if touches else 1.0),
                    distance_m=None if distance is None else round(distance, 5),
                    lateral_m=None if lateral is None else round(lateral, 5),
                )
            )
        zone = Zone.CLEAR if closest is None else zone_of_distance(closest.distance_m, zones)
        truth_frames.append(
            TruthFrame(
                frame=frame,
                t_s=t_s,
                T_world_rover=poses[index],
                rocks=tuple(listed),
                closest=closest,
                zone=zone.value,
                faults=(),
            )
        )
    rocks = tuple(
        TruthRock(
            id=s.id,
            center_m=tuple(float(v) for v in centres[s.id]) if s.id in centres else None,
            size_m=(widths[s.id], widths[s.id], heights[s.id]),
            yaw_rad=0.0,
        )
        for s in seeds
    )
    return Truth(
        rocks=rocks,
        frames=tuple(truth_frames),
        source="labelled",
        extra=_labelled_extra(seeds, centres, seeds_path=seeds_path, tape_path=tape_path, odometry=odometry),
    )


def _rock_sizes(seeds, boxes, distances, poses, camera: _Camera) -> tuple[dict, dict, dict]:
    """Each rock's height, width and world centre from the frame with both a box and a distance, nearest."""
    heights: dict[int, float] = {}
    widths: dict[int, float] = {}
    centres: dict[int, np.ndarray] = {}
    for seed in seeds:
        both = [(i, boxes[seed.id][i], distances[seed.id][i]) for i in boxes[seed.id] if i in distances[seed.id]]
        if not both:  # never both boxed and measured: its place is unknown, its height is the seed's
            heights[seed.id] = widths[seed.id] = seed.height_m
            continue
        i, box, d = min(both, key=lambda item: item[2])  # the nearest view measures best
        lateral, width = camera.at_distance(box, d)
        heights[seed.id] = seed.height_m if seed.height_m is not None else (box[3] - box[1]) * d / camera.focal_px
        widths[seed.id] = width
        centre_rover = np.array([camera.x_m + d + width / 2, lateral, heights[seed.id] / 2, 1.0])
        centres[seed.id] = (poses[i] @ centre_rover)[:3]
    return heights, widths, centres


def _labelled_extra(seeds, centres: dict, *, seeds_path, tape_path, odometry: bool) -> dict[str, Any]:
    """truth.json's ``labelled`` block: how it was made and from what."""
    return {
        "labelled": {
            "method": "opal label: CSRT boxes from hand keyframes, tape distances interpolated "
            + (
                "by the odometry's motion (the rock fixed in the world)"
                if odometry
                else "at constant speed (linear in time)"
            ),
            "seeds": str(seeds_path),
            "tape": None if tape_path is None else str(tape_path),
            "descriptions": {str(s.id): s.description for s in seeds},
            "unmeasured_rocks": [s.id for s in seeds if s.id not in centres],  # no place; size = height
            "sizes": "width from the box at the nearest measured view; length set to the width; "
            "height from the seeds' height_m, else from the box",
        }
    }


def write_preview(
    clip_path: str | Path, truth: Truth, folder: Path, *, every: int = 0, obstacle_height_m: float
) -> Path:
    """A contact sheet of the labelled boxes every ``every`` frames (0: 12 tiles); return its path."""
    from opal.synth.preview import Tile, draw_truth, make_contact_sheet, truth_heights

    folder.mkdir(parents=True, exist_ok=True)
    heights = truth_heights(truth)
    n = len(truth.frames)
    step = every if every > 0 else max(1, -(-n // 12))
    tiles = []
    with open_clip(clip_path) as clip:
        for index in range(0, n, step):
            frame = truth.frames[index]
            try:
                image = clip.read_pair(index).left
            except FrameError:
                continue
            tiles.append(
                Tile(f"frame {frame.frame}", draw_truth(image, frame, heights, obstacle_height_m=obstacle_height_m))
            )
        name = clip.info.name
    if not tiles:
        raise InputError(clip_path, "no readable frame to preview")
    sheet = make_contact_sheet(tiles, columns=4, title=f"{name}: labelled boxes (opal label), every {step} frames")
    path = folder / "labels.png"
    cv2.imwrite(str(path), sheet)
    return path
