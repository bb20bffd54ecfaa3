"""One tracker step and map update against the number of rocks and detections (issues 5 and 10).

Usage: .venv/bin/python benchmarks/bench_tracker.py [--steps 200]
Each case is a map of N confirmed rocks of which M are in view: M rocks 0.5-2.0 m ahead, inside
the field of view, detected every frame with stereo noise, and N - M remembered around and behind
the rover (out of view, so no misses count against them); median times after 20 warm-up steps
of the tracker step, the map's update from it, and both. The map's capacity is raised to the case's rock count
(by default it keeps 256, so 1,000 rocks would be cut to 256 at the first update).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from mapping.config import MapConfig
from mapping.rockmap import RockMap
from tracking.config import TrackerConfig
from tracking.models import Measurement
from tracking.tracker import SensorView, Tracker
from vocab.pose import Pose


def measurement(p: np.ndarray, rng: np.random.Generator) -> Measurement:
    sigma = np.array([0.02 + 0.05 * p[0] ** 2, 0.015, 0.015])
    return Measurement(position_m=p + rng.normal(0, sigma), covariance_m2=np.diag(sigma**2), height_m=0.1, width_m=0.1)


def run_case(n_tracks: int, n_detections: int, steps: int) -> tuple[float, float, float, float]:
    rng = np.random.default_rng(0)
    ahead = np.column_stack([rng.uniform(0.5, 2.0, n_detections), rng.uniform(-0.3, 0.3, n_detections)])
    ahead[:, 1] *= ahead[:, 0]  # inside the 65 degree view at every distance
    # remembered rocks: passed on the way, now beside and behind the rover, out of view
    around = np.column_stack(
        [rng.uniform(-2.8, -0.6, n_tracks - n_detections), rng.uniform(-1.2, 1.2, n_tracks - n_detections)]
    )
    rocks = np.column_stack([np.vstack([ahead, around]), np.full(n_tracks, 0.05)])
    tracker = Tracker(TrackerConfig(), SensorView())
    rock_map = RockMap(MapConfig(capacity=max(n_tracks, MapConfig().capacity)))
    # the walks that saw them: five lanes 0.5 m apart, 5 cm steps, each frame detecting every
    # remembered rock 0.3-2.0 m ahead inside the view (farther, a 10 cm rock is not expected)
    i = 0
    for lane in (-1.0, -0.5, 0.0, 0.5, 1.0):
        for x in np.arange(-4.0, -0.1, 0.05):
            walk = np.eye(4)
            walk[:2, 3] = x, lane
            rel = rocks[n_detections:] - walk[:3, 3]
            seen = rel[(rel[:, 0] > 0.3) & (rel[:, 0] < 2.0) & (np.abs(rel[:, 1]) < 0.65 * rel[:, 0])]
            tracker.step(i, 0.2 * i, Pose(T_world_rover=walk), [measurement(p, rng) for p in seen])
            rock_map.update(tracker, Pose(T_world_rover=walk))
            i += 1
    start_frame = i
    pose = Pose(T_world_rover=np.eye(4))
    track_ms, map_ms, mapped = [], [], []
    for i in range(start_frame, start_frame + 20 + steps):
        batch = [measurement(p, rng) for p in rocks[:n_detections]]
        start = time.perf_counter()
        tracker.step(i, 0.2 * i, pose, batch)
        middle = time.perf_counter()
        rock_map.update(tracker, pose)
        end = time.perf_counter()
        if i >= start_frame + 20:
            track_ms.append(1000 * (middle - start))
            map_ms.append(1000 * (end - middle))
            mapped.append(len(tracker.tracks))
    both = [a + b for a, b in zip(track_ms, map_ms)]
    return statistics.median(track_ms), statistics.median(map_ms), statistics.median(both), statistics.median(mapped)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    print("| rocks | detections a frame | tracks (median) | tracker step ms | map update ms | tracker + map ms |")
    print("| --- | --- | --- | --- | --- | --- |")
    for n_tracks, n_detections in ((10, 5), (100, 5), (100, 20), (1000, 20), (1000, 50)):
        track, mapped, both, tracks = run_case(n_tracks, n_detections, args.steps)
        print(f"| {n_tracks} | {n_detections} | {tracks:.0f} | {track:.2f} | {mapped:.2f} | {both:.2f} |")


if __name__ == "__main__":
    main()
