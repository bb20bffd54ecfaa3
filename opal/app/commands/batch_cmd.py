"""``opal batch``: reconstruct + analyze many clips and parameter points on Dask."""

from __future__ import annotations

import argparse
from pathlib import Path

from opal.app.config import Config

EXAMPLE = """\
example:
  opal batch clips/* --out out/batch --sweep cluster.min_area_m2=0.0006,0.0009,0.0012
  opal batch --synth rock_field:0-3 --synth two_rocks_in_line:0,1 --out out/sweep \\
      --sweep tracking.confirm_hits=2,3,4 --sweep stereo.mode=SGBM,SGBM_3WAY
  opal batch clips/* --out /shared/batch --scheduler tcp://10.0.0.5:8786   # an existing cluster
                                                                            # (clips and OUT on a shared disk)
Needs the optional extra: pip install 'opal-rover[batch]'. Re-running skips finished tasks.
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "batch",
        parents=parents,
        help="reconstruct + analyze many clips and parameter sweeps on Dask",
        description="Run opal reconstruct and opal analyze for every clip (and synthesized clip) at every "
        "point of the sweeps, as dask.distributed tasks (a local cluster unless --scheduler is "
        "given). Writes OUT/results.csv, a plot of each metric against each swept parameter, and "
        "each task's outputs under OUT/runs/KEY (keyed by clip, parameters and code version).",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clips", nargs="*", type=Path, help="clip folders with truth.json")
    parser.add_argument("--out", type=Path, required=True, help="results folder")
    parser.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="SECTION.KEY=V1,V2,...",
        help="a parameter and its values (repeatable: every combination is run)",
    )
    parser.add_argument(
        "--synth",
        action="append",
        default=[],
        metavar="SCENARIO:SEEDS",
        help="synthesize clips as part of the batch, e.g. rock_field:0-3 (repeatable)",
    )
    parser.add_argument(
        "--synth-frames", type=int, help="length of the synthesized clips (default: the scenario's walk)"
    )
    parser.add_argument("--scheduler", help="address of a running Dask scheduler (default: a local cluster)")
    parser.add_argument("--workers", type=int, default=2, help="local cluster workers (default 2)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Plan, run, tabulate, plot. Exit 1 when a task failed."""
    from opal.app.batch import (
        parse_sweeps,
        parse_synth,
        plan_tasks,
        plot_results,
        run_batch,
        summary,
        sweep_points,
        write_results,
    )
    from opal.app.config import load_config
    from opal.app.progress import progress_bar
    from opal.status import InputError

    if args.overrides:
        raise InputError("--set", "opal batch takes parameters as --sweep key=v1,v2 (a single value is fine)")
    sweeps = parse_sweeps(args.sweep)
    synth = parse_synth(args.synth)
    if not args.clips and not synth:
        raise InputError("opal batch", "give clip folders and/or --synth SCENARIO:SEEDS")
    points = sweep_points(sweeps)
    for point in points:  # a bad key or value stops here, before any task runs
        load_config(args.config, point)
    tasks = plan_tasks(list(args.clips), synth, points, args.out, args.config, synth_frames=args.synth_frames)
    args.out.mkdir(parents=True, exist_ok=True)
    pending = sum(not (Path(t.out) / "task.json").is_file() for t in tasks)
    where = args.scheduler or f"a local cluster of {args.workers} workers"
    print(f"opal batch: {len(tasks)} tasks ({len(tasks) - pending} already done) on {where}")
    bar, progress = progress_bar("opal batch", args.quiet, unit="task")
    with bar:
        rows = run_batch(tasks, scheduler=args.scheduler, workers=args.workers, progress=progress)
    table = write_results(rows, sweeps, args.out)
    print(summary(rows, sweeps))
    print(f"\n{table}")
    for path in plot_results(rows, sweeps, args.out):
        print(path)
    return 1 if any(r["status"] != "ok" for r in rows) else 0
