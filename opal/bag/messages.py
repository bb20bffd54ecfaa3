"""ROS message types OPAL reads, and their decoding: stamps, CameraInfo pairs, images."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from opal.calibration import Mount, StereoCalibration
from opal.clip import check_image, decode_image
from opal.status import FrameError, InputError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMU = "sensor_msgs/msg/Imu"
JOINT_STATE = "sensor_msgs/msg/JointState"
# raw Image encodings OPAL takes: channels in the message, conversion to gray or BGR
ENCODINGS = {
    "mono8": (1, None),
    "8UC1": (1, None),
    "bgr8": (3, None),
    "8UC3": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "8UC4": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
}


def _field(message: Any, name: str) -> Any:
    """A message field by its ROS 2 name, or its ROS 1 one (CameraInfo's K, D, R, P)."""
    return getattr(message, name) if hasattr(message, name) else getattr(message, name.upper())


def stamp_ns(message: Any) -> int:
    """A message's header stamp in nanoseconds."""
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def calibration_from_camera_info(left: Any, right: Any, mount: Mount, *, where: str) -> StereoCalibration:
    """The stereo calibration that two CameraInfo messages describe.

    ROS gives each camera its raw intrinsics K and distortion D, the rotation R from its raw
    frame to the common rectified frame, and the rectified projection P, whose right
    P[0, 3] = -f' B (Tx; the baseline B). OpenCV's stereo convention (calibration.yaml) maps
    left camera points into the right camera, x_r = R x_l + T: with t = (Tx / f', Ty / f', 0)
    the right rectified camera's offset, R = R_r^T R_l and T = R_r^T t.

    Raises:
        InputError: Naming ``where``: a distortion model other than plumb_bob (or
            rational_polynomial without its k4-k6), sizes that differ, no baseline in the right
            P, or values that make no calibration.
    """
    sides = []
    for name, info in (("left", left), ("right", right)):
        model = str(info.distortion_model)
        d = np.asarray(_field(info, "d"), np.float64).ravel()
        if d.size == 0:
            d = np.zeros(5)
        elif model in ("plumb_bob", "rational_polynomial", "") and (d.size == 5 or (d.size == 8 and not np.any(d[5:]))):
            d = d[:5]
        else:
            raise InputError(
                where,
                f"{name} camera_info: distortion model {model!r} with {d.size} coefficients is "
                "not supported (plumb_bob: k1 k2 p1 p2 k3); give --calibration calibration.yaml",
            )
        K = np.asarray(_field(info, "k"), np.float64).reshape(3, 3)
        R = np.asarray(_field(info, "r"), np.float64).reshape(3, 3)
        P = np.asarray(_field(info, "p"), np.float64).reshape(3, 4)
        sides.append((int(info.width), int(info.height), K, d, R, P))
    (wl, hl, K_l, d_l, R_l, P_l), (wr, hr, K_r, d_r, R_r, P_r) = sides
    if (wl, hl) != (wr, hr):
        raise InputError(where, f"the left camera_info is {wl}x{hl}, the right {wr}x{hr}")
    if P_r[0, 0] <= 0 or P_r[0, 3] == 0:
        raise InputError(
            where,
            "the right camera_info's P has no baseline (P[0,3] = -f' B is 0): the stereo "
            "extrinsics are not in the bag; give --calibration calibration.yaml",
        )
    offset = np.array([(P_r[0, 3] - P_l[0, 3]) / P_r[0, 0], (P_r[1, 3] - P_l[1, 3]) / P_r[1, 1], 0.0])
    try:
        return StereoCalibration(
            image_size=(wl, hl),
            K_left=K_l,
            dist_left=d_l,
            K_right=K_r,
            dist_right=d_r,
            R=R_r.T @ R_l,
            T_m=R_r.T @ offset,
            mount=mount,
        )
    except ValueError as exc:
        raise InputError(where, f"the camera_info messages make no calibration: {exc}") from None


def image_from_message(message: Any, msgtype: str, where: str, size: tuple[int, int] | None) -> np.ndarray:
    """Decode an Image or CompressedImage message to 8-bit gray or BGR.

    Decode an Image or CompressedImage message to 8-bit gray or BGR, checked against ``size``
    (w, h; None: any size).

    Raises:
        FrameError: Code 20, naming ``where``: an unsupported encoding, data too short for its
            rows, an image that does not decode, or the wrong size.
    """
    if msgtype == COMPRESSED_IMAGE:
        data = np.asarray(message.data, np.uint8)
        if size is None:
            probe = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
            if probe is None:
                raise FrameError(where, f"compressed image ({message.format!r}) does not decode")
            size = (probe.shape[1], probe.shape[0])
        return decode_image(data, where, size)
    encoding = str(message.encoding)
    if encoding not in ENCODINGS:
        raise FrameError(where, f"image encoding {encoding!r} is not supported (8-bit: {', '.join(ENCODINGS)})")
    channels, conversion = ENCODINGS[encoding]
    h, w, step = int(message.height), int(message.width), int(message.step)
    data = np.asarray(message.data, np.uint8).ravel()
    if step < w * channels or data.size < step * h:
        raise FrameError(
            where,
            f"image data is {data.size} bytes; {h} rows of {w} {encoding} pixels "
            f"(step {step}) need {max(step, w * channels) * h}",
        )
    image = data[: step * h].reshape(h, step)[:, : w * channels].reshape((h, w, channels) if channels > 1 else (h, w))
    image = np.ascontiguousarray(image)
    if conversion is not None:
        image = cv2.cvtColor(image, conversion)
    return check_image(image, where, size or (w, h))
