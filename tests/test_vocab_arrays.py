"""The shared array helpers agree with the numpy functions they stand in for."""

import numpy as np
import pytest

from vocab.arrays import median, nonzero_rc


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_median_equals_numpys_bit_for_bit(dtype):
    rng = np.random.default_rng(0)
    for n in list(range(1, 40)) + [101, 1000]:
        for _ in range(20):
            values = (rng.normal(size=n) * 10 ** rng.uniform(-3, 3)).astype(dtype)
            ours, numpys = median(values), np.median(values)
            assert ours == numpys and ours.dtype == numpys.dtype


def test_median_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="empty"):
        median(np.zeros(0))


def test_nonzero_rc_equals_numpys_nonzero():
    rng = np.random.default_rng(0)
    for shape in [(0, 5), (1, 1), (3, 7), (480, 640)]:
        for density in (0.0, 0.01, 0.5, 1.0):
            mask = rng.random(shape) < density
            rows, cols = nonzero_rc(mask)
            expected = np.nonzero(mask)
            assert np.array_equal(rows, expected[0]) and np.array_equal(cols, expected[1])
    with pytest.raises(ValueError, match="2-D"):
        nonzero_rc(np.ones(3, dtype=bool))
