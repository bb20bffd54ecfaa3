"""The tracker behind the detector on rendered clips (truth poses: odometry is tested apart)."""

from __future__ import annotations

import numpy as np
import pytest

from opal.app.config import load_config
from opal.app.pipeline import measurement_of, sensor_view
from opal.clip import open_clip
from opal.detector import Detector
from opal.status import FrameError, StatusCode
from tracking.quality import average_nis, nis_band
from tracking.tracker import Tracker
from vocab.pose import Pose

CONFIG = load_config()
GLITCHES = ("sky_glitch@10", "sky_glitch@25")


def track_clip(path):
    """Detect and track every frame; return (truth, per-frame believed {id: position}, births, tracker)."""
    with open_clip(path) as clip:
        truth = clip.read_truth()
        detector = Detector(clip.calibration, CONFIG.detector_settings())
        tracker = Tracker(CONFIG.tracking, sensor_view(clip.calibration))
        believed, births = [], {}
        for (frame, t_s, pair), frame_truth in zip(clip.iter_pairs(), truth.frames):
            pose = Pose(T_world_rover=frame_truth.T_world_rover)
            if isinstance(pair, FrameError):
                tracker.step(frame, t_s, pose, [], frame_usable=False)
            else:
                result = detector.detect(pair.left, pair.right)
                tracker.step(
                    frame,
                    t_s,
                    pose,
                    [measurement_of(d) for d in result.detections],
                    frame_usable=result.status is StatusCode.OK,
                )
            for track in tracker.tracks:
                births.setdefault(track.id, frame)
            believed.append({t.id: t.position_m for t in tracker.tracks if t.believed})
    return truth, believed, births, tracker


@pytest.fixture(scope="module")
def glitched(rendered_clip):
    return track_clip(rendered_clip("two_rocks_in_line", GLITCHES))


def _front(rock) -> np.ndarray:
    return np.array(rock.center_m[:2]) - [rock.size_m[1] / 2, 0.0]


@pytest.mark.slow
def test_glitch_frames_never_make_a_confirmed_rock(glitched):
    truth, believed, births, _ = glitched
    obstacles = [r for r in truth.rocks if r.size_m[2] > 0.03]
    # a real rock may first be seen in a glitch frame; what must never be believed is no rock
    for frame_tracks in believed:
        for track_id, position in frame_tracks.items():
            nearest = min(np.linalg.norm(position[:2] - _front(r)) for r in obstacles)
            assert nearest < 0.15, f"track {track_id} at {position} is no rock"


@pytest.mark.slow
def test_two_rocks_in_line_two_stable_tracks_remembered_out_of_view(glitched):
    truth, believed, _, tracker = glitched
    in_line = sorted((r for r in truth.rocks if r.size_m[2] > 0.1), key=lambda r: r.center_m[0])
    assert len(in_line) == 2
    final = believed[-1]
    ids = []
    for rock in in_line:
        matches = [i for i, p in final.items() if np.linalg.norm(p[:2] - _front(rock)) < 0.06]
        assert len(matches) == 1, (rock, final)
        ids.append(matches[0])
    # once believed, each rock keeps its id to the end
    for rock_id in ids:
        first = next(i for i, frame in enumerate(believed) if rock_id in frame)
        assert all(rock_id in frame for frame in believed[first:])
    # the walk ends turned away from them: out of view, still remembered
    assert not any(t.in_view for t in tracker.tracks if t.id in ids)


@pytest.mark.slow
def test_filter_on_detector_output_is_not_overconfident(glitched):
    *_, tracker = glitched
    nis = [v for t in tracker.tracks if t.believed for v in t.stats.nis]
    low, high = nis_band(3, len(nis))
    print(f"average NIS {average_nis(nis):.2f} over {len(nis)} updates; 95% band [{low:.2f}, {high:.2f}]")
    assert len(nis) >= 30 and average_nis(nis) <= high
