"""Issue 22: a dark, low-texture rock in the path is detected, whatever the fixed grey-level gates say."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from opal.app.config import build_config, load_config
from opal.app.runtime import run_clip
from opal.clip import read_truth
from opal.synth import scenarios
from opal.synth.generate import SynthSettings
from opal.synth.motion import Segment
from opal.synth.rocks import RockSpec
from opal.synth.terrain import TerrainSpec
from tests.helpers import synthesize_with


def _dark_rock(rng) -> scenarios.Scenario:
    # the rock: 12 cm wide, 9 cm high, straight ahead; albedo 0.05 on regolith of 0.12,
    # its surface texture 2% (the facets' shading is all it shows)
    rock = RockSpec(center_xy_m=(1.1, 0.0), size_m=(0.12, 0.12, 0.09), albedo=0.05, texture_contrast=0.02)
    return scenarios.Scenario(
        name="dark_rock",
        description="a dark, smooth rock ahead",
        terrain=TerrainSpec(),
        rocks=(rock,),
        plan=(Segment(kind="walk", amount=0.6),),
    )


def _reports(clip: Path, tmp_path: Path, *overrides: str) -> list[dict]:
    config = build_config({}, list(overrides), source="test")
    report = tmp_path / f"run-{len(list(tmp_path.glob('run-*')))}.jsonl"
    run_clip(clip, config, report)
    return [json.loads(line) for line in report.read_text().splitlines()]


@pytest.mark.slow
def test_a_dark_low_texture_rock_in_the_path_is_detected(tmp_path: Path, monkeypatch):
    monkeypatch.setitem(scenarios.SCENARIOS, "dark_rock", _dark_rock)
    config = load_config()
    clip = tmp_path / "dark_rock"
    synthesize_with(config, "dark_rock", clip, SynthSettings(frames=8))
    truth = read_truth(clip / "truth.json")
    # the fixed gates (3 grey levels for an obstacle's points) never see it: its face is under them
    # (stereo.hollow_faces off too: a face filled inside its outline gives it detections of its own)
    fixed = ("stereo.faint_texture_range_m=0", "stereo.hollow_faces=false")
    assert all(not r["detections"] for r in _reports(clip, tmp_path, *fixed))
    lines = _reports(clip, tmp_path)
    near = [(r, f) for r, f in zip(lines, truth.frames) if f.closest is not None and f.closest.distance_m < 0.9]
    assert len(near) >= 5
    for k, (report, frame) in enumerate(near):
        true_m = frame.closest.distance_m
        assert any(abs(d["distance_m"] - true_m) < 0.08 for d in report["detections"]), report
        if k >= 2:  # confirmed after its third detection: the closest rock the rover is told of
            assert report["closest"] is not None, report
            assert report["closest"]["distance_m"] == pytest.approx(true_m, abs=0.08)
