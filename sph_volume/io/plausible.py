"""Values no simulation writes: caught when a file is read, not when a render hangs.

The scale of the data is twice the interquartile range of the positions on the widest axis
(the width of a uniform box; quartiles, so outliers do not set it; from a sample of
``SAMPLE`` particles in large files) or the median h, whichever is larger. Then:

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


#: the quartiles and medians come from at most this many particles (a fixed random
#: sample): good to about 0.5% of the extent, which a threshold of 1e6 x it cannot feel,
#: and a partition of 64k values instead of three of N (0.07 s per million particles)
SAMPLE = 1 << 16


def _centre_and_scale(positions, h):
    """(per-axis medians, scale) from the quartiles and median of each axis."""
    x = np.asarray(positions)
    if len(x) > SAMPLE:
        x = x[np.sort(np.random.default_rng(0).integers(0, len(x), SAMPLE))]
    q25, q50, q75 = np.percentile(x, [25, 50, 75], axis=0)
    extent = 2.0 * float(np.max(q75 - q25)) if len(x) > 1 else 0.0
    return q50, max(extent, _median(h))


def _median(a):
    a = np.asarray(a)
    lo, hi = a.min(), a.max()
    return float(lo) if lo == hi else float(np.median(a))   # constant h: no partition


def data_scale(positions, h):
    """The data's length scale: twice the largest per-axis interquartile range of the
    positions (on a sample of them), or the median smoothing length if that is larger."""
    return _centre_and_scale(positions, h)[1]


def _far_from_centre(positions, centre, limit):
    """Indices of the particles farther than ``limit`` from ``centre`` on some axis (axis
    by axis, so the temporaries are one column, not (N, 3)). The usual case costs two
    reductions over the flat array: no value is beyond the limit from every centre."""
    if positions.max() - centre.min() <= limit and centre.max() - positions.min() <= limit:
        return np.zeros(0, dtype=np.intp)
    far = np.zeros(len(positions), dtype=bool)
    for j in range(positions.shape[1]):
        far |= np.abs(positions[:, j] - centre[j]) > limit
    return np.flatnonzero(far)


def check_plausible(path, positions, h, mass, names):
    """Warnings (list of str) for stray positions; ReaderError for absurd h or masses."""
    centre, scale = _centre_and_scale(positions, h)
    if h.max() > FAR * scale:
        i = int(np.flatnonzero(h > FAR * scale)[0])
        raise ReaderError(path, f"h = {h[i]:.3g} at index {i} is more than {FAR:.0e} x the "
                                f"data's extent ({scale:.3g}): corrupt value?",
                          field=names.get("smoothing_length", "smoothing_length"))
    m_max = mass.max()
    m_min = np.min(mass, where=mass > 0, initial=np.inf)   # smallest positive mass
    if m_max > 0 and m_max > MASS_SPAN * m_min:
        raise ReaderError(path, f"masses span {m_min:.3g} to {m_max:.3g}, more "
                                f"than a factor {MASS_SPAN:.0e}: corrupt values?",
                          field=names.get("mass", "mass"))
    far = _far_from_centre(positions, centre, FAR * scale)
    if len(far) == 0:
        return []
    i = int(far[0])
    return [f"{len(far)} particle(s) lie more than {FAR:.0e} x the data's extent "
            f"({scale:.3g}) from its centre, e.g. index {i} at "
            f"{np.array2string(positions[i], precision=3)}"]
