"""Writing a clip folder (:class:`ClipWriter`) and turning a side-by-side video into one."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import yaml

from opal import safe_io
from opal.calibration import StereoCalibration, load_calibration, save_calibration
from opal.clip.format import CLIP_FORMAT, DEFAULT_LIMITS, ClipInfo, FrameTimes, StereoLayout
from opal.clip.logs import read_imu, read_odometry, write_frame_times, write_imu, write_odometry
from opal.clip.truth import Truth, write_truth
from opal.config import LimitsConfig
from opal.status import InputError
from vocab.logs import ImuLog, OdometryLog


class ClipWriter:
    """Write a clip frame by frame; ``close()`` (or leaving the ``with``) writes frames.csv.

    A side-by-side clip's stereo.mp4 is lossless FFV1 by default, so a written clip reads back
    identically; ``video_codec="mp4v"`` writes the small, lossy kind a camera records.

    Example:
        with ClipWriter(out, info, calibration) as writer:
            writer.write_pair(0, 0.0, left, right)
            writer.write_odometry(log)
    """

    def __init__(
        self,
        path: str | Path,
        info: ClipInfo,
        calibration: StereoCalibration,
        *,
        overwrite: bool = False,
        video_codec: str = "FFV1",
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise InputError(self.path, "folder exists and is not empty (use overwrite)")
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        if calibration.image_size != info.image_size:
            raise ValueError("calibration and clip image sizes differ")
        self.info = info
        self._frames: list[int] = []
        self._times: list[float] = []
        self._video: cv2.VideoWriter | None = None
        self._codec = video_codec
        clip_yaml = {
            "format": CLIP_FORMAT,
            "name": info.name,
            "fps": info.fps,
            "image_size": list(info.image_size),
            "stereo": info.stereo.value,
        }
        (self.path / "clip.yaml").write_text(yaml.safe_dump(clip_yaml, sort_keys=False), encoding="utf-8")
        save_calibration(calibration, self.path / "calibration.yaml")
        if info.stereo is StereoLayout.PAIRS:
            (self.path / "left").mkdir()
            (self.path / "right").mkdir()

    def __enter__(self) -> ClipWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write_pair(self, frame: int, t_s: float, left: np.ndarray, right: np.ndarray, *, images: bool = True) -> None:
        """Append a frame; ``images=False`` records the row only (a dropped frame)."""
        if self._frames and (frame <= self._frames[-1] or t_s <= self._times[-1]):
            raise ValueError("frames must be written with increasing frame number and t_s")
        w, h = self.info.image_size
        for image in (left, right):
            if image.dtype != np.uint8 or image.shape[:2] != (h, w):
                raise ValueError(f"images must be uint8 {w}x{h}, got {image.dtype} {image.shape}")
        self._frames.append(int(frame))
        self._times.append(float(t_s))
        if self.info.stereo is StereoLayout.PAIRS:
            if images:
                for side, image in (("left", left), ("right", right)):
                    cv2.imwrite(str(self.path / side / f"{frame:06d}.png"), image)
            return
        both = np.hstack([self._bgr(left), self._bgr(right)])
        if self._video is None:
            if frame != 0:
                raise ValueError("a side-by-side clip's frames must be numbered from 0")
            self._video = cv2.VideoWriter(
                str(self.path / "stereo.mp4"),
                cv2.CAP_FFMPEG,
                cv2.VideoWriter_fourcc(*self._codec),
                self.info.fps,
                (2 * w, h),
            )
            if not self._video.isOpened():
                raise InputError(self.path / "stereo.mp4", f"cannot open a video writer ({self._codec})")
        if frame != len(self._frames) - 1:
            raise ValueError("a side-by-side clip's frames must be consecutive (frame = video index)")
        self._video.write(both)

    @staticmethod
    def _bgr(image: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image

    def write_odometry(self, log: OdometryLog) -> None:
        """Write odometry.csv."""
        write_odometry(log, self.path / "odometry.csv")

    def write_imu(self, log: ImuLog) -> None:
        """Write imu.csv."""
        write_imu(log, self.path / "imu.csv")

    def write_truth(self, truth: Truth) -> None:
        """Write truth.json."""
        write_truth(truth, self.path / "truth.json")

    def close(self) -> None:
        """Finish the video (if any) and write frames.csv."""
        if self._video is not None:
            self._video.release()
            self._video = None
        times = FrameTimes(frame=np.array(self._frames, dtype=np.int64), t_s=np.array(self._times, dtype=np.float64))
        write_frame_times(times, self.path / "frames.csv")


def clip_from_video(
    video: str | Path,
    calibration: str | Path,
    folder: str | Path,
    *,
    odometry: str | Path | None = None,
    imu: str | Path | None = None,
    fps: float | None = None,
    limits: LimitsConfig = DEFAULT_LIMITS,
) -> Path:
    """Make a clip folder around a side-by-side stereo video (as a StereoPi records) and its files.

    The video is linked, not copied; frame times are i / fps (the video's own rate unless given);
    the logs are copied when given (their times must be on the video's clock), once they have
    been read and found sound.

    Raises:
        InputError: Naming the video, calibration or log that cannot be used.
    """
    video, calibration, folder = Path(video), Path(calibration), Path(folder)
    safe_io.check_regular_file(video, missing="video not found")
    capture = cv2.VideoCapture(str(video))
    try:
        if not capture.isOpened():
            raise InputError(video, "cannot be opened as a video")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        rate = fps or float(capture.get(cv2.CAP_PROP_FPS))
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        capture.release()
    if count < 1 or not rate or rate <= 0:
        raise InputError(video, f"has {count} frames at {rate} fps; pass --fps when the container does not say")
    if count > limits.max_clip_frames:
        raise InputError(video, f"has {count} frames, more than {limits.max_clip_frames} (limits.max_clip_frames)")
    cal = load_calibration(calibration, limits=limits)
    if (width // 2, height) != cal.image_size:
        raise InputError(
            calibration, f"image_size {list(cal.image_size)}, but the video's halves are {width // 2}x{height}"
        )
    folder.mkdir(parents=True, exist_ok=True)
    info = {
        "format": CLIP_FORMAT,
        "name": video.stem,
        "fps": rate,
        "image_size": [width // 2, height],
        "stereo": StereoLayout.SIDE_BY_SIDE.value,
    }
    (folder / "clip.yaml").write_text(yaml.safe_dump(info, sort_keys=False), encoding="utf-8")
    shutil.copyfile(calibration, folder / "calibration.yaml")
    target = folder / "stereo.mp4"
    target.unlink(missing_ok=True)
    target.symlink_to(video.resolve())
    frames = np.arange(count, dtype=np.int64)
    write_frame_times(FrameTimes(frame=frames, t_s=frames / rate), folder / "frames.csv")
    for source, name, reader in ((odometry, "odometry.csv", read_odometry), (imu, "imu.csv", read_imu)):
        (folder / name).unlink(missing_ok=True)
        if source is not None:
            reader(source, limits=limits)  # a regular file, within its bounds, every row plausible
            shutil.copyfile(source, folder / name)
    return folder
