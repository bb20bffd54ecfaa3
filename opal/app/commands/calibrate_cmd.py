"""``opal calibrate``: stereo calibration from chessboard views (OPAL-FUN-01)."""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

import cv2

from opal.app.config import Config
from opal.calibration import Mount, calibrate_chessboard, save_calibration
from opal.status import InputError

EXAMPLE = """\
example:
  opal synth chessboard --out boards          # 12 rendered views of a 9x6 board, 25 mm squares
  opal calibrate --left 'boards/left/*.png' --right 'boards/right/*.png' \\
      --board 9x6 --square-m 0.025 --out calibration.yaml
"""

MAX_RMS_PX = 0.2  # OPAL-FUN-01


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "calibrate",
        parents=parents,
        help="calibrate the stereo pair from chessboard views",
        description="Find a chessboard's inner corners in matching left/right views (sorted by "
        "file name), calibrate each camera and then the pair with OpenCV, and write "
        f"calibration.yaml. Refuses when the RMS reprojection error exceeds {MAX_RMS_PX} px "
        "(OPAL-FUN-01) unless --force. The mount (height, pitch, roll) comes from the "
        "config's camera section.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--left", required=True, metavar="GLOB", help="left views, e.g. 'left/*.png'")
    parser.add_argument("--right", required=True, metavar="GLOB", help="right views, same count and order")
    parser.add_argument("--board", required=True, metavar="COLSxROWS", help="inner corners, e.g. 9x6")
    parser.add_argument("--square-m", required=True, type=float, help="side of one square in metres")
    parser.add_argument("--out", required=True, type=Path, help="calibration.yaml to write")
    parser.add_argument("--force", action="store_true", help=f"write even when the RMS exceeds {MAX_RMS_PX} px")
    parser.set_defaults(run=run)


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError("--board", f"must be COLSxROWS of inner corners, e.g. 9x6; got {text!r}") from None
    if cols < 2 or rows < 2:
        raise InputError("--board", f"needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def _read(path: str):
    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(path, "cannot be read as an image")
    return image


def run(args: argparse.Namespace, config: Config) -> int:
    """Calibrate; exit 1 when the calibration is refused."""
    board = _board(args.board)
    if not args.square_m > 0:
        raise InputError("--square-m", f"must be > 0, got {args.square_m}")
    lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
    if not lefts:
        raise InputError(args.left, "no file matches")
    if len(lefts) != len(rights):
        raise InputError(args.right, f"{len(rights)} files match, but {len(lefts)} left views do")
    pairs = [(_read(a), _read(b)) for a, b in zip(lefts, rights)]
    camera = config.camera
    mount = Mount(height_m=camera.height_m, pitch_rad=camera.pitch_rad, roll_rad=camera.roll_rad)
    try:
        result = calibrate_chessboard(pairs, board=board, square_m=args.square_m, mount=mount)
    except ValueError as exc:
        raise InputError(args.left, str(exc)) from None
    c = result.calibration
    for index in result.views_rejected:
        print(f"skipped   {Path(lefts[index]).name} / {Path(rights[index]).name}: board not found in both")
    print(f"views     {result.views_used} used of {len(pairs)}")
    print(f"focal     left {c.K_left[0, 0]:.2f} px, right {c.K_right[0, 0]:.2f} px")
    print(f"baseline  {1000 * c.baseline_m:.2f} mm")
    print(f"RMS       {result.rms_px:.3f} px (limit {MAX_RMS_PX})")
    if result.rms_px > MAX_RMS_PX and not args.force:
        print(
            f"opal calibrate: refused: RMS reprojection error {result.rms_px:.3f} px exceeds {MAX_RMS_PX} px "
            "(OPAL-FUN-01); retake blurred or badly lit views, or pass --force"
        )
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_calibration(c, args.out)
    print(f"wrote     {args.out}")
    return 0
