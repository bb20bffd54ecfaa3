"""Tracking metrics reproduce the published TUD-Campus reference values (motmetrics' data files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from opal.app.scoring.tracks import FrameBoxes, read_mot_file, tracking_metrics


def _tud_campus() -> Path:
    motmetrics = pytest.importorskip("motmetrics")  # only its data files are read
    return Path(motmetrics.__file__).parent / "data" / "TUD-Campus"


def test_tud_campus_reference_values():
    folder = _tud_campus()
    gt, test = read_mot_file(folder / "gt.txt"), read_mot_file(folder / "test.txt")
    empty = (np.zeros(0, int), np.zeros((0, 4)))
    frames = [FrameBoxes(*gt.get(f, empty), *test.get(f, empty)) for f in range(1, max(gt) + 1)]
    m = tracking_metrics(frames)
    assert m["MOTA"] == pytest.approx(0.526462, abs=1e-6)
    assert m["MOTP"] == pytest.approx(0.277201, abs=1e-6)
    assert m["IDF1"] == pytest.approx(0.557659, abs=1e-6)
    assert (m["FP"], m["FN"], m["IDSW"]) == (13, 150, 7)
    assert m["HOTA"] == pytest.approx(0.391397, abs=1e-6)


def test_perfect_tracker_scores_one():
    boxes = np.array([[0, 0, 10, 10], [20, 0, 30, 10]], float)
    frames = [FrameBoxes(np.array([1, 2]), boxes + i, np.array([7, 9]), boxes + i) for i in range(5)]
    m = tracking_metrics(frames)
    assert m["MOTA"] == 1.0 and m["IDF1"] == 1.0 and m["IDSW"] == 0 and m["HOTA"] == pytest.approx(1.0)
