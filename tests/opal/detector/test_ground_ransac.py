"""The ground's plane fits: least squares and RANSAC with a plausibility check (numpy, no scikit-learn)."""

from __future__ import annotations

import numpy as np
import pytest

from opal.plane_fit import fit_plane_least_squares, fit_plane_ransac

TRUE_PLANE = (0.004, 0.39, 1.2)  # a level ground 0.10 m under a 40 mm, 502 px stereo camera


def _plane_points(plane, count, rng, noise_px=0.1):
    X = np.column_stack([rng.uniform(-320, 320, count), rng.uniform(0, 240, count)])
    d = plane[0] * X[:, 0] + plane[1] * X[:, 1] + plane[2] + rng.normal(0, noise_px, count)
    return X, d


def _everything(alpha, beta, gamma):
    return np.ones(np.shape(alpha), dtype=bool)


def test_fit_plane_least_squares_known_plane():
    X, d = _plane_points(TRUE_PLANE, 500, np.random.default_rng(0), noise_px=0.0)
    assert fit_plane_least_squares(X, d) == pytest.approx(TRUE_PLANE, abs=1e-9)


def test_fit_plane_least_squares_rejects_mismatched_points():
    with pytest.raises(ValueError, match=r"X must be \(N, 2\) and d \(N,\), got \(5, 3\)"):
        fit_plane_least_squares(np.zeros((5, 3)), np.zeros(5))


def test_fit_plane_ransac_recovers_the_plane_among_outliers():
    rng = np.random.default_rng(1)
    X, d = _plane_points(TRUE_PLANE, 3000, rng)
    rocks = rng.random(3000) < 0.35  # a third of the points stand off the ground by up to 20 px
    d[rocks] += rng.uniform(1.0, 20.0, rocks.sum())
    alpha, beta, gamma = fit_plane_ransac(X, d, _everything, residual_px=0.8, max_trials=200)
    assert (alpha, beta) == pytest.approx(TRUE_PLANE[:2], abs=1e-3)  # px a px
    assert gamma == pytest.approx(TRUE_PLANE[2], abs=0.05)  # px
    # least squares on all points is pulled up by the rocks: RANSAC is what keeps the ground
    assert fit_plane_least_squares(X, d)[2] > TRUE_PLANE[2] + 1.0


def test_fit_plane_ransac_same_seed_same_plane():
    rng = np.random.default_rng(2)
    X, d = _plane_points(TRUE_PLANE, 2000, rng, noise_px=0.4)
    d[:600] += rng.uniform(1.0, 10.0, 600)
    first = fit_plane_ransac(X, d, _everything, residual_px=0.8, max_trials=200, seed=0)
    again = fit_plane_ransac(X, d, _everything, residual_px=0.8, max_trials=200, seed=0)
    assert first == again


def test_fit_plane_ransac_skips_implausible_hypotheses_for_a_plausible_minority():
    rng = np.random.default_rng(3)
    wall = (0.0, 0.05, 30.0)  # most points on a plane the check rejects (a rock face filling the view)
    X_wall, d_wall = _plane_points(wall, 1200, rng)
    X_ground, d_ground = _plane_points(TRUE_PLANE, 800, rng)
    X, d = np.vstack([X_wall, X_ground]), np.concatenate([d_wall, d_ground])
    seen = []

    def ground_like(alpha, beta, gamma):
        seen.append(alpha.size)
        return beta > 0.2

    alpha, beta, gamma = fit_plane_ransac(X, d, ground_like, residual_px=0.8, max_trials=200)
    assert (alpha, beta) == pytest.approx(TRUE_PLANE[:2], abs=1e-3)
    assert gamma == pytest.approx(TRUE_PLANE[2], abs=0.05)
    assert sum(seen) > 0


def test_fit_plane_ransac_nothing_plausible_is_none():
    X, d = _plane_points(TRUE_PLANE, 500, np.random.default_rng(4))
    nothing = fit_plane_ransac(X, d, lambda a, b, g: np.zeros(np.shape(a), dtype=bool), residual_px=0.8, max_trials=50)
    assert nothing is None


def test_fit_plane_ransac_points_on_one_line_give_no_plane():
    x = np.arange(0.0, 300.0, 3.0)
    X = np.column_stack([x, np.full(x.size, 120.0)])  # one image row: no plane d(x, y) is determined
    assert fit_plane_ransac(X, 0.01 * x + 40.0, _everything, residual_px=0.8, max_trials=50) is None


def test_fit_plane_ransac_stops_early_on_a_clean_plane():
    X, d = _plane_points(TRUE_PLANE, 2000, np.random.default_rng(5), noise_px=0.05)
    hypotheses = []

    def counting(alpha, beta, gamma):
        hypotheses.append(alpha.size)
        return np.ones(alpha.size, dtype=bool)

    fit_plane_ransac(X, d, counting, residual_px=0.8, max_trials=200)
    assert sum(hypotheses) <= 16  # every point an inlier: one all-inlier sample is enough, one batch drawn


def test_fit_plane_ransac_rejects_too_few_points():
    with pytest.raises(ValueError, match=r"N >= 3, got \(2, 2\) and \(2,\)"):
        fit_plane_ransac(np.zeros((2, 2)), np.zeros(2), _everything, residual_px=0.8, max_trials=10)
