"""A Rerun recording of a run (``--rerun FILE.rrd``): what OPAL saw, believed and reported.

Open it with the Rerun viewer (``rerun FILE.rrd``, the viewer of the same ``rerun-sdk``).
Timelines ``frame`` (the report's frame) and ``time`` (its t_s). Entities:

```
camera/left              the raw left image                                  Image
camera/left/detections   this frame's boxes, labelled with track id and distance   Boxes2D
camera/disparity         the matcher's disparity, rectified left view, coloured   Image
world                    the world frame (x forward at the start, y left, z up)
world/rocks              the believed tracks, ellipsoids of 2 sigma           Ellipsoids3D
world/rover              the rover's pose                                     Transform3D
world/trajectory         the path walked so far                               LineStrips3D
world/map                (reconstruct) the fused rocks' boxes and points      Boxes3D, Points3D
plots/zone               0 clear, 1 stop, 2 danger, 3 blind, 4 unknown        Scalars
plots/closest_m          the closest confirmed rock's distance (none: no value)   Scalars
plots/closest_near_m     its near edge, distance - 2 sigma (what the zone judges)  Scalars
status                   each frame's status code and message                  TextLog
```
``rerun-sdk`` (the ``[rerun]`` extra) is imported only here, so ``opal run`` without
``--rerun`` never loads it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from opal.app.report import FrameReport
from opal.status import FrameError, InputError
from vocab.zones import Zone

ZONE_LEVELS = {zone.value: level for level, zone in enumerate(Zone)}  # clear 0 .. blind 3, unknown 4
STATE_COLOURS = {"confirmed": (255, 170, 0), "lost": (220, 60, 60), "tentative": (160, 160, 160)}  # RGB
ENTITIES = (
    "camera/left",
    "camera/left/detections",
    "camera/disparity",
    "world/rocks",
    "world/rover",
    "world/trajectory",
    "plots/zone",
    "plots/closest_m",
    "plots/closest_near_m",
    "status",
)
JPEG_QUALITY = 90  # pictures to look at: a tenth of the raw size, no visible loss


class RerunLog:
    """Writes one recording; give :meth:`on_frame` to ``run_clip`` and :meth:`close` it at the end.

    Example:
        log = RerunLog(Path("run.rrd"), max_disparity_px=96)
        run_clip(clip, config, report, on_frame=log.on_frame)
        log.close()
    """

    def __init__(self, path: Path, *, max_disparity_px: int, name: str = "opal") -> None:
        try:
            import rerun as rr
        except ImportError:
            raise InputError(
                path, "writing a Rerun recording needs rerun-sdk: pip install 'opal-rover[rerun]'"
            ) from None
        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.max_disparity_px = max_disparity_px
        self.rec = rr.RecordingStream("opal")  # a new recording id each run: two runs never merge
        self.rec.save(self.path)
        self.rec.send_recording_name(name)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.trajectory: list[list[float]] = []

    def on_frame(self, report: FrameReport, pair, result, frame_pose) -> None:
        """Log one frame (the ``on_frame`` hook of :func:`opal.app.runtime.run_clip`)."""
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=int(report.frame))
        rec.set_time("time", duration=float(report.t_s))
        if pair is not None and not isinstance(pair, FrameError):
            left = pair.left if pair.left.ndim == 2 else cv2.cvtColor(pair.left, cv2.COLOR_BGR2RGB)
            rec.log("camera/left", rr.Image(left).compress(jpeg_quality=JPEG_QUALITY))
        detections = report.detections
        rec.log(
            "camera/left/detections",
            rr.Boxes2D(
                array=np.array([d.box_px for d in detections], np.float32).reshape(-1, 4),
                array_format=rr.Box2DFormat.XYXY,
                labels=[(f"#{d.track_id} " if d.track_id else "") + f"{d.distance_m:.2f} m" for d in detections],
            ),
        )
        if result is not None and result.disparity is not None:
            rec.log(
                "camera/disparity",
                rr.Image(self._coloured(result.disparity.disparity_px)).compress(jpeg_quality=JPEG_QUALITY),
            )
        tracks = report.tracks
        rec.log(
            "world/rocks",
            rr.Ellipsoids3D(
                centers=np.array([t.position_m for t in tracks], np.float32).reshape(-1, 3),
                half_sizes=np.array([[max(2 * s, 0.005) for s in t.sigma_m] for t in tracks], np.float32).reshape(
                    -1, 3
                ),
                colors=[STATE_COLOURS.get(t.state, (160, 160, 160)) for t in tracks],
                labels=[f"#{t.id} {t.state}" for t in tracks],
            ),
        )
        T = frame_pose.pose.T_world_rover
        rec.log("world/rover", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self.trajectory.append([float(v) for v in T[:3, 3]])
        rec.log("world/trajectory", rr.LineStrips3D([self.trajectory]))
        rec.log("plots/zone", rr.Scalars([ZONE_LEVELS.get(report.zone, 4)]))
        closest = report.closest
        if closest is not None:
            rec.log("plots/closest_m", rr.Scalars([closest.distance_m]))
            rec.log("plots/closest_near_m", rr.Scalars([closest.distance_m - 2 * closest.distance_sigma_m]))
        level = {"ok": "INFO", "degraded": "WARN"}.get(report.status, "ERROR")
        rec.log(
            "status",
            rr.TextLog(
                f"frame {report.frame}: code {report.code} {report.status}"
                + (f": {report.message}" if report.message else ""),
                level=level,
            ),
        )

    def log_map(self, rocks: list[dict[str, Any]], clouds: list[tuple[int, np.ndarray]]) -> None:
        """Log the reconstructed map (static): each rock's box and its fused points."""
        rr = self.rr
        self.rec.log(
            "world/map",
            rr.Boxes3D(
                centers=np.array([r["center_m"] for r in rocks], np.float32).reshape(-1, 3),
                sizes=np.array([[r["size_m"][1], r["size_m"][0], r["size_m"][2]] for r in rocks], np.float32).reshape(
                    -1, 3
                ),
                labels=[f"#{r['id']} {100 * r['height_m']:.0f} cm" for r in rocks],
            ),
            static=True,
        )
        if clouds:
            self.rec.log(
                "world/map/points",
                rr.Points3D(np.concatenate([c for _, c in clouds]).astype(np.float32), radii=0.002),
                static=True,
            )

    def _coloured(self, disparity_px: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB: the disparity on the turbo scale up to the search range, invalid black."""
        valid = np.isfinite(disparity_px)
        scaled = np.zeros(disparity_px.shape, np.uint8)
        scaled[valid] = np.clip(disparity_px[valid] * (255.0 / self.max_disparity_px), 0, 255).astype(np.uint8)
        coloured = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
        coloured[~valid] = 0
        return cv2.cvtColor(coloured, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        """Flush and close the file."""
        self.rec.flush()
        self.rec.disconnect()
