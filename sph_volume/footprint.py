"""The exact footprint of a particle in a voxel: kernel integrals the GPU samples from tables.

Point samples at slice centres lose what lies between the planes: a particle thinner than a
slice is undersampled in depth, one narrower than a pixel can fall between pixel centres.
Voxel-averaged resampling deposits, per (particle, slice) pair and pixel, the kernel
averaged over the slice's depth interval along the pixel's ray (and, for particles narrower
than a pixel, over the pixel's area). Two dimensionless tables per kernel, in float64:

- partial column G(sigma, beta) = int_0^sigma w(sqrt(beta^2 + s^2)) ds: the integral of
  w along a line at impact parameter beta from its closest point (G is odd in sigma and
  constant once the line leaves the support). The average of w over a ray segment
  [sigma0, sigma1] is (G(sigma1) - G(sigma0)) / (sigma1 - sigma0).
- marginal tail T(u) = int_u^2 int int w dy dz dx: the kernel's mass beyond u along one
  axis. For particles much smaller than a pixel the voxel's share of the mass is the
  product of the shares along x, y and depth: exact in total (the differences telescope),
  approximate in shape (a kernel is not a product), which matters only below the pixel.

All lengths in units of h, support 2 (the kernels of kernels.py)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

#: Table sizes: nodes over [0, support] in sigma (and u) and in beta. Bilinear
#: interpolation error ~ (step^2 / 8) |G''| <= 2e-6 * 0.4 of w(0): below float32 use here.
SIGMA_NODES = 1024
BETA_NODES = 512
CDF_NODES = 2048
_GAUSS = np.polynomial.legendre.leggauss(8)


def _cell_integrals(f, edges):
    """Integrals of f over consecutive [edges[..., i], edges[..., i+1]] (8-point Gauss each,
    float64), along the last axis."""
    x, wts = _GAUSS
    lo, hi = edges[..., :-1], edges[..., 1:]
    half = 0.5 * (hi - lo)
    nodes = (0.5 * (hi + lo))[..., None] + half[..., None] * x
    return np.sum(f(nodes) * wts, axis=-1) * half


@lru_cache(maxsize=None)
def partial_column_table(kernel):
    """G on a (BETA_NODES, SIGMA_NODES) grid, sigma and beta from 0 to the support."""
    R = kernel.support
    sigma = np.linspace(0.0, R, SIGMA_NODES)
    beta = np.linspace(0.0, R, BETA_NODES)[:, None]
    cells = _cell_integrals(lambda s: kernel.w(np.sqrt(beta[..., None] ** 2 + s * s)),
                            np.broadcast_to(sigma, (BETA_NODES, SIGMA_NODES)))
    table = np.zeros((BETA_NODES, SIGMA_NODES))
    table[:, 1:] = np.cumsum(cells, axis=1)
    return table


@lru_cache(maxsize=None)
def marginal_tail_table(kernel):
    """T(u) = 1 - C(u), the mass beyond u along one axis, at CDF_NODES nodes over u in
    [0, support] (T(0) = 1/2). Kept as a tail so far-out shares keep their digits."""
    R = kernel.support
    u = np.linspace(0.0, R, CDF_NODES)
    # one-axis marginal density M(u) = 2 pi int_{|u|}^{R} w(q) q dq, from the node above
    shells = _partial_shell(kernel, u[:-1], u[1:])
    above = np.concatenate([np.cumsum(shells[::-1])[::-1], [0.0]])   # M at the nodes

    def marginal(x):
        idx = np.clip((x / R * (CDF_NODES - 1)).astype(int), 0, CDF_NODES - 2)
        return above[idx + 1] + _partial_shell(kernel, x, u[idx + 1])

    cells = _cell_integrals(marginal, u)
    return np.concatenate([np.cumsum(cells[::-1])[::-1], [0.0]])


def _partial_shell(kernel, lo, hi):
    """2 pi int_lo^hi w(q) q dq for arrays lo <= hi (8-point Gauss)."""
    x, wts = _GAUSS
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    half = 0.5 * (hi - lo)
    nodes = (0.5 * (hi + lo))[..., None] + half[..., None] * x
    return np.sum(2.0 * np.pi * kernel.w(nodes) * nodes * wts, axis=-1) * half


# -- which rule each particle gets (the shader variants of resample_frag.glsl) -------------
POINT, SIMPSON, TABLE, MASS = range(4)
RULE_NAMES = ("point", "simpson", "table", "mass")
#: Along the pixel's ray, by the length of the segment a pair's slice cuts from it, in
#: units of h (chosen per pair: a particle near the eye meets slices far thinner than its
#: far side's): the midpoint (the voxel centre) below 0.01, error (0.01^2 / 24) |w''| /
#: w(0) = 1.3e-5; Simpson's rule below 0.35, per voxel within 3e-4 (cubic) / 9e-4
#: (Wendland) of w(0) at 0.35 and 7e-6 / 3e-5 at 0.1, columns within 2e-5 / 6e-5 of the
#: central column (measured); table differences above, within 1e-5 of w(0). Simpson is
#: the fast one: on llvmpipe a frame of table pairs costs 2.5-3x a point-sampled one,
#: of Simpson pairs 1.2-1.3x (benchmarks/bench_footprint.py).
MIDPOINT_BELOW = 0.01
SIMPSON_BELOW = 0.35
#: Across the pixel, by h in pixels: the voxel's share of the mass below MASS_UNTIL_H, one
#: ray per pixel from RAY_FROM_H, a smooth blend of the two between (both drawn, weighted:
#: an image never jumps as a particle's size crosses a threshold). Mass shares keep the
#: mass exactly and show the pixel-averaged column (measured 3.8e-4 of the central column
#: off it at 0.1 px); rays show the column at the pixel centre, exactly, and hold the mass
#: to the kernel's lattice sum (4e-4 at 1 px, 1.3e-3 at 1.5 px; an isolated particle of
#: 0.5 px can be 30% off). The band is low because the true image (sph_volume.reference.
#: continuous, pixel-centre rays) is point sampled across the pixel too: on a SPlisHSPlasH
#: frame with h = 0.5 px, mass shares from 0.75 px up gave 8.5e-3 RMS / 0.135 max of the
#: peak against it, rays 2.8e-3 / 0.063 (point sampling at voxel centres 2.4e-3 / 0.076).
MASS_UNTIL_H = 0.2
RAY_FROM_H = 0.4


def mass_shares(view, grid, footprint="average"):
    """The fraction of each particle's weight drawn by the MASS rule, from its view-space
    (x, y, depth, h): 1 well below a pixel, 0 from RAY_FROM_H up, smooth between."""
    if footprint == "point":
        return np.zeros(len(view), np.float32)
    h_pixels = (np.asarray(view[:, 3], np.float64)
                / grid.voxel_width(np.asarray(view[:, 2], np.float64)))
    t = np.clip((RAY_FROM_H - h_pixels) / (RAY_FROM_H - MASS_UNTIL_H), 0.0, 1.0)
    return (t * t * (3.0 - 2.0 * t)).astype(np.float32)   # smoothstep: C1 in h


def ray_rules(h, thickness, grid, footprint="average"):
    """The ray rule of each (particle, slice) pair from the particle's h and the slice's
    thickness: the segment a pixel's ray crosses is thickness x L / h long in units of h,
    L between 1 and the corner rays' length factor."""
    if footprint == "point":
        return np.full(len(h), POINT, np.int8)
    corner = grid.max_length_factor()
    ratio = np.asarray(thickness, np.float64) / np.asarray(h, np.float64)
    return np.where(ratio * corner < MIDPOINT_BELOW, POINT,
                    np.where(ratio < SIMPSON_BELOW, SIMPSON, TABLE)).astype(np.int8)
