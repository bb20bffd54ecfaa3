"""Clear only where seen: a frame vouches for the corridor only as far as it saw the ground there."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from opal.app.cli import main
from opal.app.config import load_config
from opal.calibration import load_calibration, mount_transform
from opal.corridor import GroundSeen, Seen, observe_ground, verified_distance_m
from opal.roi import Roi
from opal.stereo import Disparity
from tests.helpers import level_ground, rover_geometry
from vocab.frames import invert_transform

CONFIG = load_config()
NEEDED_M = CONFIG.zones.stop_m + CONFIG.corridor.verify_margin_m


def _seen(cells: dict[tuple[float, float], Seen]) -> GroundSeen:
    """A 1 m x +-0.5 m grid of 2 cm cells, ground everywhere from 0.3 m, and the given cells."""
    forward, lateral = np.arange(51) * 0.02, np.arange(-25, 26) * 0.02
    state = np.zeros((50, 50), np.uint8)
    state[15:, :] = Seen.GROUND
    for (x, y), kind in cells.items():
        state[int(x / 0.02), int((y + 0.5) / 0.02)] = kind
    return GroundSeen(forward_edges_m=forward, lateral_edges_m=lateral, state=state)


def test_the_corridor_is_verified_up_to_its_first_hidden_patch():
    half = CONFIG.zones.corridor_half_width_m
    assert verified_distance_m(_seen({}), half) == pytest.approx(1.0)
    assert verified_distance_m(_seen({(0.41, 0.05): Seen.HIDDEN}), half) == pytest.approx(0.40)
    assert verified_distance_m(_seen({(0.41, -0.31): Seen.HIDDEN}), half) == pytest.approx(1.0)  # beside it
    assert verified_distance_m(_seen({(0.41, 0.05): Seen.OBSTACLE}), half) == pytest.approx(1.0)  # a found rock
    nothing = GroundSeen(
        forward_edges_m=np.arange(51) * 0.02,
        lateral_edges_m=np.arange(-25, 26) * 0.02,
        state=np.zeros((50, 50), np.uint8),
    )
    assert verified_distance_m(nothing, half) == 0.0  # nothing of it seen: nothing vouched for


def _paint_blank_patch(clip: Path, forward_m: float, size_m: float) -> None:
    """A flat, textureless square on the ground ahead, in both views where the ground puts it."""
    calibration = load_calibration(clip / "calibration.yaml")
    T_camera_rover = invert_transform(mount_transform(calibration.mount))
    x = calibration.mount.x_m + forward_m
    half = size_m / 2
    corners_rover = np.array(
        [[x - half, -half, 0.0], [x + half, -half, 0.0], [x + half, half, 0.0], [x - half, half, 0.0]]
    )
    left_cam = corners_rover @ T_camera_rover[:3, :3].T + T_camera_rover[:3, 3]
    right_cam = left_cam @ calibration.R.T + calibration.T_m
    views = {
        "left": (left_cam, calibration.K_left, calibration.dist_left),
        "right": (right_cam, calibration.K_right, calibration.dist_right),
    }
    for side, (points, K, dist) in views.items():
        pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, dist)
        polygon = np.round(pixels.reshape(-1, 2)).astype(np.int32)
        for png in sorted((clip / side).glob("*.png")):
            image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            inside = cv2.fillConvexPoly(np.zeros(image.shape[:2], np.uint8), polygon, 1).astype(bool)
            cv2.fillConvexPoly(image, polygon, int(np.mean(image[inside])))  # as bright as the ground it covers
            cv2.imwrite(str(png), image)


def _run(clip: Path, report: Path) -> list[dict]:
    assert main(["run", str(clip), "--report", str(report), "--quiet"]) == 0
    return [json.loads(line) for line in report.read_text().splitlines()]


@pytest.mark.slow
def test_an_unmatched_patch_big_enough_for_a_rock_is_not_reported_clear(rendered_clip, tmp_path: Path):
    original = rendered_clip("walkable_only", (), 5)
    plain = _run(original, tmp_path / "plain.jsonl")
    assert all(r["zone"] == "clear" and r["code"] == 0 for r in plain[1:])
    assert all(r["corridor_verified_m"] >= NEEDED_M for r in plain[1:])

    patched = tmp_path / "patched"
    shutil.copytree(original, patched)
    _paint_blank_patch(patched, forward_m=0.45, size_m=0.12)  # a 12 cm flat face: room for a 3 cm rock
    lines = _run(patched, tmp_path / "patched.jsonl")
    for r in lines:
        assert r["zone"] == "unknown", r
        assert r["code"] == 14 and r["status"] == "degraded", r
        assert r["corridor_verified_m"] < NEEDED_M
        assert "seen clear to" in r["message"]


def test_the_noise_estimate_reads_the_sensor_noise_whatever_the_shading():
    from opal.stereo import noise_sigma_dn

    rng = np.random.default_rng(0)
    for sigma in (1.0, 2.0, 4.0):
        flat = np.clip(100 + rng.normal(0, sigma, (200, 600)), 0, 255)
        assert noise_sigma_dn(flat) == pytest.approx(sigma, rel=0.1)
    ramp = np.tile(np.linspace(40, 200, 600), (200, 1)) + rng.normal(0, 2.0, (200, 600))
    assert noise_sigma_dn(ramp) == pytest.approx(2.0, rel=0.1)  # shading is no noise


def test_far_mismatches_in_the_corridor_are_no_ground_and_cost_no_memory():
    """Ground matched at 1/16 px (SGBM's least step: 320 m at this baseline) is a gross mismatch:
    it leaves its patch unverified, and its points are not binned into a top view that large
    (the corridor once built a 1.6 GB grid from such samples)."""
    import tracemalloc

    geometry = rover_geometry()
    roi = Roi(top=200, bottom=470, left=10, right=630, horizon_row=230)
    d, ground = level_ground(geometry, roi)
    row = int(ground.plane_row(320.0, geometry.focal_baseline / 0.5))  # the ground 0.5 m ahead
    d[row - 30 : row + 30, 260:380] = 1 / 16  # a 60 x 120 px patch (about 8 x 12 cm there)

    def observe() -> GroundSeen:
        return observe_ground(
            Disparity(disparity_px=d, confidence=np.ones_like(d)),
            ground,
            geometry,
            roi,
            [],
            min_confidence=0.5,
            obstacle_height_m=CONFIG.classify.obstacle_height_m,
            base_height_m=CONFIG.classify.base_height_m,
            min_disparity_px=geometry.focal_baseline / CONFIG.classify.max_range_m,
            max_disparity_px=95.0,
            ground_config=CONFIG.ground,
            config=CONFIG.corridor,
        )

    observe()  # warm-up: first-call allocations are not the stage's
    tracemalloc.start()
    seen = observe()
    peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    assert peak_mb < 50, peak_mb
    verified = verified_distance_m(seen, CONFIG.zones.corridor_half_width_m)
    assert 0.3 < verified < 0.5  # seen up to the patch, not through it


class _OneRockDetector:
    """A detector that sees one rock at ``distance_m`` straight ahead, every frame, and no ground picture."""

    def __init__(self, distance_m: float) -> None:
        from opal.classify import Detection
        from opal.detector import DetectionResult, StageTimings
        from opal.status import StatusCode

        rock = Detection(
            box_px=(300, 250, 340, 290),
            distance_m=distance_m,
            distance_sigma_m=0.01,
            lateral_m=0.0,
            height_m=0.08,
            width_m=0.10,
            position_rover_m=np.array([distance_m, 0.0, 0.04]),
            covariance_rover_m2=np.diag([1e-4, 1e-4, 1e-4]),
            n_points=200,
        )
        self.result = DetectionResult(detections=(rock,), status=StatusCode.OK, message="", timings_ms=StageTimings())

    def detect(self, left, right):
        return self.result


def _reports_of_one_rock(distance_m: float, frames: int) -> list[tuple[str, int, str]]:
    """(zone, code, message) of ``frames`` reports of a runtime whose detector sees one rock, standing still."""
    from mapping.odometry import FramePose
    from opal.app.runtime import Runtime
    from opal.clip import StereoPair
    from tests.helpers import make_calibration
    from vocab.pose import Pose

    runtime = Runtime(make_calibration((640, 480)), CONFIG)
    runtime.detector = _OneRockDetector(distance_m)
    blank = np.zeros((480, 640), np.uint8)
    still = FramePose(pose=Pose(T_world_rover=np.eye(4)), stale=False, distance_m=0.0)
    out = []
    for frame in range(frames):
        pair = StereoPair(frame=frame, t_s=0.1 * frame, left=blank, right=blank)
        report, _, _ = runtime.process(frame, 0.1 * frame, pair, still)
        out.append((report.zone, int(report.code), report.message))
    return out


@pytest.mark.parametrize("distance_m", [0.35, 0.45])
def test_a_rock_first_seen_in_the_path_within_the_stop_line_is_no_clear_path(distance_m):
    # a rock missed until near (a sunlit white rock, saturated; a dark one in shade) is a tentative
    # track for its first frames: the confirmed rocks say clear, but the path was not seen clear
    zones = _reports_of_one_rock(distance_m, 6)
    assert zones[0][:2] == ("unknown", 14) and "not confirmed" in zones[0][2], zones
    assert all(zone != "clear" for zone, _, _ in zones), zones
    assert zones[-1][0] in ("danger", "blind"), zones  # once confirmed, the rock's own zone


def test_a_rock_first_seen_beyond_the_stop_line_leaves_the_path_clear():
    assert _reports_of_one_rock(1.5, 1)[0][:2] == ("clear", 0)
