"""The shared array helpers agree with the numpy functions they stand in for."""

import numpy as np
import pytest

from vocab.arrays import median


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
