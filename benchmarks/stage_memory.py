"""Where `opal run`'s memory goes: the imports one by one, then every stage of every frame (issue 27).

Usage: .venv/bin/python benchmarks/stage_memory.py SOURCE_CLIP [--frames 300] [--tracemalloc]
       .venv/bin/python benchmarks/stage_memory.py SOURCE_CLIP --imports numpy cv2 scipy.optimize

Part 1, in a fresh process each: the per-frame path's modules imported one after the other in
the order given (the RSS each adds to what came before), then what `opal run` itself imports,
split into anonymous (heap) and file-backed (mapped libraries) pages (/proc/self/smaps_rollup),
and what scikit-learn's linear_model (the ground's RANSAC until issue 27) adds on top of it.

Part 2: SOURCE_CLIP cycled to --frames frames (bench_run_memory.cycled_clip), run through
`run_clip` (what `opal run` calls) in a fresh process with the detector's stage clock, the
detector and the runtime's process() wrapped to sample VmRSS and VmHWM at every boundary: per
step, the RSS after it (first frame and median over the frames after the 10th) and how much the
step raised the process's high-water mark over the whole run (which steps set the peak). With
--tracemalloc, also the largest Python/numpy allocation peak inside each step (tracemalloc slows
the run several times and adds its own memory: the RSS columns are then not comparable).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_run_memory import cycled_clip  # noqa: E402

# what the per-frame path (opal run: reading, detector, odometry, tracker, map, report) imports,
# in the order the runtime pulls them in; scikit-learn is measured on its own below
CHAIN = (
    "numpy",
    "cv2",
    "yaml",
    "tqdm",
    "lap",
    "opal.detector",
    "tracking.tracker",
    "mapping.rockmap",
    "mapping.odometry",
    "opal.app.runtime",
    "opal.app.cli",
)

IMPORTS = """
import importlib, json, sys, time
def status():
    out = {}
    for line in open("/proc/self/status"):
        if line.startswith(("VmRSS:", "VmHWM:")):
            out[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    for line in open("/proc/self/smaps_rollup"):
        if line.startswith(("Anonymous:", "Rss:")):
            out[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    return out
rows = [("python", status(), 0, 0.0)]
for name in sys.argv[1:]:
    n, start = len(sys.modules), time.perf_counter()
    importlib.import_module(name)
    rows.append((name, status(), len(sys.modules) - n, time.perf_counter() - start))
print(json.dumps(rows))
"""

CHILD = """
import json, sys, time, resource
from statistics import median
import opal.detector as detector_module
import opal.app.runtime as runtime_module
from opal.app.config import load_config
from opal.app.runtime import run_clip

clip, report, use_tracemalloc = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
if use_tracemalloc:
    import tracemalloc
    tracemalloc.start()

def sample():
    out = {}
    for line in open("/proc/self/status"):
        if line.startswith(("VmRSS:", "VmHWM:")):
            out[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    return out

frames, current, last = [], {}, [None]
def mark(step):
    s = sample()
    if use_tracemalloc:
        s["traced_peak"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.reset_peak()
    current[step] = s

lap = detector_module._Clock.lap
def traced_lap(self, stage):
    lap(self, stage)
    mark(stage)
detector_module._Clock.lap = traced_lap

process = runtime_module.Runtime.process
def traced_process(self, *args, **kwargs):
    mark("read + odometry")
    out = process(self, *args, **kwargs)
    mark("tracker + map + report")
    return out
runtime_module.Runtime.process = traced_process

detect = detector_module.Detector.detect
def traced_detect(self, *args, **kwargs):
    mark("detector entry")
    out = detect(self, *args, **kwargs)
    mark("detector exit")
    return out
detector_module.Detector.detect = traced_detect

def on_frame(report, pair, result, frame_pose):
    frames.append(dict(current))
    current.clear()

before = sample()
run_clip(clip, load_config(), report, on_frame=on_frame)
print(json.dumps({"before": before, "frames": frames,
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""

STEPS = (
    "read + odometry",
    "detector entry",
    "preprocess",
    "rectify",
    "roi",
    "stereo",
    "ground",
    "cloud",
    "cluster",
    "classify",
    "detector exit",
    "tracker + map + report",
)


def import_table(chain: tuple[str, ...]) -> None:
    rows = json.loads(
        subprocess.run([sys.executable, "-c", IMPORTS, *chain], check=True, capture_output=True, text=True).stdout
    )
    print("| import (in this order) | RSS after, MB | added, MB | of it heap (anonymous), MB | modules | s |")
    print("| --- | --- | --- | --- | --- | --- |")
    prev = None
    for name, s, modules, seconds in rows:
        added = s["VmRSS"] - prev["VmRSS"] if prev else 0.0
        anon = s["Anonymous"] - prev["Anonymous"] if prev else 0.0
        print(f"| {name} | {s['VmRSS']:.1f} | {added:+.1f} | {anon:+.1f} | {modules} | {seconds:.2f} |")
        prev = s
    last = rows[-1][1]
    print(
        f"total: RSS {last['VmRSS']:.1f} MB, of it anonymous {last['Anonymous']:.1f} MB, "
        f"file-backed {last['Rss'] - last['Anonymous']:.1f} MB"
    )


def stage_table(source: Path, frames: int, use_tracemalloc: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "clip"
        cycled_clip(source, clip, frames)
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(clip), str(clip / "r.jsonl"), "1" if use_tracemalloc else "0"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        elapsed = time.perf_counter() - start
    data = json.loads(out.strip().splitlines()[-1])
    runs = data["frames"]
    print(
        f"{len(runs)} frames in {elapsed:.0f} s; RSS before the first frame {data['before']['VmRSS']:.1f} MB, "
        f"peak (ru_maxrss) {data['maxrss_mb']:.1f} MB"
    )
    # how much each step raised the high-water mark, summed over the run
    raised = dict.fromkeys(STEPS, 0.0)
    hwm = data["before"]["VmHWM"]
    for frame in runs:
        for step in STEPS:
            if step in frame:
                raised[step] += frame[step]["VmHWM"] - hwm
                hwm = frame[step]["VmHWM"]
    steady = runs[10:] or runs
    traced = ["traced peak in step, MB (median)"] if use_tracemalloc else []
    print(
        "| step | RSS after, frame 1, MB | RSS after, median of frames 11-, MB | "
        "raised the peak by (whole run), MB |" + "".join(f" {t} |" for t in traced)
    )
    print("| --- | --- | --- | --- |" + " --- |" * len(traced))
    for step in STEPS:
        seen = [f[step] for f in steady if step in f]
        if not seen:
            continue
        first = runs[0][step]["VmRSS"] if step in runs[0] else float("nan")
        rss = sorted(s["VmRSS"] for s in seen)[len(seen) // 2]
        cells = f"| {step} | {first:.1f} | {rss:.1f} | {raised[step]:+.1f} |"
        if use_tracemalloc:
            cells += f" {sorted(s['traced_peak'] for s in seen)[len(seen) // 2]:.1f} |"
        print(cells)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--tracemalloc", action="store_true")
    parser.add_argument("--skip-imports", action="store_true")
    parser.add_argument(
        "--imports",
        nargs="+",
        metavar="MODULE",
        help="only the import table of these modules, in this order (e.g. numpy cv2 scipy.optimize)",
    )
    args = parser.parse_args()
    if args.imports:
        import_table(tuple(args.imports))
        return
    if not args.skip_imports:
        import_table(CHAIN)
        print()
        import_table(("numpy", "sklearn.linear_model"))
        print()
        import_table(("opal.app.runtime", "opal.app.cli", "sklearn.linear_model"))
        print()
    stage_table(args.source, args.frames, args.tracemalloc)


if __name__ == "__main__":
    main()
