"""opal demo's table: the map's rocks against the truth, the closest rock by phase, zones, glitches."""

from __future__ import annotations

import numpy as np

from opal.app.report import FrameReport


def demo_summary(data: dict, truth, reports: list[FrameReport]) -> str:
    """The demo's table: rocks found against the truth, the closest rock by phase, zones, glitches."""
    lines = ["rocks (obstacles > 3 cm)          true centre (x, y)   found centre     height true/found"]
    obstacles = [r for r in truth.rocks if r.size_m[2] > 0.03 and abs(r.center_m[1]) < 1.0]
    for rock in obstacles:
        found = min(
            data["rocks"],
            key=lambda m: np.hypot(m["center_m"][0] - rock.center_m[0], m["center_m"][1] - rock.center_m[1]),
            default=None,
        )
        if (
            found is None
            or np.hypot(found["center_m"][0] - rock.center_m[0], found["center_m"][1] - rock.center_m[1]) > 0.2
        ):
            lines.append(
                f"  rock {rock.id:<3} {100 * rock.size_m[2]:4.0f} cm tall       ({rock.center_m[0]:.2f}, {rock.center_m[1]:+.2f})   not found"
            )
            continue
        lines.append(
            f"  rock {rock.id:<3} -> track #{found['id']:<3}            ({rock.center_m[0]:.2f}, {rock.center_m[1]:+.2f})"
            f"   ({found['center_m'][0]:.2f}, {found['center_m'][1]:+.2f})   "
            f"{100 * rock.size_m[2]:.1f} / {100 * found['height_m']:.1f} cm"
        )
    lines.append("")
    lines.append("phase          frames   closest reported (m)   closest true (m)   zone reported / true")
    n = len(reports)
    for name, part in (("far", slice(0, n // 3)), ("near", slice(n // 3, 2 * n // 3)), ("end", slice(2 * n // 3, n))):
        rep, tru = reports[part], truth.frames[part]
        if not rep:
            continue
        last, last_truth = rep[-1], tru[-1]
        reported = "none" if last.closest is None else f"{last.closest.distance_m:.2f}"
        true = "none" if last_truth.closest is None else f"{last_truth.closest.distance_m:.2f}"
        lines.append(
            f"{name:<14} {rep[0].frame:>2}-{rep[-1].frame:<4} {reported:>12}          {true:>12}        "
            f"{last.zone} / {last_truth.zone}"
        )
    changes, previous = [], None
    for r in reports:
        if r.zone != previous:
            changes.append(f"{r.zone}@{r.frame}")
            previous = r.zone
    lines.append("")
    lines.append("zone changes   " + " -> ".join(changes))
    glitch_frames = [f.frame for f in truth.frames if "sky_glitch" in f.faults]
    confirmed_from_glitch = [
        t
        for t in data["tracks"]
        if t["state"] != "tentative"
        and not any(
            np.hypot(t["position_m"][0] - r.center_m[0], t["position_m"][1] - r.center_m[1]) < 0.3 for r in obstacles
        )
    ]
    lines.append(
        f"sky glitches   frames {glitch_frames}: {len(glitch_frames) - min(len(confirmed_from_glitch), len(glitch_frames))} "
        f"of {len(glitch_frames)} rejected; believed tracks that are no rock: {len(confirmed_from_glitch)}"
    )
    return "\n".join(lines)
