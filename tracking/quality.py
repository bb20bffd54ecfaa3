"""Per-track statistics for track-quality analysis: hits, misses, age, and filter consistency."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class TrackStats:
    """What one track went through. nis: the normalised innovation squared of every update."""

    born_t_s: float
    last_hit_t_s: float
    hits: int = 1
    expected_misses: int = 0
    unseen_frames: int = 0  # frames it could not be seen (out of view, hidden, failed frame)
    nis: list[float] = field(default_factory=list)

    def age_s(self, now_s: float) -> float:
        """Seconds since the track was born."""
        return now_s - self.born_t_s


def nis_band(dof: int, count: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided band for the average of ``count`` NIS values of ``dof`` degrees of freedom.

    The sum of ``count`` NIS values is chi-square with count * dof degrees of freedom (Bar-Shalom,
    Estimation with Applications to Tracking and Navigation, 5.4.2).
    """
    from scipy.stats import chi2

    if count < 1:
        raise ValueError("count must be >= 1")
    tail = (1.0 - probability) / 2.0
    n = dof * count
    return float(chi2.ppf(tail, n) / count), float(chi2.ppf(1.0 - tail, n) / count)


def average_nis(values: list[float] | np.ndarray) -> float:
    """Mean of NIS values (NaN when there are none)."""
    values = np.asarray(values, dtype=np.float64)
    return float(values.mean()) if values.size else float("nan")
