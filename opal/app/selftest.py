"""opal serve --selftest: stream a clip through a real server on loopback and compare with opal run."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from opal.app.config import Config
from opal.app.serve import Service, listen, serve
from opal.status import StatusCode

SELFTEST_SCENARIO = "two_rocks_in_line"
SELFTEST_FAULTS = ("sky_glitch@3", "drop@5", "corrupt@7", "odometry_gap@9")
IGNORED = ("timing_ms",)  # differs run to run


def compare_reports(served: list[dict[str, Any]], run: list[dict[str, Any]]) -> list[str]:
    """Where the served reports differ from ``opal run``'s.

    Where the served reports differ from ``opal run``'s (timings aside; for a bad frame the
    message names a file in one and the request in the other, so only its code is compared).
    """
    problems = []
    if len(served) != len(run):
        problems.append(f"{len(served)} replies for {len(run)} frames")
    for got, want in zip(served, run):
        keys = set(got) | set(want)
        for key in sorted(keys - set(IGNORED)):
            if key == "message" and want.get("code") == int(StatusCode.BAD_FRAME) == got.get("code"):
                continue
            if got.get(key) != want.get(key):
                problems.append(f"frame {want.get('frame')}: {key} {got.get(key)!r} != {want.get(key)!r}")
    return problems


def selftest(config: Config, clip: Path | None = None, *, workdir: Path, progress=None) -> list[str]:
    """Stream a clip through a real server on loopback and compare with ``opal run``.

    Without ``clip``, renders a short synth clip with faults into ``workdir``. Returns the
    differences (none: passed).
    """
    import json

    from opal.app.client import Client, stream_clip
    from opal.app.runtime import run_clip
    from opal.clip import open_clip

    if clip is None:
        from opal.synth.generate import SynthSettings, synthesize_clip

        clip = workdir / "selftest-clip"
        synthesize_clip(
            SELFTEST_SCENARIO,
            clip,
            SynthSettings(frames=12, faults=SELFTEST_FAULTS),
            camera=config.camera,
            synth=config.synth,
            zones=config.zones,
            obstacle_height_m=config.classify.obstacle_height_m,
            overwrite=True,
        )
    report = workdir / "selftest-run.jsonl"
    run_clip(clip, config, report)
    expected = [json.loads(line) for line in report.read_text(encoding="utf-8").splitlines()]
    with open_clip(clip) as opened:
        calibration = opened.calibration
    service = Service(calibration, config, state_path=workdir / "selftest-serve.state.json", resume=False)
    listener = listen("127.0.0.1", 0)
    port = listener.getsockname()[1]
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(service, listener), kwargs={"stop": stop}, daemon=True)
    thread.start()
    served = []
    try:
        with Client("127.0.0.1", port) as client:
            for reply in stream_clip(client, clip):
                if reply.get("type") != "report":
                    served.append({"frame": None, "reply": reply})
                else:
                    served.append(reply["report"])
                if progress is not None:
                    progress(len(served), len(expected))
    finally:
        stop.set()
        thread.join(timeout=30)
        listener.close()
    return compare_reports(served, expected)
