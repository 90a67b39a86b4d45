"""Values no simulation writes: caught when a file is read, not when a render hangs.

The scale of the data is twice the interquartile range of the positions on the widest axis
(the width of a uniform box; quartiles, so outliers do not set it) or the median h,
whichever is larger. Then:

* a smoothing length beyond ``FAR`` x that scale (h = 4.9e37 in a metre-sized frame) is
  an error: it would put one particle's support over everything;
* masses whose positive values span more than ``MASS_SPAN`` (1e-157 beside 1) are an
  error: no code mixes such particles, a flipped exponent bit does;
* positions beyond ``FAR`` x the scale from the median are a warning
  (``attributes["warnings"]``, shown in the dataset panel): a stray particle is data, and
  the neighbour search no longer cares about it.
"""
from __future__ import annotations

import numpy as np

from ..errors import ReaderError

FAR = 1e6
MASS_SPAN = 1e30


def data_scale(positions, h):
    x = np.asarray(positions, dtype=np.float64)
    extent = 0.0
    if len(x) > 1:   # one axis at a time: a column's copy, not the whole (N, 3) array's
        extent = 2.0 * max(float(np.subtract(*np.percentile(x[:, j], [75, 25])))
                           for j in range(x.shape[1]))
    return max(extent, float(np.median(h)))


def _far_from_centre(positions, limit):
    """Indices of the particles farther than ``limit`` from the median on some axis
    (axis by axis, so the temporaries are one column, not (N, 3))."""
    far = np.zeros(len(positions), dtype=bool)
    for j in range(positions.shape[1]):
        col = positions[:, j]
        far |= np.abs(col - np.median(col)) > limit
    return np.flatnonzero(far)


def check_plausible(path, positions, h, mass, names):
    """Warnings (list of str) for stray positions; ReaderError for absurd h or masses."""
    scale = data_scale(positions, h)
    big = np.flatnonzero(h > FAR * scale)
    if len(big):
        i = int(big[0])
        raise ReaderError(path, f"h = {h[i]:.3g} at index {i} is more than {FAR:.0e} x the "
                                f"data's extent ({scale:.3g}): corrupt value?",
                          field=names.get("smoothing_length", "smoothing_length"))
    pos_m = mass[mass > 0]
    if len(pos_m) and pos_m.max() > MASS_SPAN * pos_m.min():
        raise ReaderError(path, f"masses span {pos_m.min():.3g} to {pos_m.max():.3g}, more "
                                f"than a factor {MASS_SPAN:.0e}: corrupt values?",
                          field=names.get("mass", "mass"))
    far = _far_from_centre(positions, FAR * scale)
    if len(far) == 0:
        return []
    i = int(far[0])
    return [f"{len(far)} particle(s) lie more than {FAR:.0e} x the data's extent "
            f"({scale:.3g}) from its centre, e.g. index {i} at "
            f"{np.array2string(positions[i], precision=3)}"]
