"""``opal batch``: reconstruct + analyze many clips at many parameter points, as Dask tasks.

Every (clip, sweep point) is one ``dask.distributed`` task (a ``LocalCluster`` when no scheduler
is given); synthesizing clips can be tasks too. A task's result is keyed by the clip's content,
the parameters and the code's version, and written to ``OUT/runs/KEY/`` (``task.json`` last, so a
task killed half-way is redone); re-running skips finished tasks. A failed task is reported with
its clip and parameters and does not stop the others. Dask is the optional extra ``[batch]``
and is imported only here.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import math
import re
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from opal.status import InputError

METRICS = {  # column: (path in metrics.json, label)
    "precision": (("detection", "precision"), "detection precision"),
    "recall": (("detection", "recall"), "detection recall"),
    "distance_rms_m": (("distance", "rms_error_m"), "distance RMS error (m)"),
    "inside_2_sigma": (("distance", "inside_2_sigma"), "share inside 2 sigma"),
    "MOTA": (("tracking", "MOTA"), "MOTA"),
    "IDF1": (("tracking", "IDF1"), "IDF1"),
    "HOTA": (("tracking", "HOTA"), "HOTA"),
    "unsafe_frames": (("safety", "unsafe_frames"), "unsafe frames"),
    "false_stops": (("safety", "false_stops"), "false stops"),
    "map_f1": (("map", "rock_cell_f1"), "map rock-cell F1"),
}


@dataclass(frozen=True, slots=True)
class Task:
    """One unit of work: a clip (or a clip to synthesize first) at one parameter point."""

    clip: str
    overrides: tuple[str, ...]
    key: str
    out: str
    synth: tuple[str, int, int | None] | None = None  # (scenario, seed, frames) to render into ``clip`` first
    config_path: str | None = None


# -- parsing --------------------------------------------------------------------------------


def parse_sweeps(texts: list[str]) -> list[tuple[str, list[str]]]:
    """``section.key=v1,v2,...`` -> [(section.key, [v1, v2, ...])].

    Raises:
        InputError: On a malformed sweep or a key given twice.
    """
    sweeps: dict[str, list[str]] = {}
    for text in texts:
        key, sep, values = text.partition("=")
        key = key.strip()
        if not sep or not re.fullmatch(r"[a-z_]+\.[a-z_0-9]+", key) or not values.strip():
            raise InputError(
                "--sweep", f"{text!r}: expected section.key=v1,v2,... e.g. cluster.min_area_m2=0.0006,0.0009"
            )
        if key in sweeps:
            raise InputError("--sweep", f"{key} is swept twice")
        sweeps[key] = [v.strip() for v in values.split(",") if v.strip()]
    return list(sweeps.items())


def parse_synth(texts: list[str]) -> list[tuple[str, int]]:
    """``SCENARIO:SEEDS`` (seeds ``0,1,2`` or ``0-3``) -> [(scenario, seed), ...].

    Raises:
        InputError: On an unknown scenario or malformed seeds.
    """
    from opal.synth.scenarios import scenario_builders

    known = scenario_builders()
    out = []
    for text in texts:
        scenario, _, seeds = text.partition(":")
        if scenario not in known:
            raise InputError("--synth", f"{scenario!r} is no scenario (known: {', '.join(known)})")
        try:
            values = []
            for part in (seeds or "0").split(","):
                lo, dash, hi = part.partition("-")
                values += list(range(int(lo), int(hi) + 1)) if dash else [int(lo)]
        except ValueError:
            raise InputError("--synth", f"{text!r}: seeds must be like 0,1,2 or 0-3") from None
        out += [(scenario, seed) for seed in values]
    return out


def sweep_points(sweeps: list[tuple[str, list[str]]]) -> list[tuple[str, ...]]:
    """Every combination of the sweeps, as ``--set`` overrides (one empty point without sweeps)."""
    if not sweeps:
        return [()]
    names = [name for name, _ in sweeps]
    return [
        tuple(f"{n}={v}" for n, v in zip(names, values))
        for values in itertools.product(*(values for _, values in sweeps))
    ]


# -- keys -----------------------------------------------------------------------------------


def code_version() -> str:
    """A hash of the source of the three packages: results of other code are not reused."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in ("opal", "tracking", "mapping"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def clip_identity(clip: Path) -> str:
    """A hash of a clip's small files (which frames, when, calibration, truth): its content, cheaply."""
    from opal.clip import INPUT_FILES, content_digest

    return content_digest(clip, (*INPUT_FILES, "truth.json"))


def task_key(identity: str, overrides: tuple[str, ...], version: str, config_text: str) -> str:
    """The key of a result: the clip, the parameters (config file and overrides) and the code."""
    text = json.dumps([identity, sorted(overrides), version, config_text])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def plan_tasks(
    clips: list[Path],
    synth: list[tuple[str, int]],
    points: list[tuple[str, ...]],
    out: Path,
    config_path: Path | None,
    *,
    synth_frames: int | None = None,
) -> list[Task]:
    """The tasks of a batch (synth clips keyed by scenario and seed, as they are not rendered yet)."""
    version = code_version()
    config_text = config_path.read_text(encoding="utf-8") if config_path else ""
    tasks = []
    for clip in clips:
        if not (clip / "clip.yaml").is_file():
            raise InputError(clip, "not a clip folder (no clip.yaml)")
        if not (clip / "truth.json").is_file():
            raise InputError(clip, "has no truth.json: opal batch scores against the truth")
        identity = clip_identity(clip)
        for point in points:
            key = task_key(identity, point, version, config_text)
            tasks.append(
                Task(
                    clip=str(clip),
                    overrides=point,
                    key=key,
                    out=str(out / "runs" / key),
                    config_path=None if config_path is None else str(config_path),
                )
            )
    for scenario, seed in synth:
        name = f"{scenario}-s{seed}" + (f"-{synth_frames}f" if synth_frames else "")
        clip = out / "clips" / name
        for point in points:
            key = task_key(f"synth:{name}", point, version, config_text)
            tasks.append(
                Task(
                    clip=str(clip),
                    overrides=point,
                    key=key,
                    out=str(out / "runs" / key),
                    synth=(scenario, seed, synth_frames),
                    config_path=None if config_path is None else str(config_path),
                )
            )
    return tasks


# -- one task (runs on a worker) ------------------------------------------------------------


def run_task(task: Task) -> dict[str, Any]:
    """Reconstruct and analyze one clip at one point; never raises (a failure is its result)."""
    out = Path(task.out)
    done = out / "task.json"
    if done.is_file():
        return {**json.loads(done.read_text(encoding="utf-8")), "skipped": True}
    row: dict[str, Any] = {"clip": task.clip, "overrides": list(task.overrides), "key": task.key}
    try:
        from opal.app.config import load_config
        from opal.app.reconstruct import reconstruct
        from opal.app.report import read_reports
        from opal.app.scoring.analysis import analyze, score_map
        from opal.clip import read_truth

        config = load_config(task.config_path, task.overrides)
        if config.stereo.threads == 0:  # one task per worker process and core: one OpenCV thread each
            config = dataclasses.replace(config, stereo=dataclasses.replace(config.stereo, threads=1))
        clip = Path(task.clip)
        if task.synth is not None:
            _synthesize(task.synth, clip, config)
        data = reconstruct(clip, out, config)
        truth = read_truth(clip / "truth.json")
        metrics = analyze(read_reports(out / "report.jsonl"), truth, config)
        metrics["map"] = score_map(data, truth, obstacle_height_m=config.classify.obstacle_height_m)
        (out / "metrics.json").write_text(json.dumps(metrics), encoding="utf-8")
        row.update(status="ok", **{name: _get(metrics, path) for name, (path, _) in METRICS.items()})
    except Exception as exc:  # reported with its clip and parameters; the other tasks go on
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
        return row
    from mapping.store import write_json_atomic

    write_json_atomic(done, row)
    return row


def _synthesize(spec: tuple[str, int, int | None], clip: Path, config) -> None:
    """Render a synth clip once (a marker file says it is whole; a half-written one is redone)."""
    marker = clip / ".complete"
    if marker.is_file():
        return
    import fcntl

    from opal.synth.generate import SynthSettings, synthesize_clip

    clip.parent.mkdir(parents=True, exist_ok=True)
    with open(clip.parent / f".{clip.name}.lock", "w") as lock:  # two sweep points, one clip
        fcntl.flock(lock, fcntl.LOCK_EX)
        if marker.is_file():
            return
        scenario, seed, frames = spec
        synthesize_clip(
            scenario,
            clip,
            SynthSettings(seed=seed, frames=frames),
            camera=config.camera,
            synth=config.synth,
            zones=config.zones,
            obstacle_height_m=config.classify.obstacle_height_m,
            overwrite=True,
        )
        marker.write_text("ok\n")


def _get(metrics: dict[str, Any], path: tuple[str, ...]):
    value: Any = metrics
    for part in path:
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return None if isinstance(value, float) and math.isnan(value) else value


# -- the batch ------------------------------------------------------------------------------


def run_batch(
    tasks: list[Task], *, scheduler: str | None = None, workers: int = 2, progress=None
) -> list[dict[str, Any]]:
    """Run the tasks on a Dask cluster; return their rows in the tasks' order."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("opal batch", "needs Dask: pip install 'opal-rover[batch]' (dask[distributed])") from None
    import logging

    for name in ("distributed", "tornado"):  # their INFO chatter and shutdown tracebacks hide the bar
        logging.getLogger(name).setLevel(logging.CRITICAL)
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            host="127.0.0.1",
            silence_logs=logging.CRITICAL,
        )
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = {
                client.submit(run_task, task, key=f"opal-task-{task.key}", pure=False): i
                for i, task in enumerate(tasks)
            }
            rows: list[dict[str, Any] | None] = [None] * len(tasks)
            for done, future in enumerate(as_completed(futures), start=1):
                index = futures[future]
                try:
                    rows[index] = future.result()
                except Exception as exc:  # the worker itself died: still a row
                    task = tasks[index]
                    rows[index] = {
                        "clip": task.clip,
                        "overrides": list(task.overrides),
                        "key": task.key,
                        "status": "failed",
                        "error": f"{type(exc).__name__}: {exc}",
                    }
                if progress is not None:
                    progress(done, len(tasks))
    finally:
        if cluster is not None:
            cluster.close()
    return rows  # type: ignore[return-value]


def write_results(rows: list[dict[str, Any]], sweeps: list[tuple[str, list[str]]], out: Path) -> Path:
    """results.csv: a row a task, its swept values and metrics."""
    names = [name for name, _ in sweeps]
    path = out / "results.csv"
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["clip", *names, "status", *METRICS, "key", "error"])
        for row in rows:
            values = dict(o.split("=", 1) for o in row["overrides"])
            writer.writerow(
                [
                    row["clip"],
                    *(values.get(n, "") for n in names),
                    row["status"],
                    *(_cell(row.get(m)) for m in METRICS),
                    row["key"],
                    row.get("error", ""),
                ]
            )
    return path


def _cell(value) -> str:
    return "" if value is None else (f"{value:.4f}" if isinstance(value, float) else str(value))


def summary(rows: list[dict[str, Any]], sweeps: list[tuple[str, list[str]]]) -> str:
    """The terminal table: one line a sweep point, metrics averaged over the clips that succeeded."""
    names = [name for name, _ in sweeps]
    shown = ["precision", "recall", "distance_rms_m", "MOTA", "IDF1", "unsafe_frames"]
    header = [*(n.split(".")[-1] for n in names), "clips", *shown]
    lines = []
    points: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for row in rows:
        points.setdefault(tuple(row["overrides"]), []).append(row)
    for point, group in points.items():
        ok = [r for r in group if r["status"] == "ok"]
        values = dict(o.split("=", 1) for o in point)
        cells = [values.get(n, "") for n in names] + [f"{len(ok)}/{len(group)}"]
        for metric in shown:
            numbers = [r[metric] for r in ok if r.get(metric) is not None]
            cells.append(f"{sum(numbers) / len(numbers):.3f}" if numbers else "-")
        lines.append(cells)
    widths = [max(len(str(c)) for c in column) for column in zip(header, *lines)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    text = [fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*cells) for cells in lines]
    failed = [r for r in rows if r["status"] != "ok"]
    for row in failed:
        text.append(f"FAILED {row['clip']} {' '.join(row['overrides']) or '(defaults)'}: {row.get('error')}")
    return "\n".join(text)


def plot_results(rows: list[dict[str, Any]], sweeps: list[tuple[str, list[str]]], out: Path) -> list[Path]:
    """One figure per swept parameter: every metric against it, a line per clip, the mean in black."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    ok = [r for r in rows if r["status"] == "ok"]
    colours = {clip: plt.cm.tab10(i % 10) for i, clip in enumerate(sorted({r["clip"] for r in ok}))}
    for name, values in sweeps:
        try:
            xs = [float(v) for v in values]
        except ValueError:
            xs = list(range(len(values)))  # categorical values: evenly spaced, labelled
        fig, axes = plt.subplots(2, 5, figsize=(17, 6.5), constrained_layout=True)
        for ax, (metric, (_, label)) in zip(axes.ravel(), METRICS.items()):
            by_clip: dict[str, dict[float, list[float]]] = {}
            for row in ok:
                value = dict(o.split("=", 1) for o in row["overrides"]).get(name)
                if value is None or row.get(metric) is None:
                    continue
                by_clip.setdefault(row["clip"], {}).setdefault(xs[values.index(value)], []).append(row[metric])
            for clip, series in by_clip.items():
                x = sorted(series)
                ax.plot(
                    x,
                    [sum(series[v]) / len(series[v]) for v in x],
                    "o-",
                    lw=1,
                    ms=3,
                    alpha=0.7,
                    color=colours[clip],
                    label=Path(clip).name,
                )
            if not by_clip:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", color="0.5")
            means = [[v for s in by_clip.values() for v in s.get(x, [])] for x in xs]
            ax.plot(
                [x for x, m in zip(xs, means) if m], [sum(m) / len(m) for m in means if m], "k-", lw=2, label="mean"
            )
            ax.set_title(label, fontsize=10)
            ax.set_xticks(xs, values, fontsize=8)
            ax.grid(alpha=0.3)
        handles = [plt.Line2D([], [], color=c, marker="o", lw=1) for c in colours.values()]
        fig.legend(
            [*handles, plt.Line2D([], [], color="k", lw=2)],
            [*(Path(c).name for c in colours), "mean"],
            loc="outside lower center",
            ncol=min(len(colours) + 1, 6),
            fontsize=8,
        )
        fig.suptitle(f"opal batch: each metric against {name}")
        path = out / f"plot_{name.replace('.', '_')}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
