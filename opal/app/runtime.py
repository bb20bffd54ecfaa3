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
from mapping.zones import closest_in_corridor, zone_of
from opal.app.config import Config
from opal.app.pipeline import measurement_of, sensor_view
from opal.app.report import FrameReport, keep_report_until, make_report
from opal.calibration import StereoCalibration
from opal.clip import StereoPair
from opal.corridor import verified_distance_m
from opal.detector import STAGES, DetectionResult, Detector
from opal.status import FrameError, Status, StatusCode
from opal.visual_turn import VisualTurn
from tracking.models import PoseDoubt
from tracking.tracker import Tracker
from vocab.pose import Pose
from vocab.zones import Zone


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
        report, result, frame_pose = runtime.process(frame, t_s, pair_or_error, odometry.pose_at(t_s), odometry)
    """

    def __init__(self, calibration: StereoCalibration, config: Config, *, tracking: bool = True) -> None:
        self.config = config
        self.tracking = tracking  # False: the memoryless per-frame detector (the thesis' OPAL), a baseline
        self.detector = Detector(calibration, config.detector_settings())
        self.tracker = Tracker(config.tracking, sensor_view(calibration))
        self.map = RockMap(config.map)
        self.state = RuntimeState()
        self.camera_x_m = float(calibration.mount.x_m)
        turns = config.visual_turn.enabled and self.detector.failure == ""
        min_confidence = config.stereo.wls_min_confidence
        self.turns = (
            VisualTurn(self.detector.geometry, config.visual_turn, min_confidence=min_confidence) if turns else None
        )

    def process(
        self, frame: int, t_s: float, pair: StereoPair | FrameError, frame_pose: FramePose, odometry=None
    ) -> tuple[FrameReport, DetectionResult | None, FramePose]:
        """Detect, track, map and report one frame. Never raises for a bad frame.

        With the ``odometry`` (whose pose at ``t_s`` is ``frame_pose``), the turn the camera saw
        since the previous frame updates it first; the pose returned is the one then used.
        """
        start = time.perf_counter()
        result = None
        if isinstance(pair, FrameError):
            code, message, detections = pair.code, pair.problem, ()
        else:
            result = self.detector.detect(pair.left, pair.right)
            code, message, detections = result.status, result.message, result.detections
        turn_ms = None
        if self.turns is not None and odometry is not None:
            turn_start = time.perf_counter()
            seen = self.turns.measure_frame(t_s, result, frame_pose.pose.T_world_rover)
            if seen is not None and odometry.observe_turn(seen.from_t_s, seen.rotation_rad, seen.covariance_rad2):
                frame_pose = odometry.pose_at(t_s)
            self.turns.remember_pose(frame_pose.pose.T_world_rover)
            turn_ms = 1000.0 * (time.perf_counter() - turn_start)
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
        bound = self.config.odometry.max_heading_sigma_rad
        if frame_pose.heading_sigma_rad > bound and code is StatusCode.OK:
            code = StatusCode.POSE_UNCERTAIN
            message = (
                f"heading sigma {math.degrees(frame_pose.heading_sigma_rad):.1f} deg over its bound "
                f"{math.degrees(bound):.1f} deg: the pose is uncertain, margins widened"
            )
        state = self.state
        state.last_frame = frame
        state.usable_frames += usable
        state.failed_in_a_row = 0 if usable else state.failed_in_a_row + 1
        closest = closest_in_corridor(rocks, pose, camera_x_m=self.camera_x_m, zones=self.config.zones)
        if state.usable_frames == 0 or state.failed_in_a_row >= self.config.map.unknown_after_failed_frames:
            zone = Zone.UNKNOWN
        else:
            zone = zone_of(closest, self.config.zones)
        verified_m = None
        if result is not None and result.ground_seen is not None:
            verified_m = verified_distance_m(result.ground_seen, self.config.zones.corridor_half_width_m)
            needed_m = self.config.zones.stop_m + self.config.corridor.verify_margin_m
            if zone is Zone.CLEAR and verified_m < needed_m:
                zone = Zone.UNKNOWN  # clear only where seen: never vouch for ground not observed
                if code is StatusCode.OK:
                    code = StatusCode.PATH_UNSEEN
                    message = (
                        f"the corridor was seen clear to {verified_m:.2f} m only (a patch there could hide "
                        f"a rock; {needed_m:.2f} m needed)"
                    )
        if zone is Zone.CLEAR and self.tracking:
            zone, code, message = self._unconfirmed_in_path(detections, track_ids, pose, code, message)
        state.zone = zone.value
        timings = {name: round(getattr(result.timings_ms, name), 2) for name in STAGES} if result else {}
        if turn_ms is not None:
            timings["visual_turn"] = round(turn_ms, 2)
        timings["total"] = round(1000.0 * (time.perf_counter() - start), 2)
        report = make_report(
            frame=frame,
            t_s=t_s,
            status=Status.of(code),
            code=code,
            message=message,
            closest=closest,
            zone=zone,
            corridor_verified_m=verified_m,
            detections=detections,
            track_ids=track_ids,
            tracks=self.tracker.tracks if self.tracking else (),
            pose=pose,
            timing_ms=timings,
        )
        return report, result, frame_pose

    def _unconfirmed_in_path(self, detections, track_ids, pose: Pose, code: StatusCode, message: str):
        """The zone when nothing confirmed is in the path: ``unknown`` if this frame saw a rock there not yet confirmed.

        A rock first found within the stop line (missed until near: a sunlit white rock, a dark one
        in shade) is a tentative track for its first frames; its box stands where the corridor's
        ground would be, so the corridor counts as seen, and the confirmed rocks say ``clear``.
        That is no positive evidence of a clear path (DESIGN.md): the rover waits. A measurement the
        tracker rejected as implausible (a sky glitch) has no track and does not count.
        """
        believed = {t.id for t in self.tracker.tracks if t.believed}
        young = [d for d, i in zip(detections, track_ids) if i is not None and i not in believed]
        if not young:
            return Zone.CLEAR, code, message
        zones = self.config.zones
        seen = closest_in_corridor(_detections_as_rocks(young, pose), pose, camera_x_m=self.camera_x_m, zones=zones)
        if seen is None or zone_of(seen, zones) is Zone.CLEAR:
            return Zone.CLEAR, code, message
        if code is StatusCode.OK:
            code = StatusCode.PATH_UNSEEN
            message = f"a rock seen {seen.distance_m:.2f} m ahead in the corridor is not confirmed yet"
        return Zone.UNKNOWN, code, message

    def save(self, path, **extra: Any) -> None:
        """Checkpoint the tracks, the loop's state and the camera's last frame (atomically), with the caller's ``extra``."""
        from mapping.store import save_checkpoint

        turns = None if self.turns is None else self.turns.to_dict()
        save_checkpoint(path, self.tracker, {**dataclasses.asdict(self.state), "visual_turn": turns, **extra})

    def load(self, path) -> dict[str, Any]:
        """Restore from :meth:`save`'s checkpoint; return the caller's ``extra``.

        The file is read within ``limits`` (a regular file, its size, depth and values bounded)
        and every field is checked as strictly as a request's; nothing changes unless all is sound.

        Raises:
            InputError: Naming the file, when it is no whole, sound checkpoint.
        """
        from mapping.store import restore_checkpoint
        from opal.safe_io import read_json
        from opal.status import InputError

        limits = self.config.limits
        data = read_json(
            path,
            max_bytes=limits.max_checkpoint_bytes,
            max_depth=limits.max_nesting,
            max_elements=limits.max_json_elements,
            limit="limits.max_checkpoint_bytes",
        )
        tracker = Tracker(self.tracker.config, self.tracker.sensor)
        try:
            extra = dict(restore_checkpoint(data, tracker))
            turns = extra.pop("visual_turn", None)  # a checkpoint from before it: no frame remembered
            if self.turns is not None:
                self.turns.restore(turns)
            state = RuntimeState(
                **{f.name: _state_field(f.name, extra.pop(f.name), f.default) for f in dataclasses.fields(RuntimeState)}
            )
        except KeyError as exc:
            raise InputError(path, f"not a whole checkpoint: it lacks the loop's {exc.args[0]}") from None
        except ValueError as exc:
            raise InputError(path, f"not a sound checkpoint: {exc}") from None
        self.tracker, self.state = tracker, state
        return extra


def _state_field(name: str, value: Any, default: Any) -> Any:
    """A checkpointed RuntimeState field, checked: whole numbers not below the default (or -1)."""
    if isinstance(default, str):
        zones = [zone.value for zone in Zone]
        if value not in zones:
            raise ValueError(f"{name} must be one of {zones}")
        return value
    if isinstance(value, bool) or not isinstance(value, int) or value < min(default, 0):
        raise ValueError(f"{name} must be a whole number >= {min(default, 0)}")
    return value


def _detections_as_rocks(detections, pose: Pose) -> tuple:
    """This frame's detections as map rocks (id 0: no track), for the memoryless baseline."""
    from mapping.rockmap import MapRock

    R, t = pose.T_world_rover[:3, :3], pose.T_world_rover[:3, 3]
    return tuple(
        MapRock(
            id=0,
            state="detected",
            position_m=R @ d.position_rover_m + t,
            covariance_m2=R @ d.covariance_rover_m2 @ R.T,
            width_m=d.width_m,
            height_m=d.height_m,
            first_seen_t_s=0.0,
            last_seen_t_s=0.0,
            hits=1,
            misses=0,
            in_view=True,
            doubt=PoseDoubt.of(pose),
        )
        for d in detections
    )


def pose_unknown(note: str = NO_ODOMETRY) -> FramePose:
    """The pose when there is no odometry at all: the start, doubted."""
    return FramePose(pose=Pose(T_world_rover=np.eye(4)), stale=True, distance_m=0.0, note=note)


def missing_logs_note(clip) -> str:
    """Why a clip runs without odometry, for its report lines: the logs it lacks."""
    missing = " and ".join(str(clip.source_of(name)) for name in ("odometry.csv", "imu.csv") if not clip.has(name))
    return f"no odometry ({missing} absent): tracking in the rover frame, the pose held at the start"


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What a run over a clip did."""

    frames: int
    resumed_from: int | None
    codes: dict[int, int]
    report_path: str
    zones: tuple[str, ...]
    odometry_note: str = ""  # why the run had no odometry, when it had none


def open_odometry(clip, config: Config, *, log_offset_s: float = 0.0):
    """The clip's odometry; None when the clip has no logs.

    ``log_offset_s`` is added to the logs' times to put them on the camera's clock. Frames the
    logs do not cover (before their first row, or more than ``odometry.max_gap_s`` after their
    last) get a predicted pose (status 12).

    Raises:
        InputError: Naming the log that has fewer than two rows or covers none of the frames.
    """
    from mapping.odometry import Odometry
    from opal.status import InputError

    if not (clip.has("odometry.csv") and clip.has("imu.csv")):
        return None
    legs, imu = clip.read_odometry(), clip.read_imu()
    first, last = float(clip.times.t_s[0]), float(clip.times.t_s[-1])
    offset = f" with --log-offset-s {log_offset_s:g}" if log_offset_s else ""
    for name, log_t in (("odometry.csv", legs.t_s), ("imu.csv", imu.t_s)):
        if log_t.size < 2:
            raise InputError(clip.source_of(name), f"has {log_t.size} rows: at least two are needed")
        start, end = float(log_t[0]) + log_offset_s, float(log_t[-1]) + log_offset_s
        if start > last or end + config.odometry.max_gap_s < first:
            raise InputError(
                clip.source_of(name),
                f"covers {start:.2f}-{end:.2f} s{offset}, none of the clip's "
                f"frames at {first:.2f}-{last:.2f} s: is its clock offset from the camera's "
                "(opal run --log-offset-s)?",
            )
    return Odometry.from_logs(legs, imu, config.odometry, t_world_s=first, log_offset_s=log_offset_s)


def clip_record(clip) -> dict[str, str]:
    """What a checkpoint records of its clip: the name and a digest of its content."""
    return {"name": clip.info.name, "identity": clip.identity()}


def resume_from(runtime: Runtime, state_path, clip, odometry=None) -> None:
    """Load the checkpoint of this clip into ``runtime`` (and the ``odometry``'s state, when it has one).

    Raises:
        InputError: Naming the checkpoint: unreadable, or of another clip (or of none recorded).
    """
    from opal.status import InputError

    try:
        extra = runtime.load(state_path)
    except InputError as exc:
        raise InputError(
            state_path, f"cannot resume from this checkpoint ({exc.problem}); move it away or run without --resume"
        ) from None
    recorded, this = extra.get("clip"), clip_record(clip)
    if recorded != this:
        whose = (
            f"the checkpoint of clip {recorded.get('name')!r} ({recorded.get('identity')})"
            if isinstance(recorded, dict)
            else "a checkpoint that records no clip"
        )
        raise InputError(
            state_path,
            f"is {whose}, not of {this['name']!r} ({this['identity']}): "
            "run without --resume, or give this clip's checkpoint with --state",
        )
    if odometry is not None and extra.get("odometry") is not None:
        from mapping.odometry_state import OdometryState

        try:
            odometry.continue_from(OdometryState.from_dict(extra["odometry"]))
        except ValueError as exc:
            raise InputError(state_path, f"cannot resume from this checkpoint ({exc})") from None


def run_clip(
    clip_path,
    config: Config,
    report_path,
    *,
    resume: bool = False,
    state_path=None,
    progress=None,
    on_frame=None,
    tracking: bool = True,
    calibration=None,
    log_offset_s: float = 0.0,
) -> RunSummary:
    """Stream a clip (or a ROS bag) through the runtime, a report line per frame, checkpointing the memory.

    Args:
        clip_path: A clip folder or bag, or a clip already opened (``open_source``).
        report_path: The JSONL report to write (on resume: kept up to the checkpoint, then appended).
        state_path: The checkpoint (default: the report's path + ".state.json").
        progress: Called with (done, total): (0, total) first, then after each frame.
        on_frame: Called with (report, pair, detection result, frame pose) after each frame.
        tracking: False runs the memoryless per-frame detector alone (a baseline for analysis).
        calibration: A calibration.yaml replacing a bag's CameraInfo (bags only).
        log_offset_s: Added to the odometry and IMU logs' times: the logs' clock on the camera's.
    """
    import os
    from contextlib import nullcontext
    from pathlib import Path

    from opal.app.source import open_source

    report_path = Path(report_path)
    state_path = Path(state_path) if state_path else report_path.with_name(report_path.name + ".state.json")
    codes: dict[int, int] = {}
    zones: list[str] = []
    opened = hasattr(clip_path, "iter_pairs")  # a clip the caller opened (and closes)
    with nullcontext(clip_path) if opened else open_source(clip_path, config, calibration=calibration) as clip:
        odometry = open_odometry(clip, config, log_offset_s=log_offset_s)
        note = missing_logs_note(clip) if odometry is None else ""
        no_pose = pose_unknown(note) if odometry is None else None
        runtime = Runtime(clip.calibration, config, tracking=tracking)
        record = clip_record(clip)
        resumed_from = None
        if resume and os.path.lexists(state_path):
            resume_from(runtime, state_path, clip, odometry)
            resumed_from = runtime.state.last_frame
            keep_report_until(report_path, resumed_from, clip.times.frame)
        report_path.parent.mkdir(parents=True, exist_ok=True)
        total = len(clip)
        every = config.map.checkpoint_every_frames
        if progress is not None:
            progress(0, total)
        with report_path.open("a" if resumed_from is not None else "w", encoding="utf-8") as out:
            for done, (frame, t_s, pair) in enumerate(clip.iter_pairs(), start=1):
                if resumed_from is not None and frame <= resumed_from:
                    continue
                frame_pose = odometry.pose_at(t_s) if odometry is not None else no_pose
                report, result, frame_pose = runtime.process(frame, t_s, pair, frame_pose, odometry)
                out.write(report.to_json() + "\n")
                out.flush()
                codes[report.code] = codes.get(report.code, 0) + 1
                zones.append(report.zone)
                if done % every == 0 or done == total:
                    os.fsync(out.fileno())  # the report is on disk before a checkpoint says it is
                    runtime.save(state_path, clip=record, odometry=_without_rows(odometry))
                if on_frame is not None:
                    on_frame(report, pair, result, frame_pose)
                if progress is not None:
                    progress(done, total)
    return RunSummary(
        frames=sum(codes.values()),
        resumed_from=resumed_from,
        codes=codes,
        report_path=str(report_path),
        zones=tuple(zones),
        odometry_note=note,
    )


def _without_rows(odometry) -> dict[str, Any] | None:
    """The odometry's state to checkpoint, without the rows it has not integrated (the clip has them)."""
    if odometry is None:
        return None
    from mapping.odometry_state import OdometryState

    state = dataclasses.replace(odometry.state, legs_rows=OdometryState().legs_rows, imu_rows=OdometryState().imu_rows)
    return state.to_dict()
