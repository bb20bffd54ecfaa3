"""opal reconstruct and opal demo on rendered clips: the files, the rocks' centres and heights."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from opal.app.cli import main
from opal.clip import read_truth

GLITCHES = ("sky_glitch@10", "sky_glitch@25")  # the demo's


@pytest.fixture(scope="module")
def mapped(rendered_clip, tmp_path_factory):
    clip = rendered_clip("two_rocks_in_line", GLITCHES)
    out = tmp_path_factory.mktemp("map")
    assert main(["reconstruct", str(clip), "--out", str(out), "--quiet"]) == 0
    return clip, out


@pytest.mark.slow
def test_reconstruct_writes_the_map_files_a_person_can_open(mapped):
    clip, out = mapped
    for name in ("map.json", "rocks.ply", "map.png", "annotated.mp4", "report.jsonl"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert cv2.imread(str(out / "map.png")) is not None
    video = cv2.VideoCapture(str(out / "annotated.mp4"))
    frames = 0
    while video.read()[0]:
        frames += 1
    assert frames == len(read_truth(clip / "truth.json").frames)
    ply = (out / "rocks.ply").read_bytes()
    assert ply.startswith(b"ply") and b"element vertex" in ply


@pytest.mark.slow
def test_reconstruct_rock_centres_and_heights(mapped):
    """Issue 7: centre <= 5 cm for rocks seen within 1.5 m, height <= 2 cm (measured: 4.4 and
    1.9 cm, 0.5 and 0.4 cm). The back of a rock is never seen: its length is a prior."""
    clip, out = mapped
    truth = read_truth(clip / "truth.json")
    rocks = json.loads((out / "map.json").read_text())["rocks"]
    for true in (r for r in truth.rocks if r.size_m[2] > 0.1):
        found = min(rocks, key=lambda m: np.hypot(*(np.array(m["center_m"][:2]) - true.center_m[:2])))
        assert found["nearest_seen_m"] <= 1.5
        assert np.hypot(*(np.array(found["center_m"][:2]) - true.center_m[:2])) <= 0.05
        assert abs(found["height_m"] - true.size_m[2]) <= 0.02


@pytest.mark.slow
def test_demo_reuses_its_cached_clip_and_reports_the_glitches_rejected(rendered_clip, tmp_path: Path,
                                                                       monkeypatch, capsys):
    cache = tmp_path / "cache"
    shutil.copytree(rendered_clip("two_rocks_in_line", GLITCHES), cache / "opal" / "demo-two_rocks_in_line")
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "2 of 2 rejected; believed tracks that are no rock: 0" in printed
    assert printed.count("-> track #") == 2 and "not found" not in printed
    assert "danger" in printed and (tmp_path / "demo" / "map.png").is_file()
