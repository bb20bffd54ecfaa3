"""Shared fixtures."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.helpers import (
    cached_render,
    clip_cache_root,
    content_key,
    library_versions,
    prune_clip_cache,
    source_files,
    write_clip,
)


@pytest.fixture
def small_clip(tmp_path: Path) -> Path:
    return write_clip(tmp_path / "clip")


@pytest.fixture(scope="session")
def rendered_clip():
    """A default-size synth clip, rendered once and cached on disk by content:
    rendered_clip(name, faults=(), frames=None, video_rate=False, depth=False, side_by_side=False).

    The cache (tests/helpers.py: clip_cache_root, $OPAL_TEST_CLIPS to move it) is keyed on the
    renderer's source files, the configuration it renders with, the library versions and the
    arguments: a change to any renders again; otherwise every test run, every xdist worker
    and every worktree on the machine reuses the same clip. Tests must not write into it."""
    from opal.app.config import load_config
    from opal.clip import StereoLayout
    from opal.synth.generate import SynthSettings, synthesize_clip

    config = load_config()
    root = clip_cache_root()
    prune_clip_cache(root)
    sources = source_files(["opal.synth.generate"])
    rendering = (
        config.camera,
        config.synth,
        config.zones,
        config.classify.obstacle_height_m,
        sys.version,
        library_versions("numpy", "scipy", "opencv-contrib-python-headless", "open3d-cpu", "open3d"),
    )

    def render(
        name: str,
        faults: tuple[str, ...] = (),
        frames: int | None = None,
        video_rate: bool = False,
        depth: bool = False,
        side_by_side: bool = False,
    ) -> Path:
        layout = StereoLayout.SIDE_BY_SIDE if side_by_side else StereoLayout.PAIRS
        settings = SynthSettings(faults=tuple(faults), frames=frames, video_rate=video_rate, depth=depth, layout=layout)
        key = content_key(sources=sources, settings=(name, settings, rendering))
        return cached_render(
            root,
            name,
            key,
            lambda out: synthesize_clip(
                name,
                out,
                settings,
                camera=config.camera,
                synth=config.synth,
                zones=config.zones,
                obstacle_height_m=config.classify.obstacle_height_m,
            ),
        )

    return render
