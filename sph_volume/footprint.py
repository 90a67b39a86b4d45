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
POINT, SIMPSON, TABLE, MASS, SIMPSON_AREA, TABLE_AREA = range(6)
RULE_NAMES = ("point", "simpson", "table", "mass", "simpson sub-rays", "table sub-rays")
#: The ray rules with Gauss-Legendre sub-rays across the pixel (area_codes > 1): shaders of
#: their own, since a software GPU pays for the sub-ray loop even where it is skipped
#: (measured 1.7x the frame on llvmpipe with every particle on one ray). Per such shader:
#: its ray rule and that it averages across the pixel.
BASE_RULE = {SIMPSON_AREA: (SIMPSON, True), TABLE_AREA: (TABLE, True)}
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
#: Across the pixel, by h in pixels. Below MASS_UNTIL_H the voxel's share of the mass (exact
#: in total, its shape a product of one-axis marginals: 3.8e-4 of the central column off the
#: pixel-averaged column at 0.1 px). From AREA_FROM_H to AREA_UNTIL_H the kernel averaged
#: over the pixel's area as well as along the ray: N x N Gauss-Legendre sub-rays, each
#: exact along its ray, N from AREA_NODES. From RAY_FROM_H one ray through the pixel
#: centre. Between, a smooth blend of the neighbours (an image never jumps as a particle's
#: size crosses a threshold). Why the area: one ray per pixel holds an isolated particle's
#: mass only to the kernel's lattice sum, 30% off at 0.5 px, 1e-2 (Wendland) at 1 px,
#: 2e-3 (cubic) at 1.25 px, 2e-4 from 2 px; averaged over the pixel the lattice sum is the
#: integral, and the nodes hold it to 5e-4 at every size (float64 measurements, both
#: kernels, random offsets, the blends included). The image then shows each pixel's
#: average column, the box-filtered picture, up to 2 px; it differs from the pixel-centre
#: one by several % of the central column there, which is one more reason why point
#: sampling, which the continuous reference's pixel-centre rays also see, stays the
#: default for pictures under non-linear transfer functions. The band ends as low as the
#: mass allows because sub-rays cost: N^2 segment averages per fragment.
MASS_UNTIL_H = 0.2
AREA_FROM_H = 0.4
AREA_UNTIL_H = 1.5
RAY_FROM_H = 2.0
#: (h in pixels below which, Gauss-Legendre nodes per axis): odd, so the centre node is
#: the pixel-centre ray that the blend into RAY_FROM_H shifts weight to. Measured lattice
#: sums (mass) and largest pixel error over the pixel-averaged column, relative to 1 and to
#: the central column, worst of the two kernels at each band's small end: 7 nodes at 0.3 px
#: 7e-4 / 1e-4 (half of it drawn as mass shares there), 5 at 0.5 px 4e-4 / 2e-4, 3 at
#: 1.1 px 2e-4 / 2e-4.
AREA_NODES = ((0.5, 7), (1.1, 5), (np.inf, 3))


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)   # C1 in h


def _h_pixels(view, grid):
    return (np.asarray(view[:, 3], np.float64)
            / grid.voxel_width(np.asarray(view[:, 2], np.float64)))


def mass_shares(view, grid, footprint="average"):
    """The fraction of each particle's weight drawn by the MASS rule, from its view-space
    (x, y, depth, h): 1 well below a pixel, 0 from AREA_FROM_H up, smooth between."""
    if footprint == "point":
        return np.zeros(len(view), np.float32)
    t = (AREA_FROM_H - _h_pixels(view, grid)) / (AREA_FROM_H - MASS_UNTIL_H)
    return _smoothstep(t).astype(np.float32)


def area_codes(view, grid, footprint="area"):
    """Per particle, how the ray rules cover its pixels, as one float the shader reads:
    N + c, N Gauss-Legendre nodes per axis across the pixel (AREA_NODES) and c in [0, 1)
    the extra weight of the centre node (the blend into one ray, AREA_UNTIL_H to
    RAY_FROM_H); 1.0 for the pixel-centre ray alone (footprints other than "area")."""
    if footprint != "area":
        return np.ones(len(view), np.float32)
    h_pixels = _h_pixels(view, grid)
    bounds, nodes = zip(*AREA_NODES)
    n = np.asarray(nodes, np.float64)[np.searchsorted(bounds, h_pixels, side="right")]
    centre = _smoothstep((h_pixels - AREA_UNTIL_H) / (RAY_FROM_H - AREA_UNTIL_H))
    # c is stored below 1 (float32 holds N + c to 1e-6): the last 1e-3 of the blend is
    # a step of 1e-3 x the pixel-average / centre difference there (4e-2): 4e-5
    code = np.where(centre >= 1.0 - 1e-3, 1.0, n + np.minimum(centre, 1.0 - 1e-3))
    return code.astype(np.float32)


def gauss_nodes(counts=(3, 5, 7)):
    """Gauss-Legendre nodes and weights over a pixel [-1/2, 1/2] for each node count, all
    in two flat arrays, and where each count starts: (nodes, weights, {count: start})."""
    xs, ws, start = [], [], {}
    for n in counts:
        x, w = np.polynomial.legendre.leggauss(n)
        start[n] = sum(len(a) for a in xs)
        xs.append(0.5 * x)
        ws.append(0.5 * w)
    return np.concatenate(xs), np.concatenate(ws), start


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
