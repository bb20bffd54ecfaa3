"""The on-rover loop: one frame in, one report out; detector, odometry, tracker and map wired.

Nothing here imports open3d or matplotlib: this is the path that runs on the rover.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mapping.odometry import NO_ODOMETRY, FramePose
from mapping.rockmap import RockMap
from mapping.zones import Zone, clear_distance_m, closest_in_corridor, zone_of
from opal.app.config import Config
from opal.app.pipeline import measurement_of, sensor_view
from opal.calibration import StereoCalibration
from opal.clip import StereoPair
from opal.cloud import distance_sigma_m
from opal.detector import STAGES, Detector, DetectionResult
from opal.status import FrameError, StatusCode
from tracking.models import Pose
from tracking.tracker import Tracker

DEGRADED = {StatusCode.NO_GROUND, StatusCode.LOW_TEXTURE, StatusCode.ODOMETRY_STALE}


def status_word(code: StatusCode) -> str:
    """The report's status: ok, degraded (reported from memory), or error."""
    if code is StatusCode.OK:
        return "ok"
    return "degraded" if code in DEGRADED else "error"


@dataclass(slots=True)
class RuntimeState:
    """What the loop remembers besides the tracks (checkpointed with them)."""

    last_frame: int = -1
    usable_frames: int = 0
    failed_in_a_row: int = 0
    zone: str = Zone.UNKNOWN.value


class Runtime:
    """Processes frames in order and returns each frame's report (DESIGN.md report format).

    Example:
        runtime = Runtime(clip.calibration, config)
        report = runtime.process(frame, t_s, pair_or_error, frame_pose)
    """

    def __init__(self, calibration: StereoCalibration, config: Config, *, tracking: bool = True) -> None:
        self.config = config
        self.tracking = tracking  # False: the memoryless per-frame detector (the thesis' OPAL), a baseline
        self.detector = Detector(calibration, config.detector_settings())
        self.tracker = Tracker(config.tracking, sensor_view(calibration))
        self.map = RockMap(config.map)
        self.state = RuntimeState()
        self.camera_x_m = float(calibration.mount.x_m)
        # clear needs the corridor seen free out to where a rock would be a stop (0: no geometry,
        # the calibration is unusable and every frame says so)
        error = config.stereo_error
        self.clear_needs_m = 0.0 if self.detector.failure else clear_distance_m(
            config.zones, lambda z: distance_sigma_m(z, self.detector.geometry, k_px=error.k_px,
                                                     point_sigma_m=error.point_sigma_m))

    def process(self, frame: int, t_s: float, pair: StereoPair | FrameError, frame_pose: FramePose
                ) -> tuple[dict[str, Any], DetectionResult | None]:
        """Detect, track, map and report one frame. Never raises for a bad frame."""
        start = time.perf_counter()
        result = None
        if isinstance(pair, FrameError):
            code, message, detections = pair.code, pair.problem, ()
        else:
            result = self.detector.detect(pair.left, pair.right)
            code, message, detections = result.status, result.message, result.detections
        usable = code is StatusCode.OK
        pose = frame_pose.pose
        if self.tracking:
            step = self.tracker.step(frame, t_s, pose, [measurement_of(d) for d in detections], frame_usable=usable)
            self.map.update(self.tracker, pose)
            track_ids, rocks = step.track_ids, self.map.rocks
        else:
            track_ids, rocks = (None,) * len(detections), _detections_as_rocks(detections, pose)
        if frame_pose.stale and code is StatusCode.OK:
            code, message = StatusCode.ODOMETRY_STALE, frame_pose.note or "odometry missing: the pose is predicted"
        state = self.state
        state.last_frame = frame
        state.usable_frames += usable
        state.failed_in_a_row = 0 if usable else state.failed_in_a_row + 1
        closest = closest_in_corridor(rocks, pose, camera_x_m=self.camera_x_m, zones=self.config.zones)
        if state.usable_frames == 0 or state.failed_in_a_row >= self.config.map.unknown_after_failed_frames:
            zone = Zone.UNKNOWN
        else:
            zone = zone_of(closest, self.config.zones)
        # a frame vouches for a clear corridor only as far as it saw it (a failed frame: not at all)
        verified_m = result.corridor.verified_m if result is not None else 0.0
        if zone is Zone.CLEAR and verified_m < self.clear_needs_m:
            zone = Zone.UNKNOWN
            message = message or (f"the corridor was seen free to {verified_m:.2f} m only "
                                  f"({self.clear_needs_m:.2f} m needed for clear)")
        state.zone = zone.value
        timings = {name: round(getattr(result.timings_ms, name), 2) for name in STAGES} if result else {}
        timings["total"] = round(1000.0 * (time.perf_counter() - start), 2)
        T = pose.T_world_rover
        report = {
            "frame": frame, "t_s": t_s, "status": status_word(code), "code": int(code), "message": message,
            "closest": None if closest is None else {
                "track_id": closest.track_id or None, "distance_m": round(closest.distance_m, 4),
                "distance_sigma_m": round(closest.distance_sigma_m, 4), "lateral_m": round(closest.lateral_m, 4),
                "height_m": round(closest.height_m, 4), "width_m": round(closest.width_m, 4),
                "in_view": closest.in_view},
            "zone": zone.value,
            "corridor_verified_m": round(verified_m, 3),
            "detections": [{"box_px": list(d.box_px), "distance_m": round(d.distance_m, 4),
                            "lateral_m": round(d.lateral_m, 4), "height_m": round(d.height_m, 4),
                            "track_id": track_id}
                           for d, track_id in zip(detections, track_ids)],
            "tracks": [{"id": t.id, "state": t.state.value, "position_m": [round(v, 4) for v in t.position_m],
                        "sigma_m": [round(float(math.sqrt(max(v, 0.0))), 4) for v in np.diag(t.covariance_m2)],
                        "hits": t.stats.hits, "misses": t.misses} for t in (self.tracker.tracks if self.tracking else ())],
            "pose": {"x_m": round(float(T[0, 3]), 4), "y_m": round(float(T[1, 3]), 4),
                     "yaw_rad": round(float(math.atan2(T[1, 0], T[0, 0])), 5)},
            "timing_ms": timings,
        }
        return report, result

    def save(self, path, **extra: Any) -> None:
        """Checkpoint the tracks and the loop's state (atomically), with the caller's ``extra``."""
        from mapping.store import save_checkpoint

        save_checkpoint(path, self.tracker, {**dataclasses.asdict(self.state), **extra})

    def load(self, path) -> dict[str, Any]:
        """Restore from :meth:`save`'s checkpoint; return the caller's ``extra``.

        Raises:
            ValueError: Naming the file, when it is no whole checkpoint.
        """
        from mapping.store import load_checkpoint

        extra = load_checkpoint(path, self.tracker)
        names = [f.name for f in dataclasses.fields(RuntimeState)]
        try:
            self.state = RuntimeState(**{name: extra.pop(name) for name in names})
        except KeyError as exc:
            raise ValueError(f"{path}: the checkpoint lacks the loop's {exc.args[0]}") from None
        return extra


def _detections_as_rocks(detections, pose: Pose) -> tuple:
    """This frame's detections as map rocks (id 0: no track), for the memoryless baseline."""
    from mapping.rockmap import MapRock

    R, t = pose.T_world_rover[:3, :3], pose.T_world_rover[:3, 3]
    return tuple(MapRock(id=0, state="detected", position_m=R @ d.position_rover_m + t,
                         covariance_m2=R @ d.covariance_rover_m2 @ R.T, width_m=d.width_m, height_m=d.height_m,
                         first_seen_t_s=0.0, last_seen_t_s=0.0, hits=1, misses=0, in_view=True)
                 for d in detections)


def pose_unknown() -> FramePose:
    """The pose when there is no odometry at all: the start, doubted."""
    return FramePose(pose=Pose(T_world_rover=np.eye(4)), stale=True, distance_m=0.0, note=NO_ODOMETRY)


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What a run over a clip did."""

    frames: int
    resumed_from: int | None
    codes: dict[int, int]
    report_path: str
    zones: tuple[str, ...]


def open_odometry(clip, config: Config):
    """The clip's odometry, checked to cover its frames; None when the clip has no logs.

    Raises:
        InputError: Naming the log that does not cover the clip.
    """
    from mapping.odometry import Odometry
    from opal.status import InputError

    if not (clip.has("odometry.csv") and clip.has("imu.csv")):
        return None
    legs, imu = clip.read_odometry(), clip.read_imu()
    first, last = float(clip.times.t_s[0]), float(clip.times.t_s[-1])
    slack = config.odometry.max_gap_s
    for name, log_t in (("odometry.csv", legs.t_s), ("imu.csv", imu.t_s)):
        if log_t.size < 2 or log_t[0] > first + slack or log_t[-1] < last - slack:
            span = f"{log_t[0]:.2f}-{log_t[-1]:.2f} s" if log_t.size else "nothing"
            raise InputError(clip.path / name, f"covers {span}, the clip's frames {first:.2f}-{last:.2f} s")
    return Odometry.from_logs(legs, imu, config.odometry, t_world_s=first)


def run_clip(clip_path, config: Config, report_path, *, resume: bool = False, state_path=None,
             progress=None, on_frame=None, tracking: bool = True) -> RunSummary:
    """Stream a clip through the runtime, a report line per frame, checkpointing the memory.

    Args:
        report_path: The JSONL report to write (on resume: kept up to the checkpoint, then appended).
        state_path: The checkpoint (default: the report's path + ".state.json").
        progress: Called with (done, total) after each frame.
        on_frame: Called with (report, pair, detection result, frame pose) after each frame.
        tracking: False runs the memoryless per-frame detector alone (a baseline for analysis).
    """
    import json
    from pathlib import Path

    from opal.clip import open_clip

    report_path = Path(report_path)
    state_path = Path(state_path) if state_path else report_path.with_name(report_path.name + ".state.json")
    codes: dict[int, int] = {}
    zones: list[str] = []
    with open_clip(clip_path) as clip:
        odometry = open_odometry(clip, config)
        runtime = Runtime(clip.calibration, config, tracking=tracking)
        resumed_from = None
        if resume and state_path.exists():
            runtime.load(state_path)
            resumed_from = runtime.state.last_frame
            kept = []
            if report_path.exists():
                for line in report_path.read_text(encoding="utf-8").splitlines():
                    try:
                        if json.loads(line)["frame"] <= resumed_from:
                            kept.append(line)
                    except (ValueError, KeyError, TypeError):
                        break  # a torn last line
            report_path.write_text("".join(k + "\n" for k in kept), encoding="utf-8")
        report_path.parent.mkdir(parents=True, exist_ok=True)
        total = len(clip)
        every = config.map.checkpoint_every_frames
        with report_path.open("a" if resumed_from is not None else "w", encoding="utf-8") as out:
            for done, (frame, t_s, pair) in enumerate(clip.iter_pairs(), start=1):
                if resumed_from is not None and frame <= resumed_from:
                    continue
                frame_pose = odometry.pose_at(t_s) if odometry is not None else pose_unknown()
                report, result = runtime.process(frame, t_s, pair, frame_pose)
                out.write(json.dumps(report) + "\n")
                out.flush()
                codes[report["code"]] = codes.get(report["code"], 0) + 1
                zones.append(report["zone"])
                if done % every == 0 or done == total:
                    runtime.save(state_path)
                if on_frame is not None:
                    on_frame(report, pair, result, frame_pose)
                if progress is not None:
                    progress(done, total)
    return RunSummary(frames=sum(codes.values()), resumed_from=resumed_from, codes=codes,
                      report_path=str(report_path), zones=tuple(zones))
