"""What `opal serve`'s memory costs to keep: a checkpoint after every frame, and the snapshot that
makes a frame request all-or-nothing (issue 26).

Usage: .venv/bin/python benchmarks/bench_checkpoint.py [--tracks 0 20 100 256] [--repeats 20] [--clip DIR]

For each map size (the map holds at most `map.capacity` = 256 rocks) a service is given that many
confirmed tracks with 200 NIS values each (what a checkpoint keeps of a long-lived track), then
`Service.save` (JSON, write beside, fsync, rename, fsync the folder: what happens before every
reply), the snapshot taken before every frame, and its restore (only when a frame fails) are
timed; medians in ms, and the checkpoint's size. With ``--clip``, the clip's frames also go
through ``Service.handle`` (detector, odometry, tracker, map, snapshot, checkpoint) with a
checkpoint after every frame and after every 10th, alternately, twice: the median frame each way.
"""

from __future__ import annotations

import argparse
import json
import statistics
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from opal.app.client import clip_requests
from opal.app.config import load_config
from opal.app.serve import Service
from opal.calibration import ideal_calibration
from tracking.state import restore_tracker, snapshot_tracker, tracker_from_dict


def tracks(n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    return [
        {
            "id": i + 1,
            "state": "confirmed",
            "x": [1.0 + 0.01 * i, 0.1, 0.05],
            "P": (np.eye(3) * 1e-3).tolist(),
            "born_frame": 0,
            "window": [True] * 3,
            "misses": 0,
            "height_m": 0.05,
            "width_m": 0.1,
            "box_px": [1, 2, 30, 40],
            "in_view": True,
            "pending_s": 0.0,
            "view_xy": [1.0, 0.0],
            "stats": {
                "born_t_s": 0.0,
                "last_hit_t_s": 1.0,
                "hits": 200,
                "expected_misses": 0,
                "unseen_frames": 0,
                "nis": rng.chisquare(3, 200).tolist(),
            },
        }
        for i in range(n)
    ]


def median_ms(action, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tracks", type=int, nargs="*", default=[0, 20, 100, 256])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--clip", type=Path, help="also time whole frames through Service.handle")
    args = parser.parse_args()
    config = load_config()
    if args.clip:
        frame_times(args.clip, config)
    print("| tracks | checkpoint (save) ms | its size | snapshot ms | restore ms |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory(prefix="opal-bench-checkpoint-") as tmp:
        for n in args.tracks:
            state = Path(tmp) / f"serve-{n}.state.json"
            service = Service(ideal_calibration(config.camera), config, state_path=state, resume=False)
            tracker = service.runtime.tracker
            tracker_from_dict(tracker, {"next_id": n + 1, "t_s": 1.0, "tracks": tracks(n)})
            save = median_ms(service.save, args.repeats)
            snapshot = snapshot_tracker(tracker)
            take = median_ms(service._remember, args.repeats)  # tracker, map, loop state, odometry
            put = median_ms(lambda t=tracker, s=snapshot: restore_tracker(t, s), args.repeats)
            print(f"| {n} | {save:.1f} | {state.stat().st_size / 1024:.0f} KB | {take:.2f} | {put:.2f} |")


def frame_times(clip: Path, config) -> None:
    from dataclasses import replace

    from opal.clip import open_clip

    with open_clip(clip) as opened:
        calibration = opened.calibration
    requests = []
    for _, message in clip_requests(clip):
        size = struct.unpack("!II", message[:8])[0]
        requests.append((json.loads(message[8 : 8 + size]), message[8 + size :]))
    medians: dict[int, list[float]] = {1: [], 10: []}
    with tempfile.TemporaryDirectory(prefix="opal-bench-frames-") as tmp:
        for _ in range(2):
            for every in (1, 10):
                settings = replace(config, serve=replace(config.serve, checkpoint_every_frames=every))
                service = Service(calibration, settings, state_path=Path(tmp) / "state.json", resume=False)
                times = []
                for header, payload in requests:
                    start = time.perf_counter()
                    reply, _ = service.handle(header, payload)
                    times.append(time.perf_counter() - start)
                    assert reply["type"] == "report", reply
                medians[every].append(1000.0 * statistics.median(times))
                tracks = len(service.runtime.tracker.tracks)
    for every, values in medians.items():
        print(
            f"{clip.name}: {len(requests)} frames, checkpoint every {every:>2}: median frame "
            f"{' / '.join(f'{v:.1f}' for v in values)} ms ({tracks} tracks at the end)"
        )


if __name__ == "__main__":
    main()
