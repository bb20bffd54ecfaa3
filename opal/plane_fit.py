"""A plane d = alpha (u - cx) + beta (v - cy) + gamma through disparity points: least squares and RANSAC.

RANSAC in a few lines of numpy (scikit-learn's RANSACRegressor as the ground used it, without its
imports): hypotheses drawn and scored in batches, each checked for plausibility by the caller.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# RANSAC stops once an all-inlier minimal sample has been drawn with this probability, given the
# best inlier share so far (scikit-learn's default, which the fit used until it was replaced)
RANSAC_STOP_PROBABILITY = 0.99
RANSAC_BATCH = 16  # hypotheses drawn and scored together; the stop rule still runs in draw order


def fit_plane_least_squares(X: np.ndarray, d: np.ndarray) -> tuple[float, float, float]:
    """The least-squares plane d = alpha x + beta y + gamma through points.

    Args:
        X: (N, 2) float x, y of the points (here pixels from the principal point), N >= 3.
        d: (N,) float their values (here disparities, px).

    Returns:
        (alpha, beta, gamma).
    """
    if X.ndim != 2 or X.shape[1] != 2 or d.shape != (X.shape[0],):
        raise ValueError(f"X must be (N, 2) and d (N,), got {X.shape} and {d.shape}")
    design = np.column_stack([X, np.ones(len(X))])
    alpha, beta, gamma = np.linalg.lstsq(design, d, rcond=None)[0]
    return float(alpha), float(beta), float(gamma)


def _sample_planes(
    points: np.ndarray, rng: np.random.Generator, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(count,) alpha, beta, gamma of planes through three distinct random (N, 3) points (x, y, d) each.

    NaN for three points whose (x, y) lie on one line (no plane d(x, y) passes through them).
    """
    n = len(points)
    i = rng.integers(0, n, count)
    j = rng.integers(0, n - 1, count)
    j += j >= i
    k = rng.integers(0, n - 2, count)  # skip over i and j, the lower first: three distinct indices
    k += k >= np.minimum(i, j)
    k += k >= np.maximum(i, j)
    normal = np.cross(points[j] - points[i], points[k] - points[i])
    spans = np.abs(normal[:, 2]) > 1e-9  # the three (x, y) not on one line: a plane d(x, y) exists
    nz = np.where(spans, normal[:, 2], np.nan)
    alpha, beta = -normal[:, 0] / nz, -normal[:, 1] / nz
    gamma = points[i, 2] - alpha * points[i, 0] - beta * points[i, 1]
    return alpha, beta, gamma


def _r_squared(X: np.ndarray, d: np.ndarray, alpha: float, beta: float, gamma: float) -> float:
    """Coefficient of determination of a plane on points (0 when the values do not vary)."""
    total = float(np.sum((d - d.mean()) ** 2))
    residual = float(np.sum((d - (alpha * X[:, 0] + beta * X[:, 1] + gamma)) ** 2))
    return 1.0 - residual / total if total > 0 else 0.0


def _trials_needed(inliers: int, points: int) -> float:
    """Trials after which an all-inlier sample of 3 has been drawn with RANSAC_STOP_PROBABILITY."""
    eps = np.spacing(1.0)
    miss = max(eps, 1.0 - (inliers / points) ** 3)
    if miss == 1.0:
        return np.inf
    return float(np.ceil(np.log(max(eps, 1.0 - RANSAC_STOP_PROBABILITY)) / np.log(miss)))


PlaneCheck = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]  # (K,) alpha, beta, gamma -> (K,) bool


def fit_plane_ransac(
    X: np.ndarray, d: np.ndarray, plausible: PlaneCheck, *, residual_px: float, max_trials: int, seed: int = 0
) -> tuple[float, float, float] | None:
    """RANSAC of a plane d = alpha x + beta y + gamma, each hypothesis checked for plausibility.

    Each trial draws three distinct points; their plane is dropped (the trial spent) when
    collinear or when ``plausible`` rejects it. The plausible hypothesis with the most points
    within ``residual_px`` wins, a tie going to the better R^2 on its inliers; the trials stop
    at ``max_trials``, or earlier once an all-inlier sample has been drawn with probability
    RANSAC_STOP_PROBABILITY at the best inlier share; the winner is refitted by least squares
    on its inliers. (scikit-learn's RANSACRegressor with an is_model_valid hook, as used before.)

    Args:
        X: (N, 2) float x, y of the points, N >= 3.
        d: (N,) float their values.
        plausible: (K,) alpha, beta, gamma -> (K,) bool, True for a plane that may be the answer.
        residual_px: Largest |d - plane| of an inlier.
        max_trials: Most hypotheses drawn.
        seed: Of the random samples: the same inputs give the same plane.

    Returns:
        (alpha, beta, gamma), or None when no hypothesis was plausible.
    """
    if X.ndim != 2 or X.shape[1] != 2 or d.shape != (X.shape[0],) or d.size < 3:
        raise ValueError(f"X must be (N, 2) and d (N,) with N >= 3, got {X.shape} and {d.shape}")
    rng = np.random.default_rng(seed)
    points = np.column_stack([X, d])
    best_count, best_score, best_inliers = 1, -np.inf, None
    trials, limit = 0, max_trials
    while trials < limit:
        alpha, beta, gamma = _sample_planes(points, rng, RANSAC_BATCH)
        keep = np.flatnonzero(np.isfinite(alpha) & np.isfinite(beta) & np.isfinite(gamma))
        keep = keep[plausible(alpha[keep], beta[keep], gamma[keep])]
        inliers = np.abs(d[:, None] - (X @ np.stack([alpha[keep], beta[keep]]) + gamma[keep])) <= residual_px
        counts = np.zeros(RANSAC_BATCH, dtype=np.int64)
        counts[keep] = inliers.sum(axis=0)
        column = np.full(RANSAC_BATCH, -1)
        column[keep] = np.arange(keep.size)
        for h in range(RANSAC_BATCH):  # in draw order, so the stop rule sees what a serial loop would
            if trials >= limit:
                break
            trials += 1
            if column[h] < 0 or counts[h] < best_count:
                continue
            mask = inliers[:, column[h]]
            score = _r_squared(X[mask], d[mask], alpha[h], beta[h], gamma[h])
            if counts[h] == best_count and score < best_score:
                continue
            best_count, best_score, best_inliers = int(counts[h]), score, mask
            limit = min(limit, _trials_needed(best_count, d.size))
    if best_inliers is None:
        return None
    return fit_plane_least_squares(X[best_inliers], d[best_inliers])
