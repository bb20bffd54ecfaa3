"""Per-frame detection accuracy of the detector on clips with truth (no tracking).

usage: .venv/bin/python benchmarks/eval_detector.py CLIP... [--set section.key=value ...]
"""

from __future__ import annotations

import argparse
import sys
import time

from opal.app.config import load_config
from opal.app.evaluate import DetectorScore, score_detector


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("clips", nargs="+")
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    args = parser.parse_args()
    settings = load_config(None, args.overrides).detector_settings()
    total = DetectorScore()
    for clip in args.clips:
        start = time.perf_counter()
        score = score_detector(clip, settings)
        total.merge(score)
        print(f"{clip}: {score.summary()} statuses {score.statuses} ({time.perf_counter() - start:.0f} s)",
              flush=True)
    print(f"all: {total.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
