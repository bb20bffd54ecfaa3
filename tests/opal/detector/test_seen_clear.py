"""A dark rock in shade is a rock; a corridor the camera did not see is not `clear` (issue 22).

The case from the independent scenes: a dark rock 9 cm high and 12 cm wide, in shade, straight
ahead, whose face has matched disparities but little gradient in grey levels. A texture gate in
grey levels removed its points and the report said `clear` while the truth went stop, danger,
blind. The gates are now against the frame's own noise, and a frame vouches for a clear
corridor only as far as it saw its ground.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from opal.app.config import load_config
from opal.app.runtime import Runtime, pose_unknown
from opal.app.scoring.matching import CountRule, match_frame
from opal.clip import StereoPair, open_clip
from opal.detector import Detector
from opal.synth import scenarios
from opal.synth.generate import SynthSettings, synthesize_clip
from opal.synth.motion import Segment
from opal.synth.render import Lighting, Sky, Surfaces
from opal.synth.rocks import RockShape, RockSpec
from opal.synth.scenarios import Scenario, SceneLook
from opal.synth.terrain import TerrainSpec

CONFIG = load_config()


def _dark_rock_in_shade(rng: np.random.Generator) -> Scenario:
    """A dark, almost untextured rock 1 m ahead on bright regolith, the sun low behind it."""
    rock = RockSpec(center_xy_m=(1.06, 0.0), size_m=(0.12, 0.14, 0.09), yaw_rad=0.3, shape=RockShape.ROUNDED,
                    albedo=0.15, texture_contrast=0.03)
    look = SceneLook(
        lighting=Lighting(sun_elevation_rad=math.radians(12.0), sun_azimuth_rad=math.radians(10.0), ambient=0.03,
                          sky=Sky.BLACK),
        surfaces=Surfaces(regolith_albedo=0.35, regolith_contrast=0.3, ground_relief_rad=math.radians(8.0)),
        exposure_stops=0.0, read_noise_dn=2.0, lens_blur_px=0.6, vignetting=0.0, jpeg_quality=0,
        camera_height_m=0.10, camera_pitch_rad=0.0, supersample=2)
    return Scenario(name="dark_rock_in_shade", description="a dark rock in shade, backlit, 1 m ahead",
                    terrain=TerrainSpec(), rocks=(rock,), plan=(Segment(kind="walk", amount=0.5),), look=look)


@pytest.fixture(scope="module")
def dark_rock_clip(tmp_path_factory):
    original = scenarios.scenario_builders
    scenarios.scenario_builders = lambda: {**original(), "dark_rock_in_shade": _dark_rock_in_shade}
    try:
        out = tmp_path_factory.mktemp("dark") / "clip"
        synthesize_clip("dark_rock_in_shade", out, SynthSettings(frames=3), camera=CONFIG.camera,
                        synth=CONFIG.synth, zones=CONFIG.zones, obstacle_height_m=CONFIG.classify.obstacle_height_m)
    finally:
        scenarios.scenario_builders = original
    return out


@pytest.mark.slow
def test_a_dark_low_texture_rock_in_shade_in_the_path_is_detected(dark_rock_clip):
    with open_clip(dark_rock_clip) as clip:
        truth = clip.read_truth()
        heights = {r.id: r.size_m[2] for r in truth.rocks}
        detector = Detector(clip.calibration, CONFIG.detector_settings())
        found = 0
        for (_frame, _t, pair), frame_truth in zip(clip.iter_pairs(), truth.frames):
            result = detector.detect(pair.left, pair.right)
            match = match_frame(np.array([d.box_px for d in result.detections], float), frame_truth, heights,
                                CountRule())
            found += len(match.true_positives) == 1 and not match.missed
    assert found == 3  # in every frame, one box on it at IoU >= 0.5


def _blanked(pair: StereoPair, rows: slice, columns: slice) -> StereoPair:
    """The pair with a uniform, textureless patch in both views (nothing there can be matched)."""
    left, right = pair.left.copy(), pair.right.copy()
    for image in (left, right):
        image[rows, columns] = int(np.median(image[rows, columns]))
    return dataclasses.replace(pair, left=left, right=right)


@pytest.mark.slow
def test_a_corridor_with_an_unmatched_patch_big_enough_for_a_rock_is_not_clear(rendered_clip):
    with open_clip(rendered_clip("walkable_only", frames=2)) as clip:
        frames = list(clip.iter_pairs())
        calibration = clip.calibration
    (_, t0, seen), (_, t1, second) = frames
    # an untextured patch in the corridor's ground 0.4-0.5 m ahead, twice a 3 cm rock's face
    f, cy = calibration.K_left[0, 0], calibration.K_left[1, 2]
    rows = slice(int(cy + f * 0.1 / 0.5) - 30, int(cy + f * 0.1 / 0.4))
    columns = slice(290, 350)
    runtime = Runtime(calibration, CONFIG)
    report, _ = runtime.process(0, t0, seen, pose_unknown())
    assert report.corridor_verified_m >= runtime.clear_needs_m  # the walkable ground, seen
    assert report.zone == "clear"
    report, _ = runtime.process(1, t1, _blanked(second, rows, columns), pose_unknown())
    assert report.corridor_verified_m < 0.45
    assert report.zone == "unknown"  # not clear, though no rock is in the path
    assert report.closest is None and "seen free to" in report.message
