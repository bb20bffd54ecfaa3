"""Top-view clustering: occupancy grid + scipy.ndimage.label against DBSCAN (issue 4, stage 8).

Usage: .venv/bin/python benchmarks/bench_cluster.py [--points 100000] [--runs 5]

Each method clusters the same dense obstacle points (five rocks' worth and scattered noise,
lateral metres x disparity): the project's grid, DBSCAN on the occupied cells (the voxel-
downsampled top view), and for reference DBSCAN on every point as scikit-learn is usually
called. Prints the median time after a warm-up and the peak traced allocation of one call.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

import numpy as np

from opal.cluster import cluster_top_view
from opal.config import ClusterConfig


def make_points(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centres = [(-0.3, 40.0), (-0.1, 25.0), (0.1, 20.0), (0.25, 15.0), (0.0, 10.0)]
    per = n // (len(centres) + 1)
    lateral = [rng.normal(x, 0.03, per) for x, _ in centres] + [rng.uniform(-0.6, 0.6, n - per * len(centres))]
    disparity = [rng.normal(d, 0.4, per) for _, d in centres] + [rng.uniform(5, 60, n - per * len(centres))]
    return np.concatenate(lateral), np.concatenate(disparity)


def dbscan_points(lateral: np.ndarray, disparity: np.ndarray, config: ClusterConfig) -> np.ndarray:
    from sklearn.cluster import DBSCAN

    scaled = np.stack([lateral / config.cell_lateral_m, disparity / config.cell_disparity_px], axis=1)
    return DBSCAN(eps=1.5, min_samples=4).fit(scaled).labels_


def measure(fn, runs: int) -> tuple[float, float]:
    fn()  # warm-up
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - start))
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return statistics.median(times), peak / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    lateral, disparity = make_points(args.points)
    grid, cells = ClusterConfig(method="grid"), ClusterConfig(method="dbscan")
    rows = [
        ("grid + ndimage.label", lambda: cluster_top_view(lateral, disparity, config=grid)),
        ("DBSCAN on occupied cells", lambda: cluster_top_view(lateral, disparity, config=cells)),
        ("DBSCAN on every point", lambda: dbscan_points(lateral, disparity, grid)),
    ]
    print(f"{args.points} points, median of {args.runs} runs after a warm-up")
    for name, fn in rows:
        ms, mib = measure(fn, args.runs)
        print(f"  {name:<26} {ms:8.1f} ms   peak {mib:7.1f} MiB")


if __name__ == "__main__":
    main()
