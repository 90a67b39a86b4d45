"""The exact CPU reference: the SPH field at any points, and a ray caster of a grid.

Everything the GPU computes is tested against these, in float64.

    A(r) = sum_j A_j m_j / rho_j W(|r - r_j|, h_j)

Grids here use the storage layout of PerspectiveGrid.shape: (res_z, res_y, res_x), row j = 0
at the bottom of the view (s_y grows upward). Images are returned top-down (row 0 = top),
the way EXR stores them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kernels import get_kernel
from ..neighbours import sph_sum
from ..transfer import (MAX_PIECE_TAU, MAX_PIECES, corrected_opacity, moment_profile,
                        slice_profile)

#: Channels of a resampled grid, on the GPU and here alike.
GRID_CHANNELS = ("field", "weight")   # sum A m/rho W, and the Shepard sum m/rho W
#: ... and where the frame has it (Centre Rays, no Shepard: gpu_shaders/render.py) a third,
#: the field's first moment in depth across each slice: sum A m/rho <W u>, u from -1/2 at
#: the slice's front to 1/2 at its back (transfer.moment_profile); then four channels on
#: the GPU (RGBA32F), the fourth 0.
MOMENT_CHANNEL = 2

#: Depth written for a pixel whose transmittance never falls to DEPTH_OPACITY.
BACKGROUND_DEPTH = 1e10
DEPTH_TRANSMITTANCE = 0.5


def particle_weights(particles, field):
    """Per-particle weights of the grid channels: (A m / rho, m / rho)."""
    vol = particles.volume
    return np.column_stack([particles.scalar(field) * vol, vol])


def field_at(particles, field, points, kernel="cubic_spline"):
    """Exact SPH sums at world ``points`` (P, 3): array (P, 2) of GRID_CHANNELS."""
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    return sph_sum(particles.positions, particles.smoothing_length,
                   particle_weights(particles, field), np.asarray(points, dtype=np.float64), k)


def reference_grid(particles, field, camera, grid, kernel="cubic_spline"):
    """GRID_CHANNELS at every voxel centre of ``grid``: array (res_z, res_y, res_x, 2).

    Evaluated in view space (camera-relative, so large coordinates lose nothing)."""
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    view = camera.to_view(particles.positions)
    centres = grid.voxel_centres().reshape(-1, 3)
    out = sph_sum(view, particles.smoothing_length, particle_weights(particles, field),
                  centres, k)
    return out.reshape(grid.shape + (2,))


def sample_columns(grid, values, image_width, image_height):
    """Bilinear samples (clamp to edge) of every slice at the image's pixel centres.

    Returns (res_z, image_height, image_width) bottom-up, and the pixel centres in grid
    coordinates. With the image at grid resolution this is the grid itself, exactly."""
    sx = (np.arange(image_width) + 0.5) * (grid.res_x / image_width)
    sy = (np.arange(image_height) + 0.5) * (grid.res_y / image_height)

    def weights(s, n):
        x = np.clip(s - 0.5, 0.0, n - 1)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        f = x - i0
        return i0, np.minimum(i0 + 1, n - 1), f

    x0, x1, fx = weights(sx, grid.res_x)
    y0, y1, fy = weights(sy, grid.res_y)
    v = values[:, :, x0] * (1 - fx) + values[:, :, x1] * fx
    v = v[:, y0, :] * (1 - fy)[:, None] + v[:, y1, :] * fy[:, None]
    return v, sx, sy


@dataclass
class Image:
    rgba: np.ndarray           # (H, W, 4) premultiplied, top-down
    depth: np.ndarray          # (H, W) view depth where transmittance first < 1/2
    transmittance: np.ndarray  # (H, W)


class FrontToBack:
    """Emission-absorption compositing of ray segments, front to back, for a set of rays.

    The one rule every CPU ray caster here shares (and the GPU shader mirrors): a segment of
    length ds with table opacity A adds alpha = 1 - (1 - A)^(ds / unit_length); a ray whose
    transmittance is already below ``terminate`` adds nothing more; the depth is the first
    segment after which the transmittance is below DEPTH_TRANSMITTANCE."""

    def __init__(self, shape, tf, terminate=0.0):
        self.tf, self.terminate = tf, terminate
        self.colour = np.zeros(tuple(shape) + (3,))
        self.trans = np.ones(shape)
        self.depth = np.full(shape, BACKGROUND_DEPTH)

    def add(self, values, ds, depth):
        """Composite one segment per ray: field ``values``, path length ``ds``, at ``depth``."""
        rgba = self.tf.lookup(self.tf.normalise(values))
        self._composite(corrected_opacity(rgba[..., 3], ds, self.tf.unit_length),
                        rgba[..., :3], depth)

    def add_linear(self, values_a, values_b, ds, depth):
        """Composite one segment per ray along which the field runs linearly from
        ``values_a`` to ``values_b``: the table pre-integrated over it (its mean extinction
        and extinction-weighted colour, TransferFunction.segment_means). Where that mean
        medium is optically thicker than MAX_PIECE_TAU, in pieces front to back (t runs
        linearly, so each piece is a part of t's range: transfer.MAX_PIECE_TAU)."""
        tf = self.tf
        t_a, t_b = tf.position(values_a), tf.position(values_b)
        ds = np.broadcast_to(ds, np.shape(t_a))
        live = self.trans >= self.terminate   # (a ray ends between segments, not pieces)
        tau, alpha, rgb = self._medium(t_a, t_b, ds)
        with np.errstate(invalid="ignore"):   # (a flat segment is one medium: whole)
            pieces = np.where((tau > MAX_PIECE_TAU) & (t_a != t_b),
                              np.minimum(np.ceil(tau / MAX_PIECE_TAU), MAX_PIECES), 1.0)
        whole = pieces == 1
        self._composite(np.where(whole, alpha, 0.0), rgb, depth, live)
        step = 1.0 / pieces
        for j in range(int(pieces.max())):
            a = t_a * (1.0 - j * step) + t_b * (j * step)
            b = np.where(j == pieces - 1, t_b, t_a * (1.0 - (j + 1) * step)
                         + t_b * ((j + 1) * step))
            _, alpha_j, rgb_j = self._medium(a, b, ds * step)
            self._composite(np.where(~whole & (j < pieces), alpha_j, 0.0), rgb_j, depth, live)

    def _medium(self, t_a, t_b, ds):
        """(optical depth, opacity, colour) of segments of length ``ds`` along which t runs
        linearly from ``t_a`` to ``t_b``, each one mean medium (the table's own rule where
        flat, as ``add``; the optical depth is only read where not flat, to cut pieces)."""
        tf = self.tf
        mean = tf.segment_means(t_a, t_b)
        kappa = mean[..., 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            rgb = np.where(kappa[..., None] > 0, mean[..., :3] / kappa[..., None], 0.0)
        flat = t_a == t_b
        rgba = tf.lookup(np.clip(t_a, 0.0, 1.0))
        tau = kappa * ds / tf.unit_length
        alpha = np.where(flat, corrected_opacity(rgba[..., 3], ds, tf.unit_length),
                         -np.expm1(-tau))
        return tau, alpha, np.where(flat[..., None], rgba[..., :3], rgb)

    def _composite(self, alpha, rgb, depth, live=None):
        live = self.trans >= self.terminate if live is None else live
        alpha = np.where(live, alpha, 0.0)
        self.colour += (self.trans * alpha)[..., None] * rgb
        self.trans *= 1.0 - alpha
        hit = (self.depth == BACKGROUND_DEPTH) & (self.trans < DEPTH_TRANSMITTANCE)
        self.depth[hit] = depth

    def image(self, flip_rows=False):
        rgba = np.concatenate([self.colour, (1.0 - self.trans)[..., None]], axis=-1)
        rows = slice(None, None, -1) if flip_rows else slice(None)
        return Image(rgba[rows].copy(), self.depth[rows].copy(), self.trans[rows].copy())


def raycast_grid(grid, values, tf, image_width=None, image_height=None,
                 terminate_transmittance=0.0, preintegrate=True, moments=None):
    """Front-to-back emission-absorption through the slices of ``values`` (res_z, res_y, res_x).

    Each slice is one ray segment from its front edge to its back edge; the opacity is
    corrected for the segment's length along the ray. With ``preintegrate`` (for grids of
    voxel averages) the field inside each slice is taken linear (exponential under log
    scaling) in depth, its mean the slice's value and its slope from its neighbours (0
    beyond the grid: transfer.slice_profile), and the table is integrated over the slice
    (the GPU's PREINTEGRATE); with ``moments`` (the grid's depth-moment channel, shaped
    like ``values``) the profile is the slice's own mean and moment's
    (transfer.moment_profile: the GPU's DEPTH_MOMENTS). Without ``preintegrate`` the slice
    is sampled at its centre plane. A ray stops (adds nothing more) once its
    transmittance is below ``terminate_transmittance``."""
    w = grid.res_x if image_width is None else int(image_width)
    h = grid.res_y if image_height is None else int(image_height)
    cols, sx, sy = sample_columns(grid, np.asarray(values, dtype=np.float64), w, h)
    length = grid.ray_length_factor(sx[None, :], sy[:, None])     # (h, w)
    edges = grid.slice_edges()
    centres = grid.slice_centres()
    rays = FrontToBack((h, w), tf, terminate_transmittance)
    padded = np.concatenate([np.zeros_like(cols[:1]), cols, np.zeros_like(cols[:1])])
    if moments is not None:   # (bilinear like the means, as the GPU's fetches)
        moments = sample_columns(grid, np.asarray(moments, dtype=np.float64), w, h)[0]
    for k in range(grid.res_z):
        if not preintegrate:
            rays.add(cols[k], (edges[k + 1] - edges[k]) * length, centres[k])
            continue
        if moments is not None:
            front, back = moment_profile(cols[k], moments[k], tf.scaling)
        else:
            front, back = slice_profile(padded[k], cols[k], padded[k + 2], tf.scaling)
        rays.add_linear(front, back, (edges[k + 1] - edges[k]) * length, centres[k])
    return rays.image(flip_rows=True)   # grid rows are bottom-up, images top-down


def shepard(grid_channels):
    """Field / weight sum of a grid of GRID_CHANNELS (0 where no particle reaches)."""
    field, weight = grid_channels[..., 0], grid_channels[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(weight > 0, field / np.where(weight > 0, weight, 1.0), 0.0)


def column_integral(grid, values, s_x, s_y):
    """Midpoint-rule integral of ``values`` along the ray of grid column (s_x, s_y)."""
    edges = grid.slice_edges()
    length = grid.ray_length_factor(s_x, s_y)
    i, j = int(np.floor(s_x)), int(np.floor(s_y))
    return float(np.sum(values[:, j, i] * np.diff(edges) * length))
