"""``opal reconstruct``: the offline map of a clip, with pictures and an annotated video."""

from __future__ import annotations

import argparse
from pathlib import Path

from opal.app.config import Config
from opal.app.source import BAG_HELP, add_bag_arguments, with_bag_topics

EXAMPLE = """\
example:
  opal reconstruct clips/two_rocks --out out/two_rocks_map
  # then look at out/two_rocks_map/map.png and annotated.mp4 (H.264: a browser plays it)
  opal reconstruct walk.mcap --out out/walk --rerun out/walk/map.rrd   # a ROS bag; open the .rrd with rerun
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "reconstruct",
        parents=parents,
        help="offline map of a clip: fused rock clouds, map.png, video",
        description="Run the clip as opal run does, fuse each confirmed rock's points from every frame "
        "into one cloud in the world frame (open3d: voxel down-sampling, statistical "
        "outlier removal), measure each rock, and write report.jsonl, map.json, rocks.ply, "
        "map.png and annotated.mp4 into --out.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", help=f"clip folder (opal-clip/1), or {BAG_HELP}")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--rerun",
        type=Path,
        metavar="FILE.rrd",
        help="also write a Rerun recording: images, boxes, disparity, 3D map with uncertainty, "
        "trajectory, zone and closest distance (needs rerun-sdk)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_bag_arguments(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Reconstruct and say where the results are."""
    from opal.app.progress import progress_bar
    from opal.app.reconstruct import reconstruct

    config = with_bag_topics(config, args)
    bar, progress = progress_bar("opal reconstruct", args.quiet)
    with bar:
        data = reconstruct(
            args.clip, args.out, config, progress=progress, calibration=args.calibration, rerun=args.rerun
        )
    print(f"{data['frames']} frames, {len(data['rocks'])} rocks mapped")
    for rock in data["rocks"]:
        x, y, _ = rock["center_m"]
        print(
            f"  rock #{rock['id']:<3} at x {x:5.2f} m, y {y:+5.2f} m, {100 * rock['height_m']:4.1f} cm tall, "
            f"{100 * rock['size_m'][0]:4.1f} cm wide, {rock['points']} points"
        )
    for name in ("map.png", "annotated.mp4", "rocks.ply", "map.json", "report.jsonl"):
        print(f"  {args.out / name}")
    if args.rerun:
        print(f"  {args.rerun} (open with: rerun {args.rerun})")
    return 0
