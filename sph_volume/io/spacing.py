"""The particle radius of a fluid file that stores none (SPlisHSPlasH .bgeo, VTK, ...).

SPlisHSPlasH seeds particles on a cubic lattice of spacing 2 r, gives each the mass
m = c rho0 (2 r)^3 (c = 1 in 2.x; 0.8 in older versions) and sums densities with its cubic
spline of support 4 r. Once the fluid flows the lattice is gone (the median
nearest-neighbour distance falls to 0.78-0.89 x 2 r on DamBreakModel frames), so the
spacing alone is a poor estimate. Two that hold:

* with a stored density (the usual export): the simulator's own sum. For each particle
  of a sample, rho_i / rho0 = (c/8) sum_j f(d_ij / 4r) with f the unit-support cubic
  spline (m and the kernel's 1/(4r)^3 leave c/8); it grows with r, so one r_i solves it.
  Free-surface and bulk particles give the simulator's r; particles beside a wall (whose
  boundary contribution is not in the file) give a larger one, so the estimate is a low
  quantile of r_i. Measured: within 0.05% of r on SPlisHSPlasH 2.19 DamBreakModel frames
  (r = 0.025 and 0.015) and on the splashsurf dam-break frame (r = 0.025, c = 0.8).
* without: the number density of the bulk, n = 1 / (2r)^3, from the 12 nearest
  neighbours (the lattice's first two shells: 0.996 x 2r on a lattice; 0.985-1.007 on
  flowing frames).

Both run on a sample of at most ``SAMPLE`` particles against a k-d tree of all of them,
so the cost is the tree build (about 0.1 s per million particles, leaves of 128) plus a
constant (the solve: about 0.1 s).
"""
from __future__ import annotations

import numpy as np

from ..kernels import CubicSplineM4

_M4 = CubicSplineM4()


SAMPLE = 2_000   # the quantile of 2000 values is good to about 0.1%
#: below this fraction of agreeing particles the stored density is not the simulator's
#: sum (real frames: 52-80%; a constant density or another code's: 2-7%)
MIN_AGREEING = 0.3
#: quantile of the per-particle radii taken as the estimate (see module docstring)
RADIUS_QUANTILE = 0.25
_KNN_SHELL = 12


def cubic_unit(q):
    """SPlisHSPlasH's cubic spline of support 1 (3D), 8/pi normalisation: our M4 cubic
    spline (support 2h) with h = 1/2, i.e. 8 w(2q)."""
    return 8.0 * _M4.w(2.0 * np.asarray(q, dtype=np.float64))


def _sample(n, rng_seed=0):
    if n <= SAMPLE:
        return np.arange(n)
    return np.sort(np.random.default_rng(rng_seed).choice(n, SAMPLE, replace=False))


def _neighbour_distances(positions, idx, k):
    """(len(idx), k) distances from the sampled particles to their k nearest others."""
    from ..neighbours import _kdtree_query
    return _kdtree_query(positions, positions[idx], k + 1)[:, 1:]


#: particle volume / (2r)^3 of the SPlisHSPlasH generations: 1 (2.x, measured on 2.19
#: frames), 0.8 (older FluidModel::initMasses, "mass slightly reduced to prevent pressure
#: at the beginning"; the splashsurf dam-break frame matches it)
VOLUME_FACTORS = (1.0, 0.8)
MATCH_TOLERANCE = 1e-3


def _radii_solving_density(d, target):
    """Per particle, the r with target = 1/8 sum f(d / 4r) (self term included); NaN where
    the self term alone exceeds the target (an isolated particle)."""
    # bracket in log r: 4r below the nearest neighbour gives only the self term (too
    # little); r = d_k puts all k neighbours at q <= 1/4 (about 18 x rest density)
    lo = np.log(np.maximum(d[:, 0], 1e-300) / 8.0)
    hi = np.log(np.maximum(d[:, -1], 1e-300))
    self_term = float(cubic_unit(0.0)) / 8.0

    def excess(log_r):
        support = 4.0 * np.exp(log_r)[:, None]
        # rows ascend: the columns beyond every row's support add exact zeros (the bracket
        # narrows to about 34 of the 64 in a few steps: the solve's main cost, cut)
        k = max(1, int((d < support).sum(1).max()))
        return self_term + cubic_unit(d[:, :k] / support).sum(1) / 8.0 - target

    # Bisection first (the sum is flat, only the self term, while 4r is below the nearest
    # neighbour: regula falsi crawls there), then Illinois regula falsi on the smooth,
    # increasing rest; 1 + 6 + 8 kernel evaluations of the sample's neighbours (the
    # estimate's main cost) against 24 for bisection alone, and converged to ~1e-9.
    f_lo, f_hi = np.full(len(d), self_term) - target, excess(hi)
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        f = excess(mid)
        up = f > 0
        lo, hi = np.where(up, lo, mid), np.where(up, mid, hi)
        f_lo, f_hi = np.where(up, f_lo, f), np.where(up, f, f_hi)
    side = np.zeros(len(d), dtype=np.int8)
    for _ in range(8):
        with np.errstate(divide="ignore", invalid="ignore"):
            mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        mid = np.where(np.isfinite(mid) & (mid > lo) & (mid < hi), mid, 0.5 * (lo + hi))
        f = excess(mid)
        up = f > 0
        # the end that stays twice in a row has its value halved (Illinois)
        f_lo = np.where(up, np.where(side == -1, 0.5 * f_lo, f_lo), f)
        f_hi = np.where(up, f, np.where(side == 1, 0.5 * f_hi, f_hi))
        lo, hi = np.where(up, lo, mid), np.where(up, mid, hi)
        side = np.where(up, -1, 1).astype(np.int8)   # -1: hi moved last, 1: lo did
    root = np.where(np.abs(f_lo) < np.abs(f_hi), lo, hi)
    return np.where(target > self_term, np.exp(root), np.nan)


#: neighbours the density sum looks at: support 4r holds about 34 at rest; 64 leaves room
DENSITY_NEIGHBOURS = 64


def sample_distances(positions, k=DENSITY_NEIGHBOURS):
    """(sample indices, their distances to the k nearest others): one k-d tree query that
    both estimates below can share (the first 12 of the 64 nearest are the 12 nearest)."""
    x = np.asarray(positions, dtype=np.float64)
    idx = _sample(len(x))
    return idx, _neighbour_distances(x, idx, min(len(x) - 1, k))


def radius_from_density(positions, density, rest_density, distances=None):
    """(r, volume factor, detail dict) solving the simulator's density sum on a sample.

    Each volume factor c (m = c rho0 (2r)^3) is tried; the right one makes most particles
    agree on one r to 0.1% (52-80% on real frames, against 7-37% for the wrong one), so
    the factor with the larger agreeing fraction wins. None when nothing is solvable.
    ``distances``: :func:`sample_distances` of these positions, if already computed."""
    idx, d = distances if distances is not None else sample_distances(positions)
    rho = np.asarray(density, dtype=np.float64)[idx] / float(rest_density)
    best = None
    for c in VOLUME_FACTORS:
        r_i = _radii_solving_density(d, rho / c)
        r_i = r_i[np.isfinite(r_i)]
        if len(r_i) < 10:
            continue
        r = float(np.quantile(r_i, RADIUS_QUANTILE))
        agree = float(np.mean(np.abs(r_i / r - 1.0) < MATCH_TOLERANCE))
        if best is None or agree > best[2]:
            best = (r, c, agree)
    if best is None or best[2] < MIN_AGREEING:
        return None, None, {"agreeing_fraction": 0.0 if best is None else best[2]}
    r, c, agree = best
    return r, c, {"method": "simulator's density sum", "sample": int(len(idx)),
                  "volume_factor": c, "agreeing_fraction": round(agree, 3)}


def radius_from_spacing(positions, distances=None):
    """(r, 1.0, detail dict) from the bulk number density of the 12 nearest neighbours
    (within 1.5% of the simulator's r on DamBreakModel frames; volume factor unknown).
    ``distances``: :func:`sample_distances` (with k >= 12) of these positions, if known."""
    if distances is None:
        distances = sample_distances(positions, _KNN_SHELL)
    idx, d = distances
    k = min(d.shape[1], _KNN_SHELL)
    d = d[:, k - 1]
    s = (4.0 * np.pi / (3.0 * k)) ** (1.0 / 3.0) * d
    r = 0.5 * float(np.quantile(s, RADIUS_QUANTILE))
    return r, 1.0, {"method": f"{k}-neighbour spacing", "sample": int(len(idx)),
               "quantile": RADIUS_QUANTILE}
