"""Instructions a frame, stage by stage, counted by valgrind's callgrind (issue 27, point 2).

Usage: .venv/bin/python benchmarks/callgrind_frame.py CLIP [--frames 3] [--warmup 1] [--out DIR]
                                                        [--set section.key=value ...]

Hardware counters are not available on these machines, so the instructions are counted by
callgrind (an x86-64 instruction count: Ir). One process, on one thread (stereo.threads=1,
OMP/OpenBLAS threads 1), runs CLIP's frames through the odometry and the runtime exactly as
`opal run` does (run_clip); collection is off during the start-up and the --warmup frames, then
on for --frames frames, and the counters are dumped (CALLGRIND_DUMP_STATS_AT, through a
three-function C helper compiled here with gcc against valgrind's callgrind.h) at every stage
boundary: the detector's stage clock, the matcher's compute (its left SGBM, right SGBM and WLS
filter apart, and apart from the rest of the stereo stage), the runtime's process() (tracking,
map and report) and the frame's report I/O. After each counted frame, OpenCV's SGBM alone on
the full rectified pair (the baseline of issue 10) is counted too. Prints instructions a frame
per step (mean over the counted frames) and writes callgrind_annotate's inclusive top entries of
the left SGBM, the ground and the cloud stages to DIR. Takes about 10-20 minutes (Python's start-up under valgrind is most of it).

Projection to the rover: benchmarks/RESULTS.md gives the assumptions (instructions per cycle,
the x86-to-ARM instruction ratio, NEON).
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HELPER_C = r"""
#include <valgrind/callgrind.h>
void opal_cg_toggle(void) { CALLGRIND_TOGGLE_COLLECT; }
void opal_cg_dump(const char *label) { CALLGRIND_DUMP_STATS_AT(label); }
void opal_cg_zero(void) { CALLGRIND_ZERO_STATS; }
"""

SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}

# the steps of a frame in the order they run; "SGBM alone" is the baseline, outside the frame
MATCHER_STEPS = (
    "matcher: padding",
    "matcher: SGBM, left view",
    "matcher: SGBM, right view",
    "matcher: WLS filter",
    "matcher: confidence + conversions",
)
FRAME_STEPS = (
    "read + odometry",
    "runtime before detector",
    "preprocess",
    "rectify",
    "roi",
    "stereo: before matching",
    *MATCHER_STEPS,
    "stereo: texture + masks",
    "ground",
    "cloud",
    "restore",
    "cluster",
    "classify",
    "corridor",
    "detector after classify",
    "visual turn",
    "tracker + map + report",
    "report I/O + checkpoint",
)
BASELINE = "SGBM alone, full 640x480 pair"


class _Enough(Exception):
    """Raised from the frame callback once the counted frames are done, to leave run_clip."""


def build_helper(out: Path) -> Path:
    source, library = out / "opal_cg.c", out / "libopal_cg.so"
    source.write_text(HELPER_C)
    subprocess.run(["gcc", "-O1", "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    return library


class _Counted:
    """Forwards to an OpenCV matcher or filter, dumping the counters after ``method`` as ``label``."""

    def __init__(self, wrapped, method: str, label: str, dump) -> None:
        self._wrapped, self._method, self._label, self._dump = wrapped, method, label, dump

    def __getattr__(self, name: str):
        attribute = getattr(self._wrapped, name)
        if name != self._method:
            return attribute

        def counted(*args, **kwargs):
            self._dump("matcher: padding" if self._label == "matcher: SGBM, left view" else None)
            out = attribute(*args, **kwargs)
            self._dump(self._label)
            return out

        return counted


def child(args: argparse.Namespace) -> None:
    """Inside valgrind: run the clip, dumping the counters at every step boundary."""
    import ctypes

    helper = ctypes.CDLL(args.helper)

    import opal.app.runtime as runtime_module
    import opal.detector as detector_module
    import opal.visual_turn as visual_turn_module
    from opal.app.config import load_config
    from opal.app.runtime import run_clip
    from opal.calibration import rectify_pair
    from opal.preprocess import preprocess_image
    from opal.stereo import create_matcher

    config = load_config(None, ["stereo.threads=1", *args.overrides])
    state = {"frames": 0, "on": False}
    baseline = create_matcher(config.stereo)

    def dump(label: str | None) -> None:
        if state["on"] and label:
            helper.opal_cg_dump(f"{state['frames']}|{label}".encode())

    lap = detector_module._Clock.lap

    def counted_lap(self, stage):
        lap(self, stage)
        dump("stereo: texture + masks" if stage == "stereo" else stage)

    detector_module._Clock.lap = counted_lap

    detect = detector_module.Detector.detect

    def counted_detect(self, *a, **k):
        dump("runtime before detector")
        matcher = self.matcher
        if not hasattr(matcher, "_counted"):  # SGBM left, SGBM right and WLS apart (opal.stereo.StereoMatcher)
            matcher.left = _Counted(matcher.left, "compute", "matcher: SGBM, left view", dump)
            if matcher.right is not None:  # stereo.left_right=sgbm has no right matcher
                matcher.right = _Counted(matcher.right, "compute", "matcher: SGBM, right view", dump)
            if hasattr(matcher, "wls"):  # sgbm: its own confidence and smoothing count as "confidence"
                matcher.wls = _Counted(matcher.wls, "filter", "matcher: WLS filter", dump)
            compute = matcher.compute

            def counted_compute(left, right):
                dump("stereo: before matching")
                out = compute(left, right)
                dump("matcher: confidence + conversions")
                return out

            matcher.compute = counted_compute
            matcher._counted = True
        out = detect(self, *a, **k)
        dump("detector after classify")
        return out

    detector_module.Detector.detect = counted_detect

    process = runtime_module.Runtime.process

    def counted_process(self, frame, t_s, pair, frame_pose, odometry=None):
        dump("read + odometry")
        out = process(self, frame, t_s, pair, frame_pose, odometry)
        dump("tracker + map + report")
        state["last"] = (self, pair)
        return out

    runtime_module.Runtime.process = counted_process
    measure_frame = visual_turn_module.VisualTurn.measure_frame

    def counted_measure_frame(self, *a, **k):
        out = measure_frame(self, *a, **k)
        dump("visual turn")
        return out

    visual_turn_module.VisualTurn.measure_frame = counted_measure_frame

    def on_frame(report, pair, result, frame_pose):
        dump("report I/O + checkpoint")
        runtime = state["last"][0]
        if state["on"] and not isinstance(pair, Exception):
            rect = rectify_pair(
                preprocess_image(pair.left, config=config.preprocess),
                preprocess_image(pair.right, config=config.preprocess),
                runtime.detector.rectification,
            )
            dump("baseline set-up")
            baseline.compute(*rect)
            dump(BASELINE)
        state["frames"] += 1
        if state["frames"] == args.warmup:
            helper.opal_cg_zero()
            helper.opal_cg_toggle()  # collection on from the next frame's reading
            state["on"] = True
        elif state["frames"] == args.warmup + args.frames:
            helper.opal_cg_toggle()
            state["on"] = False
            raise _Enough

    with tempfile.TemporaryDirectory() as tmp:
        try:
            run_clip(args.clip, config, Path(tmp) / "r.jsonl", on_frame=on_frame)
        except _Enough:
            pass


def read_dumps(out: Path) -> dict[str, list[int]]:
    """Instructions per label over the counted frames, from the dump files' descriptions and totals."""
    counts: dict[str, list[int]] = collections.defaultdict(list)
    for path in sorted(out.glob("callgrind.out.*")):
        text = path.read_text(errors="replace")
        trigger = re.search(r"^desc: Trigger: Client Request: (\d+)\|(.+)$", text, re.M)
        total = re.search(r"^(?:summary|totals): (\d+)", text, re.M)
        if trigger and total:
            counts[trigger.group(2)].append(int(total.group(1)))
    return counts


def annotate(out: Path, label: str, name: str) -> None:
    """callgrind_annotate's inclusive top functions of the first counted dump of ``label``."""
    for path in sorted(out.glob("callgrind.out.*")):
        head = path.read_text(errors="replace")[:4000]
        if f"|{label}\n" in head:
            text = subprocess.run(
                ["callgrind_annotate", "--inclusive=yes", "--threshold=95", str(path)], capture_output=True, text=True
            ).stdout
            (out / f"annotate-{name}.txt").write_text(text)
            return


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("clip")
    parser.add_argument("--frames", type=int, default=3, help="frames counted (default 3)")
    parser.add_argument("--warmup", type=int, default=1, help="frames run before counting (default 1)")
    parser.add_argument("--out", type=Path, help="folder for the dumps (default: a temporary one, kept)")
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="SECTION.KEY=VALUE")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--helper", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    out = args.out or Path(tempfile.mkdtemp(prefix="callgrind-frame-"))
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("callgrind.out.*"):
        old.unlink()
    helper = build_helper(out)
    command = [
        "valgrind",
        "--tool=callgrind",
        "--collect-atstart=no",
        "--dump-instr=no",
        f"--callgrind-out-file={out}/callgrind.out.%p",
        sys.executable,
        __file__,
        "--child",
        "--helper",
        str(helper),
        "--frames",
        str(args.frames),
        "--warmup",
        str(args.warmup),
        args.clip,
        *[f"--set={o}" for o in args.overrides],
    ]
    print(f"running: {' '.join(command)}", flush=True)
    subprocess.run(command, check=True, env={**os.environ, **SINGLE_THREAD}, stderr=subprocess.DEVNULL)
    counts = read_dumps(out)
    # the baseline is counted once a counted frame (a stage may lap twice in one, as "cloud" does)
    frames = len(counts.get(BASELINE, [])) or max((len(v) for v in counts.values()), default=0)
    print(
        f"\n{frames} counted frames of {args.clip} (after {args.warmup} warm-up), one thread; "
        "x86-64 instructions (Ir), mean a frame:"
    )
    print("| step | instructions a frame (million) | share of the frame |")
    print("| --- | --- | --- |")
    frame_total = sum(sum(counts.get(s, [])) for s in FRAME_STEPS) / max(frames, 1)
    for step in FRAME_STEPS:
        if step in counts:
            mean = sum(counts[step]) / frames
            print(f"| {step} | {mean / 1e6:.1f} | {100 * mean / frame_total:.1f}% |")
    detector_steps = FRAME_STEPS[FRAME_STEPS.index("preprocess") : FRAME_STEPS.index("detector after classify") + 1]
    detector = sum(sum(counts.get(s, [])) for s in detector_steps) / max(frames, 1)
    matcher = sum(sum(counts.get(s, [])) for s in MATCHER_STEPS) / max(frames, 1)
    alone = sum(counts.get(BASELINE, [])) / max(frames, 1)
    print(f"| **detector** (preprocess .. classify) | **{detector / 1e6:.1f}** | {100 * detector / frame_total:.1f}% |")
    print(
        f"| matcher (SGBM left + right + WLS, with its padding and conversions) | {matcher / 1e6:.1f} | "
        f"{100 * matcher / frame_total:.1f}% |"
    )
    print(
        f"| detector less the matcher | {(detector - matcher) / 1e6:.1f} | "
        f"{100 * (detector - matcher) / frame_total:.1f}% |"
    )
    print(f"| **whole frame** | **{frame_total / 1e6:.1f}** | 100% |")
    if alone:
        print(
            f"| {BASELINE} (not part of the frame) | {alone / 1e6:.1f} | whole frame / SGBM alone = "
            f"{frame_total / alone:.2f} |"
        )
    annotate(out, "matcher: SGBM, left view", "sgbm-left")
    annotate(out, "cloud", "cloud")
    annotate(out, "ground", "ground")
    print(f"\ndumps and callgrind_annotate's top functions (annotate-*.txt) in {out}")


if __name__ == "__main__":
    main()
