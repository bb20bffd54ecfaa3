"""The bands scores are broken down by: distance and rock height, metres.

Two sets of distance bands, as the two scorings have always printed them (to be made one: their
figures in RESULTS.md would change): ``RUN_DISTANCE_BANDS`` for a run's detections and
distance errors (opal analyze, opal batch), ``RECALL_*_BANDS`` for the detector's recall
(benchmarks/eval_detector.py).
"""

from __future__ import annotations

import numpy as np

# (lower inclusive, upper exclusive): a detection outside them is not scored by a run's analysis
RUN_DISTANCE_BANDS = ((0.3, 0.7), (0.7, 1.2), (1.2, 2.0))


def _named_bands(
    bounds: tuple[tuple[float, float], ...], scale: float, unit: str
) -> tuple[tuple[str, float, float], ...]:
    return tuple(
        (f">={lo * scale:g} {unit}" if hi == np.inf else f"{lo * scale:g}-{hi * scale:g} {unit}", lo, hi)
        for lo, hi in bounds
    )


# recall is reported per band of true rock height and of distance: (name, lower bound inclusive,
# upper bound exclusive, except the last band's, which holds its bound: 2 m is counted)
RECALL_HEIGHT_BANDS = _named_bands(((0.03, 0.05), (0.05, 0.10), (0.10, np.inf)), 100, "cm")
RECALL_DISTANCE_BANDS = _named_bands(((0.3, 1.0), (1.0, 1.5), (1.5, 2.0)), 1, "m")


def distance_band(distance: float) -> tuple[float, float] | None:
    """The band of RUN_DISTANCE_BANDS holding a distance, None outside them (where detection is not scored)."""
    return next(((lo, hi) for lo, hi in RUN_DISTANCE_BANDS if lo <= distance < hi), None)
