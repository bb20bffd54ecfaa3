"""opal label: CSRT boxes from hand keyframes and interpolated tape distances, against exact truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from opal.app.cli import main
from opal.app.config import load_config
from opal.app.label import _Camera, interpolate_distances, label_clip, pose_prediction
from opal.app.report import read_reports
from opal.app.runtime import run_clip
from opal.app.scoring.analysis import analyze
from opal.clip import read_truth
from opal.cluster import box_iou
from opal.status import InputError
from tests.helpers import make_calibration, write_clip

CONFIG = load_config()


def _seeds_from_truth(clip: Path, folder: Path, *, keyframes=(0,)) -> tuple[Path, Path, list[int]]:
    """Seeds from the truth's boxes at ``keyframes`` (frame indices) of the obstacles fully in view
    at the first, and tape points at the first and last frame each is boxed."""
    truth = read_truth(clip / "truth.json")
    heights = {r.id: r.size_m[2] for r in truth.rocks}
    rocks, tape = [], ["frame,rock_id,distance_m"]
    for r in truth.frames[0].rocks:
        if r.box_px is None or heights[r.id] <= 0.03 or r.visible_fraction < 0.99:
            continue
        keys = []
        for k in keyframes:
            box = next(x.box_px for x in truth.frames[k].rocks if x.id == r.id)
            keys.append({"frame": truth.frames[k].frame, "box_px": list(box)})
        rocks.append({"id": r.id, "description": f"rock {r.id}", "keyframes": keys})
        boxed = [f for f in truth.frames if any(x.id == r.id and x.box_px is not None for x in f.rocks)]
        for f in (boxed[0], boxed[-1]):
            tape.append(f"{f.frame},{r.id},{next(x.distance_m for x in f.rocks if x.id == r.id)}")
    assert rocks, "no obstacle fully in view at the first frame"
    (folder / "seeds.yaml").write_text(yaml.safe_dump({"rocks": rocks}))
    (folder / "tape.csv").write_text("\n".join(tape) + "\n")
    return folder / "seeds.yaml", folder / "tape.csv", [r["id"] for r in rocks]


@pytest.mark.slow
def test_label_a_video_rate_clip_from_first_frame_boxes_and_two_tape_points(rendered_clip, tmp_path: Path):
    clip = rendered_clip("two_rocks_in_line", (), 40, video_rate=True)
    seeds, tape, ids = _seeds_from_truth(clip, tmp_path)
    assert (
        main(
            [
                "label",
                str(clip),
                "--seeds",
                str(seeds),
                "--tape",
                str(tape),
                "--out",
                str(tmp_path / "truth.json"),
                "--preview",
                str(tmp_path / "preview"),
                "--quiet",
            ]
        )
        == 0
    )
    labelled, exact = read_truth(tmp_path / "truth.json"), read_truth(clip / "truth.json")
    assert labelled.source == "labelled" and "CSRT" in labelled.extra["labelled"]["method"]
    assert (tmp_path / "preview" / "labels.png").stat().st_size > 10_000
    for rock_id in ids:
        ious, errors = [], []
        for t, lab in zip(exact.frames, labelled.frames):
            true = next(r for r in t.rocks if r.id == rock_id)
            got = next((r for r in lab.rocks if r.id == rock_id), None)
            if true.box_px is not None and true.visible_fraction >= 0.99:
                boxed = got is not None and got.box_px is not None
                ious.append(
                    float(box_iou(np.array([true.box_px], float), np.array([got.box_px], float))[0, 0])
                    if boxed
                    else 0.0
                )
            if got is not None and got.distance_m is not None:
                errors.append(abs(got.distance_m - true.distance_m))
        assert np.mean(np.array(ious) >= 0.7) >= 0.9, (rock_id, ious)
        assert errors and max(errors) <= 0.03, (rock_id, max(errors))
    # opal analyze takes it as is
    run_clip(clip, CONFIG, tmp_path / "run.jsonl")
    metrics = analyze(read_reports(tmp_path / "run.jsonl"), labelled, CONFIG)
    detection = metrics["detection"]
    assert metrics["frames"] == len(labelled.frames)
    assert detection["tp"] + detection["fn"] >= len(labelled.frames) // 2  # the labelled rock is counted


@pytest.mark.slow
def test_two_keyframes_are_kept_exactly_and_the_span_between_agrees_with_both(rendered_clip, tmp_path: Path):
    clip = rendered_clip("two_rocks_in_line", (), 40, video_rate=True)
    seeds, _, ids = _seeds_from_truth(clip, tmp_path, keyframes=(0, 30))
    data = yaml.safe_load(seeds.read_text())
    for rock in data["rocks"]:
        rock["height_m"] = 0.2  # without a tape every rock needs its height, as a person measured it
    seeds.write_text(yaml.safe_dump(data))
    truth = label_clip(clip, seeds, None, CONFIG)
    exact = read_truth(clip / "truth.json")
    for rock_id in ids:
        for k in (0, 30):
            got = next(r for r in truth.frames[k].rocks if r.id == rock_id).box_px
            assert got == next(r for r in exact.frames[k].rocks if r.id == rock_id).box_px
        assert all(next(r for r in f.rocks if r.id == rock_id).distance_m is None for f in truth.frames)


def test_tape_distances_at_constant_speed_and_by_the_odometry_through_a_turn():
    index_of, times = {i: i for i in range(5)}, np.arange(5.0)
    linear = interpolate_distances([(0, 1.0), (4, 0.6)], index_of, times)
    assert linear == pytest.approx({0: 1.0, 1: 0.9, 2: 0.8, 3: 0.7, 4: 0.6})
    assert interpolate_distances([(2, 0.5)], index_of, times) == {2: 0.5}  # outside the span: none

    # the rover walks 0.2 m, stands, then turns 30 degrees on the spot: a rock 1 m ahead
    def pose(x, yaw):
        T = np.eye(4)
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[0, 3] = x
        return T

    poses = [pose(0.0, 0), pose(0.1, 0), pose(0.2, 0), pose(0.2, np.radians(15)), pose(0.2, np.radians(30))]
    camera = _Camera(make_calibration())
    forward = lambda T: float((np.linalg.inv(T) @ [1.0 + camera.x_m, 0, 0, 1])[0] - camera.x_m)  # noqa: E731
    truth = [forward(T) for T in poses]

    def box_at(T):  # the rock's box: its point projected by the calibration, 20 px wide
        local = np.linalg.inv(camera.T_rover_camera) @ np.linalg.inv(T) @ [1.0 + camera.x_m, 0, 0, 1]
        ((u, v),) = cv2.projectPoints(local[None, :3], np.zeros(3), np.zeros(3), camera.K, camera.dist)[0][:, 0]
        return (int(round(u)) - 10, int(round(v)) - 10, int(round(u)) + 10, int(round(v)) + 10)

    predict = pose_prediction(poses, camera, {0: box_at(poses[0]), 4: box_at(poses[4])})
    got = interpolate_distances([(0, truth[0]), (4, truth[4])], index_of, times, predict)
    assert [got[i] for i in range(5)] == pytest.approx(truth, abs=0.01)
    assert abs(linear[3] - 0.7) < 1e-9 and abs(truth[3] - got[3]) < 0.01  # constant speed would be off here


@pytest.mark.parametrize(
    "seeds, tape, message",
    [
        (
            {"rocks": [{"id": 1, "keyframes": [{"frame": 0, "box_px": [60, 10, 80, 30]}]}]},
            None,
            r"not a box inside the 64x48",
        ),
        ({"rocks": [{"id": 1, "keyframes": [{"frame": 99, "box_px": [1, 1, 20, 20]}]}]}, None, r"99 is no frame"),
        ({"rocks": [{"id": 1, "keyframes": []}]}, None, r"keyframes: must be a non-empty list"),
        (
            {"rocks": [{"id": 1, "height_m": 0.1, "keyframes": [{"frame": 0, "box_px": [1, 1, 20, 20]}]}]},
            "frame,rock_id,distance_m\n0,7,1.0\n",
            r"tape.csv: line 2: rock 7 is not in the seeds",
        ),
        (
            {"rocks": [{"id": 1, "keyframes": [{"frame": 0, "box_px": [1, 1, 20, 20]}]}]},
            None,
            r"no tape distance and no height_m",
        ),
        (
            {"rocks": [{"id": 1, "height_m": 0.1, "keyframes": [{"frame": 0, "box_px": [1, 1, 20, 20]}]}]},
            "frame,rock,d\n",
            r"tape.csv: line 1: header",
        ),
    ],
)
def test_bad_seeds_and_tape_are_clear_errors(tmp_path: Path, seeds, tape, message):
    clip = write_clip(tmp_path / "clip")
    (tmp_path / "seeds.yaml").write_text(yaml.safe_dump(seeds))
    if tape is not None:
        (tmp_path / "tape.csv").write_text(tape)
    with pytest.raises(InputError, match=message):
        label_clip(clip, tmp_path / "seeds.yaml", tmp_path / "tape.csv" if tape else None, CONFIG)
