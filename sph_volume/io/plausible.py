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
  the neighbour search no longer cares about it;
* smoothing lengths and (positive) masses more than ``SPREAD`` x above or below their
  median, and densities more than ``SPREAD**3`` x (rho ~ m / h^3; counted only where h and
  m are not already flagged), are a warning: h = 1e-20 among values of 0.15 (an implied
  density of 1e57), one mass 4e9 x every other.

Every warning is one line naming the file, the field (as the file calls it), how many
values are off and the first one's index.
"""
from __future__ import annotations

import numpy as np

from ..errors import ReaderError

FAR = 1e6
MASS_SPAN = 1e30
#: Largest factor between a smoothing length or a mass and its median before a warning.
#: Real data stays far inside it: density contrasts of 1e10-1e12 (star formation,
#: cosmological zooms) spread h by 1e3-1e4 about its median; gas masses are equal or differ
#: by the few factors of 8 of zoom levels; sinks are read on their own. A flipped bit of a
#: float32's exponent changes a value by 2^(2^k): k <= 4 (up to 65536) cannot be told
#: from a real spread, k = 5, 6, 7 (4.3e9, 1.8e19, 3.4e38) are caught with a margin of 4e3.
SPREAD = 1e6


#: the quartiles and medians come from at most this many particles (a fixed random
#: sample): good to about 0.5% of the extent, which a threshold of 1e6 x it cannot feel,
#: and a partition of 64k values instead of three of N (0.07 s per million particles)
SAMPLE = 1 << 16


def _centre_and_scale(positions, h):
    """(per-axis medians, scale) from the quartiles and median of each axis."""
    x = _sample(positions)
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


def _sample(a):
    """``a`` itself, or a fixed random sample of SAMPLE of its values when it is larger."""
    a = np.asarray(a)
    if len(a) > SAMPLE:
        a = a[np.sort(np.random.default_rng(0).integers(0, len(a), SAMPLE))]
    return a


def _off_median(values, spread):
    """(indices, median) of the positive ``values`` more than ``spread`` x above or below
    the median of the positive values (zeros are no outliers: a massless particle is
    allowed). The usual case costs two reductions: nothing beyond either bound."""
    values = np.asarray(values)
    sample = _sample(values)
    sample = sample[sample > 0]
    if len(sample) == 0:
        return np.zeros(0, dtype=np.intp), 0.0
    med = _median(sample)
    lo, hi = med / spread, med * spread
    if values.max() <= hi and np.min(values, where=values > 0, initial=np.inf) >= lo:
        return np.zeros(0, dtype=np.intp), med
    return np.flatnonzero((values > hi) | ((values > 0) & (values < lo))), med


def _warning(path, field, message):
    """One printable line naming the file and the field: a ReaderError's text."""
    return str(ReaderError(path, message, field=field))


def _spread_warnings(path, columns, names):
    """Warnings for the columns {name: (values, spread)} with values off their median;
    a density is not counted where the h or the mass it follows from is already off."""
    out, flagged = [], np.zeros(0, dtype=np.intp)
    for key, (values, spread) in columns.items():
        if values is None:
            continue
        off, med = _off_median(values, spread)
        if key == "density":
            off = np.setdiff1d(off, flagged, assume_unique=True)
        else:
            flagged = np.union1d(flagged, off)
        if len(off) == 0:
            continue
        i = int(off[0])
        out.append(_warning(path, names.get(key, key),
                            f"{len(off)} value(s) more than {spread:.0e} x above or below "
                            f"the median {med:.3g}, first at index {i}: {values[i]:.3g} "
                            "(corrupt value?)"))
    return out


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


def check_plausible(path, positions, h, mass, names, density=None):
    """Warnings (list of one-line str naming the file and the field) for stray positions,
    smoothing lengths, masses and densities; ReaderError for absurd h or masses. ``names``
    maps positions, smoothing_length, mass and density to the file's names for them."""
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
    warnings = _spread_warnings(path, {"smoothing_length": (h, SPREAD),
                                       "mass": (mass, SPREAD),
                                       "density": (density, SPREAD ** 3)}, names)
    far = _far_from_centre(positions, centre, FAR * scale)
    if len(far) == 0:
        return warnings
    i = int(far[0])
    return warnings + [_warning(
        path, names.get("positions", "positions"),
        f"{len(far)} particle(s) lie more than {FAR:.0e} x the data's extent ({scale:.3g}) "
        f"from its centre, first at index {i}: "
        f"{np.array2string(np.asarray(positions[i]), precision=3)}")]
