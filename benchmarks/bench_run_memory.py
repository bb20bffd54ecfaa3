"""Peak RSS of `opal run` against clip length (issue 7: <= 300 MB on 300 frames, not growing).

Usage: .venv/bin/python benchmarks/bench_run_memory.py SOURCE_CLIP [--frames 100 300 1000]

Builds clips of N frames by cycling SOURCE_CLIP's frames (the rover standing, its logs
rewritten to cover them), runs `opal run` on each in a fresh process, and prints the child's
peak RSS (getrusage ru_maxrss) and the time a frame. Also the cost of the imports alone.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from opal.clip import ClipInfo, ClipWriter, ImuLog, OdometryLog, open_clip


def cycled_clip(source: Path, out: Path, frames: int) -> None:
    with open_clip(source) as clip:
        pairs = [clip.read_pair(i) for i in range(len(clip))]
        info, calibration = clip.info, clip.calibration
    dt = 1.0 / info.fps
    with ClipWriter(out, ClipInfo(name=f"{info.name}-x{frames}", fps=info.fps, image_size=info.image_size,
                                  stereo=info.stereo), calibration) as writer:
        for i in range(frames):
            pair = pairs[i % len(pairs)]
            writer.write_pair(i, 2.0 + i * dt, pair.left, pair.right)
        t = np.arange(0.0, 2.0 + frames * dt + 1.0, 0.05)
        writer.write_odometry(OdometryLog(t_s=t, left_rev=np.zeros(t.size), right_rev=np.zeros(t.size)))
        ti = np.arange(0.0, 2.0 + frames * dt + 1.0, 0.02)
        accel = np.tile([0.0, 0.0, 1.62], (ti.size, 1))
        writer.write_imu(ImuLog(t_s=ti, gyro_rad_s=np.zeros((ti.size, 3)), accel_m_s2=accel))


def peak_rss_mb(args: list[str]) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    elapsed = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(peak, before) / 1024.0, elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("--frames", type=int, nargs="+", default=[100, 300])
    args = parser.parse_args()
    imports, _ = peak_rss_mb([sys.executable, "-c", "import opal.app.runtime, opal.app.cli"])
    print(f"imports alone (opal.app.runtime): peak RSS {imports:.0f} MB")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.frames:
            clip = Path(tmp) / f"clip{n}"
            cycled_clip(args.source, clip, n)
            # each run in its own process: ru_maxrss of children is the max over them, so measure one at a time
            code = ("import resource, sys; from opal.app.cli import main; main(sys.argv[1:]); "
                    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
            start = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", code, "run", str(clip), "--report", str(clip / "r.jsonl"),
                                  "--quiet"], check=True, capture_output=True, text=True).stdout
            elapsed = time.perf_counter() - start
            peak = int(out.strip().splitlines()[-1]) / 1024.0
            print(f"opal run, {n:5d} frames: peak RSS {peak:.0f} MB, {1000 * elapsed / n:.0f} ms a frame")
            shutil.rmtree(clip)


if __name__ == "__main__":
    main()
