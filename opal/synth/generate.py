"""Synthesize a clip (opal-clip/1) of a named scenario, with exact ground truth."""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mapping.config import ZonesConfig
from vocab.frames import invert_transform, make_transform, rotation_y, rover_camera_transform
from opal.calibration import Mount, StereoCalibration
from opal.clip import ClipInfo, ClipWriter, StereoLayout, Truth, TruthRock
from vocab.logs import OdometryLog
from opal.config import CameraConfig
from opal.synth import faults as fault_lib
from opal.synth.config import SynthConfig
from opal.synth.motion import (
    draw_gyro_bias,
    frame_interval_s,
    make_imu,
    make_odometry,
    make_trajectory,
    on_log_clock,
    plan_length_frames,
)
from opal.synth.render import (CameraModel, Lighting, Scene, Sky, Surfaces, area_mean, auto_exposure_gain,
                               compress_jpeg, expose_image, vignetting_falloff)
from opal.synth.rocks import place_rock
from opal.synth.scenarios import Scenario, SceneLook, build_scenario
from opal.synth.terrain import make_terrain
from opal.synth.truth import compute_frame_truth

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, kw_only=True)
class SynthSettings:
    """What to synthesize, besides the scenario's name."""

    seed: int = 0
    frames: int | None = None  # None: as many as the scenario's walk fills
    faults: tuple[str, ...] = ()
    depth: bool = False  # write exact left-camera depth maps (depth/NNNNNN.npy, metres)
    video_rate: bool = False  # continuous walking filmed at synth.video_fps
    layout: StereoLayout = StereoLayout.PAIRS


def stereo_calibration(camera: CameraConfig, synth: SynthConfig) -> StereoCalibration:
    """The exact calibration of the synthetic pair: lens distortion and a mis-aligned right camera.

    OpenCV convention: x_right = R x_left + T; the right camera's centre is ``baseline`` to
    the left camera's +x.
    """
    w, h = camera.image_width_px, camera.image_height_px
    f = camera.focal_px
    K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    dist = np.array([synth.distortion_k1, 0.0, 0.0, 0.0, 0.0])
    # the right camera yawed (about camera y) and rolled (about camera z) a little
    c, s = np.cos(synth.right_roll_rad), np.sin(synth.right_roll_rad)
    R_left_right = rotation_y(synth.right_yaw_rad) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R = R_left_right.T
    centre = np.array([camera.baseline_m, 0.0, 0.0])
    return StereoCalibration(
        image_size=(w, h), K_left=K, dist_left=dist, K_right=K.copy(), dist_right=dist.copy(),
        R=R, T_m=-R @ centre,
        mount=Mount(height_m=camera.height_m, pitch_rad=camera.pitch_rad, roll_rad=camera.roll_rad),
        reprojection_error_px=0.0,
    )


# an automatic exposure sets its gain within 4 stops of the fixed one, either way (the camera's
# range of exposure time and analogue gain)
AUTO_EXPOSURE_RANGE = (1.0 / 16.0, 16.0)


def scene_look(scenario: Scenario, synth: SynthConfig, camera: CameraConfig) -> SceneLook:
    """The scenario's own look, or (the named scenarios) the one the config gives."""
    if scenario.look is not None:
        return scenario.look
    azimuth = synth.sun_azimuth_rad if scenario.sun_azimuth_rad is None else scenario.sun_azimuth_rad
    sky = Sky(synth.sky)
    lighting = Lighting(sun_elevation_rad=synth.sun_elevation_rad, sun_azimuth_rad=azimuth,
                        ambient=synth.ambient if sky is Sky.BLACK else max(synth.ambient, 0.25), sky=sky)
    surfaces = Surfaces(regolith_albedo=synth.regolith_albedo, regolith_contrast=synth.regolith_contrast,
                        rock_contrast=synth.rock_contrast)
    return SceneLook(lighting=lighting, surfaces=surfaces, exposure_stops=None, read_noise_dn=synth.image_noise,
                     lens_blur_px=synth.lens_blur_px, vignetting=synth.vignetting, jpeg_quality=synth.jpeg_quality,
                     camera_height_m=camera.height_m, camera_pitch_rad=camera.pitch_rad)


def build_scene(scenario: Scenario, look: SceneLook, rng: np.random.Generator) -> Scene:
    """Terrain, rocks (ids from 1), lighting and surfaces of a scenario."""
    terrain = make_terrain(scenario.terrain, rng)
    rocks = [place_rock(i + 1, spec, terrain, rng) for i, spec in enumerate(scenario.rocks)]
    return Scene(terrain, rocks, look.lighting, rng, surfaces=look.surfaces)


def scenario_for_seed(name: str, seed: int) -> Scenario:
    """The scenario ``synthesize_clip`` renders for a seed: its layout and factors, without rendering.

    Raises:
        ValueError: For an unknown scenario.
    """
    return build_scenario(name, np.random.default_rng(np.random.default_rng(seed).integers(2**63)))


@dataclass(frozen=True, slots=True)
class SynthSummary:
    """What was written."""

    path: Path
    frames: int
    rocks: int
    obstacles: int
    faults: tuple[tuple[str, int], ...]


@dataclass(frozen=True, slots=True, eq=False)
class _Rig:
    """The stereo camera as the renderer sees it: models, transforms and the lens' falloff."""

    left: CameraModel
    left_fine: CameraModel  # the pixel-area (supersampled) models, or the cameras themselves
    right_fine: CameraModel
    fine: int
    T_rover_camera: np.ndarray
    T_left_right: np.ndarray
    falloff: np.ndarray | None


def _rig(calibration, camera: CameraConfig, synth: SynthConfig, look) -> _Rig:
    size = calibration.image_size
    left_camera = CameraModel.build(calibration.K_left, calibration.dist_left, size)
    right_camera = CameraModel.build(calibration.K_right, calibration.dist_right, size)
    # the images may integrate each pixel's area (synth.supersample, or the scene's own); truth
    # and depth are of the pixel's centre, from the left camera itself
    fine = look.supersample or synth.supersample
    left_fine, right_fine = ((left_camera.supersampled(fine), right_camera.supersampled(fine)) if fine > 1
                             else (left_camera, right_camera))
    T_rover_camera = rover_camera_transform(height_m=camera.height_m, pitch_rad=camera.pitch_rad,
                                            roll_rad=camera.roll_rad)
    # right camera in the left camera's frame: x_left = R^T (x_right - T)
    T_left_right = make_transform(calibration.R.T, -calibration.R.T @ calibration.T_m)
    falloff = vignetting_falloff(size, look.vignetting) if look.vignetting > 0 else None
    return _Rig(left=left_camera, left_fine=left_fine, right_fine=right_fine, fine=fine,
                T_rover_camera=T_rover_camera, T_left_right=T_left_right, falloff=falloff)


def _frame_images(scene, rig: _Rig, T_scene_left, pool, *, look, synth: SynthConfig, active, layout: StereoLayout,
                  dust, image_rng, fault_rng):
    """One frame's left and right images, its faults applied; whether it keeps its images; the left view."""
    fine = rig.fine
    # the two views in parallel: ray casts, remaps and large numpy operations release the GIL
    right_job = pool.submit(scene.render, T_scene_left @ rig.T_left_right, rig.right_fine)
    view_left = scene.render(T_scene_left, rig.left)
    radiance_left = (view_left.radiance if fine == 1 else
                     area_mean(scene.render(T_scene_left, rig.left_fine).radiance, fine))
    radiance_right = area_mean(right_job.result().radiance, fine)
    if rig.falloff is not None:
        radiance_left, radiance_right = radiance_left * rig.falloff, radiance_right * rig.falloff
    gain = synth.exposure_gain
    if look.exposure_stops is not None:  # metered on the left view, set for both
        limits = (gain * AUTO_EXPOSURE_RANGE[0], gain * AUTO_EXPOSURE_RANGE[1])
        gain = auto_exposure_gain(radiance_left, target=synth.auto_exposure_target,
                                  stops=look.exposure_stops, limits=limits)
    gain = gain * (fault_lib.exposure_factor(fault_rng) if "exposure_jump" in active else 1.0)
    left, right = (expose_image(radiance, gain=gain, noise_sigma=look.read_noise_dn,
                                blur_sigma_px=look.lens_blur_px, rng=image_rng)
                   for radiance in (radiance_left, radiance_right))
    if "sky_glitch" in active:
        left, right = fault_lib.add_sky_glitch(left, right, view_left.rock_index == -2, fault_rng)
    if "lens_flare" in active:
        left, right = fault_lib.add_lens_flare(left, right, fault_rng)
    if "dust" in active:
        if dust[3] == 0:
            left = fault_lib.add_dust(left, dust[:2], dust[2])
        else:
            right = fault_lib.add_dust(right, dust[:2], dust[2])
    if look.jpeg_quality:  # in the camera, before the images travel
        left, right = compress_jpeg(left, look.jpeg_quality), compress_jpeg(right, look.jpeg_quality)
    images = True
    if layout is StereoLayout.PAIRS:
        images = "drop" not in active
    elif "drop" in active:
        left, right = np.zeros_like(left), np.zeros_like(right)  # a video keeps its slot
    if "corrupt" in active and layout is StereoLayout.SIDE_BY_SIDE:
        left = fault_lib.tear_frame(left, fault_rng)
    return left, right, images, view_left


def _write_logs(writer, trajectory, plan, synth: SynthConfig, log_rng) -> np.ndarray:
    """Write odometry.csv (its faults' gaps cut out) and imu.csv; return the IMU's gyro bias."""
    odometry = make_odometry(trajectory, synth, log_rng)
    for fault, onset in plan.onsets:
        if fault == "odometry_gap":
            t0 = trajectory.frame_t_s[onset]
            keep = (odometry.t_s < t0 - fault_lib.ODOMETRY_GAP_S[0]) | (odometry.t_s > t0 + fault_lib.ODOMETRY_GAP_S[1])
            odometry = OdometryLog(t_s=odometry.t_s[keep], left_rev=odometry.left_rev[keep],
                                   right_rev=odometry.right_rev[keep])
    writer.write_odometry(on_log_clock(odometry, synth))
    gyro_bias = draw_gyro_bias(synth, log_rng)
    writer.write_imu(on_log_clock(make_imu(trajectory, synth, log_rng, bias_rad_s=gyro_bias), synth))
    return gyro_bias


def _truth_rocks(scene, T_world_scene: np.ndarray) -> tuple[TruthRock, ...]:
    """The scene's rocks in the world frame (the rover at the first frame)."""
    yaw_world_scene = float(np.arctan2(T_world_scene[1, 0], T_world_scene[0, 0]))
    return tuple(
        TruthRock(id=r.id, center_m=tuple(round(float(v), 5) for v in (T_world_scene[:3, :3] @ r.center_m + T_world_scene[:3, 3])),
                  size_m=tuple(round(float(v), 5) for v in r.size_m),
                  yaw_rad=round(float(r.yaw_rad + yaw_world_scene), 5))
        for r in scene.rocks
    )


def synthesize_clip(
    name: str,
    out: str | Path,
    settings: SynthSettings,
    *,
    camera: CameraConfig,
    synth: SynthConfig,
    zones: ZonesConfig,
    obstacle_height_m: float,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SynthSummary:
    """Render scenario ``name`` into a clip folder ``out``.

    Deterministic for a seed: the same settings give the same files.

    Raises:
        ValueError: For an unknown scenario or fault, or a fault frame outside the clip.
    """
    rng = np.random.default_rng(settings.seed)
    rng.integers(2**63)  # the scenario's own generator, drawn alike by scenario_for_seed
    scenario = scenario_for_seed(name, settings.seed)
    look = scene_look(scenario, synth, camera)
    camera = replace(camera, height_m=look.camera_height_m, pitch_rad=look.camera_pitch_rad)
    n_frames = settings.frames or plan_length_frames(list(scenario.plan), synth, video_rate=settings.video_rate)
    plan = fault_lib.parse_faults(list(settings.faults), n_frames, np.random.default_rng(rng.integers(2**63)))
    scene = build_scene(scenario, look, np.random.default_rng(rng.integers(2**63)))
    trajectory = make_trajectory(list(scenario.plan), n_frames, scene.terrain, synth,
                                 np.random.default_rng(rng.integers(2**63)), video_rate=settings.video_rate)
    calibration = stereo_calibration(camera, synth)
    size = calibration.image_size
    rig = _rig(calibration, camera, synth, look)
    T_world_scene = invert_transform(trajectory.pose_at(float(trajectory.frame_t_s[0])))
    image_rng = np.random.default_rng(rng.integers(2**63))
    fault_rng = np.random.default_rng(rng.integers(2**63))
    dust = (fault_rng.uniform(0.2, 0.8) * size[0], fault_rng.uniform(0.5, 0.9) * size[1],
            fault_rng.uniform(25, 45), fault_rng.integers(0, 2))  # x, y, radius, which lens

    interval = frame_interval_s(synth, video_rate=settings.video_rate)
    info = ClipInfo(name=name, fps=1.0 / interval, image_size=size, stereo=settings.layout)
    out = Path(out)
    frames = []
    with ClipWriter(out, info, calibration, overwrite=overwrite) as writer, \
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="render-right") as pool:
        if settings.depth:
            (out / "depth").mkdir()
        for index, t_s in enumerate(trajectory.frame_t_s):
            t_s = round(float(t_s), 6)
            active = plan.active(index, t_s, trajectory.frame_t_s)
            T_scene_rover = trajectory.pose_at(t_s)
            left, right, images, view_left = _frame_images(
                scene, rig, T_scene_rover @ rig.T_rover_camera, pool, look=look, synth=synth, active=active,
                layout=settings.layout, dust=dust, image_rng=image_rng, fault_rng=fault_rng)
            writer.write_pair(index, t_s, left, right, images=images)
            if "corrupt" in active and settings.layout is StereoLayout.PAIRS and images:
                png = out / "left" / f"{index:06d}.png"
                data = png.read_bytes()
                png.write_bytes(data[: len(data) // 3])  # truncated, as by a failed transfer
            if settings.depth:
                np.save(out / "depth" / f"{index:06d}.npy", view_left.depth_m)
            frames.append(compute_frame_truth(
                frame=index, t_s=t_s, scene=scene, T_scene_rover=T_scene_rover,
                T_world_scene=T_world_scene, T_rover_camera=rig.T_rover_camera, camera=rig.left,
                rendering=view_left, zones=zones, obstacle_height_m=obstacle_height_m, faults=active,
            ))
            if progress is not None:
                progress(index + 1, n_frames)
        gyro_bias = _write_logs(writer, trajectory, plan, synth, np.random.default_rng(rng.integers(2**63)))
        extra = {"scenario": name, "description": scenario.description, "seed": settings.seed,
                 "faults_injected": [{"fault": f, "frame": i} for f, i in plan.onsets],
                 "gyro_bias_rad_s": [round(float(v), 6) for v in gyro_bias],
                 "log_clock_offset_s": synth.log_clock_offset_s}
        if scenario.factors is not None:
            extra["factors"] = scenario.factors
        writer.write_truth(Truth(rocks=_truth_rocks(scene, T_world_scene), frames=tuple(frames),
                                 source="synthetic", extra=extra))
    obstacles = sum(1 for r in scene.rocks if r.size_m[2] > obstacle_height_m)
    return SynthSummary(path=out, frames=n_frames, rocks=len(scene.rocks), obstacles=obstacles,
                        faults=plan.onsets)


def with_ideal_optics(synth: SynthConfig) -> SynthConfig:
    """The same config with no distortion and perfectly aligned cameras (rectification = identity)."""
    return replace(synth, distortion_k1=0.0, right_yaw_rad=0.0, right_roll_rad=0.0)

