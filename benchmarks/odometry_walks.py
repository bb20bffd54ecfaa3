"""Odometry alone on randomized walks without any standstill (issue 23): heading, distance, consistency.

Usage: .venv/bin/python benchmarks/odometry_walks.py [--walks 60] [--seed 0] [--bias-deg-s 0.5]
       [--slip-side-std 0.01] [--stand-s 0] [--set odometry.key=value ...]

Each walk: a plan of 3 m of walking in 3-5 pieces, each bending at a curvature drawn in
+-1 /m, with turns on the spot of 15-90 degrees (either way) between some of them; it starts
walking at its first frame (``synth.stand_s`` 0: no standstill at all). The synth's generator
makes the true trajectory on a rough terrain (gait bob, heading drift), the leg log (per step a
slip common to both sides drawn in 0-15%: normal, mean 7.5%, std 4.5%, clipped to [0, 15%];
each side's own part ``--slip-side-std``) and the IMU log (a gyro bias uniform in
+-``--bias-deg-s`` on each axis, noise). No rendering: trajectory -> logs -> Odometry -> the
pose at each frame (a frame every 1 s, 5 cm walked), against the truth's.

Printed: the heading error at the walk's end (3 m; median and worst), the error of the distance
walked (the odometry's against the true path's length, %) and of the end position (% of the
distance), the share of frames whose heading error is inside the reported 2 sigma, and the
odometry's time (``Odometry.from_logs`` and a pose a frame) per second of logs.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from mapping.config import OdometryConfig
from mapping.odometry import Odometry
from opal.app.config import build_config
from opal.synth.config import SynthConfig
from opal.synth.motion import Segment, make_imu, make_odometry, make_trajectory, plan_length_frames
from opal.synth.terrain import TerrainSpec, make_terrain
from vocab.frames import yaw_of

WALK_M = 3.0


def random_plan(rng: np.random.Generator) -> list[Segment]:
    """3 m of walking in 3-5 bending pieces, with turns on the spot between some of them."""
    pieces = int(rng.integers(3, 6))
    lengths = rng.dirichlet(np.full(pieces, 2.0)) * WALK_M
    plan: list[Segment] = []
    for k, length in enumerate(lengths):
        if k > 0 and rng.random() < 0.5:
            plan.append(Segment(kind="turn", amount=float(rng.choice([-1, 1]) * math.radians(rng.uniform(15, 90)))))
        plan.append(Segment(kind="walk", amount=float(length), curvature_per_m=float(rng.uniform(-1.0, 1.0))))
    return plan


def run_walk(seed: int, synth: SynthConfig, odometry_config: OdometryConfig) -> dict[str, np.ndarray | float]:
    """One walk: per-frame heading errors and 2-sigma bounds, the end's distance errors."""
    rng = np.random.default_rng(seed)
    plan = random_plan(rng)
    terrain = make_terrain(TerrainSpec(), rng)
    n = plan_length_frames(plan, synth, video_rate=False)
    trajectory = make_trajectory(plan, n, terrain, synth, rng)
    legs, imu = make_odometry(trajectory, synth, rng), make_imu(trajectory, synth, rng)
    frames = trajectory.frame_t_s
    # the last frame at which the walk is complete (the plan's end; the trajectory stands after it)
    walked = np.concatenate([[0.0], np.cumsum(np.abs(trajectory.v_m_s[:-1]) * np.diff(trajectory.t_s))])
    t_end = float(trajectory.t_s[np.searchsorted(walked, walked[-1] - 1e-9)])
    frames = frames[frames <= t_end + 1e-9]
    start = time.perf_counter()
    odometry = Odometry.from_logs(legs, imu, odometry_config, t_world_s=float(frames[0]))
    estimates = [odometry.pose_at(float(t)) for t in frames]
    seconds = time.perf_counter() - start
    T_world_true = np.linalg.inv(trajectory.pose_at(float(frames[0])))
    errors, sigmas = [], []
    for t, estimate in zip(frames, estimates):
        truth = T_world_true @ trajectory.pose_at(float(t))
        errors.append(_wrap(yaw_of(estimate.pose.T_world_rover) - yaw_of(truth)))
        sigmas.append(math.sqrt(estimate.pose.yaw_variance_rad2))
    true_walked = float(np.interp(frames[-1], trajectory.t_s, walked))
    position_error = float(np.linalg.norm(estimate.pose.T_world_rover[:2, 3] - truth[:2, 3]))
    return {
        "heading_error_rad": np.array(errors),
        "heading_sigma_rad": np.array(sigmas),
        "distance_error": (estimate.distance_m - true_walked) / true_walked,
        "position_error": position_error / true_walked,
        "ms_per_log_second": 1000.0 * seconds / float(frames[-1] - frames[0]),
    }


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--walks", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bias-deg-s", type=float, default=0.5, help="gyro bias uniform in +- this per axis")
    parser.add_argument("--slip-side-std", type=float, default=SynthConfig().slip_side_std)
    parser.add_argument("--stand-s", type=float, default=0.0)
    parser.add_argument("--set", action="append", default=[], help="odometry.key=value overrides")
    args = parser.parse_args()
    synth = dataclasses.replace(
        SynthConfig(),
        stand_s=args.stand_s,
        gyro_bias_rad_s=math.radians(args.bias_deg_s),
        gyro_bias_uniform=True,
        slip_mean=0.075,
        slip_std=0.045,
        slip_max=0.15,
        slip_side_std=args.slip_side_std,
    )
    odometry_config = build_config({}, args.set, source="defaults").odometry
    results = [run_walk(args.seed * 1000 + k, synth, odometry_config) for k in range(args.walks)]
    end = np.degrees([abs(r["heading_error_rad"][-1]) for r in results])
    inside = np.concatenate([np.abs(r["heading_error_rad"][1:]) <= 2 * r["heading_sigma_rad"][1:] for r in results])
    distance = 100 * np.abs([r["distance_error"] for r in results])
    position = 100 * np.array([r["position_error"] for r in results])
    print(
        f"{args.walks} walks of {WALK_M} m, standing {args.stand_s} s before the first frame, gyro bias uniform in "
        f"+-{args.bias_deg_s} deg/s per axis, slip 0-15% a step, side std {args.slip_side_std}"
    )
    print(
        f"heading error at {WALK_M} m: median {np.median(end):.2f} deg, 90% {np.percentile(end, 90):.2f}, "
        f"worst {end.max():.2f}; over 2 deg {np.sum(end > 2)}, over 5 deg {np.sum(end > 5)} of {end.size} walks"
    )
    print(f"distance walked error: median {np.median(distance):.2f}%, worst {distance.max():.2f}%")
    print(f"end position error: median {np.median(position):.2f}% of the distance, worst {position.max():.2f}%")
    print(f"frames with the heading error inside 2 sigma: {100 * inside.mean():.1f}% of {inside.size}")
    print(
        f"odometry time: {np.median([r['ms_per_log_second'] for r in results]):.2f} ms per second of logs "
        "(median over the walks)"
    )
    print(
        f"reported heading sigma at the end: median {np.degrees(np.median([r['heading_sigma_rad'][-1] for r in results])):.2f} deg"
    )


if __name__ == "__main__":
    main()
