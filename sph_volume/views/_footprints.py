"""Scatter per-particle footprints into an image, vectorised without a loop per particle.

Each particle covers an inclusive box of pixels [i_lo, i_hi] x [j_lo, j_hi]. Particles are
grouped by the box's size rounded up to a class (every size to 16 pixels, then steps of
1/8), so that one group is one dense (K, rows, cols) block: its values come from one
broadcast expression, and ``np.bincount`` adds them into the image. Pixels of the padded
block outside a particle's own box add nothing.
"""
from __future__ import annotations

import numpy as np

#: Values evaluated at once (per block of particles of one class).
BLOCK_VALUES = 1 << 21


def _size_classes(largest):
    sizes = list(range(1, 17))
    while sizes[-1] < largest:
        sizes.append(int(np.ceil(sizes[-1] * 1.125)))
    return np.array(sizes, dtype=np.int64)


def scatter(shape, i_lo, i_hi, j_lo, j_hi, values, coefficients):
    """Images sum_k coefficients[c][k] * values(...)[k] for each row c of ``coefficients``.

    Parameters
    ----------
    shape : tuple of int
        (rows, cols) of the images.
    i_lo, i_hi, j_lo, j_hi : ndarray of int
        Each particle's inclusive column and row range, inside the image, not empty.
    values : callable
        ``values(index, ii, jj)`` -> (K, by, bx) float64: the particles ``index`` (K,) at
        columns ``ii`` (K, bx) and rows ``jj`` (K, by) (the padded block; entries past a
        particle's own range may hold anything finite).
    coefficients : sequence of ndarray
        One weight per particle for each image.

    Returns
    -------
    list of ndarray
        One (rows, cols) float64 image per entry of ``coefficients``.
    """
    rows, cols = shape
    size = rows * cols
    images = [np.zeros(size) for _ in coefficients]
    if len(i_lo) == 0:
        return [im.reshape(shape) for im in images]
    nx = i_hi - i_lo + 1
    ny = j_hi - j_lo + 1
    sizes = _size_classes(int(max(nx.max(), ny.max())))
    cx = np.searchsorted(sizes, nx)
    cy = np.searchsorted(sizes, ny)
    key = cy * len(sizes) + cx
    order = np.argsort(key, kind="stable")
    keys, starts = np.unique(key[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    for k, s, e in zip(keys, starts, ends):
        by, bx = int(sizes[k // len(sizes)]), int(sizes[k % len(sizes)])
        step = max(1, BLOCK_VALUES // (by * bx))
        for b in range(s, e, step):
            index = order[b:min(e, b + step)]
            ii = i_lo[index, None] + np.arange(bx)
            jj = j_lo[index, None] + np.arange(by)
            inside = ((ii <= i_hi[index, None])[:, None, :]
                      & (jj <= j_hi[index, None])[:, :, None])
            flat = np.where(inside, jj[:, :, None] * cols + ii[:, None, :], 0).ravel()
            v = np.where(inside, values(index, ii, jj), 0.0)
            for image, c in zip(images, coefficients):
                image += np.bincount(flat, weights=(v * c[index, None, None]).ravel(),
                                     minlength=size)
    return [im.reshape(shape) for im in images]
