"""The matching stage on real imagery: the Middlebury motorcycle pair that scikit-image ships."""

from __future__ import annotations

import numpy as np
import pytest

from opal.config import PreprocessConfig, StereoConfig
from opal.preprocess import preprocess_image
from opal.stereo import StereoMatcher


def bad2_and_density(disparity_px: np.ndarray, truth_px: np.ndarray, margin: int) -> tuple[float, float]:
    """Middlebury's bad-2.0 (share of valid pixels off by > 2 px) and density, over known truth."""
    known = np.isfinite(truth_px)
    known[:, :margin] = False  # no search room at the left for either matcher
    valid = known & np.isfinite(disparity_px)
    bad = np.abs(disparity_px[valid] - truth_px[valid]) > 2.0
    return float(bad.mean()), float(valid.sum() / known.sum())


def test_matching_stage_no_worse_than_plain_sgbm_on_middlebury_motorcycle():
    skimage_data = pytest.importorskip("skimage.data")
    left, right, truth = skimage_data.stereo_motorcycle()
    config = StereoConfig()  # thesis parameters; the scene's disparities fit in 96
    gray_left, gray_right = (preprocess_image(img, config=PreprocessConfig()) for img in (left, right))
    matcher = StereoMatcher(config)
    plain = matcher.compute_raw(gray_left, gray_right)
    ours = matcher.compute(gray_left, gray_right).disparity_px
    plain_bad, plain_density = bad2_and_density(plain, truth, config.num_disparities)
    ours_bad, ours_density = bad2_and_density(ours, truth, config.num_disparities)
    print(
        f"plain SGBM: bad-2.0 {plain_bad:.3f} density {plain_density:.3f}; "
        f"SGBM+WLS: bad-2.0 {ours_bad:.3f} density {ours_density:.3f}"
    )
    assert ours_bad <= plain_bad
    assert ours_density >= plain_density - 1e-9
    assert plain_density > 0.5  # the comparison means something: both matched most of the scene
