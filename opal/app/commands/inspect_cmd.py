"""``opal inspect``: check a clip and summarise it."""

from __future__ import annotations

import argparse

from tqdm import tqdm

from opal.app.config import Config
from opal.clip import open_clip
from opal.status import FrameError, InputError

EXAMPLE = """\
example:
  opal inspect clips/two_rocks_in_line --frames
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "inspect", parents=parents, help="check a clip (opal-clip/1) and summarise it",
        description="Read a clip's metadata, calibration and logs, and with --frames every "
                    "frame; list what is wrong. Exit 1 when any part is unusable.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", help="clip folder")
    parser.add_argument("--frames", action="store_true", help="also decode every frame")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Inspect the clip; return 1 when something in it is unusable."""
    problems = 0
    with open_clip(args.clip, limits=config.limits) as clip:
        info = clip.info
        w, h = info.image_size
        print(f"clip      {info.name}: {len(clip)} frames at {info.fps:g} fps, {w}x{h}, "
              f"{info.stereo.value}")
        duration = clip.times.t_s[-1] - clip.times.t_s[0] if len(clip) else 0.0
        print(f"time      {duration:.2f} s")
        cal = clip.calibration
        error = "" if cal.reprojection_error_px is None else f", RMS {cal.reprojection_error_px:.3f} px"
        print(f"camera    f = {cal.K_left[0, 0]:.1f} px, baseline {cal.baseline_m * 1000:.1f} mm, "
              f"height {cal.mount.height_m:.3f} m{error}")
        for name, reader in (("odometry.csv", clip.read_odometry), ("imu.csv", clip.read_imu),
                             ("truth.json", clip.read_truth)):
            if not clip.has(name):
                print(f"{name:<13} absent")
                continue
            try:
                value = reader()
            except InputError as exc:
                print(f"{name:<13} UNUSABLE: {exc}")
                problems += 1
                continue
            count = len(value.frames) if name == "truth.json" else value.t_s.size
            print(f"{name:<13} {count} rows")
        if args.frames:
            bad = 0
            for frame, _, pair in tqdm(clip.iter_pairs(), total=len(clip), desc="frames", unit="fr",
                                       leave=False):
                if isinstance(pair, FrameError):
                    bad += 1
                    print(f"frame {frame}: code {int(pair.code)}: {pair}")
            print(f"frames    {len(clip) - bad} readable, {bad} unreadable")
            problems += bad > 0
    return 1 if problems else 0
