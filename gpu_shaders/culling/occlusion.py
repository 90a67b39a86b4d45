"""Occlusion culling (Fraedrich et al. 2010, section 5): skip particles that would only be
drawn behind pixels that are already opaque.

After some slabs, the accumulated transmittance T of every pixel gives a boolean opacity
map (T < t_opaque). Its mipmap marks a coarse texel opaque only if every pixel under it is
opaque; sizes that are not powers of two are padded with opaque texels, which is right
because a particle's footprint outside the image adds nothing. A particle is skipped when,
at the mip level whose texel is at least as wide as its screen circle, the 2 x 2 texels
nearest its centre (the bilinear footprint, which then holds the whole circle) are all
opaque.

Cost: a skipped particle can change only pixels with T < t_opaque, by at most T (the
light that still gets through), so the image changes by less than t_opaque.
"""
from __future__ import annotations

import numpy as np


def opacity_mipmap(transmittance, t_opaque):
    """[level 0, level 1, ...] boolean arrays (rows bottom-up, as the grid), level 0 = pixels."""
    level = np.asarray(transmittance) < t_opaque
    levels = [level]
    while max(level.shape) > 1:
        h, w = level.shape
        padded = np.ones((h + h % 2, w + w % 2), bool)   # outside the image counts as opaque
        padded[:h, :w] = level
        level = (padded[0::2, 0::2] & padded[1::2, 0::2] & padded[0::2, 1::2]
                 & padded[1::2, 1::2])
        levels.append(level)
    return levels


def occluded(levels, centre_x, centre_y, radius, first_level=0):
    """Mask of circles (pixel units; centre in [0, w) x [0, h)) lying only over opaque texels.

    ``levels`` may start at mip level ``first_level`` (a map reduced on the GPU to tiles of
    2^first_level pixels): circles smaller than a tile are then tested at the tile level,
    which is conservative (a tile is opaque only if all its pixels are)."""
    centre_x, centre_y = np.asarray(centre_x, float), np.asarray(centre_y, float)
    radius = np.asarray(radius, float)
    with np.errstate(divide="ignore"):
        lvl = np.ceil(np.log2(np.maximum(2.0 * radius, 1e-300)))
    lvl = np.clip(lvl, first_level, first_level + len(levels) - 1).astype(np.int64)
    fits = 2.0 * radius <= 2.0 ** lvl          # false only when the circle beats the top level
    out = np.zeros(len(centre_x), bool)
    for L in np.unique(lvl):
        sel = np.flatnonzero((lvl == L) & fits)
        if len(sel) == 0:
            continue
        grid = levels[L - first_level]
        size = 2.0 ** L
        i0 = np.floor(centre_x[sel] / size - 0.5).astype(np.int64)
        j0 = np.floor(centre_y[sel] / size - 0.5).astype(np.int64)
        h, w = grid.shape
        ok = np.ones(len(sel), bool)
        for dj in (0, 1):
            for di in (0, 1):
                i, j = i0 + di, j0 + dj
                inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
                # outside the map = outside the image = nothing to draw there
                ok &= np.where(inside, grid[np.clip(j, 0, h - 1), np.clip(i, 0, w - 1)], True)
        out[sel] = ok
    return out


def screen_circles(view, support_radius, grid, width, height):
    """Conservative screen circles (pixel centre x, y and radius) of particle supports, for
    the window of ``grid`` (a PerspectiveGrid: its tan_x, tan_y, shift and projection)
    seen at width x height pixels.

    Pinhole: a point c + u of the sphere (|u| <= R) projects to within |c_z u_xy - u_z c_xy|
    / (c_z (c_z + u_z)) <= R d / (z (z - R)) of the centre's projection (d = |c|, z = c_z), in
    image-plane units. Spheres reaching the eye plane get an infinite radius (never culled).
    Orthographic: the sphere's shadow is a circle of radius R at every depth."""
    x, y, z = view[:, 0], view[:, 1], view[:, 2]
    g = grid.plane_scale(z)
    cx = grid.s_x(x, z) * (width / grid.res_x)
    cy = grid.s_y(y, z) * (height / grid.res_y)
    pixels_per_unit = max(0.5 * height / grid.tan_y, 0.5 * width / grid.tan_x)
    if grid.ortho:
        return cx, cy, np.asarray(support_radius, float) * pixels_per_unit * np.ones_like(g)
    near = z - support_radius
    d = np.sqrt(x * x + y * y + z * z)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = support_radius * d / (z * near)
    return cx, cy, np.where(near > 0, r * pixels_per_unit, np.inf)
