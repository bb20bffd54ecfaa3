"""``opal export``: write a clip as a ROS bag, so it plays in ROS tools, Foxglove and Rerun."""

from __future__ import annotations

import argparse
from pathlib import Path

from opal.app.config import Config

EXAMPLE = """\
example:
  opal export clips/two_rocks --bag bags/two_rocks               # rosbag2, MCAP (a folder)
  opal export clips/two_rocks --bag bags/two_rocks.bag --storage ros1
  opal run bags/two_rocks                                        # the same reports as the clip's
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "export",
        parents=parents,
        help="write a clip as a ROS bag (rosbag2 MCAP) with images, camera info, IMU, legs",
        description="Write a clip's frames as sensor_msgs/Image (or PNG CompressedImage: both lossless), "
        "each camera's CameraInfo (K, D, and the R and P of its rectification), the IMU as "
        "sensor_msgs/Imu and the legs as sensor_msgs/JointState (the tripods' shaft angles in "
        "radians, named bag.left_joint and bag.right_joint), stamped with the clip's times. "
        "Frames the clip cannot read are left out and listed. Needs rosbags: "
        "pip install 'opal-rover[ros]'.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", help="clip folder (opal-clip/1)")
    parser.add_argument("--bag", type=Path, required=True, help="the bag to write (a folder; ROS 1: a .bag file)")
    parser.add_argument(
        "--storage",
        choices=["mcap", "sqlite3", "ros1"],
        default="mcap",
        help="rosbag2 with MCAP (default) or sqlite3 storage, or a ROS 1 bag",
    )
    parser.add_argument("--compressed", action="store_true", help="PNG CompressedImage instead of raw Image")
    parser.add_argument("--force", action="store_true", help="overwrite an existing bag")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Export and say what was written."""
    from opal.app.progress import progress_bar
    from opal.app.source import open_source
    from opal.bag.writer import TOPICS, export_bag

    with open_source(args.clip, config) as clip:
        bar, progress = progress_bar("opal export", args.quiet)
        with bar:
            summary = export_bag(
                clip,
                args.bag,
                config=config.bag,
                storage=args.storage,
                compressed=args.compressed,
                overwrite=args.force,
                progress=progress,
            )
    skipped = (
        f"; frames {', '.join(map(str, summary.skipped_frames))} unreadable in the clip: not written"
        if summary.skipped_frames
        else ""
    )
    print(
        f"{summary.frames} frames, {summary.imu_rows} IMU and {summary.legs_rows} leg messages{skipped} -> {summary.path}"
    )
    print("topics    " + ", ".join(TOPICS.values()) + (" (images: .../compressed)" if args.compressed else ""))
    m = clip.calibration.mount
    print(
        f"mount     not in the bag: run it with camera.height_m={m.height_m:g} camera.pitch_rad={m.pitch_rad:g} "
        f"(the defaults: {'yes' if (m.height_m, m.pitch_rad, m.roll_rad) == (config.camera.height_m, config.camera.pitch_rad, config.camera.roll_rad) else 'no'})"
    )
    return 0
