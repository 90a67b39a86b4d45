"""The same-planes reference image (a DIAGNOSTIC): the exact field on the render grid's planes.

At every ray sample the field is the float64 kernel sum over the particles that reach it
(sph_volume.neighbours), then mapped by the same transfer function and composited the same
way as the GPU (reference.raycast_grid's rules). Samples sit on the perspective grid's
slice planes, ``oversample`` per slice, so with oversample = 1 the only difference from the
GPU image is how the field was obtained: it shares the grid's depth sampling and cannot see
its error. The true answer is sph_volume.reference.continuous (its own steps, converged);
with oversample -> infinity this one tends to it at second order.
It is slow (a kernel sum per sample), so it can render a sub-window of the image.
"""
from __future__ import annotations

import numpy as np

from ..kernels import get_kernel
from ..neighbours import sph_sum
from ..reference import FrontToBack, particle_weights


def reference_image(particles, field, camera, grid, tf, width, height, window=None,
                    oversample=1, kernel="cubic_spline", terminate_transmittance=0.0):
    """Image of ``window`` = (x0, y0, x1, y1) in image pixels, top-down rows (default: all).

    ``camera`` must be the one the grid was made for (its fitted near/far)."""
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    x0, y0, x1, y1 = window or (0, 0, width, height)
    cols = np.arange(x0, x1) + 0.5
    rows_top = np.arange(y0, y1) + 0.5
    sx = cols * grid.res_x / width
    sy = (height - rows_top) * grid.res_y / height          # bottom-up grid coordinates
    SX, SY = np.meshgrid(sx, sy)
    length = grid.ray_length_factor(SX, SY)
    sub = (np.arange(oversample) + 0.5) / oversample
    s_z = (np.arange(grid.res_z)[:, None] + sub[None, :]).ravel()     # sample positions
    z = grid.depth(s_z)
    edges = grid.depth(np.concatenate([[0.0], (np.arange(1, len(s_z) + 1)) / oversample]))
    ds = np.diff(edges)
    view = camera.to_view(particles.positions)
    weights = particle_weights(particles, field)[:, 0]
    rays = FrontToBack(SX.shape, tf, terminate_transmittance)
    for i in range(len(s_z)):
        pts = np.stack([grid.x(SX, z[i]), grid.y(SY, z[i]), np.full(SX.shape, z[i])], -1)
        value = sph_sum(view, particles.smoothing_length, weights, pts.reshape(-1, 3), k)
        rays.add(value.reshape(SX.shape), ds[i] * length, z[i])
    return rays.image()
