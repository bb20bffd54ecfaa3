"""Generalization: the tracked on-rover loop (`opal run`) over the randomized splits, scored per factor bin.

usage: .venv/bin/python benchmarks/generalization.py --splits ~/.cache/opal/splits [--split dev|dev2|test|both]
           [--set section.key=value ...] [--jobs 2] [--json OUT] [--reports DIR]
       .venv/bin/python benchmarks/generalization.py --clips CLIP [CLIP ...] [--set ...]

Each clip of the split (rendered by benchmarks/splits.py) runs through opal.app.runtime.run_clip,
as `opal run CLIP` does, and its report lines are scored against its truth:
- per-frame detections (the report's `detections`) matched one to one at IoU 0.5
  (opal.app.scoring.match_frame), counting rocks within 0.3-2 m, at least half visible, and the
  false positives (detections on no obstacle) reported within 0.3-2 m, as opal analyze does;
  precision and recall for rocks of 5 cm and more, and apart for rocks of 3-5 cm (a detection on
  a rock of the other class is neither a hit nor a false positive; the false positives are the
  same for both classes);
- unsafe frames (the report less severe than the truth's zone) and false stops (stop, danger or
  blind reported while the truth is clear), as opal analyze counts them (opal.app.scoring.analysis), the
  false stops also as a share of the truly clear frames; and the frames reported `unknown`;
- the same per bin of each factor the scenes drew (truth.json's extra.factors): scene factors
  (sun, sky, exposure, ...) bin whole clips; rock factors (albedo, texture, shape, distance,
  height) bin the counted rock-frames for recall, the unsafe frames by the truth's closest rock,
  and (distance, height only) the false positives by their reported distance and height and the
  false stops by the reported closest's distance;
- the development-test gap (test minus dev) in precision and recall of the rocks of 5 cm and more.
The test split is run only to report, never to tune (benchmarks/splits.py). --clips scores any
clips with truth as one group instead (the named scenarios of `opal synth all`: the tracked check
that a change leaves the project's own scenes no worse); clips without the randomized family's
factors bin by distance and height only.

example: .venv/bin/python benchmarks/splits.py render --out ~/.cache/opal/splits --jobs 2
         .venv/bin/python benchmarks/generalization.py --splits ~/.cache/opal/splits --split dev
         .venv/bin/python benchmarks/generalization.py --splits ~/.cache/opal/splits --split both --json /tmp/gen.json
         .venv/bin/opal synth all --out /tmp/named && .venv/bin/python benchmarks/generalization.py --clips /tmp/named/*
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from opal.app.report import FrameReport

sys.path.insert(0, str(Path(__file__).resolve().parent))

import splits as split_defs  # noqa: E402  (benchmarks/splits.py: the seeds and the render keys)

SMALL_M = 0.05  # rocks under this are the 3-5 cm class, reported apart
# scene factors: (name in extra.factors.scene, bins as (label, low inclusive, high exclusive) or values)
SCENE_BINS: dict[str, list] = {
    "sun_elevation_deg": [("3-10", 3, 10), ("10-25", 10, 25), ("25-45", 25, 45), ("45-70", 45, 71)],
    "lighting": ["backlit", "side-lit", "front-lit"],
    "sky": ["black", "cloudy"],
    "exposure_stops": [("-1..-1/3", -1.01, -1 / 3), ("-1/3..1/3", -1 / 3, 1 / 3), ("1/3..1", 1 / 3, 1.01)],
    "jpeg_quality": [("none", 0, 1), ("40-69", 1, 70), ("70-95", 70, 101)],
    "read_noise_dn": [("1-2", 1, 2), ("2-3", 2, 3), ("3-4", 3, 4.01)],
    "regolith_albedo": [("0.08-0.16", 0.08, 0.16), ("0.16-0.25", 0.16, 0.25), ("0.25-0.40", 0.25, 0.41)],
    "ground_relief_deg": [("3-7", 3, 7), ("7-11", 7, 11), ("11-15", 11, 15.01)],
    "slope_along_abs_deg": [("0-4", 0, 4), ("4-8", 4, 8), ("8-12", 8, 12.01)],
    "mount_pitch_deg": [("-5..-5/3", -5.01, -5 / 3), ("-5/3..5/3", -5 / 3, 5 / 3), ("5/3..5", 5 / 3, 5.01)],
    "crater": [False, True],
}
# rock factors: of the counted rock-frames (and of the unsafe frames' closest rocks)
ROCK_BINS: dict[str, list] = {
    "rock_albedo": [("0.15-0.3", 0.15, 0.3), ("0.3-0.5", 0.3, 0.5), ("0.5-0.7", 0.5, 0.7), ("0.7-0.9", 0.7, 0.91)],
    "albedo_over_regolith": [("darker <0.7", 0, 0.7), ("alike 0.7-1.4", 0.7, 1.4), ("brighter >=1.4", 1.4, math.inf)],
    "rock_texture_contrast": [("0.02-0.06", 0.0, 0.06), ("0.06-0.2", 0.06, 0.2), ("0.2-0.8", 0.2, 0.81)],
    "shape": ["rounded", "slab", "tall", "half_buried"],
    "placement": ["path", "edge", "line", "beside"],
    "distance_m": [("0.3-0.7", 0.3, 0.7), ("0.7-1.2", 0.7, 1.2), ("1.2-2.0", 1.2, 2.0001)],
    "height_cm": [("3-5", 3, 5), ("5-10", 5, 10), ("10-20", 10, 20), (">=20", 20, math.inf)],
}
MEASURED = ("distance_m", "height_cm")  # rock factors a detection reports too (its precision can be binned)


def bin_of(value: Any, bins: list) -> str | None:
    """The label of the bin holding ``value`` (None when none does)."""
    if value is None:
        return None
    for b in bins:
        if isinstance(b, tuple):
            if b[1] <= value < b[2]:
                return b[0]
        elif b == value:
            return str(b)
    return None


def _labels(bins: list) -> list[str]:
    return [b[0] if isinstance(b, tuple) else str(b) for b in bins]


def score_clip(reports: list[FrameReport], truth) -> dict[str, Any]:
    """One clip's records: its factors, each counted rock-frame, each false positive, each frame's zones.

    JSON-ready: the workers send it back and ``--json`` keeps it.
    """
    from opal.app.scoring.analysis import is_false_stop, is_unsafe
    from opal.app.scoring.bands import band_of
    from opal.app.scoring.matching import CountRule, match_frame

    heights = {r.id: r.size_m[2] for r in truth.rocks}
    factors = truth.extra.get("factors")
    if factors is None:  # a clip of another kind (a named scenario): binnable by distance and height only
        scene: dict[str, Any] = {}
        rocks = {r.id: {"height_cm": 100 * heights[r.id]} for r in truth.rocks}
    else:
        scene = dict(factors["scene"], slope_along_abs_deg=abs(factors["scene"]["slope_along_deg"]))
        rocks = {
            int(rock_id): {
                "rock_albedo": f["albedo"],
                "albedo_over_regolith": f["albedo"] / scene["regolith_albedo"],
                "rock_texture_contrast": f["texture_contrast"],
                "shape": f["shape"],
                "placement": f["placement"],
                "height_cm": 100 * heights[int(rock_id)],
            }
            for rock_id, f in factors["rocks"].items()
        }
    by_frame = {f.frame: f for f in truth.frames}
    rule = CountRule()
    rock_frames, false_positives, frames = [], [], []
    for report in reports:
        frame = by_frame.get(report.frame)
        if frame is None:
            continue
        detections = report.detections
        match = match_frame([d.box_px for d in detections], frame, heights, rule)
        distances = {r.id: r.distance_m for r in frame.rocks}
        found = {rock_id for _, rock_id in match.true_positives}
        for rock_id in (*found, *match.missed):
            rock_frames.append([frame.frame, rock_id, distances[rock_id], rock_id in found])
        for i in match.false_positives:  # scored where opal analyze scores them: reported 0.3-2 m
            if band_of(detections[i].distance_m) is not None:
                false_positives.append([frame.frame, detections[i].distance_m, 100 * detections[i].height_m])
        closest = report.closest
        frames.append(
            {
                "frame": frame.frame,
                "true_zone": frame.zone,
                "zone": report.zone,
                "code": report.code,
                "unsafe": is_unsafe(frame.zone, report.zone),
                "false_stop": is_false_stop(frame.zone, report.zone),
                "true_closest": None if frame.closest is None else [frame.closest.id, frame.closest.distance_m],
                "reported_distance_m": None if closest is None else closest.distance_m,
            }
        )
    return {
        "scene": scene,
        "rocks": {str(k): v for k, v in rocks.items()},
        "rock_frames": rock_frames,
        "false_positives": false_positives,
        "frames": frames,
    }


@dataclass(slots=True)
class Tally:
    """Counts of one group of frames, rock-frames or clips."""

    tp: int = 0
    fn: int = 0
    tp_small: int = 0
    fn_small: int = 0
    fp: int | None = 0  # None: false positives cannot be binned by this factor
    frames: int = 0
    clear: int = 0
    unsafe: int = 0
    false_stops: int | None = 0
    unknown: int = 0
    clips: int = 0

    def count_rock(self, height_cm: float, found: bool) -> None:
        """Tally one counted rock-frame in its height class."""
        if height_cm < 100 * SMALL_M:
            self.tp_small += found
            self.fn_small += not found
        else:
            self.tp += found
            self.fn += not found

    def as_dict(self) -> dict[str, Any]:
        precision = None if self.fp is None else (self.tp / (self.tp + self.fp) if self.tp + self.fp else None)
        recall = self.tp / (self.tp + self.fn) if self.tp + self.fn else None
        small_p = (
            None
            if self.fp is None
            else (self.tp_small / (self.tp_small + self.fp) if self.tp_small + self.fp else None)
        )
        small_r = self.tp_small / (self.tp_small + self.fn_small) if self.tp_small + self.fn_small else None
        share = None if self.false_stops is None or not self.clear else self.false_stops / self.clear
        return {
            "precision": precision,
            "recall": recall,
            "tp": self.tp,
            "fn": self.fn,
            "fp": self.fp,
            "small_precision": small_p,
            "small_recall": small_r,
            "small_tp": self.tp_small,
            "small_fn": self.fn_small,
            "frames": self.frames,
            "clear_frames": self.clear,
            "unsafe_frames": self.unsafe,
            "false_stops": self.false_stops,
            "false_stop_share": share,
            "unknown_frames": self.unknown,
            "clips": self.clips,
        }


def _add_clip(tally: Tally, clip: dict[str, Any]) -> None:
    """Add a whole clip's counts."""
    tally.clips += 1
    for _frame, rock_id, _distance, found in clip["rock_frames"]:
        tally.count_rock(clip["rocks"][str(rock_id)]["height_cm"], found)
    tally.fp += len(clip["false_positives"])
    for frame in clip["frames"]:
        tally.frames += 1
        tally.clear += frame["true_zone"] == "clear"
        tally.unsafe += frame["unsafe"]
        tally.false_stops += frame["false_stop"]
        tally.unknown += frame["zone"] == "unknown"


def summarize(clips: list[dict[str, Any]]) -> dict[str, Any]:
    """A split's totals and its per-bin figures."""
    total = Tally()
    for clip in clips:
        _add_clip(total, clip)
    bins: dict[str, dict[str, dict[str, Any]]] = {}
    for factor, edges in SCENE_BINS.items():
        tallies = {label: Tally() for label in _labels(edges)}
        for clip in clips:
            label = bin_of(clip["scene"].get(factor), edges)
            if label is not None:
                _add_clip(tallies[label], clip)
        bins[factor] = {label: t.as_dict() for label, t in tallies.items()}
    for factor, edges in ROCK_BINS.items():
        tallies = {
            label: Tally(fp=0 if factor in MEASURED else None, false_stops=0 if factor == "distance_m" else None)
            for label in _labels(edges)
        }
        for clip in clips:
            for _frame, rock_id, distance, found in clip["rock_frames"]:
                values = dict(clip["rocks"][str(rock_id)], distance_m=distance)
                if values["height_cm"] < 100 * SMALL_M and factor != "height_cm":
                    continue  # the rock factors' recall is of the rocks of 5 cm and more
                label = bin_of(values.get(factor), edges)
                if label is not None:
                    tallies[label].count_rock(values["height_cm"], found)
            if factor in MEASURED:
                for _frame, distance, height in clip["false_positives"]:
                    label = bin_of(distance if factor == "distance_m" else height, edges)
                    if label is not None:
                        tallies[label].fp += 1
            for frame in clip["frames"]:
                if frame["unsafe"] and frame["true_closest"] is not None:
                    rock_id, distance = frame["true_closest"]
                    values = dict(clip["rocks"][str(rock_id)], distance_m=distance)
                    label = bin_of(values.get(factor), edges)
                    if label is not None:
                        tallies[label].unsafe += 1
                if factor == "distance_m" and frame["false_stop"]:
                    label = bin_of(frame["reported_distance_m"], edges)
                    if label is not None:
                        tallies[label].false_stops += 1
        bins[factor] = {label: t.as_dict() for label, t in tallies.items()}
    return {"total": total.as_dict(), "bins": bins}


def _run(clip: str, overrides: list[str], report: str) -> tuple[str, dict[str, Any], float]:
    """Run one clip through the on-rover loop and score it (a worker process)."""
    from opal.app.config import load_config
    from opal.app.report import read_reports
    from opal.app.runtime import run_clip
    from opal.clip import open_clip

    start = time.perf_counter()
    config = load_config(None, overrides)
    run_clip(clip, config, report, tracking=True)
    with open_clip(clip) as opened:
        truth = opened.read_truth()
    return clip, score_clip(read_reports(report), truth), time.perf_counter() - start


def dev_test_gap(results: dict[str, dict[str, Any]]) -> dict[str, float | None] | None:
    """Test minus dev in precision and recall of the rocks of 5 cm and more (None without both splits)."""
    if "dev" not in results or "test" not in results:
        return None
    dev, test = results["dev"]["total"], results["test"]["total"]
    return {k: None if dev[k] is None or test[k] is None else test[k] - dev[k] for k in ("precision", "recall")}


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _line(t: dict[str, Any]) -> str:
    share = "" if t["false_stop_share"] is None else f" ({100 * t['false_stop_share']:.1f}%)"
    return (
        f"P {_fmt(t['precision'])} R {_fmt(t['recall'])} (tp {t['tp']} fn {t['fn']} fp {_fmt(t['fp'])})  "
        f"unsafe {t['unsafe_frames']}  false stops {_fmt(t['false_stops'])}{share}"
    )


def print_results(results: dict[str, dict[str, Any]]) -> None:
    """The per-split totals, the per-bin table and the gap."""
    names = list(results)
    for name, result in results.items():
        t = result["total"]
        print(
            f"\n== {name}: {t['clips']} clips, {t['frames']} frames ({t['clear_frames']} truly clear, "
            f"{t['unknown_frames']} reported unknown)"
        )
        print(
            f"  rocks >= 5 cm within 2 m: P {_fmt(t['precision'])} R {_fmt(t['recall'])} "
            f"(tp {t['tp']} fn {t['fn']} fp {t['fp']})"
        )
        print(
            f"  rocks 3-5 cm within 2 m:  P {_fmt(t['small_precision'])} R {_fmt(t['small_recall'])} "
            f"(tp {t['small_tp']} fn {t['small_fn']}; the same fp)"
        )
        clear = t["clear_frames"]
        print(
            f"  unsafe frames {t['unsafe_frames']}; false stops {t['false_stops']} "
            f"({100 * t['false_stops'] / clear if clear else 0:.1f}% of the truly clear frames)"
        )
    print(
        "\n== per factor bin (scene factors: clips; rock factors: rock-frames >= 5 cm, height: all;"
        " '-': not binnable by this factor)"
    )
    for factor in [*SCENE_BINS, *ROCK_BINS]:
        tallies = [t for name in names for t in results[name]["bins"][factor].values()]
        if not any(t["clips"] or t["tp"] + t["fn"] + t["small_tp"] + t["small_fn"] + (t["fp"] or 0) for t in tallies):
            continue  # clips that did not draw this factor (--clips of named scenarios)
        print(f"{factor}:")
        for label in results[names[0]]["bins"][factor]:
            cells = []
            for name in names:
                t = results[name]["bins"][factor][label]
                count = f"{t['clips']} clips" if factor in SCENE_BINS else f"n {t['tp'] + t['fn']}"
                if factor == "height_cm" and label == "3-5":
                    t = dict(
                        t, precision=t["small_precision"], recall=t["small_recall"], tp=t["small_tp"], fn=t["small_fn"]
                    )
                    count = f"n {t['tp'] + t['fn']}"
                cells.append(f"{name} {count:>9}  {_line(t)}")
            print(f"  {label:<15} " + "\n  {:<15} ".format("").join(cells))
    gap = dev_test_gap(results)
    if gap is not None:
        print(
            f"\n== development-test gap (test - dev), rocks >= 5 cm: precision {_fmt(gap['precision'], 3)}, "
            f"recall {_fmt(gap['recall'], 3)}"
        )


def _split_jobs(root: Path, names: list[str], rendered_only: bool) -> tuple[list, list, list, bool]:
    """The splits' clips as (split, path) jobs, the stale and the missing ones, and whether one is missing outright."""
    code = split_defs.render_code_hash()
    jobs, stale, missing = [], [], []
    for name in names:
        for seed in split_defs.SPLITS[name]:
            path = split_defs.clip_path(root, name, seed)
            if not (path / "render.json").is_file() and rendered_only:
                missing.append(path.name)
                continue
            if not (path / "truth.json").is_file():
                print(
                    f"generalization.py: {path}: missing; render it with benchmarks/splits.py render --out {root}",
                    file=sys.stderr,
                )
                return jobs, stale, missing, True
            if not split_defs.is_current(path, split_defs.render_key(seed, code)):
                stale.append(path.name)
            jobs.append((name, str(path)))
    return jobs, stale, missing, False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--splits", type=Path, help="the folder benchmarks/splits.py rendered")
    source.add_argument(
        "--clips",
        type=Path,
        nargs="+",
        help="score these clip folders instead, as one group (e.g. the named scenarios of `opal synth all`)",
    )
    parser.add_argument(
        "--split",
        choices=[*split_defs.SPLITS, "both"],
        default="dev",
        help="dev (default), dev2 (24 more development scenes), test (report only, never tune) or both (dev and test)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="SECTION.KEY=VALUE",
        help="override one configuration value (repeatable)",
    )
    parser.add_argument("--jobs", type=int, default=2, help="clips run at once (default 2)")
    parser.add_argument("--json", type=Path, help="write every figure and each clip's records here")
    parser.add_argument("--reports", type=Path, help="keep the report lines here (default: a temporary folder)")
    parser.add_argument(
        "--rendered-only",
        action="store_true",
        help="score the clips rendered so far and skip the missing ones (the figures are then "
        "of part of the split, and say so)",
    )
    args = parser.parse_args(argv)
    from tqdm import tqdm

    from opal.app.config import load_config
    from opal.config_loader import ConfigError

    try:
        load_config(None, args.overrides)
    except ConfigError as exc:
        print(f"generalization.py: {exc}", file=sys.stderr)
        return 2
    jobs, stale, missing = [], [], []
    if args.clips:
        names = ["clips"]
        for path in args.clips:
            if not (path / "truth.json").is_file():
                print(f"generalization.py: {path}: no truth.json", file=sys.stderr)
                return 2
            jobs.append(("clips", str(path)))
    else:
        names = ["dev", "test"] if args.split == "both" else [args.split]
        jobs, stale, missing, failed = _split_jobs(args.splits.expanduser(), names, args.rendered_only)
        if failed:
            return 2
    if missing:
        print(
            f"warning: {len(missing)} clips of the split not rendered yet, left out: the figures are of "
            f"{len(jobs)} clips, not of the whole split",
            file=sys.stderr,
        )
    if not jobs:
        print("generalization.py: no rendered clip of the split", file=sys.stderr)
        return 2
    if stale:
        print(
            f"warning: {len(stale)} clips were rendered by other synth code or config than this "
            f"({', '.join(stale[:5])}...): benchmarks/splits.py render updates them",
            file=sys.stderr,
        )
    with tempfile.TemporaryDirectory() as scratch:
        reports = args.reports or Path(scratch)
        clips: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
        split_of = dict((path, name) for name, path in jobs)
        start = time.perf_counter()
        with (
            ProcessPoolExecutor(max_workers=args.jobs) as pool,
            tqdm(total=len(jobs), unit="clip", desc="opal run") as bar,
        ):
            for name in names:
                (reports / name).mkdir(parents=True, exist_ok=True)
            futures = [
                pool.submit(_run, path, args.overrides, str(reports / name / f"{Path(path).name}.jsonl"))
                for name, path in jobs
            ]
            for future in as_completed(futures):
                path, record, elapsed = future.result()
                record["clip"] = Path(path).name
                record["seconds"] = round(elapsed, 1)
                clips[split_of[path]].append(record)
                bar.set_postfix_str(f"{Path(path).name} {elapsed:.0f} s")
                bar.update()
        elapsed = time.perf_counter() - start
    results = {name: summarize(sorted(clips[name], key=lambda c: c["clip"])) for name in names}
    print(
        f"generalization: {len(jobs)} clips through opal run in {elapsed / 60:.1f} min ({args.jobs} jobs); "
        f"overrides: {' '.join(args.overrides) or 'none'}"
        + (f"; PART of the split only ({len(missing)} clips not rendered)" if missing else "")
    )
    print_results(results)
    if args.json:
        args.json.write_text(
            json.dumps(
                {"overrides": args.overrides, "results": results, "gap": dev_test_gap(results), "clips": clips},
                indent=1,
            ),
            encoding="utf-8",
        )
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
