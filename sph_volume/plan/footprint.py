"""The exact footprint of a particle in a voxel: kernel integrals along the pixel's ray (by
quadrature or in closed form) and across its area (from tables the GPU samples).

Point samples at slice centres lose what lies between the planes: a particle thinner than a
slice is undersampled in depth, one narrower than a pixel can fall between pixel centres.
Voxel-averaged resampling deposits, per (particle, slice) pair and pixel, the kernel
averaged over the slice's depth interval along the pixel's ray (and, for particles narrower
than a pixel, over the pixel's area).

Along the ray no table is needed: the average of w over a ray segment [sigma0, sigma1] at
impact parameter beta is either a 2- or 3-node Gauss-Legendre sum over the segment, or
(long segments) (G(sigma1) - G(sigma0)) / (sigma1 - sigma0) from the partial
column G(sigma, beta) = int_0^sigma w(sqrt(beta^2 + s^2)) ds in closed form
(Kernel.partial_column; the shaders' counterpart is glsl/resample/partial_column.glsl).
Across the pixel,
dimensionless tables per kernel, in float64:

- marginal tail T(u) = int_u^2 int int w dy dz dx: the kernel's mass beyond u along one
  axis (the slice's share of a particle's mass along depth);
- projected column C(b) = int w(sqrt(b^2 + s^2)) ds over the whole line, and its 2D
  cumulative P(X, Y) = int_{x<X} int_{y<Y} C(|(x, y)|) dx dy: the kernel's mass whose
  projection along a ray falls in an axis-aligned rectangle. For particles narrower than
  a pixel (or two, footprint "area") the voxel gets the particle's mass in the pixel
  (four corners of P, plus a thin correction for rays that are not parallel to the depth
  axis) times the slice's share along depth: exact in total (the differences telescope),
  exact per pixel column up to the tables and that correction, a product only in how one
  pixel's column splits among slices. The shader side: resample_frag.glsl, RULE_MASS.

All lengths in units of h, support 2 (the kernels of kernels.py)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

#: Table sizes: nodes over [0, support] in u (bilinear interpolation error ~ (step^2 / 8)
#: |T''|: below float32 use here).
CDF_NODES = 2048
#: P's nodes per axis over [-support, support]: bilinear, it puts a pixel's mass within
#: 4e-5 of the largest pixel's (float64 measurement, both kernels, 0.01 to 2 px).
PIXEL_NODES = 512
#: Gauss-Legendre nodes along a pixel's edge for the oblique-ray correction (4: pixel
#: masses within 5e-4 of the largest for ray slopes up to 0.36, 3e-3 up to 0.64 and 1e-2
#: up to 0.86, against 3 nodes' 2e-3 / 9e-3 / 4e-2; worst at 0.2-0.3 px).
EDGE_NODES = 4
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


def projected_column(kernel, b):
    """C(b): the whole column of w along a line at impact parameter b (units of h), in
    float64, Gauss-Legendre on pieces split where the line crosses the knot spheres."""
    b = np.asarray(b, np.float64)
    R = kernel.support
    end = np.sqrt(np.maximum(R * R - b * b, 0.0))
    knots = [np.minimum(np.sqrt(np.maximum(k * k - b * b, 0.0)), end)
             for k in kernel.knots() if k < R]
    edges = np.sort(np.stack([np.zeros_like(b), *knots, end], axis=-1), axis=-1)
    return 2.0 * np.sum(_cell_integrals(
        lambda s: kernel.w(np.sqrt(b[..., None, None] ** 2 + s * s)), edges), axis=-1)


@lru_cache(maxsize=None)
def line_tables(kernel):
    """The shaders' one-axis tables, one row each at CDF_NODES nodes over [0, support]:
    row 0 the marginal tail T(u), row 1 the projected column C(b)."""
    b = np.linspace(0.0, kernel.support, CDF_NODES)
    return np.stack([marginal_tail_table(kernel), projected_column(kernel, b)])


@lru_cache(maxsize=None)
def pixel_cdf_table(kernel):
    """P(X, Y) on a PIXEL_NODES^2 grid over [-support, support]^2 (rows Y, columns X),
    float64: cell integrals of C (6 x 6 Gauss-Legendre, C linear between 8193 exact
    values: 1e-8) summed up, scaled so that P(support, support) is 1 exactly."""
    R = kernel.support
    b = np.linspace(0.0, R, 8193)
    column = projected_column(kernel, b)
    x, wts = np.polynomial.legendre.leggauss(6)
    edges = np.linspace(-R, R, PIXEL_NODES)
    half = 0.5 * np.diff(edges)
    nodes = ((0.5 * (edges[1:] + edges[:-1]))[:, None] + half[:, None] * x).ravel()
    weights = (half[:, None] * wts).ravel()
    cells = np.empty((PIXEL_NODES - 1, PIXEL_NODES - 1))
    for row in range(PIXEL_NODES - 1):   # a row of cells at a time: bounded temporaries
        ys = nodes[6 * row:6 * row + 6]
        density = np.interp(np.hypot(ys[:, None], nodes[None, :]), b, column, right=0.0)
        cells[row] = (weights[6 * row:6 * row + 6] @ density * weights).reshape(-1, 6).sum(1)
    table = np.zeros((PIXEL_NODES, PIXEL_NODES))
    table[1:, 1:] = np.cumsum(np.cumsum(cells, axis=0), axis=1)
    return table / table[-1, -1]


def _partial_shell(kernel, lo, hi):
    """2 pi int_lo^hi w(q) q dq for arrays lo <= hi (8-point Gauss)."""
    x, wts = _GAUSS
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    half = 0.5 * (hi - lo)
    nodes = (0.5 * (hi + lo))[..., None] + half[..., None] * x
    return np.sum(2.0 * np.pi * kernel.w(nodes) * nodes * wts, axis=-1) * half


# -- which rule each particle gets (the shader variants of resample_frag.glsl) -------------
POINT, GAUSS2, GAUSS3, COLUMN, MASS = range(5)
RAY_RULES = (POINT, GAUSS2, GAUSS3, COLUMN)   # one ray per pixel; MASS: pixel areas
RULE_NAMES = ("point", "gauss 2", "gauss 3", "column", "pixel mass")
#: The ray rules that average w along the slice's segment of the ray (segment_average in
#: resample_frag.glsl).
SEGMENT_RULES = (GAUSS2, GAUSS3, COLUMN)
#: Along the pixel's ray, by the length of the segment a pair's slice cuts from it, in
#: units of h (chosen per pair: a particle near the eye meets slices far thinner than its
#: far side's):
#: - below 0.01 the midpoint (the voxel centre): error (0.01^2 / 24) |w''| / w(0) = 1.3e-5;
#: - below GAUSS2_BELOW 2-node, below GAUSS3_BELOW 3-node Gauss-Legendre over the segment:
#:   per voxel within 1.3e-4 / 3.9e-4 (2 nodes below 0.3) and 2.3e-4 / 7.7e-4 (3 nodes
#:   below 0.7) of w(0) for the cubic spline / Wendland C2 (float64, 8000 random segments
#:   and impact parameters in the top third of each band, where the largest are: the
#:   kernel's kinks, at the centre and the cubic's knot, are what is left; RMS 1e-5 /
#:   2e-5 and 4e-5 / 7e-5; Simpson's rule below 0.35 was 2.6e-4 / 7.7e-4). Columns through
#:   the grid, whose slices' errors largely cancel: within 1.5e-5 of the central column
#:   (the GPU tests). Per ray, the rule is picked by the longest segment any of the
#:   particle's rays cuts (ray_length_factors);
#: - above, the kernel's partial column in closed form: exact up to float32 (~1e-6 of w(0)).
#: Arc length along a ray is depth times its length factor, so the Gauss nodes of every
#: ray through a slice lie on the same depth planes: each node is a point sample, as
#: cheap as point sampling's one, drawn over the rays that meet the support on those
#: planes (resample_vert.glsl). The closed form costs about 12 evaluations
#: (benchmarks/bench_footprint.py has what each rule costs against point sampling).
MIDPOINT_BELOW = 0.01
GAUSS2_BELOW = 0.3
GAUSS3_BELOW = 0.7
#: Across the pixel, by h in pixels: (all pixel mass below, none from) per footprint, a
#: smooth blend between (an image never jumps as a particle's size crosses a threshold).
#: The pixel-mass rule (MASS) gives each pixel the particle's mass in it: the integral of
#: the image is the mass at any size, each pixel shows its average column (the
#: box-filtered picture). One ray per pixel holds an isolated particle's mass only to the
#: kernel's lattice sum: 30% off at 0.5 px, 1e-2 (Wendland) at 1 px, 2e-3 (cubic) at
#: 1.25 px, 2e-4 from 2 px (float64 measurements, random offsets).
#: - "average" keeps the pixel-centre picture, which the continuous reference's rays also
#:   see, down to 0.4 px, and draws pixel masses only where one ray would miss the
#:   particle.
#: - "area" draws pixel masses up to 1.5 px, for mass-exact images and column densities
#:   at every size.
#: - "point" is the paper's point sampling at every size (none).
#: - "ray" is the voxel average along the pixel-centre ray at every size (none): the
#:   picture the continuous reference (sph_volume.reference) integrates, one ray through
#:   each pixel's centre, so a particle between two rays is not seen.
#: In the band each pixel gets the blend of both pictures: the pixel-mass rule draws its
#: share of the weight, and the rest goes
#: - under CENTRE_RAY_BELOW ("average"'s band) into the same fragments, as the kernel's
#:   whole column along the pixel-centre ray (one ray per pixel's column, exactly: C at
#:   the ray's impact parameter) split among the slices like the pixel mass, by the
#:   particle's depth marginal (mass_lines.glsl). Columns are exact; only how a
#:   pixel's column splits among the slices such a particle spans is the
#:   marginal's, not the ray's own profile. Per pair that is one atlas texel, the pixel
#:   masses' cost (drawn a block of slices per point, mass_blocks.py: 1.19x point
#:   sampling's resampling in bench_footprint's exact sub-pixel case on Vulkan, 1.21x on
#:   OpenGL; with the rest by a ray rule in the pixel-mass fragments, before the blocks,
#:   2.1x);
#: - from it ("area"'s band, 1.5-2 px, particles 6-8 slices deep) to the ray rules, drawn
#:   by their own shaders: there the depth split shows in the grid's integral, a
#:   (h x pixel angle)^2 effect (2.3e-3 at 1.75 px on the tests' 1.7-degree pixels, 5.6e-4
#:   by the ray rules). Two draws per pair there cost "area" about 0.2 of the ratio.
PIXEL_MASS_BAND = {"average": (0.2, 0.4), "area": (1.5, 2.0)}
CENTRE_RAY_BELOW = 1.0


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)   # C1 in h


def h_pixels(view, grid):
    """Each particle's h in pixels at its depth, from its view-space (x, y, depth, h)."""
    return (np.asarray(view[:, 3], np.float64)
            / grid.voxel_width(np.asarray(view[:, 2], np.float64)))


def mass_shares(view, grid, footprint="average"):
    """The fraction of each particle's weight drawn as pixel masses, from its view-space
    (x, y, depth, h): 1 below the footprint's band, 0 above, smooth between (the rest as
    one ray per pixel)."""
    if footprint not in PIXEL_MASS_BAND:   # "point", "ray": one ray per pixel at every size
        return np.zeros(len(view), np.float32)
    until, ends = PIXEL_MASS_BAND[footprint]
    return _smoothstep((ends - h_pixels(view, grid)) / (ends - until)).astype(np.float32)


def centre_ray_shares(mass_share, footprint="average"):
    """The share of each particle's weight the pixel-mass rule draws as the pixel-centre
    ray's column (PIXEL_MASS_BAND): the rest of a blend-band particle where the band lies
    under CENTRE_RAY_BELOW px (its particles' sizes are the band's), 0 for every other."""
    share = np.asarray(mass_share)
    if footprint not in PIXEL_MASS_BAND or PIXEL_MASS_BAND[footprint][1] > CENTRE_RAY_BELOW:
        return np.zeros(share.shape, np.float32)
    band = (share > 0.0) & (share < 1.0)
    return np.where(band, 1.0 - share.astype(np.float64), 0.0).astype(np.float32)


def ray_rule_shares(mass_share, centre_ray_share):
    """The share of each particle's weight the ray rules draw (float64): all of it without
    pixel masses, the rest of an "area"-band particle, none where the pixel-mass rule
    draws the whole weight (the centre ray's part included)."""
    return np.where(np.asarray(centre_ray_share) > 0.0, 0.0,
                    1.0 - np.asarray(mass_share, np.float64))


def ray_length_factors(view, grid, support):
    """For each particle, from its view-space (x, y, depth, h), a bound on the length factor
    (ray length per unit of depth, grid.ray_length_factor) of every window ray that can
    meet its support: rays x = a z meet it only for slopes a within the support's box seen
    from the depths it spans. Pairs near the view's centre then get the rule their own
    segments need, not the corner rays' (20% longer at a 50-degree field of view)."""
    view = np.asarray(view, np.float64)
    if grid.ortho:
        return np.ones(len(view))
    radius = support * view[:, 3]
    # (a support that holds the eye: the window's edges bound it)
    lo, hi = grid.plane_box(view, radius, np.maximum(view[:, 2] - radius, grid.near * 1e-12))
    window_lo = np.array([grid.plane_x(0), grid.plane_y(0)])
    window_hi = np.array([grid.plane_x(grid.res_x), grid.plane_y(grid.res_y)])
    a = np.maximum(np.abs(np.clip(lo, window_lo, window_hi, out=lo)),
                   np.abs(np.clip(hi, window_lo, window_hi, out=hi)))
    a *= a
    return np.sqrt(1.0 + (a[:, 0] + a[:, 1]))


def shader_variants(footprint="average"):
    """Every shader variant (rule) a footprint's pairs may need, in the fixed order they
    are drawn in (every voxel then sums its contributions in the same order on every
    path): the ray rules, then the pixel-mass rule (which draws the blend band too)."""
    if footprint == "point":
        return [POINT]
    return list(RAY_RULES) if footprint == "ray" else [*RAY_RULES, MASS]


def pairs_by_variant(h, thickness, length_factor, mass_share, centre_ray_share,
                     footprint="average"):
    """Per shader variant, which (particle, slice) pairs it draws, from each pair's
    particle h, length factor, pixel-mass and centre-ray shares and its slice's thickness:
    the pixel-mass rule every pair of a particle with a mass share, the ray rules those
    with a ray-rule share (ray_rule_shares), each by the pair's rule."""
    return rule_masks(ray_rules(h, thickness, length_factor, footprint),
                      np.asarray(mass_share) > 0.0,
                      ray_rule_shares(mass_share, centre_ray_share) > 0.0, footprint)


def rule_masks(rules, massive, rays, footprint="average"):
    """pairs_by_variant from each pair's ray rule and whether its particle has a pixel-mass
    share (``massive``) and a ray-rule share (``rays``)."""
    return {rule: massive if rule == MASS else (rules == rule) & rays
            for rule in shader_variants(footprint)}


def ray_rules(h, thickness, length_factor, footprint="average"):
    """The ray rule of each (particle, slice) pair from the particle's h, the slice's
    thickness and the particle's ray_length_factors: a pixel's ray cuts a segment
    thickness x L / h long in units of h from the slice, L at most the length factor."""
    if footprint == "point":
        return np.full(len(h), POINT, np.int8)
    length = np.asarray(thickness, np.float64) / np.asarray(h, np.float64)
    length *= length_factor   # the longest segment any of the pair's rays cuts
    # POINT, GAUSS2, GAUSS3, COLUMN are 0-3: a pair's rule is how many of the bounds its
    # length is not below (NaN: all of them, the exact column)
    rules = np.zeros(length.shape, np.int8)
    for bound in (MIDPOINT_BELOW, GAUSS2_BELOW, GAUSS3_BELOW):
        rules += ~(length < bound)
    return rules
