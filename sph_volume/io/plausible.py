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
    if len(x) > 1:
        lo, hi = np.percentile(x, [25, 75], axis=0)
        extent = 2.0 * float((hi - lo).max())
    return max(extent, float(np.median(h)))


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
    centre = np.median(positions, axis=0)
    far = np.flatnonzero(np.abs(positions - centre).max(axis=1) > FAR * scale)
    if len(far) == 0:
        return []
    i = int(far[0])
    return [f"{len(far)} particle(s) lie more than {FAR:.0e} x the data's extent "
            f"({scale:.3g}) from its centre, e.g. index {i} at "
            f"{np.array2string(positions[i], precision=3)}"]
