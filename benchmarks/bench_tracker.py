"""One tracker step against the number of tracks and detections (issue 5: 100 tracks, 20 detections).

Usage: .venv/bin/python benchmarks/bench_tracker.py [--steps 200]
Each case: confirmed tracks on rocks spread 0.4-2.4 m ahead in a 2 m wide band, and each frame a
random subset detected with stereo noise; median step time after 20 warm-up steps.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tracking.config import TrackerConfig
from tracking.models import Measurement, Pose
from tracking.tracker import SensorView, Tracker


def measurement(p: np.ndarray, rng: np.random.Generator) -> Measurement:
    sigma = np.array([0.02 + 0.05 * p[0] ** 2, 0.015, 0.015])
    return Measurement(position_m=p + rng.normal(0, sigma), covariance_m2=np.diag(sigma**2),
                       height_m=0.1, width_m=0.1)


def run_case(n_tracks: int, n_detections: int, steps: int) -> float:
    rng = np.random.default_rng(0)
    rocks = np.column_stack([rng.uniform(0.4, 2.4, n_tracks), rng.uniform(-1.0, 1.0, n_tracks),
                             np.full(n_tracks, 0.05)])
    tracker = Tracker(TrackerConfig(), SensorView())
    pose = Pose(T_world_rover=np.eye(4))
    for i in range(3):  # confirm every rock
        tracker.step(i, float(i), pose, [measurement(p, rng) for p in rocks])
    times = []
    for i in range(3, 3 + 20 + steps):
        seen = rocks[rng.choice(n_tracks, size=min(n_detections, n_tracks), replace=False)]
        batch = [measurement(p, rng) for p in seen]
        start = time.perf_counter()
        tracker.step(i, float(i), pose, batch)
        if i >= 23:
            times.append(1000 * (time.perf_counter() - start))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    for n_tracks, n_detections in ((10, 5), (100, 20), (1000, 50)):
        ms = run_case(n_tracks, n_detections, args.steps)
        print(f"{n_tracks:5d} tracks, {n_detections:3d} detections: {ms:7.3f} ms a step (median)")


if __name__ == "__main__":
    main()
