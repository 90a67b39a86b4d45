"""Rows of a 2-D array picked by index or by mask, copied a row at a time.

NumPy's advanced indexing (``a[index]``, ``a[mask]``) of a 2-D array goes through its
general index machinery element by element; ``np.take`` and ``np.compress`` along axis 0
copy whole rows. The plans hold millions of narrow rows (pairs, particle rows, boxes), and
on them the general path made gathers a large part of a frame's CPU work.
"""
from __future__ import annotations

import numpy as np


def take_rows(array, which):
    """``array[which]`` for a 2-D ``array``: ``which`` a boolean mask of its rows or an
    array of row indices (negative ones count from the end, as in indexing)."""
    which = np.asarray(which)
    if which.dtype == bool:
        if which.shape != (len(array),):   # (compress would quietly cut or pad)
            raise IndexError(f"a mask of {which.shape} for {len(array)} rows")
        return np.compress(which, array, axis=0)
    return np.take(array, which, axis=0)
