"""Per-frame detection accuracy of the detector on clips with truth (no tracking).

usage: .venv/bin/python benchmarks/eval_detector.py CLIP... [--set section.key=value ...] [--exact-disparity]

Prints each clip's precision and recall, then all clips', with recall per band of rock height
and distance. --exact-disparity replaces matching by the renderer's exact disparity (clips made
with `opal synth SCENARIO --out DIR --depth`): what the stages after matching reach on their own.

example: .venv/bin/opal synth all --out /tmp/clipsd --depth
         .venv/bin/python benchmarks/eval_detector.py /tmp/clipsd/* --exact-disparity
"""

from __future__ import annotations

import argparse
import sys
import time

from opal.app.config import load_config
from opal.app.scoring.detection import DetectorScore, score_detector
from opal.status import InputError


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    parser.add_argument("clips", nargs="+", metavar="CLIP", help="clip folders with truth.json")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="SECTION.KEY=VALUE",
        help="override one configuration value (repeatable)",
    )
    parser.add_argument(
        "--exact-disparity",
        action="store_true",
        help="feed the renderer's exact disparity instead of matching (clips synthesized with --depth)",
    )
    args = parser.parse_args()
    settings = load_config(None, args.overrides).detector_settings()
    total = DetectorScore()
    for clip in args.clips:
        start = time.perf_counter()
        try:
            score = score_detector(clip, settings, exact_disparity_maps=args.exact_disparity)
        except InputError as exc:
            print(f"eval_detector: {exc}", file=sys.stderr)
            return 2
        total.merge(score)
        print(f"{clip}: {score.summary()} statuses {score.statuses} ({time.perf_counter() - start:.0f} s)", flush=True)
    print(f"all: {total.summary()}")
    print(f"all: {total.bands()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
