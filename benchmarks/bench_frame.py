"""Per-stage time of a whole frame (detector + tracker + map + report) against SGBM alone.

Usage: .venv/bin/python benchmarks/bench_frame.py CLIP [--threads 2] [--set section.key=value ...]

Runs every frame of CLIP through the odometry and the runtime twice (the first pass is the warm-up), and in the
same loop times OpenCV SGBM alone in the configured mode on the same full 640x480 rectified pair
(the thesis' baseline: no crop, no WLS). Prints medians per stage and the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

from opal.app.config import load_config
from opal.app.runtime import Runtime, open_odometry, pose_unknown
from opal.calibration import rectify_pair
from opal.clip import open_clip
from opal.detector import STAGES
from opal.preprocess import preprocess_image
from opal.status import FrameError
from opal.stereo import create_matcher


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("clip")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    args = parser.parse_args()
    config = load_config(None, [f"stereo.threads={args.threads}", *args.overrides])  # the detector sets them
    stages: dict[str, list[float]] = {
        name: [] for name in (*STAGES, "detector", "odometry", "visual_turn", "track+map+report", "frame")
    }
    sgbm = []
    with open_clip(args.clip) as clip:
        pairs = [(f, t, p) for f, t, p in clip.iter_pairs() if not isinstance(p, FrameError)]
        for warm in (True, False):
            odometry = open_odometry(clip, config)  # incremental: a fresh one a pass
            runtime = Runtime(clip.calibration, config)
            matcher = create_matcher(config.stereo)
            for frame, t_s, pair in pairs:
                start = time.perf_counter()
                pose = odometry.pose_at(t_s) if odometry else pose_unknown()
                odometry_ms = 1000 * (time.perf_counter() - start)
                report, result, _ = runtime.process(frame, t_s, pair, pose, odometry)
                total = 1000 * (time.perf_counter() - start)
                rect = rectify_pair(
                    preprocess_image(pair.left, config=config.preprocess),
                    preprocess_image(pair.right, config=config.preprocess),
                    runtime.detector.rectification,
                )
                start = time.perf_counter()
                matcher.compute(*rect)
                alone = 1000 * (time.perf_counter() - start)
                if warm:
                    continue
                sgbm.append(alone)
                detector = result.timings_ms.total
                for name in STAGES:
                    stages[name].append(getattr(result.timings_ms, name))
                stages["detector"].append(detector)
                stages["odometry"].append(odometry_ms)
                turn_ms = dict(report.timing_ms).get("visual_turn", 0.0)
                stages["visual_turn"].append(turn_ms)
                stages["track+map+report"].append(total - detector - odometry_ms - turn_ms)
                stages["frame"].append(total)
    print(f"{len(sgbm)} frames of {args.clip}, mode {config.stereo.mode}, {args.threads} OpenCV threads; medians:")
    for name, values in stages.items():
        print(f"  {name:<18} {statistics.median(values):8.1f} ms")
    alone = statistics.median(sgbm)
    print(f"  {'SGBM alone (full)':<18} {alone:8.1f} ms")
    print(f"  whole frame / SGBM alone: {statistics.median(stages['frame']) / alone:.2f}")


if __name__ == "__main__":
    main()
