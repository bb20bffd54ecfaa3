"""The matcher's disparities stay inside its search range (opal.stereo.StereoMatcher.compute)."""

from __future__ import annotations

import numpy as np

from opal.app.config import load_config
from opal.clip import open_clip
from opal.detector import Detector


def test_no_disparity_lies_beyond_the_matchers_search_range(rendered_clip):
    # SGBM searches min + num disparities; the WLS filter overflowed to 32767 / 16 = 2048 px at
    # the image's left edge and elsewhere (a point 1 cm before the camera), in frames of this clip
    config = load_config()
    limit = config.stereo.min_disparity + config.stereo.num_disparities
    with open_clip(rendered_clip("two_rocks_in_line", frames=14)) as clip:
        detector = Detector(clip.calibration, config.detector_settings())
        for index in range(len(clip.times.frame)):
            pair = clip.read_pair(index)
            disparity = detector.detect(pair.left, pair.right).disparity.disparity_px
            assert not (disparity[np.isfinite(disparity)] >= limit).any(), f"frame {index}"
