"""``opal synth``: render synthetic lunar stereo clips with exact ground truth."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from opal.app.config import Config
from opal.app.progress import progress_bar
from opal.clip import StereoLayout, open_clip
from opal.status import InputError

EXAMPLE = """\
example:
  opal synth two_rocks_in_line --out clips/two_rocks --faults sky_glitch@20 --preview
more:
  opal synth all --out clips --seed 3          # every scenario, one folder each
  opal synth --preview --out clips             # every scenario and a contact sheet of them
  opal synth --list                            # the scenarios and faults
  opal synth randomized --seed 17 --out clips/r17   # one scene of the randomized family
  opal synth chessboard --out boards           # calibration views of a 9x6 board (opal calibrate)
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "synth",
        parents=parents,
        help="render synthetic stereo clips with ground truth",
        description="Render a scenario of regolith and rocks seen by the rover's low stereo camera "
        "into an opal-clip/1 folder, with odometry, IMU and exact truth.json.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "scenario",
        nargs="?",
        help="scenario name, 'randomized' (a scene drawn from --seed), 'all' (the 8 named "
        "scenarios), or 'chessboard' (calibration views for opal calibrate)",
    )
    parser.add_argument("--out", type=Path, help="output folder (for 'all': one sub-folder a scenario)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--frames", type=int, help="number of frames (default: the scenario's walk)")
    parser.add_argument(
        "--faults",
        nargs="+",
        default=[],
        metavar="FAULT[@FRAME]",
        help="inject faults, e.g. sky_glitch@12 drop corrupt@5 (see --list)",
    )
    parser.add_argument("--depth", action="store_true", help="also write exact depth maps (depth/*.npy)")
    parser.add_argument(
        "--video-rate",
        action="store_true",
        help="film continuous walking at synth.video_fps instead of a photo every 5 cm",
    )
    parser.add_argument("--side-by-side", action="store_true", help="write stereo.mp4 instead of PNG pairs")
    parser.add_argument("--sky", choices=["black", "cloudy"], help="override synth.sky")
    parser.add_argument("--preview", action="store_true", help="write a contact sheet preview.png")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    parser.add_argument("--list", action="store_true", help="list scenarios and faults, then exit")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Synthesize the requested clips."""
    from opal.synth.faults import FAULTS
    from opal.synth.generate import SynthSettings, synthesize_clip
    from opal.synth.randomized import DESCRIPTION
    from opal.synth.scenarios import SCENARIOS, build_scenario, scenario_builders

    known = scenario_builders()
    if args.list:
        for name in SCENARIOS:
            print(f"{name:<18} {build_scenario(name, np.random.default_rng(0)).description}")
        print(f"{'randomized':<18} {DESCRIPTION}")
        print("faults:", ", ".join(FAULTS))
        return 0
    scenario = args.scenario or ("all" if args.preview else None)
    if scenario is None:
        raise InputError("opal synth", "name a scenario (or 'all'); see opal synth --list")
    if scenario == "chessboard":
        return _chessboard(args, config)
    if scenario != "all" and scenario not in known:
        raise InputError(scenario, f"unknown scenario (known: {', '.join(known)}, all)")
    if args.out is None:
        raise InputError("opal synth", "--out DIR is required")
    if args.frames is not None and args.frames < 1:
        raise InputError("--frames", f"must be >= 1, got {args.frames}")
    synth = config.synth
    if args.sky:
        from dataclasses import replace

        synth = replace(synth, sky=args.sky)
    settings = SynthSettings(
        seed=args.seed,
        frames=args.frames,
        faults=tuple(args.faults),
        depth=args.depth,
        video_rate=args.video_rate,
        layout=StereoLayout.SIDE_BY_SIDE if args.side_by_side else StereoLayout.PAIRS,
    )
    names = list(SCENARIOS) if scenario == "all" else [scenario]
    written = []
    for name in names:
        out = args.out / name if scenario == "all" else args.out
        if out.exists() and any(out.iterdir()) and not args.force:
            raise InputError(out, "exists and is not empty (use --force to overwrite)")
        start = time.perf_counter()
        bar, progress = progress_bar(name, args.quiet)
        with bar:
            try:
                summary = synthesize_clip(
                    name,
                    out,
                    settings,
                    camera=config.camera,
                    synth=synth,
                    zones=config.zones,
                    obstacle_height_m=config.classify.obstacle_height_m,
                    overwrite=args.force,
                    progress=progress,
                )
            except ValueError as exc:
                raise InputError(f"opal synth {name}", str(exc)) from None
        elapsed = time.perf_counter() - start
        faults = ", ".join(f"{f}@{i}" for f, i in summary.faults) or "none"
        print(
            f"{name}: {summary.frames} frames, {summary.obstacles} obstacles + "
            f"{summary.rocks - summary.obstacles} pebbles, faults {faults}, {elapsed:.1f} s -> {out}"
        )
        written.append(out)
    if args.preview:
        sheet_path = args.out / "preview.png"
        per_clip = 4 if len(written) > 1 else 12
        cv2.imwrite(str(sheet_path), preview_sheet(written, per_clip, config))
        print(f"contact sheet: {sheet_path}")
    return 0


def _chessboard(args: argparse.Namespace, config: Config) -> int:
    """Write 12 chessboard views per camera of the synthetic pair, and its exact calibration."""
    from opal.calibration import save_calibration
    from opal.synth.chessboard import render_chessboard_views
    from opal.synth.generate import stereo_calibration

    if args.out is None:
        raise InputError("opal synth", "--out DIR is required")
    if args.out.exists() and any(args.out.iterdir()) and not args.force:
        raise InputError(args.out, "exists and is not empty (use --force to overwrite)")
    calibration = stereo_calibration(config.camera, config.synth)
    pairs = render_chessboard_views(calibration, views=args.frames or 12, seed=args.seed)
    for side in ("left", "right"):
        (args.out / side).mkdir(parents=True, exist_ok=True)
    for index, (left, right) in enumerate(pairs):
        cv2.imwrite(str(args.out / "left" / f"{index:03d}.png"), left)
        cv2.imwrite(str(args.out / "right" / f"{index:03d}.png"), right)
    save_calibration(calibration, args.out / "true-calibration.yaml")
    print(
        f"chessboard: {len(pairs)} views of a 9x6 board, 25 mm squares -> {args.out} "
        "(the calibration they were rendered with: true-calibration.yaml)"
    )
    return 0


def preview_sheet(clips: list[Path], per_clip: int, config: Config) -> np.ndarray:
    """Contact sheet of evenly spaced left frames of each clip, truth boxes drawn."""
    from opal.synth.preview import Tile, draw_truth, make_contact_sheet, truth_heights

    tiles = []
    for path in clips:
        with open_clip(path) as clip:
            truth = clip.read_truth()
            heights = truth_heights(truth)
            picks = np.linspace(0, len(clip) - 1, min(per_clip, len(clip))).round().astype(int)
            faulty = [i for i, f in enumerate(truth.frames) if f.faults and "dust" not in f.faults[:1]]
            picks = np.unique(np.concatenate([picks, faulty[:per_clip]]).astype(int))
            for index in picks:
                frame = truth.frames[index]
                try:
                    image = clip.read_pair(int(index)).left
                except InputError as exc:  # a dropped or corrupt frame shows as such
                    image = np.zeros((clip.info.image_size[1], clip.info.image_size[0]), np.uint8)
                    cv2.putText(
                        image,
                        f"unreadable: code {getattr(exc, 'code', 20)}",
                        (40, 240),
                        cv2.FONT_HERSHEY_SIMPLEX,
                        1.0,
                        255,
                        2,
                    )
                tiles.append(
                    Tile(
                        f"{clip.info.name}  #{frame.frame}",
                        draw_truth(image, frame, heights, obstacle_height_m=config.classify.obstacle_height_m),
                    )
                )
    columns = per_clip if len(clips) > 1 else 4
    return make_contact_sheet(
        tiles,
        columns=columns,
        title="opal synth: left frames with truth boxes (green: obstacles > 3 cm, grey: pebbles)",
    )
