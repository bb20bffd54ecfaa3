"""opal analyze's outputs: the terminal summary and report.html with its pictures (matplotlib, imported here only)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from opal.app.config import Config
from opal.app.report import FrameReport
from opal.app.scoring.analysis import UNSCORED_COLOUR, ZONES
from opal.app.scoring.matching import CountRule, match_frame
from opal.clip import Truth
from opal.cloud import stereo_sigma_m
from vocab.zones import Zone

# (name, value of the metrics, what it means): the terminal summary and the HTML report's table
METRICS = (
    (
        "precision",
        lambda m: m["detection"]["precision"],
        "share of the per-frame detections that lie on a counted rock (box IoU >= 0.5)",
    ),
    (
        "recall",
        lambda m: m["detection"]["recall"],
        "share of the counted rocks (> 3 cm, 0.3-2 m ahead, at least half visible) detected in each frame",
    ),
    (
        "distance rms (m)",
        lambda m: m["distance"]["rms_error_m"],
        "root mean square of the true positives' forward-distance errors",
    ),
    (
        "inside 2 sigma",
        lambda m: m["distance"]["inside_2_sigma"],
        "share of those errors within twice the stereo error model's sigma at their distance",
    ),
    (
        "MOTA",
        lambda m: m["tracking"].get("MOTA"),
        "multi-object tracking accuracy of the believed tracks: 1 - (misses + false tracks + id switches) / rocks",
    ),
    ("IDF1", lambda m: m["tracking"].get("IDF1"), "how long each rock keeps one track id (identity F1)"),
    (
        "HOTA",
        lambda m: m["tracking"].get("HOTA"),
        "detection and association accuracy together (higher-order tracking)",
    ),
    ("ID switches", lambda m: m["tracking"].get("IDSW"), "times a rock's track id changed"),
    (
        "unsafe frames",
        lambda m: m["safety"]["unsafe_frames"],
        "frames whose reported zone is less severe than the true one (the rover would be bolder than it may)",
    ),
    (
        "false stops",
        lambda m: m["safety"]["false_stops"],
        "frames reported stop, danger or blind where the path was clear",
    ),
    (
        "glitch detections",
        lambda m: m["glitches"]["false_detections"],
        "false detections in the frames with an injected sky glitch",
    ),
    (
        "glitches reported",
        lambda m: m["glitches"]["reached_the_report"],
        "glitch frames whose reported closest obstacle is no rock: a glitch that reached the rover",
    ),
    (
        "map rock-cell F1",
        lambda m: (m.get("map") or {}).get("rock_cell_f1"),
        "15 cm cells within 1.5 m of the path: agreement of mapped and true rock cells (reconstruct runs)",
    ),
    (
        "map height ok",
        lambda m: (m.get("map") or {}).get("height_ok_share"),
        "share of those rock cells whose mapped height is within 5 cm of the truth",
    ),
)


def summary_table(metrics: dict[str, Any], other: dict[str, Any] | None = None) -> str:
    """The terminal summary (a second column when comparing)."""
    rows = [(name, get) for name, get, _ in METRICS]
    lines = [f"{'metric':<20} {'run':>10}" + (f" {'compare':>10}" if other else "")]
    for name, get in rows:
        values = [get(metrics)] + ([get(other)] if other else [])
        lines.append(f"{name:<20} " + " ".join(f"{_fmt(v):>10}" for v in values))
    return "\n".join(lines)


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "-"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def write_html(
    path: Path,
    metrics: dict[str, Any],
    reports: list[FrameReport],
    truth: Truth,
    config: Config,
    other: dict[str, Any] | None = None,
    *,
    sources: dict[str, str | None] | None = None,
    map_png: Path | None = None,
) -> list[Path]:
    """report.html with its pictures embedded; the pictures also as PNG beside it.

    Args:
        sources: What was analysed, named at the top: ``run``, ``truth``, ``clip``, ``compare``.
        map_png: The run's map.png (a reconstruct folder's), shown first when given.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pictures = [
        _result_graph(plt, path.with_name("result_graph.png"), metrics, reports, truth, config),
        _distance_error_plot(plt, path.with_name("distance_error.png"), metrics, config),
        _zone_confusion_plot(plt, path.with_name("zone_confusion.png"), metrics),
        _track_timeline_plot(plt, path.with_name("track_timeline.png"), metrics),
    ]
    shown = ([map_png] if map_png is not None else []) + pictures
    images = "".join(
        f'<figure><img alt="{p.stem}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode()}"><figcaption>{p.stem}</figcaption></figure>'
        for p in shown
    )
    named = "".join(
        f"<tr><th>{key}</th><td>{html.escape(str(value))}</td></tr>" for key, value in (sources or {}).items() if value
    )
    rows = "".join(
        f"<tr><td>{name}</td><td class=n>{_fmt(get(metrics))}</td>"
        + (f"<td class=n>{_fmt(get(other))}</td>" if other else "")
        + f"<td>{html.escape(meaning)}</td></tr>"
        for name, get, meaning in METRICS
    )
    head = "<tr><th>metric</th><th>run</th>" + ("<th>compare</th>" if other else "") + "<th>what it measures</th></tr>"
    path.write_text(
        f"""<!doctype html><html><head><meta charset="utf-8"><title>OPAL analysis</title>
<style>body{{font-family:sans-serif;max-width:960px;margin:2em auto}}pre{{background:#f4f4f4;padding:1em}}
table{{border-collapse:collapse;margin:1em 0}}td,th{{border-bottom:1px solid #ddd;padding:3px 8px;text-align:left;
vertical-align:top}}td.n{{text-align:right;font-variant-numeric:tabular-nums}}
figure{{display:inline-block;margin:0.5em}}img{{max-width:100%}}</style></head><body>
<h1>OPAL run analysis</h1><table>{named}<tr><th>frames</th><td>{metrics["frames"]}</td></tr></table>
<table>{head}{rows}</table>{images}
<h2>metrics.json</h2><pre>{json.dumps({k: v for k, v in metrics.items() if k not in ("distance", "timeline")}, indent=1)}</pre>
</body></html>""",
        encoding="utf-8",
    )
    return pictures


def _result_graph(
    plt, path: Path, metrics: dict[str, Any], reports: list[FrameReport], truth: Truth, config: Config
) -> Path:
    """Per-frame detections coloured by their scoring, the reported closest rock and the zone lines."""
    fig, ax = plt.subplots(figsize=(9, 4), dpi=100)
    by_frame = {f.frame: f for f in truth.frames}
    heights = {r.id: r.size_m[2] for r in truth.rocks}
    true_closest = [(f.frame, f.closest.distance_m) for f in truth.frames if f.closest is not None]
    if true_closest:
        ax.plot(*zip(*true_closest), "-", color="0.2", lw=1.2, label="true closest in corridor")
    for report in reports:
        frame = by_frame.get(report.frame)
        if frame is None:
            continue
        boxes = np.array([d.box_px for d in report.detections], float).reshape(-1, 4)
        match = match_frame(boxes, frame, heights, CountRule())
        tps, fps = {i for i, _ in match.true_positives}, set(match.false_positives)
        for i, d in enumerate(report.detections):
            colour = "tab:green" if i in tps else "tab:red" if i in fps else UNSCORED_COLOUR
            ax.plot(report.frame, d.distance_m, "o", ms=3, color=colour)
        if report.closest:
            c = report.closest
            ax.errorbar(
                report.frame, c.distance_m, yerr=2 * c.distance_sigma_m, fmt="_", color="tab:blue", lw=0.8, alpha=0.7
            )
    for name, value, colour in (
        ("stop", config.zones.stop_m, "goldenrod"),
        ("danger", config.zones.danger_m, "tab:orange"),
        ("blind", config.zones.blind_m, "tab:red"),
    ):
        ax.axhline(value, color=colour, lw=0.8, ls="--")
        ax.annotate(name, (0, value), fontsize=7, color=colour)
    d = metrics["detection"]
    rule = CountRule()
    for label, colour in (
        ("detection on a counted rock (true positive)", "tab:green"),
        ("detection on no rock (false positive)", "tab:red"),
        (
            f"not scored: on a rock outside {rule.min_distance_m:g}-{rule.max_distance_m:g} m "
            f"or under {rule.min_visible_fraction:.0%} visible",
            UNSCORED_COLOUR,
        ),
    ):
        ax.plot([], [], "o", ms=4, color=colour, label=label)
    ax.plot([], [], "_", ms=8, color="tab:blue", label="reported closest +-2 sigma")
    ax.set_title(
        f"per-frame detections and the reported closest rock; P {d['precision']:.2f} R {d['recall']:.2f}", fontsize=9
    )
    ax.set_xlabel("frame")
    ax.set_ylabel("forward distance (m)")
    ax.set_ylim(-0.4, 2.6)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)  # off the data
    return _save(fig, path)


def _distance_error_plot(plt, path: Path, metrics: dict[str, Any], config: Config) -> Path:
    """The true positives' distance errors against the 2-sigma stereo error curve."""
    samples = np.array(metrics["distance"]["samples"]).reshape(-1, 3)
    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    if samples.size:
        ax.plot(samples[:, 0], samples[:, 1], ".", ms=4, label="true positives")
    z = np.linspace(0.2, 2.0, 50)
    fb = config.camera.focal_px * config.camera.baseline_m
    curve = 2 * stereo_sigma_m(z, fb, k_px=config.stereo_error.k_px, point_sigma_m=config.stereo_error.point_sigma_m)
    ax.plot(z, curve, "k--", lw=0.8, label="2 sigma stereo error")
    ax.plot(z, -curve, "k--", lw=0.8)
    ax.set_xlabel("true distance (m)")
    ax.set_ylabel("distance error (m)")
    ax.legend(fontsize=7)
    ax.set_title("distance error against distance", fontsize=9)
    return _save(fig, path)


def _zone_confusion_plot(plt, path: Path, metrics: dict[str, Any]) -> Path:
    """True zone by reported zone (unsafe cells in red)."""
    fig, ax = plt.subplots(figsize=(4.5, 4), dpi=100)
    confusion = np.array(metrics["safety"]["confusion_truth_by_reported"])[: len(ZONES)]
    ax.imshow(confusion, cmap="Blues")
    for (i, j), v in np.ndenumerate(confusion):
        ax.text(j, i, str(v), ha="center", va="center", fontsize=8, color="red" if j < i and v else "black")
    ax.set_xticks(range(len(ZONES) + 1), [*ZONES, Zone.UNKNOWN.value], fontsize=7)
    ax.set_yticks(range(len(ZONES)), ZONES, fontsize=7)
    ax.set_xlabel("reported zone")
    ax.set_ylabel("true zone")
    ax.set_title(
        f"zones: {metrics['safety']['unsafe_frames']} unsafe (red), {metrics['safety']['false_stops']} false stops",
        fontsize=9,
    )
    return _save(fig, path)


def _track_timeline_plot(plt, path: Path, metrics: dict[str, Any]) -> Path:
    """A row per confirmed track, coloured by the true rock it covers."""
    fig, ax = plt.subplots(figsize=(9, 3), dpi=100)
    timeline = metrics["timeline"]
    tracks = sorted({t for _, t, _ in timeline})
    rocks = sorted({r for _, _, r in timeline if r is not None})
    palette = plt.get_cmap("tab10")
    for frame, track, rock in timeline:
        colour = "0.6" if rock is None else palette(rocks.index(rock) % 10)
        ax.plot(frame, tracks.index(track), "s", ms=5, color=colour)
    ax.set_yticks(range(len(tracks)), [f"#{t}" for t in tracks], fontsize=7)
    ax.set_xlabel("frame")
    ax.set_title(
        "track timeline: a row per confirmed track, coloured by the true rock it covers (grey: none)", fontsize=9
    )
    for k, rock in enumerate(rocks):
        ax.plot([], [], "s", color=palette(k % 10), label=f"rock {rock}")
    if rocks:
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
