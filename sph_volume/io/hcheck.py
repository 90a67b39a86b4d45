"""Which smoothing-length convention a file uses, told by its own stored densities.

The same stored number means h to one code and 2h to another (GADGET-2's HSML is the full
support, pynbody writes the support-2h h into the same block). Where a file stores both
densities and smoothing lengths, the convention that reproduces the densities is the
right one: for a sample of particles, rho_i = sum_j m_j W(|r_i - r_j|, h_i) (the gather
sum GADGET and pynbody use) is computed under each candidate and compared with the
stored rho_i. The wrong candidate is off by a factor of several (a factor 2 in h moves
the sum by up to 8), the right one by the code's own neighbour-count tolerance (a few
per cent), so the median |ln(sum / stored)| tells them apart by a wide margin.
"""
from __future__ import annotations

import numpy as np

from ..kernels import CubicSplineM4
from ..neighbours import pairs_within

SAMPLE = 400
#: above this median |ln(sum / stored)| no candidate matches (about 20%): the check is
#: reported as inconclusive and the documented convention is kept
MATCH_LIMIT = 0.2


def gather_density(positions, mass, h, idx, kernel=CubicSplineM4()):
    """rho_i = sum_j m_j W(|r_i - r_j|, h_i) for the particles ``idx`` (self included)."""
    centres, hc = positions[idx], h[idx]
    rho = np.zeros(len(idx))
    # The neighbours j in slices of an eighth of the particles (at least 512), candidate
    # pairs in chunks of the slice's size (at least 16384: fewer makes the search's
    # Python loop crawl). The search's hash of the points (about 100 bytes a point) and
    # its pairs (about 70) then cost a fraction of the file (a million particles: about
    # 20 MB for a 44 MB file, not 100 MB; 2000 particles: 0.2 MB, not 0.8 MB), for 3x the
    # time on small files (70 ms for 2000 particles). The gather sum over j is the same
    # in any order.
    n = len(positions)
    step = max(512, n // 8)
    for s in range(0, n, step):
        for pj, ci, d in pairs_within(centres, kernel.support * hc, positions[s:s + step],
                                      max_pairs=max(16384, step)):
            rho += np.bincount(ci, weights=mass[s + pj] * kernel(d, hc[ci]),
                               minlength=len(idx))
    return rho


def check_h_convention(positions, mass, density, candidates):
    """(best name or None, {name: median |ln(sum / stored)|}) over ``candidates``
    ({name: h array in our support-2h convention}); None when none matches."""
    x = np.asarray(positions, dtype=np.float64)
    n = len(x)
    idx = np.arange(n) if n <= SAMPLE else np.sort(
        np.random.default_rng(0).choice(n, SAMPLE, replace=False))
    m = np.broadcast_to(np.asarray(mass, dtype=np.float64), (n,))
    stored = np.asarray(density, dtype=np.float64)[idx]
    scores = {}
    for name, h in candidates.items():
        h = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
        rho = gather_density(x, m, h, idx)
        with np.errstate(divide="ignore", invalid="ignore"):
            scores[name] = float(np.median(np.abs(np.log(rho / stored))))
    best = min(scores, key=scores.get)
    return (best if scores[best] <= MATCH_LIMIT else None), scores


def describe(best, scores, default):
    """One line for attributes and the panel."""
    parts = ", ".join(f"{k} {v:.3g}" for k, v in scores.items())
    if best is None:
        return (f"density check inconclusive (median |ln(sum/stored)|: {parts}); "
                f"documented convention {default} kept")
    return f"density check: {best} (median |ln(sum/stored)|: {parts})"


#: stored value -> our h (support 2h) for each name a reader accepts
FACTORS = {"support_h": 0.5, "support_2h": 1.0}


def choose_convention(positions, mass, density, raw, default, forced=None):
    """(h, convention name, description) for a stored smoothing length ``raw``.

    ``forced``: the user's choice, used as is. Else with densities the density check
    decides (``default`` where it is inconclusive); without, ``default`` is used and the
    description says that nothing could be checked."""
    raw = np.asarray(raw, dtype=np.float64)
    if forced is not None:
        return raw * FACTORS[forced], forced, f"{forced} (given)"
    if density is None:
        return raw * FACTORS[default], default, (f"{default}: the code's documented "
                                                 "convention (no densities in the file to "
                                                 "check it against)")
    best, scores = check_h_convention(positions, mass, density,
                                      {k: raw * f for k, f in FACTORS.items()})
    chosen = best or default
    return raw * FACTORS[chosen], chosen, describe(best, scores, default)
