"""``opal demo``: the embedded default: synthesize two rocks in line with a sky glitch, map them."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from opal.app.config import Config

SCENARIO = "two_rocks_in_line"
FAULTS = ("sky_glitch@10", "sky_glitch@25")
EXAMPLE = """\
example:
  opal demo                      # results in out/demo, the clip cached in ~/.cache/opal
  opal demo --out /tmp/demo --fresh
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "demo", parents=parents, help="synthesize two rocks in line with sky glitches and map them",
        description=f"Render the thesis' case 3 ({SCENARIO}, with sky glitches at frames 10 and 25) into "
                    "a cache folder (reused when present), reconstruct it, and print what was found "
                    "against the truth.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="results folder (default out/demo)")
    parser.add_argument("--fresh", action="store_true", help="render the clip again even when cached")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(run=run)


def cache_dir() -> Path:
    """Where the demo's clip is cached: $XDG_CACHE_HOME/opal, or ~/.cache/opal."""
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "opal"


def run(args: argparse.Namespace, config: Config) -> int:
    """Synthesize (or reuse), reconstruct, summarise."""
    from opal.app.progress import progress_bar
    from opal.app.reconstruct import reconstruct
    from opal.clip import read_truth
    from opal.synth.generate import SynthSettings, synthesize_clip

    start = time.perf_counter()
    clip = cache_dir() / f"demo-{SCENARIO}"
    if args.fresh or not (clip / "truth.json").is_file():
        bar, progress = progress_bar("rendering the demo clip", args.quiet)
        with bar:
            synthesize_clip(SCENARIO, clip, SynthSettings(faults=FAULTS), camera=config.camera, synth=config.synth,
                            zones=config.zones, obstacle_height_m=config.classify.obstacle_height_m,
                            overwrite=True, progress=progress)
    bar, progress = progress_bar("mapping", args.quiet)
    with bar:
        data = reconstruct(clip, args.out, config, progress=progress)
    truth = read_truth(clip / "truth.json")
    print(summary(data, truth, [json.loads(line) for line in (args.out / "report.jsonl").read_text().splitlines()]))
    print(f"\nclip    {clip}")
    for name in ("map.png", "annotated.mp4", "rocks.ply", "map.json", "report.jsonl"):
        print(f"result  {args.out / name}")
    print(f"took    {time.perf_counter() - start:.0f} s")
    return 0


def summary(data: dict, truth, reports: list[dict]) -> str:
    """The demo's table: rocks found against the truth, the closest rock by phase, zones, glitches."""
    lines = ["rocks (obstacles > 3 cm)          true centre (x, y)   found centre     height true/found"]
    obstacles = [r for r in truth.rocks if r.size_m[2] > 0.03 and abs(r.center_m[1]) < 1.0]
    for rock in obstacles:
        found = min(data["rocks"], key=lambda m: np.hypot(m["center_m"][0] - rock.center_m[0],
                                                          m["center_m"][1] - rock.center_m[1]), default=None)
        if found is None or np.hypot(found["center_m"][0] - rock.center_m[0], found["center_m"][1] - rock.center_m[1]) > 0.2:
            lines.append(f"  rock {rock.id:<3} {100 * rock.size_m[2]:4.0f} cm tall       ({rock.center_m[0]:.2f}, {rock.center_m[1]:+.2f})   not found")
            continue
        lines.append(f"  rock {rock.id:<3} -> track #{found['id']:<3}            ({rock.center_m[0]:.2f}, {rock.center_m[1]:+.2f})"
                     f"   ({found['center_m'][0]:.2f}, {found['center_m'][1]:+.2f})   "
                     f"{100 * rock.size_m[2]:.1f} / {100 * found['height_m']:.1f} cm")
    lines.append("")
    lines.append("phase          frames   closest reported (m)   closest true (m)   zone reported / true")
    n = len(reports)
    for name, part in (("far", slice(0, n // 3)), ("near", slice(n // 3, 2 * n // 3)), ("end", slice(2 * n // 3, n))):
        rep, tru = reports[part], truth.frames[part]
        if not rep:
            continue
        last, last_truth = rep[-1], tru[-1]
        reported = "none" if last["closest"] is None else f"{last['closest']['distance_m']:.2f}"
        true = "none" if last_truth.closest is None else f"{last_truth.closest.distance_m:.2f}"
        lines.append(f"{name:<14} {rep[0]['frame']:>2}-{rep[-1]['frame']:<4} {reported:>12}          {true:>12}        "
                     f"{last['zone']} / {last_truth.zone}")
    changes, previous = [], None
    for r in reports:
        if r["zone"] != previous:
            changes.append(f"{r['zone']}@{r['frame']}")
            previous = r["zone"]
    lines.append("")
    lines.append("zone changes   " + " -> ".join(changes))
    glitch_frames = [f.frame for f in truth.frames if "sky_glitch" in f.faults]
    confirmed_from_glitch = [t for t in data["tracks"] if t["state"] != "tentative"
                             and not any(np.hypot(t["position_m"][0] - r.center_m[0], t["position_m"][1] - r.center_m[1]) < 0.3
                                         for r in obstacles)]
    lines.append(f"sky glitches   frames {glitch_frames}: {len(glitch_frames) - min(len(confirmed_from_glitch), len(glitch_frames))} "
                 f"of {len(glitch_frames)} rejected; believed tracks that are no rock: {len(confirmed_from_glitch)}")
    return "\n".join(lines)
