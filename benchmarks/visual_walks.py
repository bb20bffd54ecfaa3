"""Randomized walks of 3 m with turns, rendered and run through ``opal run``: the heading with the camera's turn.

Usage: .venv/bin/python benchmarks/visual_walks.py --out DIR [--walks 30] [--seed 0] [--jobs 2]
       [--bias-deg-s 0.5] [--set section.key=value ...]

Each walk is ``benchmarks/odometry_walks.py``'s (the same plan for the same seed: 3 m in 3-5
pieces bending at up to 1 /m, turns on the spot of 15-90 degrees between some; walking from its
first frame; gyro bias uniform in +-0.5 deg/s per axis; slip 0-15% a step) through a scene of
the randomized family (``opal synth randomized``'s look, terrain and rocks for the same seed:
any sun, sky, albedo and texture), rendered to DIR/walk-SEED (kept: a walk already rendered is
not rendered again). Each clip then goes through ``run_clip`` (what ``opal run`` does), and its
logs alone through the odometry (legs and gyro, no camera) for the same frames. Printed: the
heading error at the walk's end (median, 90%, worst), the share of frames inside the reported 2
sigma, and the frames whose turn was measured, each for both.

The walks' scenes are drawn by the randomized family's generator from the walk's seed, which is
not one of the frozen split's seeds (benchmarks/splits.py: 1000-1023 and 5000-5047) by default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from odometry_walks import WALK_M, random_plan  # noqa: E402

from opal.app.config import load_config  # noqa: E402
from opal.app.runtime import open_odometry, run_clip  # noqa: E402
from opal.clip import open_clip  # noqa: E402
from vocab.frames import yaw_of  # noqa: E402


def walk_synth(config, bias_deg_s: float):
    """The synth settings of odometry_walks.py's walks: no standstill, a uniform bias, slip 0-15%."""
    return dataclasses.replace(
        config.synth,
        stand_s=0.0,
        gyro_bias_rad_s=math.radians(bias_deg_s),
        gyro_bias_uniform=True,
        slip_mean=0.075,
        slip_std=0.045,
        slip_max=0.15,
    )


def render_walk(seed: int, out: Path, bias_deg_s: float, overrides: list[str]) -> Path:
    """Render walk ``seed`` into ``out`` (kept when it is already there)."""
    from opal.synth import generate
    from opal.synth.randomized import randomized

    if (out / "truth.json").exists():
        return out
    config = load_config(None, overrides)
    plan = tuple(random_plan(np.random.default_rng(seed)))
    scene = randomized(np.random.default_rng(seed))

    def walk_scenario(name: str, scenario_seed: int):  # the scene of the family, the walk's plan
        return dataclasses.replace(scene, name="walk", description=f"{scene.description}; walk {seed}", plan=plan)

    generate.scenario_for_seed = walk_scenario  # synthesize_clip draws its scenario through it
    generate.synthesize_clip(
        "randomized",
        out,
        generate.SynthSettings(seed=seed),
        camera=config.camera,
        synth=walk_synth(config, bias_deg_s),
        zones=config.zones,
        obstacle_height_m=config.classify.obstacle_height_m,
        overwrite=True,
    )
    return out


def score_walk(clip_path: Path, overrides: list[str]) -> dict:
    """Heading errors a frame, with the camera's turn (run_clip) and with the legs and gyro alone."""
    config = load_config(None, overrides)
    report_path = clip_path / "walk-report.jsonl"
    run_clip(clip_path, config, report_path)
    lines = [json.loads(line) for line in report_path.read_text().splitlines()]
    with open_clip(clip_path) as clip:
        truth = {f.frame: f for f in clip.read_truth().frames}
        odometry = open_odometry(clip, dataclasses.replace(config))
        legs_only = [odometry.pose_at(float(t)) for t in clip.times.t_s]
    walked = [frame for frame in truth.values()]
    # the walk's end: the last frame before the rover stands (the plan's end)
    positions = np.array([f.T_world_rover[:2, 3] for f in walked])
    yaws = np.array([yaw_of(f.T_world_rover) for f in walked])
    moving = np.flatnonzero(
        (np.linalg.norm(np.diff(positions, axis=0), axis=1) > 1e-4) | (np.abs(np.diff(yaws)) > 1e-4)
    )
    end = int(moving[-1]) + 1 if moving.size else len(walked) - 1
    seen, alone = [], []
    for line, pose in zip(lines, legs_only):
        frame = truth[line["frame"]]
        if line["frame"] > end:
            break
        true_yaw = yaw_of(frame.T_world_rover)
        seen.append((_wrap(line["pose"]["yaw_rad"] - true_yaw), line["pose"].get("yaw_sigma_rad") or 0.0))
        alone.append((_wrap(yaw_of(pose.pose.T_world_rover) - true_yaw), pose.heading_sigma_rad))
    return {"clip": clip_path.name, "seen": seen, "alone": alone, "codes": [line["code"] for line in lines]}


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _one(seed: int, out: Path, bias_deg_s: float, overrides: list[str]) -> dict:
    return score_walk(render_walk(seed, out / f"walk-{seed}", bias_deg_s, overrides), overrides)


def _summary(name: str, results: list[dict], key: str) -> str:
    end = np.degrees([abs(r[key][-1][0]) for r in results])
    inside = np.concatenate([[abs(e) <= 2 * s for e, s in r[key][1:]] for r in results])
    return (
        f"{name}: heading error at the walk's end median {np.median(end):.2f} deg, 90% {np.percentile(end, 90):.2f}, "
        f"worst {end.max():.2f} (over 2 deg {np.sum(end > 2)}, over 5 deg {np.sum(end > 5)} of {end.size}); "
        f"inside 2 sigma {100 * inside.mean():.1f}% of {inside.size} frames"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="example: .venv/bin/python benchmarks/visual_walks.py --out ~/.cache/opal/walks --walks 30 --jobs 2",
    )
    parser.add_argument("--out", type=Path, required=True, help="where the walks are rendered (and kept)")
    parser.add_argument("--walks", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0, help="walk seeds seed*1000 + 0..walks-1")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--bias-deg-s", type=float, default=0.5)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    args = parser.parse_args()
    seeds = [args.seed * 1000 + k for k in range(args.walks)]
    args.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(_one, seed, args.out, args.bias_deg_s, args.overrides) for seed in seeds]
        results = []
        for k, future in enumerate(futures, start=1):
            results.append(future.result())
            r = results[-1]
            counted = sum(code == 0 for code in r["codes"])
            print(
                f"[{k}/{len(seeds)}] {r['clip']}: end heading error {math.degrees(r['seen'][-1][0]):+.2f} deg "
                f"(legs and gyro alone {math.degrees(r['alone'][-1][0]):+.2f}), {len(r['codes'])} frames, "
                f"{counted} ok",
                flush=True,
            )
    print(
        f"{len(results)} walks of {WALK_M} m with turns, no standstill, gyro bias uniform in +-{args.bias_deg_s} deg/s"
    )
    print(_summary("with the camera's turn (opal run)", results, "seen"))
    print(_summary("legs and gyro alone", results, "alone"))


if __name__ == "__main__":
    main()
