"""``opal run``: the on-rover loop over a recorded clip, one report line per frame."""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from opal.app.config import Config

EXAMPLE = """\
example:
  opal run clips/two_rocks --report out/two_rocks.jsonl
  opal run clips/two_rocks --report out/two_rocks.jsonl --resume   # after a crash: go on from the checkpoint
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "run", parents=parents, help="stream a clip through detection, tracking and the map",
        description="Process a clip frame by frame as the rover would: detect, track, map, and write "
                    "one JSON report a frame (closest confirmed rock, zone, status code). The memory is "
                    "checkpointed every map.checkpoint_every_frames frames; a bad frame is reported "
                    "with its code and the run goes on.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", help="clip folder (opal-clip/1)")
    parser.add_argument("--report", type=Path, help="JSONL report to write (default: CLIP/report.jsonl)")
    parser.add_argument("--state", type=Path, help="checkpoint file (default: REPORT.state.json)")
    parser.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the clip; print a one-line summary."""
    from opal.app.runtime import run_clip

    report = args.report or Path(args.clip) / "report.jsonl"
    with tqdm(desc="opal run", unit="frame", disable=args.quiet, leave=False) as bar:
        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        summary = run_clip(args.clip, config, report, resume=args.resume, state_path=args.state, progress=progress)
    codes = ", ".join(f"{code}: {count}" for code, count in sorted(summary.codes.items()))
    resumed = f" (resumed after frame {summary.resumed_from})" if summary.resumed_from is not None else ""
    print(f"{summary.frames} frames{resumed}; status codes {codes or 'none'}; final zone "
          f"{summary.zones[-1] if summary.zones else 'none'} -> {summary.report_path}")
    return 0
