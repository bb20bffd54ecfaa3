"""The bands scores are broken down by: distance (metres) and rock height (metres, named in cm).

One rule for every band set: the lower bound is inclusive, the upper exclusive, except the last
band's, which holds its bound (a rock at exactly 2 m is counted, as the counted-rock rule counts it).
"""

from __future__ import annotations

import numpy as np

Band = tuple[str, float, float]  # (name, lower, upper)


def _named_bands(bounds: tuple[tuple[float, float], ...], scale: float, unit: str) -> tuple[Band, ...]:
    return tuple(
        (f">={lo * scale:g} {unit}" if hi == np.inf else f"{lo * scale:g}-{hi * scale:g} {unit}", lo, hi)
        for lo, hi in bounds
    )


# 0.3-0.7 m: where the zone is decided (blind 0.35, danger 0.49, stop 0.53 m, plus the margin);
# 0.7-1.2 m: the approach, a rock must be confirmed here; 1.2-2 m: out to the counting rule's 2 m
DISTANCE_BANDS = _named_bands(((0.3, 0.7), (0.7, 1.2), (1.2, 2.0)), 1, "m")
# 3-5 cm: under the 5 cm the scores are quoted for; 5-10 cm; 10 cm and more
HEIGHT_BANDS = _named_bands(((0.03, 0.05), (0.05, 0.10), (0.10, np.inf)), 100, "cm")


def band_of(value: float, bands: tuple[Band, ...] = DISTANCE_BANDS) -> Band | None:
    """The band holding ``value``, None outside them all."""
    last = bands[-1][2]
    return next((band for band in bands if band[1] <= value < band[2] or value == band[2] == last), None)
