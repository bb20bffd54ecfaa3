"""Peak RSS of `opal run` and `opal serve` against clip length (issue 7, issue 27: <= 150 MB on 300 frames).

Usage: .venv/bin/python benchmarks/bench_run_memory.py SOURCE_CLIP [--frames 100 300 1000] [--serve]

Builds clips of N frames by cycling SOURCE_CLIP's frames (the rover standing, its logs
rewritten to cover them), runs `opal run` on each in a fresh process, and prints the child's
peak RSS (its VmHWM) and the time a frame. Also the cost of the imports alone. With
--serve, also `opal serve` in a fresh process, the same clip streamed to it over loopback
(opal.app.client.stream_clip, PNG bytes and log rows as the rover sends them), and the
server's peak RSS (VmHWM) read before it is stopped.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from opal.clip import ClipInfo, ClipWriter, open_clip
from vocab.logs import ImuLog, OdometryLog


def cycled_clip(source: Path, out: Path, frames: int) -> None:
    with open_clip(source) as clip:
        pairs = [clip.read_pair(i) for i in range(len(clip))]
        info, calibration = clip.info, clip.calibration
    dt = 1.0 / info.fps
    with ClipWriter(
        out,
        ClipInfo(name=f"{info.name}-x{frames}", fps=info.fps, image_size=info.image_size, stereo=info.stereo),
        calibration,
    ) as writer:
        for i in range(frames):
            pair = pairs[i % len(pairs)]
            writer.write_pair(i, 2.0 + i * dt, pair.left, pair.right)
        t = np.arange(0.0, 2.0 + frames * dt + 1.0, 0.05)
        writer.write_odometry(OdometryLog(t_s=t, left_rev=np.zeros(t.size), right_rev=np.zeros(t.size)))
        ti = np.arange(0.0, 2.0 + frames * dt + 1.0, 0.02)
        accel = np.tile([0.0, 0.0, 1.62], (ti.size, 1))
        writer.write_imu(ImuLog(t_s=ti, gyro_rad_s=np.zeros((ti.size, 3)), accel_m_s2=accel))


HIGH_WATER = "print(next(row.split()[1] for row in open('/proc/self/status') if row.startswith('VmHWM:')))"


def serve_peak_rss_mb(clip: Path, state: Path) -> tuple[float, float]:
    """Stream ``clip`` through `opal serve` on loopback; the server's VmHWM (MB) and the time a frame (s)."""
    from opal.app.client import Client, stream_clip

    code = "import sys; from opal.app.cli import main; sys.exit(main(sys.argv[1:]))"
    server = subprocess.Popen(
        [
            sys.executable,
            "-c",
            code,
            "serve",
            "--calibration",
            str(clip / "calibration.yaml"),
            "--port",
            "0",
            "--fresh",
            "--state",
            str(state),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = server.stdout.readline()  # "opal serve: listening on HOST:PORT; memory -> ..."
        port = int(line.split("listening on ")[1].split(";")[0].rsplit(":", 1)[1])
        start, frames = time.perf_counter(), 0
        with Client("127.0.0.1", port) as client:
            for _ in stream_clip(client, clip):
                frames += 1
        elapsed = time.perf_counter() - start
        with open(f"/proc/{server.pid}/status") as status:
            peak = next(int(row.split()[1]) for row in status if row.startswith("VmHWM:")) / 1024.0
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=60)
    return peak, elapsed / max(frames, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("--frames", type=int, nargs="+", default=[100, 300])
    parser.add_argument("--serve", action="store_true", help="also opal serve, the clip streamed over loopback")
    args = parser.parse_args()
    code = f"import opal.app.runtime, opal.app.cli; {HIGH_WATER}"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    print(f"imports alone (opal.app.runtime): peak RSS {int(out.split()[-1]) / 1024:.0f} MB")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.frames:
            clip = Path(tmp) / f"clip{n}"
            cycled_clip(args.source, clip, n)
            # each run in its own process, its own high-water mark (VmHWM): ru_maxrss would carry this
            # process's peak over through the fork and exec (Linux keeps it across execve)
            code = f"import sys; from opal.app.cli import main; main(sys.argv[1:]); {HIGH_WATER}"
            start = time.perf_counter()
            out = subprocess.run(
                [sys.executable, "-c", code, "run", str(clip), "--report", str(clip / "r.jsonl"), "--quiet"],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            elapsed = time.perf_counter() - start
            peak = int(out.strip().splitlines()[-1]) / 1024.0
            print(f"opal run, {n:5d} frames: peak RSS {peak:.0f} MB, {1000 * elapsed / n:.0f} ms a frame", flush=True)
            if args.serve:
                peak, per_frame = serve_peak_rss_mb(clip, Path(tmp) / f"serve{n}.state.json")
                print(
                    f"opal serve, {n:3d} frames: peak RSS {peak:.0f} MB, {1000 * per_frame:.0f} ms a frame", flush=True
                )
            shutil.rmtree(clip)


if __name__ == "__main__":
    main()
