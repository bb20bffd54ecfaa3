"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import write_clip


@pytest.fixture
def small_clip(tmp_path: Path) -> Path:
    return write_clip(tmp_path / "clip")


@pytest.fixture(scope="session")
def rendered_clip(tmp_path_factory):
    """Render (once per session) a default-size synth clip:
    rendered_clip(name, faults=(), frames=None, video_rate=False, depth=False)."""
    from opal.app.config import load_config
    from opal.synth.generate import SynthSettings, synthesize_clip

    config = load_config()
    cache: dict[tuple, Path] = {}
    root = tmp_path_factory.mktemp("rendered")

    def render(name: str, faults: tuple[str, ...] = (), frames: int | None = None, video_rate: bool = False,
               depth: bool = False) -> Path:
        key = (name, tuple(faults), frames, video_rate, depth)
        if key not in cache:
            out = root / f"{name}-{len(cache)}"
            synthesize_clip(name, out, SynthSettings(faults=tuple(faults), frames=frames, video_rate=video_rate,
                                                       depth=depth), camera=config.camera,
                            synth=config.synth, zones=config.zones,
                            obstacle_height_m=config.classify.obstacle_height_m)
            cache[key] = out
        return cache[key]

    return render
