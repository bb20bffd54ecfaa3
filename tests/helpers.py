"""Test helpers: small calibrations and clips written by the project's own writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from opal.calibration import Mount, StereoCalibration
from opal.clip import (
    ClipInfo,
    ClipWriter,
    ImuLog,
    OdometryLog,
    StereoLayout,
    Truth,
    TruthClosest,
    TruthFrame,
    TruthFrameRock,
    TruthRock,
)

SMALL_SIZE = (64, 48)


def make_calibration(size: tuple[int, int] = SMALL_SIZE) -> StereoCalibration:
    """A slightly distorted, slightly mis-aligned pair, to exercise every field."""
    w, h = size
    f = w / (2 * np.tan(np.radians(65) / 2))
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    angle = np.radians(0.3)
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    return StereoCalibration(
        image_size=size, K_left=K, dist_left=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]),
        K_right=K * np.array([[1.001], [1.001], [1.0]]), dist_right=np.zeros(5),
        R=R, T_m=np.array([-0.040, 0.0005, 0.0]),
        mount=Mount(height_m=0.10, pitch_rad=0.02, roll_rad=-0.01, x_m=0.0, y_m=0.0),
        reprojection_error_px=0.12,
    )


def make_truth(n_frames: int) -> Truth:
    frames = tuple(
        TruthFrame(
            frame=i, t_s=i * 0.5, T_world_rover=np.eye(4),
            rocks=(TruthFrameRock(id=1, box_px=(10, 20, 30, 40) if i % 2 == 0 else None,
                                  visible_fraction=1.0 if i % 2 == 0 else 0.0,
                                  distance_m=1.0 - 0.05 * i, lateral_m=0.02),),
            closest=TruthClosest(id=1, distance_m=1.0 - 0.05 * i), zone="clear",
            faults=("sky_glitch",) if i == 1 else (),
        )
        for i in range(n_frames)
    )
    rocks = (TruthRock(id=1, center_m=(1.1, 0.02, 0.05), size_m=(0.2, 0.15, 0.1), yaw_rad=0.3),)
    return Truth(rocks=rocks, frames=frames)


def random_images(n: int, size: tuple[int, int] = SMALL_SIZE, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = size
    return [rng.integers(0, 256, (h, w), dtype=np.uint8) for _ in range(n)]


def write_clip(path: Path, *, n_frames: int = 4, layout: StereoLayout = StereoLayout.PAIRS,
               with_logs: bool = True, size: tuple[int, int] = SMALL_SIZE) -> Path:
    """Write a small clip of random-texture frames, with logs and truth."""
    info = ClipInfo(name="small", fps=2.0, image_size=size, stereo=layout)
    images = random_images(2 * n_frames, size)
    with ClipWriter(path, info, make_calibration(size)) as writer:
        for i in range(n_frames):
            writer.write_pair(i, 0.5 * i, images[2 * i], images[2 * i + 1])
        if with_logs:
            t = np.arange(0, 0.5 * n_frames, 0.05)
            writer.write_odometry(OdometryLog(t_s=t, left_rev=0.3 * t, right_rev=0.31 * t))
            rng = np.random.default_rng(1)
            writer.write_imu(ImuLog(t_s=t, gyro_rad_s=rng.normal(0, 0.01, (t.size, 3)),
                                    accel_m_s2=rng.normal([0, 0, 9.81], 0.05, (t.size, 3))))
            writer.write_truth(make_truth(n_frames))
    return path
