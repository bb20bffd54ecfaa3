"""Offline map reconstruction: the run, plus each rock's points fused over every frame (open3d).

Outputs in the folder: report.jsonl, map.json, rocks.ply, map.png, annotated.mp4 (H.264, so a
browser plays it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from opal.app.config import Config
from opal.app.report import FrameReport, read_reports
from opal.app.runtime import run_clip
from tracking.models import rock_footprint
from vocab.zones import Zone

MAP_MARGIN_M = 0.3  # map.png: room round what is drawn
MAP_MIN_SPAN_M = 1.0  # and at least this much on each axis
VOXEL_M = 0.005
OUTLIER_NEIGHBOURS = 20
OUTLIER_STD_RATIO = 2.0
BANNER = {
    Zone.CLEAR.value: (60, 160, 60),
    Zone.STOP.value: (0, 190, 255),
    Zone.DANGER.value: (0, 90, 255),
    Zone.BLIND.value: (40, 40, 220),
    Zone.UNKNOWN.value: (128, 128, 128),
}  # BGR


@dataclass(slots=True)
class RockPoints:
    """One track's fused evidence: world points, their heights, and where it was seen from."""

    points: list[np.ndarray] = field(default_factory=list)
    heights: list[np.ndarray] = field(default_factory=list)
    viewpoints: list[np.ndarray] = field(default_factory=list)
    nearest_m: float = math.inf
    width_m: float = 0.0  # the latest measured


@dataclass(frozen=True, slots=True)
class MappedRock:
    """A rock of the reconstructed map (world frame)."""

    id: int
    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]  # width across the view, length along it, height
    height_m: float
    obb: dict[str, Any]
    points: int
    nearest_seen_m: float

    def to_dict(self) -> dict[str, Any]:
        """The rock as map.json writes it."""
        return {
            "id": self.id,
            "center_m": list(self.center_m),
            "size_m": list(self.size_m),
            "height_m": self.height_m,
            "obb": self.obb,
            "points": self.points,
            "nearest_seen_m": self.nearest_seen_m,
        }


def fuse_rock(
    rock_id: int, evidence: RockPoints, *, front_m: np.ndarray, width_m: float
) -> tuple[MappedRock, np.ndarray] | None:
    """Fuse a rock's points (voxel down-sampling, statistical outlier removal) and measure it.

    The camera sees a rock's front and sides only; its hidden length is taken as its larger
    seen size (width or height: boulders are about as long as they are wide or tall), so the
    centre is the middle of the seen footprint's width, half that length behind its front, along
    the mean viewing direction. Only points near the track's rock count (a detection that
    merged two rocks in line brings the other's points too). Returns None when too few survive.
    """
    import open3d as o3d

    points = np.concatenate(evidence.points)
    heights = np.concatenate(evidence.heights)
    near = np.hypot(*(points[:, :2] - front_m[:2]).T) <= max(1.5 * width_m, 0.15)
    points, heights = points[near], heights[near]
    if points.shape[0] < OUTLIER_NEIGHBOURS:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    # the height above the local ground rides along in the colour channel through the filters
    colours = np.zeros((heights.size, 3))
    colours[:, 0] = heights
    cloud.colors = o3d.utility.Vector3dVector(colours)
    cloud = cloud.voxel_down_sample(VOXEL_M)
    cloud, _ = cloud.remove_statistical_outlier(nb_neighbors=OUTLIER_NEIGHBOURS, std_ratio=OUTLIER_STD_RATIO)
    kept = np.asarray(cloud.points)
    if kept.shape[0] < 10:
        return None
    kept_heights = np.asarray(cloud.colors)[:, 0]
    try:
        box = cloud.get_oriented_bounding_box()
        obb = {
            "center_m": np.asarray(box.center).tolist(),
            "R": np.asarray(box.R).tolist(),
            "extent_m": np.asarray(box.extent).tolist(),
        }
    except RuntimeError:  # degenerate (flat) point set
        obb = {}
    view = np.mean([kept.mean(axis=0)[:2] - v[:2] for v in evidence.viewpoints], axis=0)
    view /= max(float(np.linalg.norm(view)), 1e-9)
    across = np.array([-view[1], view[0]])
    along_coords = kept[:, :2] @ view
    across_coords = kept[:, :2] @ across
    width = float(np.percentile(across_coords, 98) - np.percentile(across_coords, 2))
    front = float(np.asarray(front_m[:2]) @ view)  # the track's filtered front face: better than any percentile
    middle = 0.5 * float(np.percentile(across_coords, 98) + np.percentile(across_coords, 2))
    height = float(kept_heights.max())  # the outliers are gone; the top is what is left highest
    xy, _ = rock_footprint(view * front + across * middle, view, width, height)
    ground_z = float(np.median(kept[:, 2] - kept_heights))
    center = (float(xy[0]), float(xy[1]), ground_z + height / 2.0)
    length = max(width, height, float(np.percentile(along_coords, 98) - front))
    return MappedRock(
        id=rock_id,
        center_m=center,
        size_m=(width, length, height),
        height_m=height,
        obb=obb,
        points=int(kept.shape[0]),
        nearest_seen_m=evidence.nearest_m,
    ), kept


class H264Writer:
    """An H.264 mp4 (yuv420p, the one kind every browser plays) written frame by frame (PyAV).

    Example:
        with H264Writer(path, (640, 480), fps=2.0, crf=20) as video:
            video.write(bgr_image)
    """

    def __init__(self, path: Path, size: tuple[int, int], *, fps: float, crf: int) -> None:
        from fractions import Fraction

        import av

        w, h = size
        self.size = (w + w % 2, h + h % 2)  # 4:2:0 needs even sides
        self.container = av.open(str(path), mode="w", options={"movflags": "+faststart"})  # playable while loading
        self.stream = self.container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        self.stream.width, self.stream.height = self.size
        self.stream.pix_fmt = "yuv420p"
        self.stream.options = {"crf": str(crf)}
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        """Append an (H, W, 3) uint8 BGR frame of the writer's size (odd sides padded)."""
        import av

        w, h = self.size
        if image.shape[:2] != (h, w):
            image = cv2.copyMakeBorder(image, 0, h - image.shape[0], 0, w - image.shape[1], cv2.BORDER_REPLICATE)
        for packet in self.stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()

    def __enter__(self) -> H264Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def reconstruct(
    clip_path, out: Path, config: Config, *, progress=None, calibration: Path | None = None, rerun: Path | None = None
) -> dict[str, Any]:
    """Run the clip (or bag), fuse the rocks, write the map, pictures and video; return map.json's data.

    Args:
        calibration: A calibration.yaml replacing a bag's CameraInfo (bags only).
        rerun: Also write a Rerun recording of the run and the map there.
    """
    from opal.app.source import open_source

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open_source(clip_path, config, calibration=calibration) as clip:
        return _reconstruct(clip, out, config, progress=progress, rerun=rerun)


def _reconstruct(clip, out: Path, config: Config, *, progress, rerun: Path | None) -> dict[str, Any]:
    evidence: dict[int, RockPoints] = {}
    trajectory: list[list[float]] = []
    size = clip.info.image_size
    log = None
    if rerun is not None:
        from opal.app.rerun_log import RerunLog

        log = RerunLog(rerun, max_disparity_px=config.stereo.num_disparities, name=clip.info.name)
    video = H264Writer(out / "annotated.mp4", size, fps=config.video.playback_fps(clip.info.fps), crf=config.video.crf)

    def on_frame(report, pair, result, frame_pose) -> None:
        if log is not None:
            log.on_frame(report, pair, result, frame_pose)
        T = frame_pose.pose.T_world_rover
        trajectory.append([float(T[0, 3]), float(T[1, 3]), float(math.atan2(T[1, 0], T[0, 0]))])
        if result is not None:
            for detection, entry in zip(result.detections, report.detections):
                track_id = entry.track_id
                if track_id is None or detection.points_rover_m.shape[0] == 0:
                    continue
                rock = evidence.setdefault(track_id, RockPoints())
                rock.points.append(detection.points_rover_m @ T[:3, :3].T + T[:3, 3])
                rock.heights.append(detection.points_height_m)
                rock.viewpoints.append(T[:3, 3].copy())
                rock.nearest_m = min(rock.nearest_m, detection.distance_m)
                rock.width_m = detection.width_m
        video.write(annotate(pair, report, size))

    try:
        summary = run_clip(clip, config, out / "report.jsonl", progress=progress, on_frame=on_frame)
    finally:
        video.close()
    final = read_reports(out / "report.jsonl")[-1]
    believed = {t.id: t for t in final.tracks if t.state != "tentative"}
    rocks, clouds = [], []
    for rock_id, track in believed.items():
        if rock_id not in evidence:
            continue
        fused = fuse_rock(
            rock_id, evidence[rock_id], front_m=np.array(track.position_m), width_m=evidence[rock_id].width_m
        )
        if fused is not None:
            rocks.append(fused[0])
            clouds.append((rock_id, fused[1]))
    write_ply(out / "rocks.ply", clouds)
    if log is not None:
        log.log_map([r.to_dict() for r in rocks], clouds)
        log.close()
    data = {
        "format": "opal-map/1",
        "clip": str(clip.path),
        "clip_name": clip.info.name,
        "frames": summary.frames,
        "rocks": [r.to_dict() for r in rocks],
        "trajectory": trajectory,
        "tracks": final.to_dict()["tracks"],
        "zones": list(summary.zones),
        "codes": summary.codes,
    }
    (out / "map.json").write_text(json.dumps(data, indent=1))
    draw_map(out / "map.png", data, config)
    return data


def write_ply(path: Path, clouds: list[tuple[int, np.ndarray]]) -> None:
    """All rocks' fused points, one colour a rock."""
    if not clouds:  # open3d refuses to write an empty cloud: a valid PLY with no vertex
        path.write_text(
            "ply\nformat ascii 1.0\ncomment opal reconstruct: no confirmed rock\nelement vertex 0\n"
            "property double x\nproperty double y\nproperty double z\nend_header\n"
        )
        return
    import open3d as o3d

    cloud = o3d.geometry.PointCloud()
    if clouds:
        points = np.concatenate([c for _, c in clouds])
        palette = np.array([[0.9, 0.3, 0.2], [0.2, 0.6, 0.9], [0.3, 0.8, 0.3], [0.9, 0.7, 0.1], [0.7, 0.3, 0.8]])
        colours = np.concatenate(
            [np.tile(palette[i % len(palette)], (c.shape[0], 1)) for i, (_, c) in enumerate(clouds)]
        )
        cloud.points = o3d.utility.Vector3dVector(points)
        cloud.colors = o3d.utility.Vector3dVector(colours)
    o3d.io.write_point_cloud(str(path), cloud)


def annotate(pair, report: FrameReport, size: tuple[int, int]) -> np.ndarray:
    """The left image with the frame's boxes, track ids and distances, and a zone banner."""
    from opal.status import FrameError

    w, h = size
    if isinstance(pair, FrameError) or pair is None:
        image = np.zeros((h, w, 3), np.uint8)
        cv2.putText(
            image,
            f"frame {report.frame}: {report.message[:60]}",
            (10, h // 2),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (200, 200, 200),
            1,
            cv2.LINE_AA,
        )
    else:
        image = pair.left if pair.left.ndim == 3 else cv2.cvtColor(pair.left, cv2.COLOR_GRAY2BGR)
        image = image.copy()
    states = {t.id: t.state for t in report.tracks}
    for d in report.detections:
        x0, y0, x1, y1 = d.box_px
        state = states.get(d.track_id, "")
        colour = (0, 220, 255) if state == "confirmed" else (160, 160, 160)
        cv2.rectangle(image, (x0, y0), (x1, y1), colour, 1)
        label = f"#{d.track_id} {d.distance_m:.2f} m" if d.track_id else f"{d.distance_m:.2f} m"
        cv2.putText(image, label, (x0, max(y0 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    zone = report.zone
    cv2.rectangle(image, (0, 0), (w, 22), BANNER.get(zone, (128, 128, 128)), -1)
    closest = report.closest
    text = f"frame {report.frame}  {zone.upper()}"
    if closest:
        seen = "in view" if closest.in_view else "from memory"
        text += f"  closest #{closest.track_id} {closest.distance_m:.2f} +- {closest.distance_sigma_m:.2f} m ({seen})"
    if report.code:
        text += f"  code {report.code}"
    cv2.putText(image, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def draw_map(path: Path, data: dict[str, Any], config: Config) -> dict[str, Any]:
    """Top-down map: trajectory, rocks as 2-sigma ellipses coloured by height, corridor, zone lines.

    Returns:
        Its layout: the world x and y limits (m), metres a pixel along each, and whether the
        title lies inside the picture.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    trajectory = np.array(data["trajectory"]) if data["trajectory"] else np.zeros((1, 3))
    ax.plot(trajectory[:, 1], trajectory[:, 0], "-", color="0.3", lw=1.5, label="rover path")
    ax.plot(trajectory[0, 1], trajectory[0, 0], "o", color="0.3", ms=5, label="start")
    end_x, end_y, end_yaw = trajectory[-1]
    ax.annotate(
        "",
        xy=(end_y + 0.15 * math.sin(end_yaw), end_x + 0.15 * math.cos(end_yaw)),
        xytext=(end_y, end_x),
        arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.5},
    )
    _draw_corridor(ax, trajectory[-1], config)
    _draw_rocks(fig, ax, data)
    ax.set_xlabel("world y (m, left +)")
    ax.set_ylabel("world x (m, forward at start)")
    # limits round everything drawn (at least MAP_MIN_SPAN_M a side), equal metres on both axes: the
    # shorter side grows to fill the figure instead of a straight walk shrinking into a strip
    drawn = np.vstack(
        [trajectory[:, :2]]
        + [np.array(line.get_xydata())[:, ::-1] for line in ax.get_lines()]
        + [
            np.array([[*p.center[::-1]]]) + np.array([[-1, -1], [1, 1]]) * [p.height / 2, p.width / 2]
            for p in ax.patches
        ]
    )
    lo, hi = drawn.min(axis=0) - MAP_MARGIN_M, drawn.max(axis=0) + MAP_MARGIN_M
    middle, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, MAP_MIN_SPAN_M / 2)
    ax.dataLim.set_points(np.array([middle[::-1] - half[::-1], middle[::-1] + half[::-1]]))
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view(tight=True)
    ax.invert_xaxis()  # left (+y) on the left, as seen from above
    ax.grid(True, lw=0.3)
    ax.set_title(
        f"OPAL map: {len(data['rocks'])} rocks, {data['frames']} frames\n"
        "ellipses: rock size + 2 sigma; lines: corridor and zones at the last pose",
        fontsize=9,
    )
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    fig.canvas.draw()
    box, title, canvas = ax.get_window_extent(), ax.title.get_window_extent(), fig.bbox
    (y_left, y_right), (x_lo, x_hi) = ax.get_xlim(), ax.get_ylim()
    layout = {
        "world_x_m": (x_lo, x_hi),
        "world_y_m": (min(y_left, y_right), max(y_left, y_right)),
        "metres_per_px_x": (x_hi - x_lo) / box.height,
        "metres_per_px_y": abs(y_left - y_right) / box.width,
        "title_inside": bool(title.x0 >= canvas.x0 and title.x1 <= canvas.x1 and title.y1 <= canvas.y1),
    }
    plt.close(fig)
    return layout


def _draw_corridor(ax, pose: np.ndarray, config: Config) -> None:
    """The walking corridor ahead of the last pose (x, y, yaw) and the zone lines across it."""
    half = config.zones.corridor_half_width_m
    x, y, yaw = pose
    forward, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    for sign in (-1, 1):
        a = np.array([x, y]) + sign * half * left
        b = a + 1.5 * forward
        ax.plot([a[1], b[1]], [a[0], b[0]], "--", color="tab:blue", lw=0.8, label="corridor" if sign < 0 else None)
    for name, distance, colour in (
        ("blind", config.zones.blind_m, "tab:red"),
        ("danger", config.zones.danger_m, "tab:orange"),
        ("stop", config.zones.stop_m, "goldenrod"),
    ):
        centre = np.array([x, y]) + distance * forward
        a, b = centre - half * left, centre + half * left
        ax.plot([a[1], b[1]], [a[0], b[0]], "-", color=colour, lw=1.2, label=f"{name} line")


def _draw_rocks(fig, ax, data: dict[str, Any]) -> None:
    """The believed tracks as ellipses of their rock's size plus 2 sigma, coloured by height."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    heights = [t for t in data["tracks"] if t["state"] != "tentative"]
    cmap = plt.get_cmap("viridis")
    by_id = {r["id"]: r for r in data["rocks"]}
    for track in heights:
        rock = by_id.get(track["id"])
        height = rock["height_m"] if rock else 0.05
        px, py = rock["center_m"][:2] if rock else track["position_m"][:2]
        sx, sy = track["sigma_m"][:2]
        colour = cmap(min(height / 0.35, 1.0))
        ax.add_patch(
            Ellipse(
                (py, px),
                width=4 * sy + (rock["size_m"][0] if rock else 0.05),
                height=4 * sx + (rock["size_m"][1] if rock else 0.05),
                color=colour,
                alpha=0.6,
            )
        )
        ax.annotate(f"#{track['id']} {100 * height:.0f} cm", (py, px), fontsize=7, ha="center")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 0.35))
    fig.colorbar(sm, ax=ax, shrink=0.7, label="rock height (m)")
