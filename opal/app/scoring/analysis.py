"""Track-quality analysis of a run against the truth: detection, distance, tracking, safety, glitches."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from opal.app.config import Config
from opal.app.report import FrameReport, report_file
from opal.app.scoring.bands import DISTANCE_BANDS, Band, band_of
from opal.app.scoring.matching import CountRule, counted_rocks, match_frame
from opal.app.scoring.tracks import FrameBoxes, tracking_metrics
from opal.clip import Truth
from opal.cloud import stereo_sigma_m
from opal.cluster import box_iou
from vocab.zones import Zone

ZONES = tuple(z.value for z in Zone if z is not Zone.UNKNOWN)  # least to most severe
SEVERITY = {z: i for i, z in enumerate(ZONES)}


UNSCORED_COLOUR = "tab:purple"  # detections neither scored right nor wrong (CountRule leaves the rock out)


def is_unsafe(true_zone: str, reported_zone: str) -> bool:
    """Whether a frame's report was less severe than its truth (``unknown`` is not: the rover waits)."""
    return reported_zone in SEVERITY and SEVERITY[reported_zone] < SEVERITY[true_zone]


def is_false_stop(true_zone: str, reported_zone: str) -> bool:
    """Whether a frame's report stopped the rover (stop, danger or blind) on a truly clear path."""
    return true_zone == Zone.CLEAR.value and reported_zone in SEVERITY and SEVERITY[reported_zone] > 0


CELL_M = 0.15  # NASA Lunar Autonomy Challenge map cells
HEIGHT_OK_M = 0.05


def read_map(path: str | Path) -> dict[str, Any] | None:
    """The reconstruct folder's map.json, or None for a bare report."""
    path = Path(path)
    map_path = path / "map.json" if path.is_dir() else path.with_name("map.json")
    return json.loads(map_path.read_text(encoding="utf-8")) if map_path.is_file() else None


def score_map(mapped: dict[str, Any], truth: Truth, *, obstacle_height_m: float) -> dict[str, Any]:
    """The rock map scored like the Lunar Autonomy Challenge's: 15 cm cells near the path.

    A cell is a rock cell when a rock's footprint covers its centre (true: the rock's box at its
    yaw; mapped: a disc of its larger size about the measured centre); its height is the
    rock's. Scored over the cells within 1.5 m of the path: rock-cell F1, and the share of the
    cells that either calls a rock whose height error is under 5 cm. Plus each true rock's
    centre and height error against the nearest mapped rock.
    """
    path = np.array([f.T_world_rover[:2, 3] for f in truth.frames])
    lo, hi = path.min(axis=0) - 1.5, path.max(axis=0) + 2.5
    xs = np.arange(lo[0], hi[0], CELL_M) + CELL_M / 2
    ys = np.arange(lo[1], hi[1], CELL_M) + CELL_M / 2
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    near_path = np.min(np.hypot(gx[..., None] - path[:, 0], gy[..., None] - path[:, 1]), axis=-1) <= 1.5
    true_h = np.zeros(gx.shape)
    obstacles = [r for r in truth.rocks if r.size_m[2] > obstacle_height_m and r.center_m is not None]
    for rock in obstacles:
        c, s_ = np.cos(rock.yaw_rad), np.sin(rock.yaw_rad)
        dx, dy = gx - rock.center_m[0], gy - rock.center_m[1]
        along, across = c * dx + s_ * dy, -s_ * dx + c * dy
        inside = (np.abs(along) <= rock.size_m[1] / 2) & (np.abs(across) <= rock.size_m[0] / 2)
        true_h = np.where(inside, np.maximum(true_h, rock.size_m[2]), true_h)
    mapped_h = np.zeros(gx.shape)
    for rock in mapped["rocks"]:
        diameter = max(rock["size_m"][0], rock["size_m"][1])  # width, and the length prior
        inside = np.hypot(gx - rock["center_m"][0], gy - rock["center_m"][1]) <= diameter / 2
        mapped_h = np.where(inside, np.maximum(mapped_h, rock["height_m"]), mapped_h)
    t, m = (true_h > 0) & near_path, (mapped_h > 0) & near_path
    tp, fp, fn = int((t & m).sum()), int((m & ~t).sum()), int((t & ~m).sum())
    either = t | m
    rocks = []
    for rock in obstacles:
        if not mapped["rocks"]:
            break
        found = min(
            mapped["rocks"],
            key=lambda r: np.hypot(r["center_m"][0] - rock.center_m[0], r["center_m"][1] - rock.center_m[1]),
        )
        error = float(np.hypot(found["center_m"][0] - rock.center_m[0], found["center_m"][1] - rock.center_m[1]))
        if error <= 0.5:
            rocks.append(
                {
                    "id": rock.id,
                    "track_id": found["id"],
                    "centre_error_m": error,
                    "height_error_m": float(found["height_m"] - rock.size_m[2]),
                }
            )
    return {
        "cell_m": CELL_M,
        "rock_cells_true": int(t.sum()),
        "rock_cells_mapped": int(m.sum()),
        "rock_cell_f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0,
        "height_ok_share": float((np.abs(true_h - mapped_h)[either] < HEIGHT_OK_M).mean()) if either.any() else 1.0,
        "rocks": rocks,
    }


def run_clip_name(path: str | Path) -> str | None:
    """The name of the clip a run was made of, as its checkpoint (or map.json) records it."""
    report = report_file(path)
    for source, get in (
        (report.with_name(report.name + ".state.json"), lambda d: d["extra"]["clip"]["name"]),
        (report.with_name("map.json"), lambda d: d["clip_name"]),
    ):
        try:
            return str(get(json.loads(source.read_text(encoding="utf-8"))))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def truth_clip_name(truth_path: str | Path) -> str | None:
    """The name of the clip a truth.json belongs to: the clip.yaml beside it, if any."""
    import yaml

    try:
        return str(yaml.safe_load((Path(truth_path).parent / "clip.yaml").read_text(encoding="utf-8"))["name"])
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError):
        return None


def check_truth_of_run(
    reports: list[FrameReport], truth: Truth, *, run_clip: str | None, truth_clip: str | None
) -> str | None:
    """Why the truth is not of this run, or None when it is.

    Why the truth is not of this run, or None when it is: the clips' names (where both are
    known), the number of frames, and each frame's time.
    """
    if run_clip is not None and truth_clip is not None and run_clip != truth_clip:
        return f"the run is of clip {run_clip!r}, the truth of clip {truth_clip!r}"
    if len(reports) != len(truth.frames):
        return f"the run has {len(reports)} frames, the truth {len(truth.frames)}"
    times = {f.frame: f.t_s for f in truth.frames}
    for report in reports:
        t_s = times.get(report.frame)
        if t_s is None:
            return f"the run's frame {report.frame} is not in the truth"
        if abs(t_s - float(report.t_s)) > 1e-6:
            return f"frame {report.frame} is at {report.t_s} s in the run, {t_s} s in the truth"
    return None


def analyze(reports: list[FrameReport], truth: Truth, config: Config) -> dict[str, Any]:
    """Every metric of a run, as JSON-ready data."""
    rule = CountRule()
    heights = {r.id: r.size_m[2] for r in truth.rocks}
    by_frame = {f.frame: f for f in truth.frames}
    counts = {(lo, hi): [0, 0, 0] for _, lo, hi in DISTANCE_BANDS}  # tp, fp, fn by the true or reported distance
    errors, frames_boxes, glitch_false, glitch_reported = [], [], 0, 0
    k, floor = config.stereo_error.k_px, config.stereo_error.point_sigma_m
    fb = config.camera.focal_px * config.camera.baseline_m
    confusion = np.zeros((len(ZONES) + 1, len(ZONES) + 1), dtype=int)  # truth x reported (+ unknown)
    closest_errors, timeline = [], []
    for report in reports:
        frame = by_frame.get(report.frame)
        if frame is None:
            continue
        boxes = np.array([d.box_px for d in report.detections], float).reshape(-1, 4)
        match = match_frame(boxes, frame, heights, rule)
        distances = {r.id: r.distance_m for r in frame.rocks}
        for i, rock_id in match.true_positives:
            d = report.detections[i]
            band = band_of(distances[rock_id])
            if band:
                counts[band[1:]][0] += 1
            error = d.distance_m - distances[rock_id]
            sigma = float(stereo_sigma_m(distances[rock_id], fb, k_px=k, point_sigma_m=floor))
            errors.append((distances[rock_id], error, abs(error) <= 2 * sigma))
        for i in match.false_positives:
            band = band_of(report.detections[i].distance_m)
            if band:
                counts[band[1:]][1] += 1
        for rock_id in match.missed:
            band = band_of(distances[rock_id])
            if band:
                counts[band[1:]][2] += 1
        if "sky_glitch" in frame.faults:
            glitch_false += len(match.false_positives)
            glitch_reported += _closest_is_no_rock(report, frame, heights)
        counted = counted_rocks(frame, heights, rule, hidden_too=True)
        believed = {t.id for t in report.tracks if t.state != "tentative"}
        tracked = [d for d in report.detections if d.track_id in believed]
        if tracked and counted:
            overlap = box_iou(
                np.array([d.box_px for d in tracked], float), np.array([r.box_px for r in counted], float)
            )
        for i, d in enumerate(tracked):
            best = int(np.argmax(overlap[i])) if counted else -1
            rock = counted[best].id if counted and overlap[i, best] >= rule.iou else None
            timeline.append([report.frame, d.track_id, rock])
        frames_boxes.append(
            FrameBoxes(
                np.array([r.id for r in counted], int),
                np.array([r.box_px for r in counted], float).reshape(-1, 4),
                np.array([d.track_id for d in tracked], int),
                np.array([d.box_px for d in tracked], float).reshape(-1, 4),
            )
        )
        reported_zone = report.zone
        confusion[SEVERITY[frame.zone], SEVERITY.get(reported_zone, len(ZONES))] += 1
        if frame.closest is not None and report.closest is not None:
            closest_errors.append(report.closest.distance_m - frame.closest.distance_m)
    return {
        "frames": len(reports),
        "detection": _detection_metrics(counts),
        "distance": _distance_metrics(errors, closest_errors),
        # a run without tracking (opal run --no-tracking) has no track ids: no tracking metrics
        "tracking": tracking_metrics(frames_boxes) if any(len(f.tracker_ids) for f in frames_boxes) else {},
        "safety": _safety_metrics(confusion),
        "timeline": timeline,  # [frame, track id, matched true rock id or None]
        "glitches": {
            "frames": [f.frame for f in truth.frames if "sky_glitch" in f.faults],
            "false_detections": glitch_false,
            "reached_the_report": glitch_reported,
        },  # frames whose reported closest was no rock
    }


def _detection_metrics(counts: dict[tuple[float, float], list[int]]) -> dict[str, Any]:
    """Precision and recall, all and by distance band, of [tp, fp, fn] counts by band."""
    tp, fp, fn = (sum(c[i] for c in counts.values()) for i in range(3))
    return {
        "precision": tp / (tp + fp) if tp + fp else 1.0,
        "recall": tp / (tp + fn) if tp + fn else 1.0,
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "by_band": {
            f"{lo}-{hi} m": {
                "tp": c[0],
                "fp": c[1],
                "fn": c[2],
                "precision": c[0] / (c[0] + c[1]) if c[0] + c[1] else None,
                "recall": c[0] / (c[0] + c[2]) if c[0] + c[2] else None,
            }
            for (lo, hi), c in counts.items()
        },
    }


def _distance_metrics(errors: list[tuple[float, float, bool]], closest_errors: list[float]) -> dict[str, Any]:
    """The true positives' distance errors ((true distance, error, within 2 sigma) each) and the closest's."""
    errors_arr = np.array(errors).reshape(-1, 3)
    return {
        "true_positives": len(errors),
        "rms_error_m": float(np.sqrt(np.mean(errors_arr[:, 1] ** 2))) if errors else None,
        "inside_2_sigma": float(errors_arr[:, 2].mean()) if errors else None,
        "closest_rms_error_m": float(np.sqrt(np.mean(np.square(closest_errors)))) if closest_errors else None,
        "by_band": {f"{band[1]}-{band[2]} m": _error_band(errors_arr, band) for band in DISTANCE_BANDS},
        "samples": errors_arr.tolist(),
    }


def _safety_metrics(confusion: np.ndarray) -> dict[str, Any]:
    """The zone confusion (truth x reported, unknown last) and its unsafe and false-stop frames."""
    labels = [*ZONES, Zone.UNKNOWN.value]
    unsafe = int(
        sum(confusion[t, r] for t in range(len(ZONES)) for r in range(len(labels)) if is_unsafe(ZONES[t], labels[r]))
    )
    false_stops = int(
        sum(
            confusion[t, r] for t in range(len(ZONES)) for r in range(len(labels)) if is_false_stop(ZONES[t], labels[r])
        )
    )
    return {
        "zones": list(ZONES),
        "confusion_truth_by_reported": confusion.tolist(),
        "reported_labels": labels,
        "unsafe_frames": unsafe,
        "false_stops": false_stops,
    }


def _closest_is_no_rock(report: FrameReport, frame, heights: dict[int, float]) -> bool:
    """Whether the frame's reported closest obstacle matches no true obstacle of the frame."""
    closest = report.closest
    if closest is None:
        return False
    tolerance = max(0.1, 3 * closest.distance_sigma_m)
    return not any(
        abs(r.distance_m - closest.distance_m) <= tolerance and abs(r.lateral_m - closest.lateral_m) <= 0.25
        for r in frame.rocks
        if heights.get(r.id, 0) > 0.03 and r.distance_m is not None and r.lateral_m is not None
    )


def _error_band(errors: np.ndarray, band: Band) -> dict[str, Any]:
    sel = np.array([band_of(d) == band for d in errors[:, 0]], bool)
    if not sel.any():
        return {"n": 0}
    e = errors[sel]
    return {
        "n": int(sel.sum()),
        "rms_m": float(np.sqrt(np.mean(e[:, 1] ** 2))),
        "inside_2_sigma": float(e[:, 2].mean()),
    }
