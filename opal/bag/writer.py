"""Write a clip as a ROS bag (rosbag2 MCAP by default), so it plays in ROS tools and Foxglove.

Topics (stamps = the clip's t_s; the bag's own timestamps are the same):

```
/camera/left/image_raw     sensor_msgs/msg/Image, mono8 or bgr8 (or .../compressed, PNG)
/camera/right/image_raw
/camera/left/camera_info   sensor_msgs/msg/CameraInfo: K, D (plumb_bob), R and P of the
/camera/right/camera_info  rectification OpenCV's stereoRectify makes of calibration.yaml
/imu                       sensor_msgs/msg/Imu, frame base_link (the rover frame)
/joint_states              sensor_msgs/msg/JointState: the two tripods' shaft angles (rad)
```
Both encodings are lossless: the images read back bit for bit. A frame the clip cannot read
(dropped, corrupt) has no image messages. The mount (height, pitch) is not in the bag: a run
of the bag takes it from the config's ``camera`` section. A rosbag2's metadata keeps the clip's
name (custom_data ``opal_clip``), so a run of the bag is named like the clip's.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from opal.bag import require_rosbags
from opal.bag.config import BagConfig
from opal.calibration import build_rectification
from opal.status import FrameError, InputError

Storage = Literal["mcap", "sqlite3", "ros1"]
TOPICS = {
    "left": "/camera/left/image_raw",
    "right": "/camera/right/image_raw",
    "left_info": "/camera/left/camera_info",
    "right_info": "/camera/right/camera_info",
    "imu": "/imu",
    "legs": "/joint_states",
}
FRAME_IDS = {"left": "camera_left_optical_frame", "right": "camera_right_optical_frame"}
ROVER_FRAME_ID = "base_link"


@dataclass(frozen=True, slots=True, kw_only=True)
class ExportSummary:
    """What :func:`export_bag` wrote."""

    path: Path
    frames: int
    skipped_frames: tuple[int, ...]  # frames the clip could not read: no messages
    imu_rows: int
    legs_rows: int


class _Messages:
    """Builds the messages of one typestore (ROS 2 or ROS 1 field names) and serialises them."""

    def __init__(self, ros1: bool) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self._seq = 0

    def serialize(self, message: Any) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(message, message.__msgtype__))
        return bytes(self.store.serialize_cdr(message, message.__msgtype__))

    def header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        Header = self.types["std_msgs/msg/Header"]
        if self.ros1:
            self._seq += 1
            return Header(seq=self._seq, stamp=stamp, frame_id=frame_id)
        return Header(stamp=stamp, frame_id=frame_id)

    def image(self, t_ns: int, frame_id: str, image: np.ndarray, compressed: bool) -> Any:
        header = self.header(t_ns, frame_id)
        if compressed:
            ok, png = cv2.imencode(".png", image)
            if not ok:
                raise ValueError("PNG encoding failed")
            return self.types["sensor_msgs/msg/CompressedImage"](header=header, format="png", data=png.ravel())
        h, w = image.shape[:2]
        channels = 1 if image.ndim == 2 else image.shape[2]
        return self.types["sensor_msgs/msg/Image"](
            header=header,
            height=h,
            width=w,
            encoding="mono8" if channels == 1 else "bgr8",
            is_bigendian=0,
            step=w * channels,
            data=np.ascontiguousarray(image).ravel(),
        )

    def camera_info(
        self,
        t_ns: int,
        frame_id: str,
        size: tuple[int, int],
        K: np.ndarray,
        d: np.ndarray,
        R: np.ndarray,
        P: np.ndarray,
    ) -> Any:
        w, h = size
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        matrices = {
            "d": np.asarray(d, np.float64).ravel(),
            "k": np.asarray(K, np.float64).ravel(),
            "r": np.asarray(R, np.float64).ravel(),
            "p": np.asarray(P, np.float64).ravel(),
        }
        if self.ros1:
            matrices = {name.upper(): value for name, value in matrices.items()}
        return self.types["sensor_msgs/msg/CameraInfo"](
            header=self.header(t_ns, frame_id),
            height=h,
            width=w,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **matrices,
        )

    def imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> Any:
        T = self.types
        vector = T["geometry_msgs/msg/Vector3"]
        unknown = np.zeros(9)
        no_orientation = np.zeros(9)
        no_orientation[0] = -1.0  # REP 145: orientation not estimated
        return T["sensor_msgs/msg/Imu"](
            header=self.header(t_ns, ROVER_FRAME_ID),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=no_orientation,
            angular_velocity=vector(x=float(gyro[0]), y=float(gyro[1]), z=float(gyro[2])),
            angular_velocity_covariance=unknown,
            linear_acceleration=vector(x=float(accel[0]), y=float(accel[1]), z=float(accel[2])),
            linear_acceleration_covariance=unknown,
        )

    def joint_state(self, t_ns: int, names: tuple[str, str], angles_rad: tuple[float, float]) -> Any:
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(t_ns, ROVER_FRAME_ID),
            name=list(names),
            position=np.array(angles_rad, np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _open_writer(out: Path, storage: Storage):
    if storage == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        return Writer1(out)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    return Writer(out, version=8, storage_plugin=plugin)


def export_bag(
    clip,
    out: str | Path,
    *,
    config: BagConfig,
    storage: Storage = "mcap",
    compressed: bool = False,
    overwrite: bool = False,
    progress=None,
) -> ExportSummary:
    """Write an opened clip (or bag) as a ROS bag.

    Args:
        clip: An opened clip (:func:`opal.clip.open_clip`).
        out: The bag: a folder for rosbag2 (mcap, sqlite3), a ``.bag`` file for ROS 1.
        config: The joint names of the legs (``bag.left_joint``, ``bag.right_joint``).
        storage: ``mcap`` (rosbag2, the default), ``sqlite3`` (rosbag2) or ``ros1``.
        compressed: PNG CompressedImage instead of raw Image (both lossless).
        overwrite: Replace ``out`` when it exists.
        progress: Called with (done, total) frames.

    Raises:
        InputError: ``out`` exists (without ``overwrite``), or a ROS 1 bag not named ``.bag``.
    """
    require_rosbags(out)
    out = _clear_output(Path(out), storage, overwrite=overwrite)
    messages = _Messages(ros1=storage == "ros1")
    calibration = clip.calibration
    rectification = build_rectification(calibration)
    cameras = {
        "left": (calibration.K_left, calibration.dist_left, rectification.R_left, rectification.P_left),
        "right": (calibration.K_right, calibration.dist_right, rectification.R_right, rectification.P_right),
    }
    skipped, imu_rows, legs_rows = [], 0, 0
    writer = _open_writer(out, storage)
    if storage != "ros1":
        from opal.bag.reader import CLIP_NAME_KEY

        writer.set_custom_data(CLIP_NAME_KEY, clip.info.name)  # so a run of the bag names the clip
    try:
        writer.open()
        connection = _camera_connections(writer, messages, compressed=compressed)
        rows: list[tuple[int, str, int]] = []  # (t_ns, log, row): merged in time order with the frames
        imu = clip.read_imu() if clip.has("imu.csv") else None
        legs = clip.read_odometry() if clip.has("odometry.csv") else None
        if imu is not None:
            connection["imu"] = writer.add_connection(TOPICS["imu"], "sensor_msgs/msg/Imu", typestore=messages.store)
            rows += [(_ns(t_s), "imu", k) for k, t_s in enumerate(imu.t_s)]
            imu_rows = int(imu.t_s.size)
        if legs is not None:
            connection["legs"] = writer.add_connection(
                TOPICS["legs"], "sensor_msgs/msg/JointState", typestore=messages.store
            )
            rows += [(_ns(t_s), "legs", k) for k, t_s in enumerate(legs.t_s)]
            legs_rows = int(legs.t_s.size)
        rows.sort()
        names = (config.left_joint, config.right_joint)

        def write_row(t_ns: int, kind: str, k: int) -> None:
            if kind == "imu":
                message = messages.imu(t_ns, imu.gyro_rad_s[k], imu.accel_m_s2[k])
            else:
                message = messages.joint_state(
                    t_ns, names, (2 * math.pi * float(legs.left_rev[k]), 2 * math.pi * float(legs.right_rev[k]))
                )
            writer.write(connection[kind], t_ns, messages.serialize(message))

        pending = iter(rows)
        next_log = next(pending, None)
        total = len(clip)
        for done, (frame, t_s, pair) in enumerate(clip.iter_pairs(), start=1):
            t_ns = _ns(t_s)
            while next_log is not None and next_log[0] <= t_ns:
                write_row(*next_log)
                next_log = next(pending, None)
            if isinstance(pair, FrameError):
                skipped.append(frame)
            else:
                _write_pair(writer, connection, messages, pair, t_ns, cameras, calibration.image_size, compressed)
            if progress is not None:
                progress(done, total)
        while next_log is not None:
            write_row(*next_log)
            next_log = next(pending, None)
        writer.close()
    except BaseException:
        _abort(writer, out)
        raise
    return ExportSummary(
        path=out, frames=len(clip) - len(skipped), skipped_frames=tuple(skipped), imu_rows=imu_rows, legs_rows=legs_rows
    )


def _camera_connections(writer, messages, *, compressed: bool) -> dict:
    """The writer's connections of the two cameras' images and CameraInfo topics, by role."""
    image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    image_topics = {side: TOPICS[side] + ("/compressed" if compressed else "") for side in ("left", "right")}
    return {
        "left": writer.add_connection(image_topics["left"], image_type, typestore=messages.store),
        "right": writer.add_connection(image_topics["right"], image_type, typestore=messages.store),
        "left_info": writer.add_connection(TOPICS["left_info"], "sensor_msgs/msg/CameraInfo", typestore=messages.store),
        "right_info": writer.add_connection(
            TOPICS["right_info"], "sensor_msgs/msg/CameraInfo", typestore=messages.store
        ),
    }


def _clear_output(out: Path, storage: Storage, *, overwrite: bool) -> Path:
    """``out``, checked for ``storage`` and made free (replaced with ``overwrite``), its folder made."""
    if storage == "ros1" and out.suffix != ".bag":
        raise InputError(out, "a ROS 1 bag is one file named *.bag")
    if out.exists():
        if not overwrite:
            raise InputError(out, "exists (use --force to overwrite)")
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def _write_pair(writer, connection, messages, pair, t_ns: int, cameras, image_size, compressed: bool) -> None:
    """A frame's two images and their CameraInfo messages, all stamped ``t_ns``."""
    for side, image in (("left", pair.left), ("right", pair.right)):
        K, d, R, P = cameras[side]
        writer.write(
            connection[side], t_ns, messages.serialize(messages.image(t_ns, FRAME_IDS[side], image, compressed))
        )
        writer.write(
            connection[f"{side}_info"],
            t_ns,
            messages.serialize(messages.camera_info(t_ns, FRAME_IDS[side], image_size, K, d, R, P)),
        )


def _abort(writer, out: Path) -> None:
    """Leave no half-written bag behind."""
    abort = getattr(writer, "abort", None)
    try:
        if abort is not None:
            abort()
    except Exception:  # noqa: BLE001 - the original error matters, not the clean-up's
        pass
    if out.is_dir():
        shutil.rmtree(out, ignore_errors=True)
    elif out.exists():
        out.unlink()
