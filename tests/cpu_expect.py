"""CPU-side expectations for GPU tests: per-voxel error bounds of the resampled grid, and a
float64 counterpart of the ray caster's iso-surface and hybrid path (raycast_frag.glsl).

Pure NumPy; nothing here imports bpy or gpu."""
from __future__ import annotations

import numpy as np

from sph_volume_render.sph_volume.kernels import Kernel, get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE
from sph_volume_render.sph_volume.reference import reference_grid
from sph_volume_render.sph_volume.transfer import corrected_opacity

#: Settings that make the GPU grid point samples of the SPH sum at the voxel centres (what
#: reference_grid computes), whatever the default footprint is.
POINT_SAMPLING = {"footprint": "point"}

EPS32 = 2.0 ** -24


class SlopeKernel(Kernel):
    """|w'(q)| of another kernel, by central differences (w is C1 for both kernels here)."""

    def __init__(self, base):
        object.__setattr__(self, "name", f"slope_{base.name}")
        object.__setattr__(self, "support", base.support)
        object.__setattr__(self, "glsl_id", -1)
        object.__setattr__(self, "_base", base)

    def w(self, q):
        d = 1e-6
        lo = np.maximum(q - d, 0.0)
        return np.abs(self._base.w(q + d) - self._base.w(lo)) / (q + d - lo)


def voxel_error_bound(particles, field, camera, grid, kernel="cubic_spline"):
    """Per-voxel bound on |GPU grid - exact float64 sum| for the field channel.

    float32 moves the voxel centre relative to each particle by up to
    delta = 2 * 2^-24 * far * ln(far / near): the slice depth near * exp(s log_step) comes
    from an argument up to ln(far / near), rounded to 2^-24 of itself, and exp adds its own
    ulps (the factor 2). A particle's weight then moves by |W'(r)| delta, and the weights,
    the field scale and the blending round each term to a few ulps (4 * 2^-24 of the sum, all
    terms being of one sign here). So

        |error| <= sum_j |A_j| m_j / rho_j (|w'(q_j)| delta / h_j + 4 * 2^-24 w(q_j)) / h_j^3.

    Near the edge of a support |w'/w| grows without bound (3 / (2 - q) for the cubic
    spline), so this is the bound that holds per voxel, where a fixed fraction of the peak
    would leave the small values unchecked."""
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    delta = 2.0 * EPS32 * grid.far * np.log(grid.far / grid.near)
    values = np.abs(particles.scalar(field))
    shifted = Particles(particles.positions, particles.smoothing_length, particles.mass,
                        particles.density,
                        {"_err": values * delta / particles.smoothing_length})
    plain = Particles(particles.positions, particles.smoothing_length, particles.mass,
                      particles.density, {"_abs": values})
    slope = reference_grid(shifted, "_err", camera, grid, SlopeKernel(k))[..., 0]
    sizes = reference_grid(plain, "_abs", camera, grid, k)[..., 0]
    return slope + 4.0 * EPS32 * sizes


# -- the ray caster's iso-surface / hybrid path, in float64 -----------------------------

def _clamped(values, k, j, i):
    """values[k, j, i] with indices clamped to the grid (the shader's clamp-to-edge)."""
    nz, ny, nx = values.shape
    return values[np.clip(k, 0, nz - 1), np.clip(j, 0, ny - 1), np.clip(i, 0, nx - 1)]


def view_gradient(values, grid, i, j, k, a):
    """The shader's gradient at voxel (i, j, k) of the column with ray slope a = (ax, ay):
    central differences across the slice in x and y over one voxel width, along the column
    in depth over the true distance between the neighbouring slices, and d/dz at fixed
    x, y by the chain rule (x = a_x z on a column)."""
    z = grid.near * np.exp((k + 0.5) * grid.log_step)
    wx = 2.0 * z * grid.tan_x / grid.res_x
    wy = 2.0 * z * grid.tan_y / grid.res_y
    gx = (_clamped(values, k, j, i + 1) - _clamped(values, k, j, i - 1)) / (2.0 * wx)
    gy = (_clamped(values, k, j + 1, i) - _clamped(values, k, j - 1, i)) / (2.0 * wy)
    z_prev = grid.near * np.exp((k - 0.5) * grid.log_step)
    z_next = grid.near * np.exp((k + 1.5) * grid.log_step)
    along = (_clamped(values, k + 1, j, i) - _clamped(values, k - 1, j, i)) / (z_next - z_prev)
    return np.array([gx, gy, along - gx * a[0] - gy * a[1]])


def raycast_expected(values, grid, iso_values=(), iso_colours=(), tf=None, ambient=0.3):
    """Image of a grid at grid resolution, front to back like raycast_frag.glsl: between
    consecutive slices each iso value crossed is composited (in the order the ray meets
    them, refined linearly, shaded AMBIENT + (1 - AMBIENT) |n . ray| with the normal from
    view_gradient at the nearer slice), then, with ``tf``, the slice's own emission and
    absorption (DVR; hybrid with iso values). No early termination.

    Returns (rgba top-down (H, W, 4), depth top-down (H, W), normals bottom-up (H, W, 3) of
    the first surface each ray meets, NaN where none)."""
    values = np.asarray(values, dtype=np.float64)
    nz, ny, nx = values.shape
    iso_values = np.asarray(iso_values, dtype=np.float64)
    order = np.argsort(iso_values)
    iso_values = iso_values[order]
    iso_colours = np.asarray(iso_colours, dtype=np.float64).reshape(-1, 4)[order]
    edges = grid.slice_edges()
    rgba = np.zeros((ny, nx, 4))
    depth = np.full((ny, nx), BACKGROUND_DEPTH)
    normals = np.full((ny, nx, 3), np.nan)
    for j in range(ny):
        for i in range(nx):
            s = np.array([i + 0.5, j + 0.5])
            a = (s / (0.5 * np.array([nx, ny])) - 1.0) * np.array([grid.tan_x, grid.tan_y])
            ray = np.array([a[0], a[1], 1.0]) / np.sqrt(1.0 + a @ a)
            length = np.sqrt(1.0 + a @ a)
            colour, trans, d = np.zeros(3), 1.0, BACKGROUND_DEPTH
            column = values[:, j, i]
            previous = column[0]
            for k in range(nz):
                v = column[k]
                if len(iso_values) and k > 0 and v != previous:
                    rising = v > previous
                    for n in (range(len(iso_values)) if rising
                              else range(len(iso_values) - 1, -1, -1)):
                        iso = iso_values[n]
                        if (previous - iso) * (v - iso) > 0.0 or previous == iso:
                            continue
                        frac = (iso - previous) / (v - previous)
                        k_near = k - 1 if frac < 0.5 else k
                        g = view_gradient(values, grid, i, j, k_near, a)
                        size = np.linalg.norm(g)   # (zero: no direction, ambient only)
                        normal = -g / size if size > 0 else np.zeros(3)
                        if np.isnan(normals[j, i, 0]):
                            normals[j, i] = normal
                        surface = iso_colours[n]
                        light = ambient + (1.0 - ambient) * abs(normal @ ray)
                        colour += trans * surface[3] * surface[:3] * light
                        trans *= 1.0 - surface[3]
                        if d == BACKGROUND_DEPTH and trans < DEPTH_TRANSMITTANCE:
                            d = grid.near * np.exp((k - 0.5 + frac) * grid.log_step)
                previous = v
                if tf is not None:
                    t = tf.normalise(np.array([v]))
                    if tf.lut[0, 3] == 0.0 and t[0] <= 0.0:
                        continue
                    c = tf.lookup(t)[0]
                    alpha = corrected_opacity(c[3], (edges[k + 1] - edges[k]) * length,
                                              tf.unit_length)
                    colour += trans * alpha * c[:3]
                    trans *= 1.0 - alpha
                    if d == BACKGROUND_DEPTH and trans < DEPTH_TRANSMITTANCE:
                        d = grid.near * np.exp((k + 0.5) * grid.log_step)
            rgba[j, i, :3], rgba[j, i, 3], depth[j, i] = colour, 1.0 - trans, d
    return rgba[::-1].copy(), depth[::-1].copy(), normals


def brute_force_ray_pairs(rays, view, radius, near, far):
    """Every (particle, ray) whose sphere the ray crosses between the depths near and far,
    by testing all pairs: the judge of reference.rays.ray_pairs' pruning."""
    origin = np.zeros_like(rays.dirs) if rays.origin is None else rays.origin
    e = rays.dirs / rays.length[:, None]
    rel = view[:, None, :] - origin[None]                  # (particles, rays, 3)
    t = np.einsum("prk,rk->pr", rel, e)
    b2 = np.sum(rel ** 2, -1) - t * t
    half = np.sqrt(np.maximum(radius[:, None] ** 2 - b2, 0))
    lo = np.maximum(t - half, near * rays.length)
    hi = np.minimum(t + half, far * rays.length)
    return np.argwhere((b2 < radius[:, None] ** 2) & (lo < hi))
