"""``opal inspect``: check a clip or a ROS bag and summarise it."""

from __future__ import annotations

import argparse
from pathlib import Path

from opal.app.config import Config
from opal.app.source import BAG_HELP, add_bag_arguments, open_source, with_bag_topics
from opal.clip import StereoLayout
from opal.status import FrameError, InputError

EXAMPLE = """\
example:
  opal inspect clips/two_rocks_in_line --frames
  opal inspect walk.mcap                          # a ROS bag: its topics and which ones OPAL would use
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "inspect",
        parents=parents,
        help="check a clip (opal-clip/1) or a ROS bag and summarise it",
        description="Read a clip's metadata, calibration and logs, and with --frames every frame; list "
        "what is wrong (images that frames.csv does not list, too). For a ROS bag: its topics "
        "with types, counts and rates, the ones OPAL would use, and the left/right images "
        "left unpaired. Exit 1 when any part is unusable.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clip", help=f"clip folder, or {BAG_HELP}")
    parser.add_argument("--frames", action="store_true", help="also decode every frame")
    add_bag_arguments(parser)
    parser.set_defaults(run=run)


def unlisted_images(clip) -> str | None:
    """What a clip folder holds beyond frames.csv: images of frames it does not list.

    Returns:
        One line saying how many and which, or None when every image is listed.
    """
    listed = {int(f) for f in clip.times.frame}
    if clip.info.stereo is StereoLayout.PAIRS:
        found = {}
        for side in ("left", "right"):
            for file in (clip.path / side).glob("*.png"):
                if file.stem.isdigit() and int(file.stem) not in listed:
                    found.setdefault(int(file.stem), []).append(side)
        extra = sorted(found)
        kind = "image pairs"
    else:
        import cv2

        video = cv2.VideoCapture(str(clip.path / "stereo.mp4"))
        count = int(video.get(cv2.CAP_PROP_FRAME_COUNT)) if video.isOpened() else 0
        video.release()
        extra = [i for i in range(count) if i not in listed]
        kind = "video frames"
    if not extra:
        return None
    shown = ", ".join(map(str, extra[:8])) + (", ..." if len(extra) > 8 else "")
    return (
        f"frames.csv lists {len(listed)} frames; {len(extra)} more {kind} are not in it ({shown}): they are never read"
    )


def _print_bag(bag) -> None:
    print(f"{'topic':<36} {'type':<33} {'count':>6} {'rate':>9}   used as")
    for topic in bag.topics:
        rate = f"{topic.rate_hz:.2f} Hz" if topic.rate_hz is not None else "-"
        print(f"{topic.name:<36} {topic.msgtype:<33} {topic.count:>6} {rate:>9}   {topic.role or '-'}")
    if not bag.choice.stereo:
        print(
            f"pairs     {len(bag) - bag.unpaired['left'] - bag.unpaired['right']} left/right pairs by header stamp "
            f"within {1000 * bag.tolerance_s:.1f} ms (bag.pair_tolerance {bag.options.config.pair_tolerance:g} of the "
            f"{1000 * bag.interval_s:.1f} ms frame interval); unpaired: {bag.unpaired['left']} left, "
            f"{bag.unpaired['right']} right (each a frame of code 20)"
        )
    source = (
        "--calibration" if bag.options.calibration is not None else f"{bag.choice.left_info} + {bag.choice.right_info}"
    )
    print(
        f"calibration from {source}; mount from "
        f"{'--calibration' if bag.options.calibration is not None else 'the config (camera.height_m, pitch_rad, roll_rad)'}"
    )
    for note in bag.notes:
        print(f"note      {note}")


def run(args: argparse.Namespace, config: Config) -> int:
    """Inspect the clip; return 1 when something in it is unusable."""
    from opal.app.progress import progress_bar

    problems = 0
    config = with_bag_topics(config, args)
    with open_source(Path(args.clip), config, calibration=args.calibration) as clip:
        is_bag = hasattr(clip, "topics")
        info = clip.info
        w, h = info.image_size
        kind = "bag " if is_bag else "clip"
        print(f"{kind}      {info.name}: {len(clip)} frames at {info.fps:g} fps, {w}x{h}, {info.stereo.value}")
        if is_bag:
            _print_bag(clip)
            problems += clip.unpaired["left"] + clip.unpaired["right"] > 0
        else:
            unlisted = unlisted_images(clip)
            if unlisted:
                print(f"frames.csv {unlisted}")
                problems += 1
        duration = clip.times.t_s[-1] - clip.times.t_s[0] if len(clip) else 0.0
        print(f"time      {duration:.2f} s")
        cal = clip.calibration
        error = "" if cal.reprojection_error_px is None else f", RMS {cal.reprojection_error_px:.3f} px"
        print(
            f"camera    f = {cal.K_left[0, 0]:.1f} px, baseline {cal.baseline_m * 1000:.1f} mm, "
            f"height {cal.mount.height_m:.3f} m{error}"
        )
        for name, reader in (
            ("odometry.csv", clip.read_odometry),
            ("imu.csv", clip.read_imu),
            ("truth.json", clip.read_truth),
        ):
            label = {"odometry.csv": "legs", "imu.csv": "imu", "truth.json": "truth"}[name] if is_bag else name
            if not clip.has(name):
                print(f"{label:<13} absent")
                continue
            try:
                value = reader()
            except InputError as exc:
                print(f"{label:<13} UNUSABLE: {exc}")
                problems += 1
                continue
            count = len(value.frames) if name == "truth.json" else value.t_s.size
            print(f"{label:<13} {count} rows")
        if args.frames:
            bad = 0
            bar, progress = progress_bar("frames", False)
            with bar:
                for done, (frame, _, pair) in enumerate(clip.iter_pairs(), start=1):
                    progress(done, len(clip))
                    if isinstance(pair, FrameError):
                        bad += 1
                        print(f"frame {frame}: code {int(pair.code)}: {pair}")
            print(f"frames    {len(clip) - bad} readable, {bad} unreadable")
            problems += bad > 0
    return 1 if problems else 0
