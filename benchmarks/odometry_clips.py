"""The pose and the closest rock of opal run against a clip's truth (issue 23), and a clip cut mid-walk.

Usage: .venv/bin/python benchmarks/odometry_clips.py CLIP [CLIP ...] [--cut 5] [--log-offset-s S]
       [--set section.key=value ...] [--out DIR]

Each clip goes through ``run_clip`` (what ``opal run`` does; the report is written to
DIR/NAME.jsonl). Printed per clip:
- heading: the report's pose yaw against truth.json's (degrees; median, worst, and the share of
  frames inside the reported 2 sigma);
- closest: the reported closest rock's lateral offset against its truth rock's (the per-frame
  truth rock nearest to it in distance and lateral offset, within 0.3 m) while it is in view:
  the median and worst error, and the frames of the wrong sign where the truth is over 5 cm off
  the path's centre;
- with ``--cut K``: the clip cut to begin at frame K (frames, log rows and truth from its time on,
  tests/helpers.py ``cut_clip``: a recording begun mid-walk) is run too; after its first 3 frames
  its frames are compared with the full clip's: the believed tracks a frame, and the closest
  rock's truth rock and distance.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.append(str(Path(__file__).resolve().parents[1]))  # tests.helpers (cut_clip); the packages come first

from opal.app.config import load_config  # noqa: E402
from opal.app.runtime import run_clip  # noqa: E402
from opal.clip import read_truth  # noqa: E402
from vocab.frames import yaw_of  # noqa: E402

MATCH_M = 0.3  # a reported closest rock farther than this from every truth rock is no rock
SIDE_M = 0.05  # the sign of a lateral offset smaller than this is not judged


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def _truth_rock(report: dict, frame) -> tuple[int | None, float | None]:
    """The truth rock the report's closest is (id and its lateral offset), or (None, None)."""
    closest = report["closest"]
    if closest is None:
        return None, None
    best, best_gap = (None, None), MATCH_M
    for rock in frame.rocks:
        if rock.distance_m is None or rock.lateral_m is None:
            continue
        gap = math.hypot(rock.distance_m - closest["distance_m"], rock.lateral_m - closest["lateral_m"])
        if gap < best_gap:
            best, best_gap = (rock.id, rock.lateral_m), gap
    return best


def score_run(lines: list[dict], truth) -> dict[str, float]:
    """Heading and closest-rock figures of one run's report against the truth."""
    heading, inside, lateral, wrong = [], [], [], 0
    for report, frame in zip(lines, truth.frames):
        error = yaw_of(_pose_matrix(report["pose"])) - yaw_of(frame.T_world_rover)
        error = (error + math.pi) % (2 * math.pi) - math.pi
        heading.append(abs(error))
        sigma = report["pose"].get("yaw_sigma_rad")
        if sigma is not None and frame.frame > 0:
            inside.append(abs(error) <= 2 * sigma)
        closest = report["closest"]
        if closest is None or not closest["in_view"]:
            continue
        rock_id, true_lateral = _truth_rock(report, frame)
        if rock_id is None:
            continue
        lateral.append(abs(closest["lateral_m"] - true_lateral))
        wrong += abs(true_lateral) > SIDE_M and np.sign(closest["lateral_m"]) != np.sign(true_lateral)
    told, told_wrong = _tracks_told(lines, truth)
    return {
        "heading_median_deg": math.degrees(float(np.median(heading))),
        "heading_worst_deg": math.degrees(max(heading)),
        "heading_inside_2sigma": float(np.mean(inside)) if inside else float("nan"),
        "lateral_frames": len(lateral),
        "lateral_median_m": float(np.median(lateral)) if lateral else float("nan"),
        "lateral_worst_m": max(lateral) if lateral else float("nan"),
        "wrong_side_frames": int(wrong),
        "told_count": len(told),
        "told_median_m": float(np.median(told)) if told else float("nan"),
        "told_worst_m": max(told) if told else float("nan"),
        "told_wrong_side": told_wrong,
    }


def _tracks_told(lines: list[dict], truth) -> tuple[list[float], int]:
    """Every obstacle in view against the believed track nearest it (the rover frame now, from the
    report's pose): lateral errors, and how many were of the wrong sign (truth over 5 cm off)."""
    tall = {r.id for r in truth.rocks if r.size_m[2] > 0.03}
    errors, wrong = [], 0
    for report, frame in zip(lines, truth.frames):
        pose = _pose_matrix(report["pose"])
        believed = [t for t in report["tracks"] if t["state"] != "tentative"]
        if not believed:
            continue
        world = np.array([t["position_m"] for t in believed])
        rover = (world[:, :2] - pose[:2, 3]) @ pose[:2, :2]
        for rock in frame.rocks:
            if rock.id not in tall or rock.box_px is None or rock.lateral_m is None:
                continue
            gaps = np.hypot(rover[:, 0] - rock.distance_m, rover[:, 1] - rock.lateral_m)
            nearest = int(np.argmin(gaps))
            if gaps[nearest] > MATCH_M:
                continue
            errors.append(abs(float(rover[nearest, 1]) - rock.lateral_m))
            wrong += abs(rock.lateral_m) > SIDE_M and np.sign(rover[nearest, 1]) != np.sign(rock.lateral_m)
    return errors, int(wrong)


def _pose_matrix(pose: dict) -> np.ndarray:
    c, s = math.cos(pose["yaw_rad"]), math.sin(pose["yaw_rad"])
    return np.array([[c, -s, 0, pose["x_m"]], [s, c, 0, pose["y_m"]], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def compare_cut(full: list[dict], cut: list[dict], truth_full, truth_cut, first: int) -> dict[str, float]:
    """After the cut's first 3 frames: frames with the same believed-track count and the same closest rock."""
    same_count = same_closest = frames = 0
    distance = []
    for k in range(3, len(cut)):
        a, b = full[first + k], cut[k]
        frames += 1
        believed = [sum(t["state"] != "tentative" for t in r["tracks"]) for r in (a, b)]
        same_count += believed[0] == believed[1]
        ids = _truth_rock(a, truth_full.frames[first + k])[0], _truth_rock(b, truth_cut.frames[k])[0]
        same_closest += ids[0] == ids[1] and (a["closest"] is None) == (b["closest"] is None)
        if a["closest"] is not None and b["closest"] is not None:
            distance.append(abs(a["closest"]["distance_m"] - b["closest"]["distance_m"]))
    ids_full = {t["id"] for r in full[first + 3 :] for t in r["tracks"] if t["state"] != "tentative"}
    ids_cut = {t["id"] for r in cut[3:] for t in r["tracks"] if t["state"] != "tentative"}
    return {
        "frames": frames,
        "same_believed_count": same_count,
        "same_closest": same_closest,
        "closest_distance_diff_worst_m": max(distance) if distance else float("nan"),
        "believed_ids_full": len(ids_full),
        "believed_ids_cut": len(ids_cut),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="+", type=Path)
    parser.add_argument("--cut", type=int, help="also run each clip cut to begin at this frame")
    parser.add_argument("--log-offset-s", type=float, default=0.0)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--out", type=Path, default=Path(tempfile.mkdtemp(prefix="odometry-clips-")))
    args = parser.parse_args()
    config = load_config(None, args.overrides)
    args.out.mkdir(parents=True, exist_ok=True)
    for clip in args.clips:
        report = args.out / f"{clip.name}.jsonl"
        offset = {"log_offset_s": args.log_offset_s} if args.log_offset_s else {}
        run_clip(clip, config, report, **offset)
        truth = read_truth(clip / "truth.json")
        lines = _lines(report)
        score = score_run(lines, truth)
        codes = {c: sum(r["code"] == c for r in lines) for c in sorted({r["code"] for r in lines})}
        print(
            f"{clip.name}: {len(lines)} frames, codes {codes}, gyro bias (deg/s) "
            f"{[round(math.degrees(v), 3) for v in truth.extra.get('gyro_bias_rad_s', [])]}"
        )
        print(
            f"  heading error: median {score['heading_median_deg']:.2f} deg, worst {score['heading_worst_deg']:.2f}, "
            f"inside 2 sigma {100 * score['heading_inside_2sigma']:.0f}% of frames"
        )
        print(
            f"  closest in view: lateral error median {100 * score['lateral_median_m']:.1f} cm, worst "
            f"{100 * score['lateral_worst_m']:.1f} cm over {score['lateral_frames']} frames; wrong side "
            f"(truth over {100 * SIDE_M:.0f} cm off) {score['wrong_side_frames']} frames"
        )
        print(
            f"  every obstacle in view, its nearest believed track: lateral error median "
            f"{100 * score['told_median_m']:.1f} cm, worst {100 * score['told_worst_m']:.1f} cm over "
            f"{score['told_count']} rock-frames; wrong side {score['told_wrong_side']}"
        )
        if args.cut:
            from tests.helpers import cut_clip

            cut_path = args.out / f"{clip.name}-cut{args.cut}"
            shutil.rmtree(cut_path, ignore_errors=True)
            cut_clip(clip, cut_path, args.cut)
            run_clip(cut_path, config, args.out / f"{clip.name}-cut{args.cut}.jsonl", **offset)
            cut_lines = _lines(args.out / f"{clip.name}-cut{args.cut}.jsonl")
            compared = compare_cut(lines, cut_lines, truth, read_truth(cut_path / "truth.json"), args.cut)
            print(
                f"  cut at frame {args.cut} (mid-walk): of {compared['frames']} frames after its first 3, "
                f"{compared['same_believed_count']} the same believed-track count, {compared['same_closest']} "
                f"the same closest rock (distance within {100 * compared['closest_distance_diff_worst_m']:.1f} cm); "
                f"believed track ids {compared['believed_ids_cut']} (full clip over those frames "
                f"{compared['believed_ids_full']})"
            )
    print(f"reports in {args.out}")


if __name__ == "__main__":
    main()
