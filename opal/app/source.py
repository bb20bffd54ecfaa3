"""Where a command's frames come from: a clip folder or a ROS bag, with the bag's options."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from opal.app.config import Config

BAG_HELP = "a ROS bag: rosbag2 folder (metadata.yaml) or .mcap/.db3/.bag file"
TOPIC_OPTIONS = ("left_topic", "right_topic", "stereo_topic", "imu_topic", "legs_topic")


def add_bag_arguments(parser: argparse.ArgumentParser, *, calibration: bool = True) -> None:
    """The options of a command that takes a bag: its topics and a calibration file."""
    group = parser.add_argument_group("ROS bags (found in the bag when not given; opal inspect BAG shows the choice)")
    group.add_argument("--left-topic", metavar="TOPIC", help="left camera: sensor_msgs/msg/Image or CompressedImage")
    group.add_argument("--right-topic", metavar="TOPIC", help="right camera")
    group.add_argument("--stereo-topic", metavar="TOPIC", help="one side-by-side (left|right) image topic instead")
    group.add_argument("--imu-topic", metavar="TOPIC", help="sensor_msgs/msg/Imu, rover frame")
    group.add_argument(
        "--legs-topic",
        metavar="TOPIC",
        help="sensor_msgs/msg/JointState with the tripods' shaft angles (bag.left_joint, bag.right_joint)",
    )
    if calibration:
        group.add_argument(
            "--calibration",
            type=Path,
            metavar="FILE",
            help="calibration.yaml instead of the bag's CameraInfo topics (its mount counts too)",
        )


def with_bag_topics(config: Config, args: argparse.Namespace) -> Config:
    """The config with the topics given on the command line in its ``bag`` section."""
    given = {name: getattr(args, name) for name in TOPIC_OPTIONS if getattr(args, name, None)}
    if not given:
        return config
    from opal.config_loader import ConfigError

    try:
        return dataclasses.replace(config, bag=dataclasses.replace(config.bag, **given))
    except ValueError as exc:
        raise ConfigError(f"bag.{exc} (command line)") from None


def bag_options(config: Config, calibration: Path | None = None):
    """How a bag is read under ``config``.

    How a bag is read under ``config``: its ``bag`` section, the mount of ``camera``, and a
    calibration file that replaces the bag's CameraInfo.
    """
    from opal.bag.reader import BagOptions
    from opal.calibration import Mount, load_calibration

    camera = config.camera
    return BagOptions(
        config=config.bag,
        mount=Mount(height_m=camera.height_m, pitch_rad=camera.pitch_rad, roll_rad=camera.roll_rad),
        calibration=load_calibration(calibration) if calibration is not None else None,
    )


def open_source(path: str | Path, config: Config, *, calibration: Path | None = None):
    """Open a clip folder or a ROS bag (``calibration`` only for a bag).

    Raises:
        InputError: One line naming the file and the problem.
    """
    from opal.bag import is_bag
    from opal.clip import open_clip
    from opal.status import InputError

    if calibration is not None and not is_bag(path):
        raise InputError(path, "--calibration is for a ROS bag or a video; a clip folder has its own calibration.yaml")
    return open_clip(path, bag=bag_options(config, calibration) if is_bag(path) else None, limits=config.limits)
