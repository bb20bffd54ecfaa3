"""``opal label``: ground truth for real footage from hand keyframes and tape points."""

from __future__ import annotations

import argparse
from pathlib import Path

from opal.app.config import Config

EXAMPLE = """\
example:
  opal label clips/yard-03 --seeds yard-03.seeds.yaml --tape yard-03.tape.csv --out clips/yard-03/truth.json \\
      --preview out/yard-03-labels
  opal analyze out/yard-03/report.jsonl --truth clips/yard-03/truth.json --out out/yard-03-analysis

seeds.yaml:                                   tape.csv:
  rocks:                                        frame,rock_id,distance_m
    - id: 1                                     0,1,1.45
      description: flat rock left of the path   30,1,0.62
      height_m: 0.13          # optional
      keyframes:
        - {frame: 0, box_px: [312, 250, 371, 290]}    # x0, y0, x1, y1, left image
        - {frame: 30, box_px: [280, 262, 372, 318]}   # a correction
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "label",
        parents=parents,
        help="make truth.json for a real clip: CSRT boxes from keyframes, tape distances",
        description="Carry hand-placed boxes (seeds.yaml keyframes) through the clip with OpenCV's CSRT "
        "tracker, forward and backward, blending between keyframes; interpolate tape-measured "
        "distances (by the odometry's walked distance when the clip has logs, else at constant "
        "speed); write an opal-truth/1 truth.json that opal analyze takes as is.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", type=Path, help="clip folder (opal-clip/1)")
    parser.add_argument("--seeds", type=Path, required=True, help="seeds.yaml: rocks with keyframe boxes")
    parser.add_argument("--tape", type=Path, help="tape.csv: frame,rock_id,distance_m")
    parser.add_argument("--out", type=Path, required=True, help="truth.json to write")
    parser.add_argument("--preview", type=Path, help="folder for a contact sheet of the boxes, to check by eye")
    parser.add_argument("--every", type=int, default=0, help="preview every N frames (default: 12 tiles)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Label the clip, write the truth (and the preview)."""
    from opal.app.label import label_clip, write_preview
    from opal.app.progress import progress_bar
    from opal.clip import write_truth

    bar, progress = progress_bar("opal label: tracking rocks", args.quiet, unit="rock")
    with bar:
        truth = label_clip(args.clip, args.seeds, args.tape, config, progress=progress)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_truth(truth, args.out)
    boxed = sum(r.box_px is not None for f in truth.frames for r in f.rocks)
    measured = sum(r.distance_m is not None for f in truth.frames for r in f.rocks)
    print(
        f"{len(truth.rocks)} rocks over {len(truth.frames)} frames: {boxed} boxes, {measured} distances -> {args.out}"
    )
    if args.preview:
        sheet = write_preview(
            args.clip, truth, args.preview, every=args.every, obstacle_height_m=config.classify.obstacle_height_m
        )
        print(f"preview {sheet}")
    return 0
