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
def test_demo_reuses_its_cached_clip_and_reports_the_glitches_rejected(
    rendered_clip, tmp_path: Path, monkeypatch, capsys
):
    cache = tmp_path / "cache"
    shutil.copytree(rendered_clip("two_rocks_in_line", GLITCHES), cache / "opal" / "demo-two_rocks_in_line")
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    assert main(["demo", "--out", str(tmp_path / "demo"), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "2 of 2 rejected; believed tracks that are no rock: 0" in printed
    assert printed.count("-> track #") == 2 and "not found" not in printed
    assert "danger" in printed and (tmp_path / "demo" / "map.png").is_file()


VIDEO_PAGE = """<!doctype html><html><body><video id="v" src="annotated.mp4" muted playsinline></video>
<pre id="out">pending</pre><script>
const v = document.getElementById('v'), out = document.getElementById('out'), r = {};
v.addEventListener('error', () => { r.error = v.error ? v.error.code : 'error'; out.textContent = JSON.stringify(r); });
v.play().then(() => { r.start = v.currentTime; setTimeout(() => { r.ready = v.readyState; r.duration = v.duration;
  r.now = v.currentTime; r.width = v.videoWidth; out.textContent = JSON.stringify(r); }, 1500); })
 .catch(e => { r.error = String(e); out.textContent = JSON.stringify(r); });
</script></body></html>"""


@pytest.mark.slow
def test_reconstruct_annotated_video_plays_in_a_browser(mapped):
    """H.264 / yuv420p at 2 fps (the clip's 1 fps held to video.min_fps): headless Chromium
    loads it, knows its length and plays it (an mp4v video fails here with error 4)."""
    import subprocess

    from tests.opal.app.scoring.test_analysis import chromium_or_skip

    clip, out = mapped
    page = out / "video.html"
    page.write_text(VIDEO_PAGE)
    dom = subprocess.run(
        [
            chromium_or_skip(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--autoplay-policy=no-user-gesture-required",
            "--virtual-time-budget=5000",
            "--dump-dom",
            page.as_uri(),
        ],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    state = json.loads(dom.split('<pre id="out">', 1)[1].split("</pre>", 1)[0])
    frames = len(read_truth(clip / "truth.json").frames)
    assert "error" not in state, state
    assert state["ready"] >= 2 and state["width"] == 640  # HAVE_CURRENT_DATA or more: a frame is shown
    assert state["duration"] == pytest.approx(frames / 2.0, abs=0.1)
    assert state["now"] - state["start"] >= 0.5  # the time advances: it plays


def test_draw_map_of_a_straight_walk_has_equal_axes_and_room_round_it(tmp_path: Path):
    from opal.app.config import load_config
    from opal.app.reconstruct import draw_map

    walk = [[0.05 * i, 0.0, 0.0] for i in range(40)]  # 2 m straight ahead
    rock = {"id": 1, "center_m": [2.4, 0.02, 0.1], "size_m": [0.2, 0.2, 0.2], "height_m": 0.2}
    data = {
        "trajectory": walk,
        "rocks": [rock],
        "frames": 40,
        "tracks": [{"id": 1, "state": "confirmed", "position_m": [2.3, 0.02, 0.1], "sigma_m": [0.02, 0.02, 0.02]}],
    }
    layout = draw_map(tmp_path / "map.png", data, load_config())
    (x_lo, x_hi), (y_lo, y_hi) = layout["world_x_m"], layout["world_y_m"]
    assert x_lo < 0 and x_hi > 2.5  # the walk and the rock inside, with a margin
    assert y_hi - y_lo >= 1.0  # not a strip: the short side grows to the figure (equal metres a pixel)
    assert layout["metres_per_px_x"] == pytest.approx(layout["metres_per_px_y"], rel=0.02)
    assert layout["title_inside"]
    assert cv2.imread(str(tmp_path / "map.png")) is not None
