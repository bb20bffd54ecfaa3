"""``opal analyze``: the quality of a run against the truth, as metrics.json and report.html."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from opal.app.config import Config
from opal.status import InputError

# trackeval requires opencv-python, which would replace the contrib build's cv2: without its deps
TRACKEVAL_INSTALL = "pip install 'opal-rover[analyze]' && pip install --no-deps trackeval==1.3.0"

EXAMPLE = """\
example:
  opal reconstruct clips/two_rocks --out out/two_rocks
  opal analyze out/two_rocks --truth clips/two_rocks/truth.json --out out/two_rocks/analysis
  opal analyze out/a/report.jsonl --truth clips/a/truth.json --out out/cmp --compare out/b/report.jsonl
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "analyze",
        parents=parents,
        help="score a run against the truth: detection, distance, tracking, safety",
        description="Score a run (a report.jsonl or a reconstruct folder) against truth.json: per-frame "
        "precision/recall at IoU 0.5 by distance band, distance errors against the stereo "
        "error curve, MOTA/MOTP/IDF1/HOTA (TrackEval), the zone confusion, unsafe frames, "
        "false stops and glitch rejection. Writes metrics.json, report.html and the PNGs.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run_path", metavar="RUN", type=Path, help="report.jsonl or a reconstruct folder")
    parser.add_argument("--truth", type=Path, required=True, help="truth.json (opal-truth/1)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--compare", type=Path, help="a second run, shown beside the first")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Analyze, write, print the summary."""
    try:
        import trackeval.metrics  # noqa: F401 - checked first: the tracking metrics need it
    except ImportError:
        raise InputError("opal analyze", f"needs TrackEval for MOTA/IDF1/HOTA: {TRACKEVAL_INSTALL}") from None
    from opal.app.report import read_reports
    from opal.app.scoring.analysis import (
        analyze,
        check_truth_of_run,
        read_map,
        run_clip_name,
        score_map,
        truth_clip_name,
    )
    from opal.app.scoring.html_report import summary_table, write_html
    from opal.clip import read_truth

    truth = read_truth(args.truth)
    reports = read_reports(args.run_path)
    other_reports = read_reports(args.compare) if args.compare else None
    for path, lines in ((args.run_path, reports), (args.compare, other_reports)):
        if lines is not None:
            problem = check_truth_of_run(
                lines, truth, run_clip=run_clip_name(path), truth_clip=truth_clip_name(args.truth)
            )
            if problem:
                raise InputError(args.truth, f"is not the truth of the run {path}: {problem}")
    metrics = analyze(reports, truth, config)
    other = analyze(other_reports, truth, config) if other_reports else None
    for result, path in ((metrics, args.run_path), (other, args.compare)):
        mapped = read_map(path) if result is not None else None
        if mapped is not None:
            result["map"] = score_map(mapped, truth, obstacle_height_m=config.classify.obstacle_height_m)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "metrics.json").write_text(json.dumps({"run": metrics, "compare": other}, indent=1))
    map_png = (
        Path(args.run_path) / "map.png" if Path(args.run_path).is_dir() else Path(args.run_path).with_name("map.png")
    )
    write_html(
        args.out / "report.html",
        metrics,
        reports,
        truth,
        config,
        other,
        sources={
            "run": str(args.run_path),
            "truth": str(args.truth),
            "clip": run_clip_name(args.run_path) or truth_clip_name(args.truth) or "not recorded",
            "compare": str(args.compare) if args.compare else None,
        },
        map_png=map_png if map_png.is_file() else None,
    )
    print(summary_table(metrics, other))
    print(f"\n{args.out / 'metrics.json'}\n{args.out / 'report.html'}")
    return 0
