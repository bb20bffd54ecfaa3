"""The ``bag`` config section: which topics of a ROS bag are the cameras, the IMU and the legs."""

from __future__ import annotations

from dataclasses import dataclass

from opal.config_loader import require


@dataclass(frozen=True, slots=True, kw_only=True)
class BagConfig:
    """How a ROS bag is read as a clip (``opal run BAG``; the topics also by --left-topic etc.).

    An empty topic is found in the bag: by its message type, and for the cameras by ``left`` or
    ``right`` in its name (``opal inspect BAG`` shows the choice).
    """

    left_topic: str = ""  # sensor_msgs/msg/Image or CompressedImage of the left camera
    right_topic: str = ""
    stereo_topic: str = ""  # one side-by-side (left|right) image topic instead of the two
    imu_topic: str = ""  # sensor_msgs/msg/Imu, in the rover frame (x forward, y left, z up)
    legs_topic: str = ""  # sensor_msgs/msg/JointState with the two tripods' shaft angles
    left_joint: str = "left_tripod"  # the joint names in it (angle in radians, cumulative)
    right_joint: str = "right_tripod"
    # Left and right images whose header stamps are this fraction of the frame interval apart
    # or less are one pair: synchronised cameras are within a few ms, and a quarter interval
    # keeps the nearest image of the other camera while refusing its neighbour frame's.
    pair_tolerance: float = 0.25

    def __post_init__(self) -> None:
        require(
            0 < self.pair_tolerance < 0.5,
            f"pair_tolerance: must be in (0, 0.5) of the frame interval, got {self.pair_tolerance}",
        )
        require(
            bool(self.left_joint) and bool(self.right_joint) and self.left_joint != self.right_joint,
            "left_joint: the two joint names must be given and differ",
        )
        require(
            not (self.stereo_topic and (self.left_topic or self.right_topic)),
            "stereo_topic: give either stereo_topic (side by side) or left_topic/right_topic",
        )
