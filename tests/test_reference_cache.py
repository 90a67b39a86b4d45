"""The cache of references (tests/reference_cache.py) returns a stored result only for the
same arguments: a wrong hit would judge the GPU against another scene's reference."""
from dataclasses import dataclass

import numpy as np

from tests.reference_cache import _key, cached


@dataclass
class Scene:
    positions: np.ndarray
    scale: float
    name: str = "a"


def test_a_result_is_stored_once_and_read_back_equal(tmp_path):
    calls = []

    def slow(scene, width, window=None):
        calls.append(1)
        return np.full((width, 2), scene.scale) + scene.positions.sum(), (window, [1.5])

    fast = cached(slow, tmp_path)
    scene = Scene(np.arange(6.0).reshape(2, 3), 0.5)
    first = fast(scene, 3, window=(0, 1))
    again = fast(scene, 3, window=(0, 1))
    assert len(calls) == 1 and len(list(tmp_path.iterdir())) == 1
    np.testing.assert_array_equal(first[0], again[0])
    assert again[1] == ((0, 1), [1.5])


def test_any_change_of_any_argument_is_another_key():
    def f():
        pass

    base = Scene(np.arange(6.0).reshape(2, 3), 0.5)
    one_ulp = base.positions.copy()
    one_ulp[1, 2] = np.nextafter(one_ulp[1, 2], np.inf)
    keys = {
        _key(f, (base, 3), {}),
        _key(f, (Scene(one_ulp, 0.5), 3), {}),                          # one ulp of one value
        _key(f, (Scene(base.positions.astype(np.float32), 0.5), 3), {}),  # its dtype
        _key(f, (Scene(base.positions.reshape(3, 2), 0.5), 3), {}),   # its shape
        _key(f, (Scene(base.positions, 0.5, "b"), 3), {}),            # a field
        _key(f, (base, 3.0), {}),                                     # int against float
        _key(f, (base, 3), {"window": None}),                         # a keyword
        _key(f, (base,), {"width": 3}),                               # positional or not
    }
    assert len(keys) == 8 and None not in keys
    # the same content in another array object is the same key
    assert _key(f, (Scene(base.positions.copy(), 0.5), 3), {}) == _key(f, (base, 3), {})


def test_an_argument_it_cannot_hash_is_computed_every_time(tmp_path):
    calls = []

    def slow(thing):
        calls.append(1)
        return 1

    fast = cached(slow, tmp_path)
    fast(object())
    fast(object())
    assert len(calls) == 2 and not list(tmp_path.iterdir())
