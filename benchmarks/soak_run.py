"""Soak: thousands of frames through `opal run`'s loop, RSS sampled every 100 frames (issue 9).

Usage: .venv/bin/python benchmarks/soak_run.py SOURCE_CLIP [--frames 5000] [--every 100] [--warmup 500]

Builds a clip of N frames by cycling SOURCE_CLIP's frames (bench_run_memory.cycled_clip), runs it
through `run_clip` (what `opal run` calls) in a fresh process, and samples that process's RSS
(VmRSS) every --every frames. Prints the samples and the growth after --warmup frames; the
target is under 10 MB.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_run_memory import cycled_clip  # noqa: E402

CHILD = """
import json, sys, time
from opal.app.config import load_config
from opal.app.runtime import run_clip

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0

clip, report, every = sys.argv[1], sys.argv[2], int(sys.argv[3])
samples, done, start = [], [0], time.perf_counter()
def on_frame(report, pair, result, frame_pose):
    done[0] += 1
    if done[0] % every == 0:
        samples.append((done[0], rss_mb(), time.perf_counter() - start))
run_clip(clip, load_config(), report, on_frame=on_frame)
print(json.dumps(samples))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("--frames", type=int, default=5000)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=500)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "soak"
        start = time.perf_counter()
        cycled_clip(args.source, clip, args.frames)
        print(f"built a {args.frames}-frame clip in {time.perf_counter() - start:.0f} s", flush=True)
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(clip), str(clip / "r.jsonl"), str(args.every)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        samples = json.loads(out.strip().splitlines()[-1])
        shutil.rmtree(clip)
    for frames, rss, elapsed in samples:
        print(f"frame {frames:6d}: RSS {rss:6.1f} MB  ({1000 * elapsed / frames:.0f} ms a frame so far)")
    after = [rss for frames, rss, _ in samples if frames >= args.warmup]
    if after:
        print(
            f"after {args.warmup} frames of warm-up: RSS {after[0]:.1f} -> {after[-1]:.1f} MB "
            f"(max {max(after):.1f}); growth {after[-1] - after[0]:+.1f} MB over {samples[-1][0] - args.warmup} frames"
        )


if __name__ == "__main__":
    main()
