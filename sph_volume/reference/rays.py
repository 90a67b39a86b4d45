"""Pixel-centre rays of a camera, and the particle supports each one crosses.

The ray of image pixel (column i, row r counted from the top) of a W x H image goes through
the image-plane point a = (u tan_x + shift_x, v tan_y + shift_y), with u = 2 (i + 1/2)/W - 1
and v = 1 - 2 (r + 1/2)/H: the pixel centres the GPU ray caster uses (gl_FragCoord). A
pinhole's ray leaves the eye along d = (a, 1) in view space (x, y, depth); an orthographic
camera's leaves the point (a, 0) of the eye plane along d = (0, 0, 1). Distance along the
ray is t = depth |d|. Where a ray crosses particle j's support (impact
parameter b_j < R_j = support h_j), the particle adds w_j W(sqrt(b_j^2 + (t - t_j)^2), h_j)
on [t_j - c_j, t_j + c_j], t_j the closest approach and c_j = sqrt(R_j^2 - b_j^2). Nothing
here knows about a render grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Rays:
    """Rays of the pixels of ``window`` = (x0, y0, x1, y1), row-major from the top."""

    window: tuple
    dirs: np.ndarray     # (N, 3) view-space (x/z, y/z, 1), or (0, 0, 1) if orthographic
    length: np.ndarray   # (N,) |dirs|: ray length per unit of depth
    origin: np.ndarray = None   # (N, 3) where each ray crosses depth 0 (None: the eye)

    @property
    def shape(self):
        """(rows, columns) of the window."""
        x0, y0, x1, y1 = self.window
        return (y1 - y0, x1 - x0)


def pixel_rays(camera, width, height, window):
    """The pixel-centre rays of ``window`` = (x0, y0, x1, y1) of a ``width`` x ``height``
    image of ``camera`` (see the module docstring)."""
    x0, y0, x1, y1 = window
    rows, cols = np.meshgrid(np.arange(y0, y1), np.arange(x0, x1), indexing="ij")
    u = 2.0 * (cols + 0.5) / width - 1.0
    v = 1.0 - 2.0 * (rows + 0.5) / height
    ax, ay = u * camera.tan_x + camera.shift_x, v * camera.tan_y + camera.shift_y
    one = np.ones(u.shape)
    if camera.is_ortho:
        dirs = np.stack([0.0 * one, 0.0 * one, one], -1).reshape(-1, 3)
        origin = np.stack([ax, ay, 0.0 * one], -1).reshape(-1, 3)
        return Rays(tuple(window), dirs, np.ones(len(dirs)), origin)
    dirs = np.stack([ax, ay, one], -1).reshape(-1, 3)
    return Rays(tuple(window), dirs, np.linalg.norm(dirs, axis=1))


def _tangent_slopes(a, z, radius):
    """Smallest and largest a/z over a sphere (the planes through the eye tangent to it).

    Only valid where z > radius; the caller treats the other spheres as covering all."""
    with np.errstate(invalid="ignore", divide="ignore"):
        root = radius * np.sqrt(np.maximum(a * a + z * z - radius * radius, 0.0))
        den = z * z - radius * radius
        return (a * z - root) / den, (a * z + root) / den


def pixel_bounds(camera, view, radius, width, height, window):
    """First/last pixel column and row (inclusive, clipped to ``window``) whose centre ray
    can meet each sphere. Empty ranges have last < first. Conservative: the exact impact
    test comes later, so a margin of 1e-6 pixel only ever adds candidates."""
    x0, y0, x1, y1 = window
    x, y, z = view[:, 0], view[:, 1], view[:, 2]
    if camera.is_ortho:   # parallel rays: the sphere's shadow on the image plane
        ax_lo, ax_hi, ay_lo, ay_hi = x - radius, x + radius, y - radius, y + radius
    else:
        ax_lo, ax_hi = _tangent_slopes(x, z, radius)
        ay_lo, ay_hi = _tangent_slopes(y, z, radius)
    ax_lo, ax_hi = (a - camera.shift_x for a in (ax_lo, ax_hi))
    ay_lo, ay_hi = (a - camera.shift_y for a in (ay_lo, ay_hi))
    eps = 1e-6
    c_lo = np.ceil((ax_lo / camera.tan_x + 1.0) * 0.5 * width - 0.5 - eps)
    c_hi = np.floor((ax_hi / camera.tan_x + 1.0) * 0.5 * width - 0.5 + eps)
    r_lo = np.ceil((1.0 - ay_hi / camera.tan_y) * 0.5 * height - 0.5 - eps)
    r_hi = np.floor((1.0 - ay_lo / camera.tan_y) * 0.5 * height - 0.5 + eps)
    # the eye plane cuts the sphere: any pixel (a pinhole's rays fan out from the eye)
    around_eye = (z <= radius * (1.0 + 1e-9)) & (not camera.is_ortho)
    gone = (z + radius <= camera.near) | (z - radius >= camera.far)
    c_lo = np.where(around_eye, x0, np.clip(c_lo, x0, x1)).astype(np.int64)
    c_hi = np.where(around_eye, x1 - 1, np.clip(c_hi, x0 - 1, x1 - 1)).astype(np.int64)
    r_lo = np.where(around_eye, y0, np.clip(r_lo, y0, y1)).astype(np.int64)
    r_hi = np.where(around_eye, y1 - 1, np.clip(r_hi, y0 - 1, y1 - 1)).astype(np.int64)
    return c_lo, np.where(gone, c_lo - 1, c_hi), r_lo, r_hi


@dataclass
class Pairs:
    """Every (ray, particle) crossing, sorted by ray; t in ray distance, clipped to the
    rays' [near, far] depth range."""

    ray: np.ndarray       # (P,) index into Rays
    particle: np.ndarray  # (P,)
    t_mid: np.ndarray     # closest approach t_j
    b2: np.ndarray        # impact parameter squared
    lo: np.ndarray        # entry, max(t_j - c_j, near |d|)
    hi: np.ndarray        # exit, min(t_j + c_j, far |d|)


def ray_pairs(rays, view, radius, bounds, near, far):
    """The crossings of ``rays`` with the spheres (view centres, radii) whose pixel
    ``bounds`` (from pixel_bounds, same window) overlap the rays' window."""
    x0, y0, x1, y1 = rays.window
    c_lo, c_hi, r_lo, r_hi = bounds
    r_lo, r_hi = np.maximum(r_lo, y0), np.minimum(r_hi, y1 - 1)     # this band's rows only
    nx = np.maximum(c_hi - c_lo + 1, 0)
    ny = np.maximum(r_hi - r_lo + 1, 0)
    count = nx * ny
    part = np.repeat(np.arange(len(view)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    col = c_lo[part] + k % nx[part]
    row = r_lo[part] + k // nx[part]
    ray = (row - y0) * (x1 - x0) + (col - x0)
    e = rays.dirs[ray] / rays.length[ray, None]
    p = view[part] if rays.origin is None else view[part] - rays.origin[ray]
    t_mid = np.einsum("ij,ij->i", p, e)
    off = p - t_mid[:, None] * e
    b2 = np.einsum("ij,ij->i", off, off)
    half = np.sqrt(np.maximum(radius[part] ** 2 - b2, 0.0))
    lo = np.maximum(t_mid - half, near * rays.length[ray])
    hi = np.minimum(t_mid + half, far * rays.length[ray])
    keep = (b2 < radius[part] ** 2) & (lo < hi)
    order = np.argsort(ray[keep], kind="stable")
    return Pairs(*(a[keep][order] for a in (ray, part, t_mid, b2, lo, hi)))
