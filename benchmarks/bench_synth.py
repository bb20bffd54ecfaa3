"""Time `opal synth` on a 100-frame 640x480 clip (issue 3: under a minute on 2 cores).

Usage: .venv/bin/python benchmarks/bench_synth.py [--frames 100] [--runs 3] [--scenario rock_field]
Prints each run and the median; the first run is a warm-up (imports, caches) and is not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

from opal.app.config import load_config
from opal.synth.generate import SynthSettings, synthesize_clip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--scenario", default="rock_field")
    args = parser.parse_args()
    config = load_config()
    times = []
    for run in range(args.runs + 1):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            synthesize_clip(
                args.scenario,
                os.path.join(tmp, "clip"),
                SynthSettings(seed=run, frames=args.frames),
                camera=config.camera,
                synth=config.synth,
                zones=config.zones,
                obstacle_height_m=config.classify.obstacle_height_m,
            )
            elapsed = time.perf_counter() - start
        label = "warm-up" if run == 0 else f"run {run}"
        print(
            f"{label}: {args.frames} frames of {args.scenario} in {elapsed:.1f} s "
            f"({1000 * elapsed / args.frames:.0f} ms a frame)"
        )
        if run:
            times.append(elapsed)
    print(f"median: {statistics.median(times):.1f} s for {args.frames} frames on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
