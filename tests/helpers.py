"""Test helpers: small calibrations and clips written by the project's own writer, and the disk
cache of rendered clips that the ``rendered_clip`` fixture (tests/conftest.py) draws on."""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from opal.calibration import Mount, StereoCalibration
from opal.clip import (
    ClipInfo,
    ClipWriter,
    FrameTimes,
    StereoLayout,
    Truth,
    TruthClosest,
    TruthFrame,
    TruthFrameRock,
    TruthRock,
    read_frame_times,
    read_imu,
    read_odometry,
    read_truth,
    write_frame_times,
    write_imu,
    write_odometry,
    write_truth,
)
from vocab.logs import ImuLog, OdometryLog

SMALL_SIZE = (64, 48)


def make_calibration(size: tuple[int, int] = SMALL_SIZE) -> StereoCalibration:
    """A slightly distorted, slightly mis-aligned pair, to exercise every field."""
    w, h = size
    f = w / (2 * np.tan(np.radians(65) / 2))
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    angle = np.radians(0.3)
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    return StereoCalibration(
        image_size=size,
        K_left=K,
        dist_left=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]),
        K_right=K * np.array([[1.001], [1.001], [1.0]]),
        dist_right=np.zeros(5),
        R=R,
        T_m=np.array([-0.040, 0.0005, 0.0]),
        mount=Mount(height_m=0.10, pitch_rad=0.02, roll_rad=-0.01, x_m=0.0, y_m=0.0),
        reprojection_error_px=0.12,
    )


def make_truth(n_frames: int) -> Truth:
    frames = tuple(
        TruthFrame(
            frame=i,
            t_s=i * 0.5,
            T_world_rover=np.eye(4),
            rocks=(
                TruthFrameRock(
                    id=1,
                    box_px=(10, 20, 30, 40) if i % 2 == 0 else None,
                    visible_fraction=1.0 if i % 2 == 0 else 0.0,
                    distance_m=1.0 - 0.05 * i,
                    lateral_m=0.02,
                ),
            ),
            closest=TruthClosest(id=1, distance_m=1.0 - 0.05 * i),
            zone="clear",
            faults=("sky_glitch",) if i == 1 else (),
        )
        for i in range(n_frames)
    )
    rocks = (TruthRock(id=1, center_m=(1.1, 0.02, 0.05), size_m=(0.2, 0.15, 0.1), yaw_rad=0.3),)
    return Truth(rocks=rocks, frames=frames)


def random_images(n: int, size: tuple[int, int] = SMALL_SIZE, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = size
    return [rng.integers(0, 256, (h, w), dtype=np.uint8) for _ in range(n)]


def write_clip(
    path: Path,
    *,
    n_frames: int = 4,
    layout: StereoLayout = StereoLayout.PAIRS,
    with_logs: bool = True,
    size: tuple[int, int] = SMALL_SIZE,
) -> Path:
    """Write a small clip of random-texture frames, with logs and truth."""
    info = ClipInfo(name="small", fps=2.0, image_size=size, stereo=layout)
    images = random_images(2 * n_frames, size)
    with ClipWriter(path, info, make_calibration(size)) as writer:
        for i in range(n_frames):
            writer.write_pair(i, 0.5 * i, images[2 * i], images[2 * i + 1])
        if with_logs:
            t = np.arange(0, 0.5 * n_frames, 0.05)
            writer.write_odometry(OdometryLog(t_s=t, left_rev=0.3 * t, right_rev=0.31 * t))
            rng = np.random.default_rng(1)
            writer.write_imu(
                ImuLog(
                    t_s=t,
                    gyro_rad_s=rng.normal(0, 0.01, (t.size, 3)),
                    accel_m_s2=rng.normal([0, 0, 9.81], 0.05, (t.size, 3)),
                )
            )
            writer.write_truth(make_truth(n_frames))
    return path


def cut_clip(source: Path, out: Path, first_frame: int) -> Path:
    """The clip as a recording begun at ``first_frame``: frames from it on (numbered from 0), log
    rows from its time on (mid-walk: no standstill before), truth in the world of its rover frame.

    Only for PNG-pair clips (copies the files).
    """
    times = read_frame_times(source / "frames.csv")
    t0 = float(times.t_s[first_frame])
    out.mkdir(parents=True)
    for name in ("clip.yaml", "calibration.yaml"):
        shutil.copy(source / name, out / name)
    for side in ("left", "right"):
        (out / side).mkdir()
        for new, old in enumerate(times.frame[first_frame:]):
            if (source / side / f"{old:06d}.png").exists():
                shutil.copy(source / side / f"{old:06d}.png", out / side / f"{new:06d}.png")
    kept = times.frame[first_frame:]
    write_frame_times(FrameTimes(frame=np.arange(kept.size), t_s=times.t_s[first_frame:]), out / "frames.csv")
    legs, imu = read_odometry(source / "odometry.csv"), read_imu(source / "imu.csv")
    keep, keep_imu = legs.t_s >= t0, imu.t_s >= t0
    write_odometry(
        OdometryLog(t_s=legs.t_s[keep], left_rev=legs.left_rev[keep], right_rev=legs.right_rev[keep]),
        out / "odometry.csv",
    )
    write_imu(
        ImuLog(t_s=imu.t_s[keep_imu], gyro_rad_s=imu.gyro_rad_s[keep_imu], accel_m_s2=imu.accel_m_s2[keep_imu]),
        out / "imu.csv",
    )
    truth = read_truth(source / "truth.json")
    T_new_old = np.linalg.inv(truth.frames[first_frame].T_world_rover)
    yaw = float(np.arctan2(T_new_old[1, 0], T_new_old[0, 0]))
    rocks = tuple(
        dataclasses.replace(
            r,
            center_m=tuple(float(v) for v in T_new_old[:3, :3] @ r.center_m + T_new_old[:3, 3]),
            yaw_rad=r.yaw_rad + yaw,
        )
        for r in truth.rocks
    )
    frames = tuple(
        dataclasses.replace(f, frame=f.frame - first_frame, T_world_rover=T_new_old @ f.T_world_rover)
        for f in truth.frames[first_frame:]
    )
    write_truth(dataclasses.replace(truth, rocks=rocks, frames=frames), out / "truth.json")
    return out


# --- rendered clips, cached on disk by content -------------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
PROJECT_PACKAGES = ("opal", "mapping", "tracking")
CACHE_KEPT_DAYS = 14  # an entry no run has used for this long is deleted (old synth code's clips)


def clip_cache_root() -> Path:
    """Where rendered test clips are kept: $OPAL_TEST_CLIPS, else $XDG_CACHE_HOME/opal/test-clips (~/.cache)."""
    configured = os.environ.get("OPAL_TEST_CLIPS")
    if configured:
        return Path(configured)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "opal" / "test-clips"


def _module_file(name: str) -> Path | None:
    if name.split(".")[0] not in PROJECT_PACKAGES:
        return None
    path = ROOT.joinpath(*name.split("."))
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    return path.with_suffix(".py") if path.with_suffix(".py").is_file() else None


def source_files(modules: Iterable[str]) -> list[Path]:
    """The project's source files these modules can run: them and what they import of the project,
    transitively, read from the import statements (a lazy import inside a function counts too)."""
    todo, seen = list(modules), set()
    while todo:
        name = todo.pop()
        path = _module_file(name)
        if path is None or path in seen:
            continue
        seen.add(path)
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # importing a.b.c runs a and a.b
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                todo += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                todo += [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
    return sorted(seen)


def library_versions(*distributions: str) -> tuple[tuple[str, str], ...]:
    """(name, version) of the installed distributions among these (a missing one is left out)."""
    from importlib.metadata import PackageNotFoundError, version

    found = []
    for name in distributions:
        try:
            found.append((name, version(name)))
        except PackageNotFoundError:
            continue
    return tuple(found)


def content_key(*, sources: Iterable[Path], settings: object) -> str:
    """A hash of the sources' bytes and of ``settings`` (anything with a stable repr)."""
    digest = hashlib.sha256(repr(settings).encode())
    for path in sources:
        digest.update(str(path.relative_to(ROOT)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


def _manifest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.opal-cache.json"
    }


def cached_render(root: Path, name: str, key: str, render: Callable[[Path], None]) -> Path:
    """The folder ``render`` writes for ``key``, rendered once and then reused from ``root``.

    Safe when several processes (pytest-xdist workers, two test runs) ask at once: the first
    takes the key's lock file and renders into a temporary folder renamed into place when
    complete; the others wait on the lock and reuse it. An entry whose files no longer match
    the manifest written with it (a test or a person changed it) is rendered again.
    """
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{name}-{key}"
    with open(root / f"{name}-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        manifest = final / "manifest.opal-cache.json"
        if final.is_dir():
            if manifest.is_file() and json.loads(manifest.read_text()) == _manifest(final):
                os.utime(final)  # used: kept another CACHE_KEPT_DAYS
                return final
            shutil.rmtree(final)
        partial = root / f".{name}-{key}.{os.getpid()}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        render(partial)
        (partial / "manifest.opal-cache.json").write_text(json.dumps(_manifest(partial)))
        os.rename(partial, final)
    return final


def synthesize_with(config, name: str, out: Path, settings) -> Path:
    """``opal.synth.generate.synthesize_clip`` of scenario ``name`` with the configuration's camera,
    renderer, zones and obstacle line (what ``opal synth`` passes); returns ``out``."""
    from opal.synth.generate import synthesize_clip

    synthesize_clip(
        name,
        out,
        settings,
        camera=config.camera,
        synth=config.synth,
        zones=config.zones,
        obstacle_height_m=config.classify.obstacle_height_m,
    )
    return out


_READING = threading.Lock()  # one thread of this process reads a kept view at a time (shared_views)


@contextlib.contextmanager
def shared_views(folder: Path, scene_key: str):
    """While inside, every view the renderer casts (``Scene.render``) is kept in ``folder`` and
    reused when the same scene is seen from the same pose by the same camera.

    The variants of one scenario (its faults, its length, depth or not, pairs or a video) walk
    the same poses and differ only in what is done to the images after the cast, so one cast
    a pose serves them all; the clips come out byte for byte as rendered alone
    (tests/test_clip_cache.py checks it). ``scene_key`` must name everything the scene is
    built from (scenario, seed, configuration, renderer code); the pose and the camera's rays
    are keyed here. Safe across processes: one casts a view under its lock, the others read it.
    """
    from unittest import mock

    from opal.synth.render import Rendering, Scene

    cast = Scene.render
    names = [field.name for field in dataclasses.fields(Rendering)]
    folder.mkdir(parents=True, exist_ok=True)

    def render(scene: Scene, T_scene_camera: np.ndarray, camera) -> Rendering:
        digest = hashlib.sha256(scene_key.encode())
        for array in (np.asarray(T_scene_camera), camera.rays_camera, camera.K, camera.dist):
            digest.update(np.ascontiguousarray(array).tobytes())
        path = folder / f"{digest.hexdigest()[:24]}.npz"
        with open(path.with_suffix(".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if path.is_file():
                # the right view is cast in a thread beside the left (opal.synth.generate); np.load
                # parses each array's header with ast, and CPython 3.11's AST constructor can fail when two
                # threads parse at once ("AST constructor recursion depth mismatch", gh-106905)
                with _READING, np.load(path) as kept:
                    return Rendering(**{name: kept[name] for name in names})
            view = cast(scene, T_scene_camera, camera)
            partial = path.with_suffix(f".{os.getpid()}.partial.npz")
            np.savez(partial, **{name: getattr(view, name) for name in names})
            os.replace(partial, path)
            return view

    with mock.patch.object(Scene, "render", render):
        yield


def prune_clip_cache(root: Path, *, now_s: float | None = None) -> list[Path]:
    """Delete the entries (and lock files) no run has used for CACHE_KEPT_DAYS, and partial renders a day old."""
    if not root.is_dir():
        return []
    now_s = time.time() if now_s is None else now_s
    removed = []
    for entry in root.iterdir():
        age_days = (now_s - entry.stat().st_mtime) / 86400
        partial = entry.name.endswith(".partial")
        if entry.is_dir() and (age_days > CACHE_KEPT_DAYS or (partial and age_days > 1)):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
        elif entry.suffix == ".lock" and age_days > CACHE_KEPT_DAYS:  # opened (and so touched) at every use
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def rover_geometry():
    """The rover's rectified 640 x 480 stereo geometry: f 502 px, 4 cm baseline, 10 cm up, level."""
    from opal.cloud import StereoGeometry
    from vocab.frames import rover_camera_transform

    return StereoGeometry(
        focal_px=502.0,
        cx_px=319.5,
        cy_px=239.5,
        baseline_m=0.04,
        T_rover_camera=rover_camera_transform(height_m=0.10),
        image_size=(640, 480),
    )


def exact_match(disparity: np.ndarray):
    """A matcher's output that is exactly ``disparity`` (NaN: unmatched), every pixel textured and trusted."""
    from opal.stereo import Disparity, StereoMatch

    return StereoMatch(
        disparity=Disparity(disparity_px=disparity, confidence=np.ones_like(disparity)),
        obstacle_textured=np.ones(disparity.shape, bool),
        matched_share=1.0,
        ground_disparity_px=disparity,
        noise_sigma_dn=1.0,
    )


def level_ground(geometry, roi) -> tuple[np.ndarray, object]:
    """A level ground's exact disparity (NaN under 1 px) and the ground the detector fits to it."""
    from opal.config import GroundConfig
    from opal.ground import AttitudePrior, expected_plane, fit_ground
    from opal.stereo import Disparity

    w, h = geometry.image_size
    alpha, beta, gamma, _ = expected_plane(AttitudePrior(), geometry)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = (alpha * (u - geometry.cx_px) + beta * (v - geometry.cy_px) + gamma).astype(np.float32)
    d[d < 1] = np.nan
    fit = fit_ground(
        Disparity(disparity_px=d.copy(), confidence=np.ones_like(d)),
        roi,
        geometry,
        prior=AttitudePrior(),
        nominal_height_m=float(geometry.T_rover_camera[2, 3]),
        min_confidence=0.5,
        config=GroundConfig(),
    )
    return d, fit.model
