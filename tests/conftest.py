"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import write_clip


@pytest.fixture
def small_clip(tmp_path: Path) -> Path:
    return write_clip(tmp_path / "clip")
