"""``opal run``: the on-rover loop over a recorded clip, one report line per frame."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from opal.app.config import Config
from opal.app.source import add_bag_arguments, with_bag_topics
from opal.bag import is_bag

EXAMPLE = """\
example:
  opal run clips/two_rocks --report out/two_rocks.jsonl
  opal run clips/two_rocks --report out/two_rocks.jsonl --resume   # after a crash: go on from the checkpoint
  opal run stereo.mp4 --calibration calib.yaml --odometry odo.csv --imu imu.csv   # a StereoPi recording
  opal run clips/walk --log-offset-s -1000.0   # logs stamped from the rover's boot, 1000 s before the camera's 0
  opal run walk.mcap --report out/walk.jsonl      # a ROS bag (topics found by type and name: opal inspect walk.mcap)
  opal run walk/ --left-topic /cam/left/image_raw --right-topic /cam/right/image_raw --calibration calib.yaml
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "run",
        parents=parents,
        help="stream a clip through detection, tracking and the map",
        description="Process a clip frame by frame as the rover would: detect, track, map, and write "
        "one JSON report a frame (closest confirmed rock, zone, status code). The memory is "
        "checkpointed every map.checkpoint_every_frames frames; a bad frame is reported "
        "with its code and the run goes on.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "clip",
        help="clip folder (opal-clip/1), a ROS bag (rosbag2 folder, .mcap, .db3, .bag), "
        "or a side-by-side stereo video with --calibration",
    )
    parser.add_argument(
        "--calibration", type=Path, help="calibration.yaml: for a video; for a bag, instead of its CameraInfo topics"
    )
    parser.add_argument("--odometry", type=Path, help="odometry.csv (t_s,left_rev,right_rev), for a video")
    parser.add_argument("--imu", type=Path, help="imu.csv (t_s,gx,gy,gz,ax,ay,az), for a video")
    parser.add_argument("--fps", type=float, help="the video's frame rate, when its container does not say")
    parser.add_argument(
        "--log-offset-s",
        type=float,
        default=0.0,
        metavar="S",
        help="seconds added to every odometry and IMU time to put them on the camera's clock "
        "(a log row stamped t was taken at camera time t + S; default 0)",
    )
    parser.add_argument(
        "--report",
        type=Path,
        help="JSONL report to write (default: CLIP/report.jsonl; for a bag BAG.report.jsonl beside it)",
    )
    parser.add_argument("--state", type=Path, help="checkpoint file (default: REPORT.state.json)")
    parser.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    parser.add_argument(
        "--no-tracking",
        action="store_true",
        help="the per-frame detector alone, no memory (a baseline for opal analyze --compare)",
    )
    parser.add_argument(
        "--rerun",
        type=Path,
        metavar="FILE.rrd",
        help="also write a Rerun recording of the run (images, boxes, disparity, tracks in 3D, "
        "trajectory, zone, closest distance; needs rerun-sdk)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_bag_arguments(parser, calibration=False)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the clip; print a one-line summary."""
    from opal.app.runtime import run_clip
    from opal.status import InputError

    if not math.isfinite(args.log_offset_s):
        raise InputError("--log-offset-s", f"must be a finite number of seconds, got {args.log_offset_s}")
    clip = Path(args.clip)
    config = with_bag_topics(config, args)
    calibration = None
    if is_bag(clip):
        if args.odometry or args.imu:
            raise InputError(
                clip, "a bag has its own IMU and legs topics (--imu-topic, --legs-topic), not --odometry/--imu"
            )
        calibration = args.calibration
    elif clip.is_file():
        from opal.clip import clip_from_video

        if args.calibration is None:
            raise InputError(clip, "a video needs --calibration calibration.yaml")
        if (args.odometry is None) != (args.imu is None):
            raise InputError(args.odometry or args.imu, "give both --odometry and --imu, or neither")
        report = args.report or clip.with_suffix(".report.jsonl")
        clip = clip_from_video(
            clip,
            args.calibration,
            report.with_name(report.stem + ".clip"),
            odometry=args.odometry,
            imu=args.imu,
            fps=args.fps,
        )
    elif args.calibration or args.odometry or args.imu:
        raise InputError(clip, "--calibration, --odometry and --imu are for a video; a clip folder has its own")
    if is_bag(clip):  # beside the bag, not inside a rosbag2 folder
        report = args.report or clip.parent / f"{clip.stem if clip.is_file() else clip.name}.report.jsonl"
    else:
        report = args.report or clip / "report.jsonl"
    from opal.app.progress import progress_bar

    log = None
    if args.rerun:
        from opal.app.rerun_log import RerunLog

        log = RerunLog(args.rerun, max_disparity_px=config.stereo.num_disparities, name=Path(clip).name)
    bar, progress = progress_bar("opal run", args.quiet)
    try:
        with bar:
            summary = run_clip(
                clip,
                config,
                report,
                resume=args.resume,
                state_path=args.state,
                progress=progress,
                tracking=not args.no_tracking,
                calibration=calibration,
                log_offset_s=args.log_offset_s,
                on_frame=log.on_frame if log else None,
            )
    finally:
        if log is not None:
            log.close()
    if summary.odometry_note:
        print(f"{summary.odometry_note}; every frame reports code 12")
    codes = ", ".join(f"{code}: {count}" for code, count in sorted(summary.codes.items()))
    resumed = f" (resumed after frame {summary.resumed_from})" if summary.resumed_from is not None else ""
    print(
        f"{summary.frames} frames{resumed}; status codes {codes or 'none'}; final zone "
        f"{summary.zones[-1] if summary.zones else 'none'} -> {summary.report_path}"
    )
    if log is not None:
        print(f"Rerun recording -> {args.rerun} (open with: rerun {args.rerun})")
    return 0
