"""Plan the GPU resampling: which particle goes into which slices, with what weights.

Pure NumPy; the GPU driver (gpu_shaders/resample/resampler.py) only uploads what this returns.
Coordinates are camera-relative view space computed in float64 and only then rounded to
float32, so data far from the origin keeps its small features.

Grid channel weights per particle (see reference.GRID_CHANNELS), with the kernel's 1/h^3
folded in here in float64 and everything divided by one common ``field_scale`` so that
float32 on the GPU never over- or underflows for fields spanning many decades:

    weight_field  = A m / rho / h^3 / field_scale
    weight_volume = m / rho / h^3 / volume_scale
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..frustum.camera import in_frustum
from ..rows import take_rows
from .footprint import centre_ray_shares, mass_shares, ray_length_factors

#: Width of the float textures that carry particle and pair data to the shaders.
TEX_WIDTH = 4096
#: Pair indices travel as float32: exact below 2^24.
MAX_PARTICLES = 1 << 24


@dataclass
class SplatPlan:
    """What the GPU resampling uploads: per-particle view-space rows and weights, the
    (particle, slice) pairs to draw and the scales of the grid's channels."""

    view: np.ndarray          # (N, 4) float32: x, y, depth, h (view space, camera-relative)
    weights: np.ndarray       # (N, 4) float32: scaled field and volume weights (see above),
                              # pixel-mass share (footprint.mass_shares), the bound on the
                              # length factor of its rays (footprint.ray_length_factors;
                              # 0 for point sampling, which picks no ray rule)
    pairs: np.ndarray         # (P, 2) float32: particle index, slice index
    mass_share: np.ndarray    # (N,) float32: share of the weight drawn by the MASS rule
    centre_ray_share: np.ndarray  # (N,) float32: share the MASS rule draws as the pixel-
                              # centre ray's column (footprint.centre_ray_shares)
    footprint: str            # "point", "average" or "area" (footprint.py picks the rules)
    field_scale: float        # grid field channel x field_scale = sum A m/rho W
    volume_scale: float       # grid weight channel x volume_scale = sum m/rho W
    n_input: int              # particles handed in
    n_visible: int            # particles that reach at least one slice
    n_dropped: int = 0        # pairs dropped for covering no pixel centre (draw_nothing)

    @property
    def n_pairs(self):
        """Number of (particle, slice) pairs to draw."""
        return len(self.pairs)

    def shader_weights(self):
        """(N, 4) float32 rows the resampling shaders read per particle: the field and
        volume weights, the pixel-mass share and the centre-ray share (the ray rules draw
        what is left of an "area"-band particle, 1 - the pixel-mass share:
        footprint.ray_rule_shares)."""
        rows = self.weights.copy()
        rows[:, 3] = self.centre_ray_share
        return rows


def _common_scale(values):
    peak = float(np.max(np.abs(values))) if len(values) else 0.0
    return peak if peak > 0 and np.isfinite(peak) else 1.0


def plan_splats(particles, field, camera, grid, kernel, footprint="point", drop_uncovered=False):
    """The (particle, slice) pairs and per-particle data of one view. ``footprint``
    "average" and "area" pair a particle with every slice whose depth interval its support
    overlaps, "point" only with the slices whose centre plane it cuts. ``drop_uncovered`` (point
    footprint only): leave out the pairs that draw nothing (``covers_pixel_centre``)."""
    view = camera.to_view(particles.positions)
    h = particles.smoothing_length
    radius = kernel.support * h
    visible = in_frustum(camera, view, radius)
    first, last = grid.slice_ranges(view[:, 2], radius, whole_slices=footprint != "point")
    visible &= last >= first
    idx = np.flatnonzero(visible)
    if len(idx) > MAX_PARTICLES:
        raise ValueError(f"{len(idx)} particles in view; one GPU batch holds {MAX_PARTICLES}")
    h_vis = h[idx]
    inv_h3 = 1.0 / h_vis ** 3
    vol = particles.volume[idx]
    wf = particles.scalar(field)[idx] * vol * inv_h3
    wv = vol * inv_h3
    fs, vs = _common_scale(wf), _common_scale(wv)

    pairs = _pairs(first[idx], last[idx])

    v4 = np.empty((len(idx), 4), np.float32)
    v4[:, :3] = take_rows(view, idx)
    v4[:, 3] = h_vis
    w4 = np.zeros((len(idx), 4), np.float32)
    w4[:, 0] = wf / fs
    w4[:, 1] = wv / vs
    mass_share = mass_shares(v4, grid, footprint)
    w4[:, 2] = mass_share   # read by the shaders: MASS draws this share, the rays the rest
    if footprint != "point":   # the ray rules' segment lengths (point sampling has none)
        w4[:, 3] = ray_length_factors(v4, grid, kernel.support)
    n_all = len(pairs)
    if drop_uncovered and footprint == "point":
        pairs = _drop_uncovered(v4, pairs, grid, kernel.support)
    return SplatPlan(v4, w4, pairs, mass_share, centre_ray_shares(mass_share, footprint),
                     footprint, fs, vs, len(particles), len(idx), n_all - len(pairs))


def _pairs(first, last):
    """(P, 2) float32 (plan index, slice) pairs of particles spanning slices [first, last]
    each, grouped by particle, slices ascending (integers below 2^24, exact)."""
    counts = (last - first + 1).astype(np.int64)
    starts = np.cumsum(counts) - counts
    pairs = np.empty((int(counts.sum()), 2), np.float32)
    pairs[:, 0] = np.repeat(np.arange(len(counts), dtype=np.int32), counts)
    # a pair's slice: its place in the list less its particle's start, plus its first
    pairs[:, 1] = np.arange(len(pairs), dtype=np.int64) - np.repeat(starts - first, counts)
    return pairs


#: Grid pixels of slack in covers_pixel_centre: a centre this close to a quad keeps the
#: pair, so float32 rounding on the GPU can never bring a dropped pair's centre inside.
COVER_SLACK = 1e-2
#: Pairs per block in covers_pixel_centre (bounds its float64 temporaries).
COVER_BLOCK = 1 << 20


#: Particles whose support radius is below this many voxels have their pairs tested by
#: covers_pixel_centre; wider ones cover a pixel centre in all but their outermost slices,
#: and testing every pair costs more on the CPU than the GPU would spend on them.
SMALL_VOXELS = 2.0


def _drop_uncovered(view, pairs, grid, support):
    """``pairs`` without those of small particles that cover no pixel centre (see
    covers_pixel_centre; which pairs are tested only decides how many go, never the image)."""
    radius_voxels = support * view[:, 3].astype(np.float64) / grid.voxel_width(
        view[:, 2].astype(np.float64))
    small = radius_voxels < SMALL_VOXELS
    if not small.any():
        return pairs
    test = np.flatnonzero(small[pairs[:, 0].astype(np.int64)])
    keep = np.ones(len(pairs), bool)
    keep[test] = covers_pixel_centre(view, take_rows(pairs, test), grid, support)
    return take_rows(pairs, keep)


def centre_plane_boxes(view, pairs, grid, support):
    """Per point-footprint pair, the grid-pixel box (x_lo, x_hi, y_lo, y_hi), float64, of
    the particle's support cut by the slice's centre plane (the vertex shader's quad, RULE
    0, without its one-pixel margin). ``view``: the plan's float32 rows, as the GPU reads."""
    p = view[pairs[:, 0].astype(np.int64)].astype(np.float64)
    zc = grid.slice_centres()[pairs[:, 1].astype(np.int64)]
    big = support * p[:, 3]
    r = np.sqrt(np.maximum(big * big - (zc - p[:, 2]) ** 2, 0.0))
    return (grid.s_x(p[:, 0] - r, zc), grid.s_x(p[:, 0] + r, zc),
            grid.s_y(p[:, 1] - r, zc), grid.s_y(p[:, 1] + r, zc))


def covers_pixel_centre(view, pairs, grid, support):
    """Mask of the point-footprint pairs whose support, cut by the slice's centre plane,
    has a grid pixel centre in its bounding box. The others draw nothing: the shader
    samples W at pixel centres on that plane only and discards every fragment beyond the
    support."""
    keep = np.empty(len(pairs), bool)
    for lo in range(0, len(pairs), COVER_BLOCK):
        x_lo, x_hi, y_lo, y_hi = centre_plane_boxes(view, pairs[lo:lo + COVER_BLOCK], grid,
                                                    support)
        ok = np.ones(len(x_lo), bool)
        for a, b, res in ((x_lo, x_hi, grid.res_x), (y_lo, y_hi, grid.res_y)):
            first = np.maximum(np.ceil(a - COVER_SLACK - 0.5), 0)
            last = np.minimum(np.floor(b + COVER_SLACK - 0.5), res - 1)
            ok &= last >= first
        keep[lo:lo + COVER_BLOCK] = ok
    return keep


def with_min_footprint(particles, camera, grid_res_y, min_voxels, depth_scale=1.0):
    """Particles whose h is at least ``min_voxels`` voxel widths at their depth.

    A particle much smaller than a voxel would touch no voxel centre and its mass would
    vanish from the grid (the peers lose up to all of it). Widening its kernel keeps its
    integral (mass, and A m / rho for any field A) and spreads it over the voxels around
    it: with h >= 1 voxel the grid holds each particle's integral to 0.2% (the kernel's
    lattice sum). 0 turns this off (exact point samples of the SPH sum)."""
    if min_voxels <= 0 or len(particles) == 0:
        return particles
    # a voxel at depth z is 2 z tan(fov_y / 2) / res_y wide (and as deep; ortho: the same
    # at every depth): no need to know near and far yet, which are fitted afterwards to
    # the widened supports
    floor = min_voxels * camera.voxel_width_at(particles.positions, grid_res_y) \
        * max(1.0, depth_scale)
    h = particles.smoothing_length
    if not np.any(h < floor):
        return particles
    from ..particles import Particles
    return Particles(particles.positions, np.maximum(h, floor), particles.mass,
                     particles.density, particles.fields, source=particles.source,
                     attributes=particles.attributes)
