"""Chi-square quantiles for the filters' gates (odometry, tracks), in closed form: no scipy.stats on the rover."""

from __future__ import annotations

import math
from statistics import NormalDist


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile for 1, 2 or 3 degrees of freedom (closed forms; no scipy.stats).

    Raises:
        ValueError: For another number of degrees of freedom or a probability outside (0, 1).
    """
    if not 0 < probability < 1:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    if dof == 1:
        return NormalDist().inv_cdf(0.5 + probability / 2) ** 2
    if dof == 2:
        return -2.0 * math.log1p(-probability)
    if dof != 3:
        raise ValueError(f"dof must be 1, 2 or 3, got {dof}")
    lo, hi = 0.0, 100.0  # P(chi2_3 <= x) = erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2), increasing
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        cdf = math.erf(math.sqrt(mid / 2)) - math.sqrt(2 * mid / math.pi) * math.exp(-mid / 2)
        lo, hi = (mid, hi) if cdf < probability else (lo, mid)
    return 0.5 * (lo + hi)
