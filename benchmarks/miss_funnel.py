"""Where the detector loses a rock: the pixels of each counted true rock, stage by stage.

usage: .venv/bin/python benchmarks/miss_funnel.py CLIP [CLIP ...] [--set section.key=value ...] [--every 4]

For every counted rock (5 cm and more, or ``--heights-cm``; 0.3-2 m, at least half visible) in
every ``--every``-th frame, the pixels of its true box (the rock's and, in the box's corners, some
ground or sky: a share of 1 is not reachable) are followed through the stages:
  matched   SGBM gave a disparity (inside the ROI)
  textured  the camera image's RMS row gradient reaches stereo.min_gradient
  obst_tex  ... reaches stereo.obstacle_min_gradient (obstacle points need it)
  trusted   the WLS confidence reaches stereo.wls_min_confidence
  above     the point stands above the base line over the local ground
  kept      V-disparity kept it (an obstacle's column)
and whether a detection hit the rock (IoU 0.5). The table is the share of a rock's pixels left
after each stage, medians over the missed and over the hit rock-frames, and the stage where the
missed ones fell under the pixels a rock of the smallest area needs (cluster.min_area_m2; within
corridor.check_m a 3 cm dome's, as the detector asks). Run on
the development split only: this is a tool to find causes, never to read the test split's.

example: .venv/bin/python benchmarks/miss_funnel.py ~/.cache/opal/splits/dev/seed-10*
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

STAGES = ("matched", "textured", "obst_tex", "trusted", "above", "kept")


def box_pixels(box, shape):
    """The (u, v) pixels of a true box [x0, y0, x1, y1] inside an image of ``shape``."""
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    v, u = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
    h, w = shape
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    return u[inside], v[inside]


def funnel(detector, pair, frame, heights, rule):
    """Per counted rock of the frame: (id, height, distance, hit, counts per stage, needed pixels)."""
    from opal.app.scoring.matching import counted_rocks, match_frame
    from opal.ground import AttitudePrior, fit_ground
    from opal.obstacles import measure_points, near_face_m2, restore_tops, select_obstacle_points
    from opal.preprocess import preprocess_image, to_gray
    from opal.roi import select_roi
    from opal.stereo import faint_min_disparity_px, match_stereo, texture_strength

    s, geometry = detector.settings, detector.geometry
    result = detector.detect(pair.left, pair.right)
    hits = {rid for _, rid in match_frame([d.box_px for d in result.detections], frame, heights, rule).true_positives}
    gl, gr = (preprocess_image(i, config=s.preprocess) for i in (pair.left, pair.right))
    from opal.calibration import rectify_pair

    rl, rr = rectify_pair(gl, gr, detector.rectification)
    raw = cv2.remap(to_gray(pair.left), *detector.rectification.map_left, cv2.INTER_LINEAR)
    roi = select_roi(rl, config=s.roi)
    raw_match = detector.matcher.compute(rl[roi.top : roi.bottom], rr[roi.top : roi.bottom])
    stereo = match_stereo(
        rl,
        rr,
        raw,
        roi,
        detector.matcher,
        crop_before_matching=True,
        faint_min_disparity_px=faint_min_disparity_px(s.stereo, detector.geometry.focal_baseline),
        config=s.stereo,
    )
    fit = fit_ground(
        stereo.disparity,
        roi,
        geometry,
        prior=AttitudePrior(),
        nominal_height_m=float(detector.calibration.mount.height_m),
        min_confidence=s.stereo.wls_min_confidence,
        config=s.ground,
    )
    if fit.model is None:
        return [], stereo.noise_sigma_dn
    points = measure_points(
        stereo, fit.model, geometry, stereo_config=s.stereo, classify=s.classify, ground_config=s.ground
    )
    points = restore_tops(
        points, stereo, fit.model, geometry, stereo_config=s.stereo, classify=s.classify, ground_config=s.ground
    )
    near_px = geometry.focal_baseline / s.corridor.check_m  # as the detector's clustering stage
    kept = select_obstacle_points(
        points,
        stereo.disparity.disparity_px,
        geometry,
        classify=s.classify,
        cluster=s.cluster,
        ground_config=s.ground,
        near_disparity_px=near_px,
    )
    h, w = raw.shape
    full = np.full((h, w), np.nan, np.float32)
    full[roi.top : roi.bottom, roi.left : roi.right] = raw_match.disparity_px[:, roi.left : roi.right]
    conf = stereo.disparity.confidence
    strength = np.zeros((h, w), np.float32)
    strength[roi.top : roi.bottom] = texture_strength(raw[roi.top : roi.bottom], window_px=s.stereo.texture_window_px)
    above = np.zeros((h, w), bool)
    above[points.v_px[points.candidate], points.u_px[points.candidate]] = True
    kept_mask = np.zeros((h, w), bool)
    kept_mask[kept.v_px, kept.u_px] = True
    rows = []
    for rock in counted_rocks(frame, heights, rule):
        u, v = box_pixels(rock.box_px, full.shape)
        d = full[v, u]
        masks = [np.isfinite(d) & (d > 0)]
        masks.append(masks[-1] & (strength[v, u] >= s.stereo.min_gradient))
        masks.append(masks[-1] & (strength[v, u] >= s.stereo.obstacle_min_gradient))
        masks.append(masks[-1] & (conf[v, u] >= s.stereo.wls_min_confidence))
        masks.append(masks[-1] & above[v, u])
        masks.append(masks[-1] & kept_mask[v, u])
        dd = geometry.focal_baseline / max(rock.distance_m, 0.1)
        area = near_face_m2(s.cluster, s.classify) if dd >= near_px else s.cluster.min_area_m2
        needed = area * (dd / geometry.baseline_m) ** 2
        rows.append(
            (rock.id, heights[rock.id], rock.distance_m, rock.id in hits, [int(m.sum()) for m in masks], u.size, needed)
        )
    return rows, stereo.noise_sigma_dn


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("clips", nargs="+", type=Path)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--every", type=int, default=4, help="every n-th frame (default 4)")
    parser.add_argument(
        "--heights-cm",
        type=float,
        nargs=2,
        default=(5.0, float("inf")),
        metavar=("LOW", "HIGH"),
        help="the rocks followed: heights in [LOW, HIGH) cm (default 5 and more; 3 5: the small obstacles)",
    )
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from opal.app.config import load_config
    from opal.app.scoring.matching import CountRule
    from opal.clip import open_clip
    from opal.detector import Detector

    config = load_config(None, args.set)
    rule = CountRule(min_height_m=args.heights_cm[0] / 100, max_height_m=args.heights_cm[1] / 100)
    lost_at, missed_share, hit_share = Counter(), [], []
    for path in args.clips:
        with open_clip(path) as clip:
            truth = clip.read_truth()
            heights = {r.id: r.size_m[2] for r in truth.rocks}
            factors = truth.extra.get("factors", {}).get("rocks", {}) if truth.extra else {}
            detector = Detector(clip.calibration, config.detector_settings())
            by_frame = {f.frame: f for f in truth.frames}
            for index in range(0, len(clip), args.every):
                pair = clip.read_pair(index)
                rows, noise = funnel(detector, pair, by_frame[pair.frame], heights, rule)
                for rid, height, dist, hit, counts, total, needed in rows:
                    f = factors.get(str(rid), {})
                    shares = [c / max(total, 1) for c in counts]
                    (hit_share if hit else missed_share).append(shares)
                    stage = next((n for n, c in zip(STAGES, counts) if c < needed), "none")
                    if not hit:
                        lost_at[stage] += 1
                    print(
                        f"{path.name} f{pair.frame:3d} rock {rid:2d} {100 * height:4.0f} cm {dist:4.2f} m "
                        f"{'HIT ' if hit else 'miss'} {f.get('shape', '?'):8s} alb {f.get('albedo', 0):.2f} "
                        f"tex {f.get('texture_contrast', 0):.3f} noise {noise:.1f} need {needed:5.0f} px "
                        + " ".join(f"{n} {c:5d}" for n, c in zip(STAGES, counts))
                        + f" / {total}"
                    )
    for name, shares in (("missed", missed_share), ("hit", hit_share)):
        if shares:
            med = np.median(np.array(shares), axis=0)
            print(
                f"{name:6s} {len(shares):4d} rock-frames, median share left: "
                + " ".join(f"{n} {m:.2f}" for n, m in zip(STAGES, med))
            )
    print(
        "missed rock-frames by the stage where they fell under the smallest face's pixels (9 cm2; 5.5 within corridor.check_m):",
        dict(lost_at),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
