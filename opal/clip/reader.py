"""Opening a clip folder and reading it lazily, a pair at a time (:func:`open_clip`)."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from opal import safe_io
from opal.calibration import StereoCalibration, load_calibration
from opal.clip.format import CLIP_FORMAT, DEFAULT_LIMITS, ClipInfo, StereoLayout, decode_image, finite_number
from opal.clip.logs import read_frame_times, read_imu, read_odometry
from opal.clip.truth import Truth, read_truth
from opal.config import LimitsConfig
from opal.safe_io import describe
from opal.status import FrameError, InputError
from vocab.logs import ImuLog, OdometryLog

# ---------------------------------------------------------------------------------------------
# The clip


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StereoPair:
    """One frame's raw (unrectified) images: (H, W) or (H, W, 3) uint8 each."""

    frame: int
    t_s: float
    left: np.ndarray
    right: np.ndarray


MAX_NAME_CHARS = 200


def _load_clip_info(path: Path, limits: LimitsConfig) -> ClipInfo:
    data = safe_io.read_yaml(
        path,
        max_bytes=limits.max_yaml_bytes,
        max_depth=limits.max_nesting,
        max_nodes=limits.max_yaml_nodes,
        missing="not found: is this folder an opal-clip/1 clip?",
    )
    if not isinstance(data, dict):
        raise InputError(path, "must be a mapping {format, name, fps, image_size, stereo}")
    if data.get("format") != CLIP_FORMAT:
        raise InputError(path, f"format must be {CLIP_FORMAT!r}, got {describe(data.get('format'))}")
    try:
        size = data["image_size"]
        if not (isinstance(size, list) and len(size) == 2 and all(type(v) is int for v in size)):
            raise ValueError(f"image_size must be [width, height], got {describe(size)}")
        if size[0] * size[1] > limits.max_image_pixels:
            raise ValueError(
                f"image_size {size[0]}x{size[1]} is more than {limits.max_image_pixels} pixels "
                "(limits.max_image_pixels)"
            )
        fps = finite_number(data["fps"], "fps")
        if fps > limits.max_camera_fps:
            raise ValueError(f"fps {fps:g} is more than the camera's {limits.max_camera_fps:g} (limits.max_camera_fps)")
        name, stereo = data["name"], data["stereo"]
        if not isinstance(name, str | int | float) or isinstance(name, bool) or len(str(name)) > MAX_NAME_CHARS:
            raise ValueError(f"name must be a text of at most {MAX_NAME_CHARS} characters, got {describe(name)}")
        layouts = [layout.value for layout in StereoLayout]
        if stereo not in layouts:
            raise ValueError(f"stereo must be one of {layouts}, got {describe(stereo)}")
        return ClipInfo(name=str(name), fps=fps, image_size=(size[0], size[1]), stereo=StereoLayout(stereo))
    except KeyError as exc:
        raise InputError(path, f"missing key {exc.args[0]!r}") from None
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


INPUT_FILES = ("clip.yaml", "calibration.yaml", "frames.csv", "odometry.csv", "imu.csv")


def content_digest(folder: Path, names: Sequence[str] = INPUT_FILES) -> str:
    """A hash of a clip's small files: which frames, when, the calibration and logs, cheaply."""
    digest = hashlib.sha256()
    for name in names:
        path = Path(folder) / name
        digest.update(name.encode())
        digest.update(path.read_bytes() if path.is_file() else b"-")
    return digest.hexdigest()[:16]


class Clip:
    """An opened clip: metadata, calibration and logs loaded; frames read on demand.

    Use :func:`open_clip`. Reading frames in order is cheapest (a video is decoded
    sequentially); random access works for both layouts.
    """

    def __init__(self, path: Path, limits: LimitsConfig = DEFAULT_LIMITS) -> None:
        self.path = path
        self.limits = limits
        if not path.is_dir():
            raise InputError(path, "clip folder not found")
        self.info = _load_clip_info(path / "clip.yaml", limits)
        self.calibration: StereoCalibration = load_calibration(path / "calibration.yaml", limits=limits)
        if self.calibration.image_size != self.info.image_size:
            raise InputError(
                path / "calibration.yaml",
                f"image_size {list(self.calibration.image_size)} differs from clip.yaml's {list(self.info.image_size)}",
            )
        self.times = read_frame_times(path / "frames.csv", limits=limits)
        self._video: cv2.VideoCapture | None = None
        self._video_next = 0
        if self.info.stereo is StereoLayout.SIDE_BY_SIDE:
            safe_io.check_regular_file(path / "stereo.mp4", missing="not found (clip.yaml says stereo: side_by_side)")

    def __len__(self) -> int:
        return int(self.times.frame.size)

    def __enter__(self) -> Clip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the video decoder, if one is open."""
        if self._video is not None:
            self._video.release()
            self._video = None

    def has(self, name: str) -> bool:
        """Whether the clip has the optional file ``name`` (odometry.csv, imu.csv, truth.json).

        Anything of that name counts (a FIFO, a dangling link): reading it then says what it is.
        """
        return os.path.lexists(self.path / name)

    def read_odometry(self) -> OdometryLog:
        """Read odometry.csv."""
        return read_odometry(self.path / "odometry.csv", limits=self.limits)

    def read_imu(self) -> ImuLog:
        """Read imu.csv."""
        return read_imu(self.path / "imu.csv", limits=self.limits)

    def read_truth(self) -> Truth:
        """Read truth.json."""
        return read_truth(self.path / "truth.json", limits=self.limits)

    def source_of(self, name: str) -> Path:
        """The file ``name`` of the clip, for messages."""
        return self.path / name

    def identity(self) -> str:
        """A digest of what a run reads besides the images (:data:`INPUT_FILES`)."""
        return content_digest(self.path)

    def _read_png(self, side: str, frame: int) -> np.ndarray:
        file = self.path / side / f"{frame:06d}.png"
        try:
            data = safe_io.read_file(
                file,
                max_bytes=self.limits.max_image_bytes,
                limit="limits.max_image_bytes",
                missing="image file missing",
            )
        except InputError as exc:
            raise FrameError(file, exc.problem) from None
        return decode_image(data, file, self.info.image_size)

    def _read_video_frame(self, index: int) -> np.ndarray:
        file = self.path / "stereo.mp4"
        if self._video is None or index != self._video_next:
            if self._video is None:
                self._video = cv2.VideoCapture(str(file))
                if not self._video.isOpened():
                    self._video = None
                    raise FrameError(file, "cannot open the video")
                w, h = self.info.image_size
                size = (int(self._video.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._video.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                if size != (2 * w, h):  # from the container, before any frame is decoded
                    self._video.release()
                    self._video = None
                    raise FrameError(file, f"video is {size[0]}x{size[1]}, expected {2 * w}x{h} (left|right)")
            self._video.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = self._video.read()
        self._video_next = index + 1
        if not ok:
            raise FrameError(file, f"frame {index} cannot be decoded (video too short or corrupt)")
        w, h = self.info.image_size
        if image.shape[:2] != (h, 2 * w):
            raise FrameError(
                file, f"video frame is {image.shape[1]}x{image.shape[0]}, expected {2 * w}x{h} (left|right)"
            )
        return image

    def read_pair(self, index: int) -> StereoPair:
        """Read the ``index``-th frame of frames.csv.

        Raises:
            FrameError: Code 20, when this frame's images are missing, corrupt or malformed.
            IndexError: When ``index`` is outside the clip.
        """
        if not 0 <= index < len(self):
            raise IndexError(f"frame index {index} outside the clip's {len(self)} frames")
        frame = int(self.times.frame[index])
        t_s = float(self.times.t_s[index])
        if self.info.stereo is StereoLayout.PAIRS:
            left, right = self._read_png("left", frame), self._read_png("right", frame)
            if left.shape != right.shape:
                raise FrameError(
                    self.path / "right" / f"{frame:06d}.png", f"right image has shape {right.shape}, left {left.shape}"
                )
        else:
            both = self._read_video_frame(frame)
            w = self.info.image_size[0]
            left, right = both[:, :w], both[:, w:]
        return StereoPair(frame=frame, t_s=t_s, left=left, right=right)

    def iter_pairs(self) -> Iterator[tuple[int, float, StereoPair | FrameError]]:
        """Yield (frame, t_s, pair or the FrameError of that frame) for every frame, in order."""
        for index in range(len(self)):
            frame, t_s = int(self.times.frame[index]), float(self.times.t_s[index])
            try:
                pair = self.read_pair(index)
            except FrameError as exc:  # without its traceback, which holds the frame's arrays
                pair = exc.with_traceback(None)
            yield frame, t_s, pair


def open_clip(path: str | Path, *, bag: Any = None, limits: LimitsConfig = DEFAULT_LIMITS) -> Clip:
    """Open a clip folder, or a ROS bag read as a clip.

    Open a clip folder, checking its metadata, calibration and frames.csv; or a ROS bag,
    read as a clip (:mod:`opal.bag`; ``bag``: its :class:`~opal.bag.reader.BagOptions`).

    Args:
        limits: The bounds every file of it is read within (the config's ``limits``).

    Raises:
        InputError: One line naming the file and the problem.
    """
    from opal.bag import is_bag

    if is_bag(path):
        from opal.bag.reader import open_bag

        return open_bag(path, bag)
    return Clip(Path(path), limits)
