"""take_rows is a[which] for the plans' 2-D arrays, mask or indices, and refuses a mask
that does not fit (np.compress alone would cut a short one's rows quietly)."""
import numpy as np
import pytest

from sph_volume.rows import take_rows


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_take_rows_is_indexing(dtype):
    rng = np.random.default_rng(3)
    a = rng.normal(size=(1000, 4)).astype(dtype)
    index = rng.integers(-1000, 1000, 5000)          # repeats, any order, negatives
    mask = rng.random(1000) < 0.3
    assert np.array_equal(take_rows(a, index), a[index])
    assert np.array_equal(take_rows(a, mask), a[mask])
    assert take_rows(a, np.zeros(0, np.int64)).shape == (0, 4)
    assert take_rows(a, list(mask)).shape == a[mask].shape


def test_a_mask_of_the_wrong_length_is_refused():
    a = np.zeros((10, 2))
    with pytest.raises(IndexError, match="for 10 rows"):
        take_rows(a, np.ones(9, bool))
    with pytest.raises(IndexError):
        take_rows(a, np.array([10]))                 # out of range, as indexing
