"""The accuracy cost of each speed option: detector time against precision, recall and distance error.

usage: .venv/bin/python benchmarks/speed_options.py CLIP... [--threads 2]

Every option is one change from the default configuration. The clips are scored option after
option on the same clip before moving to the next clip (so a noisy spell on the shared machine
hits every option alike), after a warm-up frame per option. Time is the detector's median per
frame (preprocessing to classification), per-frame precision and recall at IoU 0.5 count rocks
taller than 3 cm, 0.3-2.0 m away, at least half visible (tests/opal/detector/test_accuracy.py).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from opal.app.config import load_config
from opal.app.scoring.detection import DetectorScore, score_detector

OPTIONS = {  # name: overrides of the default configuration
    "default (SGBM_3WAY, WLS, crop, grid)": [],
    "SGBM mode SGBM": ["stereo.mode=SGBM"],
    "SGBM mode HH (thesis)": ["stereo.mode=HH"],
    "one matcher (SGBM's left-right check, no WLS confidence)": ["stereo.left_right=sgbm"],
    "no ROI crop (match the whole pair)": ["roi.crop_before_matching=false"],
    "DBSCAN on the voxelled top view": ["cluster.method=dbscan"],
    "half resolution matching": ["stereo.downscale=2"],
    "rock tops not restored (an accuracy setting: its time cost)": ["stereo.restore_rock_tops=false"],
}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("clips", nargs="+")
    parser.add_argument("--threads", type=int, default=2, help="OpenCV threads (default 2, the cores here)")
    parser.add_argument("--only", action="append", default=[], help="run only options whose name contains this")
    args = parser.parse_args()
    options = {name: o for name, o in OPTIONS.items() if not args.only or any(s in name for s in args.only)}
    settings = {
        name: load_config(None, [f"stereo.threads={args.threads}", *overrides]).detector_settings()
        for name, overrides in options.items()
    }
    totals = {name: DetectorScore() for name in options}
    for clip in args.clips:
        for name in options:
            score = score_detector(clip, settings[name])
            score.total_ms = score.total_ms[1:]  # the first frame builds maps and matchers: warm-up
            score.stereo_ms = score.stereo_ms[1:]
            totals[name].merge(score)
        print(f"{clip} done", file=sys.stderr, flush=True)
    print(f"{len(args.clips)} clips, {totals[next(iter(options))].frames} frames, {args.threads} OpenCV threads\n")
    print("| option | detector ms (median) | stereo ms | precision | recall | median distance error | within 2 sigma |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, score in totals.items():
        error = float(np.median(score.distance_error_m)) if score.distance_error_m else float("nan")
        print(
            f"| {name} | {np.median(score.total_ms):.1f} | {np.median(score.stereo_ms):.1f} | "
            f"{score.precision:.3f} | {score.recall:.3f} | {100 * error:.1f} cm | {score.within_2_sigma:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
