"""``opal analyze``: the quality of a run against the truth, as metrics.json and report.html."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from opal.app.config import Config
from opal.status import InputError

EXAMPLE = """\
example:
  opal reconstruct clips/two_rocks --out out/two_rocks
  opal analyze out/two_rocks --truth clips/two_rocks/truth.json --out out/two_rocks/analysis
  opal analyze out/a/report.jsonl --truth clips/a/truth.json --out out/cmp --compare out/b/report.jsonl
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "analyze", parents=parents, help="score a run against the truth: detection, distance, tracking, safety",
        description="Score a run (a report.jsonl or a reconstruct folder) against truth.json: per-frame "
                    "precision/recall at IoU 0.5 by distance band, distance errors against the stereo "
                    "error curve, MOTA/MOTP/IDF1/HOTA (TrackEval), the zone confusion, unsafe frames, "
                    "false stops and glitch rejection. Writes metrics.json, report.html and the PNGs.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run_path", metavar="RUN", type=Path, help="report.jsonl or a reconstruct folder")
    parser.add_argument("--truth", type=Path, required=True, help="truth.json (opal-truth/1)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--compare", type=Path, help="a second run, shown beside the first")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Analyze, write, print the summary."""
    from opal.app.analyze import analyze, read_map, read_run, score_map, summary_table, write_html
    from opal.clip import read_truth

    truth = read_truth(args.truth)
    try:
        reports = read_run(args.run_path)
        other_reports = read_run(args.compare) if args.compare else None
    except (OSError, ValueError) as exc:
        raise InputError(args.run_path, str(exc)) from None
    metrics = analyze(reports, truth, config)
    other = analyze(other_reports, truth, config) if other_reports else None
    for result, path in ((metrics, args.run_path), (other, args.compare)):
        mapped = read_map(path) if result is not None else None
        if mapped is not None:
            result["map"] = score_map(mapped, truth, obstacle_height_m=config.classify.obstacle_height_m)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "metrics.json").write_text(json.dumps({"run": metrics, "compare": other}, indent=1))
    write_html(args.out / "report.html", metrics, reports, truth, config, other)
    print(summary_table(metrics, other))
    print(f"\n{args.out / 'metrics.json'}\n{args.out / 'report.html'}")
    return 0
