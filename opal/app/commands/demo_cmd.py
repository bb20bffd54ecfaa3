"""``opal demo``: the embedded default: synthesize two rocks in line with a sky glitch, map them."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from opal.app.config import Config
from opal.app.report import read_reports
from opal.app.scoring.demo import demo_summary

SCENARIO = "two_rocks_in_line"
FAULTS = ("sky_glitch@10", "sky_glitch@25")
EXAMPLE = """\
example:
  opal demo                      # results in out/demo, the clip cached in ~/.cache/opal
  opal demo --out /tmp/demo --fresh
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "demo",
        parents=parents,
        help="synthesize two rocks in line with sky glitches and map them",
        description=f"Render the thesis' case 3 ({SCENARIO}, with sky glitches at frames 10 and 25) into "
        "a cache folder (reused when present), reconstruct it, and print what was found "
        "against the truth.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="results folder (default out/demo)")
    parser.add_argument("--fresh", action="store_true", help="render the clip again even when cached")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(run=run)


def cache_dir() -> Path:
    """Where the demo's clip is cached: $XDG_CACHE_HOME/opal, or ~/.cache/opal."""
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "opal"


def run(args: argparse.Namespace, config: Config) -> int:
    """Synthesize (or reuse), reconstruct, summarise."""
    from opal.app.progress import progress_bar
    from opal.app.reconstruct import reconstruct
    from opal.clip import read_truth
    from opal.synth.generate import SynthSettings, synthesize_clip

    start = time.perf_counter()
    clip = cache_dir() / f"demo-{SCENARIO}"
    if args.fresh or not (clip / "truth.json").is_file():
        bar, progress = progress_bar("rendering the demo clip", args.quiet)
        with bar:
            synthesize_clip(
                SCENARIO,
                clip,
                SynthSettings(faults=FAULTS),
                camera=config.camera,
                synth=config.synth,
                zones=config.zones,
                obstacle_height_m=config.classify.obstacle_height_m,
                overwrite=True,
                progress=progress,
            )
    bar, progress = progress_bar("mapping", args.quiet)
    with bar:
        data = reconstruct(clip, args.out, config, progress=progress)
    truth = read_truth(clip / "truth.json")
    print(demo_summary(data, truth, read_reports(args.out / "report.jsonl")))
    print(f"\nclip    {clip}")
    for name in ("map.png", "annotated.mp4", "rocks.ply", "map.json", "report.jsonl"):
        print(f"result  {args.out / name}")
    print(f"took    {time.perf_counter() - start:.0f} s")
    return 0
