"""Read and write clips in the ``opal-clip/1`` format (a folder; DESIGN.md).

```
clip.yaml  calibration.yaml  left/000000.png right/000000.png | stereo.mp4
frames.csv (frame,t_s)  odometry.csv (t_s,left_rev,right_rev)  imu.csv (t_s,gx,gy,gz,ax,ay,az)
truth.json (optional, opal-truth/1)
```
Frames are read lazily, one pair at a time. A frame that cannot be read raises
:class:`~opal.status.FrameError` (code 20) for that frame only; every other bad input raises
:class:`~opal.status.InputError`, one line naming the file and the problem.

The format's parts: ``format`` (constants, types), ``logs`` (the CSV files), ``truth``,
``reader`` (:func:`open_clip`), ``writer`` (:class:`ClipWriter`).
"""

from opal.clip.format import (
    CLIP_FORMAT,
    DEFAULT_LIMITS,
    PNG_END,
    PNG_SIGNATURE,
    TRUTH_FORMAT,
    ClipInfo,
    FrameTimes,
    StereoLayout,
    check_image,
    decode_image,
)
from opal.clip.logs import (
    CSV_FIELD_BYTES,
    IMU_COLUMNS,
    ODOMETRY_COLUMNS,
    frame_rows_problem,
    log_rows_problem,
    read_frame_times,
    read_imu,
    read_odometry,
    write_frame_times,
    write_imu,
    write_odometry,
)
from opal.clip.reader import INPUT_FILES, MAX_NAME_CHARS, Clip, StereoPair, content_digest, open_clip
from opal.clip.truth import (
    Truth,
    TruthClosest,
    TruthFrame,
    TruthFrameRock,
    TruthRock,
    read_truth,
    truth_from_dict,
    truth_to_dict,
    write_truth,
)
from opal.clip.writer import ClipWriter, clip_from_video

__all__ = [
    "CLIP_FORMAT",
    "CSV_FIELD_BYTES",
    "Clip",
    "ClipInfo",
    "ClipWriter",
    "DEFAULT_LIMITS",
    "FrameTimes",
    "IMU_COLUMNS",
    "INPUT_FILES",
    "MAX_NAME_CHARS",
    "ODOMETRY_COLUMNS",
    "PNG_END",
    "PNG_SIGNATURE",
    "StereoLayout",
    "StereoPair",
    "TRUTH_FORMAT",
    "Truth",
    "TruthClosest",
    "TruthFrame",
    "TruthFrameRock",
    "TruthRock",
    "check_image",
    "clip_from_video",
    "content_digest",
    "decode_image",
    "frame_rows_problem",
    "log_rows_problem",
    "open_clip",
    "read_frame_times",
    "read_imu",
    "read_odometry",
    "read_truth",
    "truth_from_dict",
    "truth_to_dict",
    "write_frame_times",
    "write_imu",
    "write_odometry",
    "write_truth",
]
