"""Where a frame's rays can skip work: which transfer functions let empty slices add
nothing, and each screen tile's occupied slice range from the splat plans."""
from __future__ import annotations

import numpy as np

from ..culling.occlusion import screen_circles
from ..slabs import particle_slice_ranges, tile_slice_ranges

#: Pixels per side of a tile of slice ranges (smaller: tighter ranges, but more
#: (particle, tile) entries to reduce on the CPU; 16 keeps them near 3 per particle).
RANGE_TILE = 16


def zero_adds_nothing(tf):
    """Whether a grid value of 0 adds nothing in the ray caster: it skips values mapped to
    t <= 0 when the table starts transparent (log scaling maps 0 to t = 0)."""
    offset = tf.scale_offset[1]
    return bool(tf.lut[0, 3] == 0.0) and (tf.scaling == "log" or offset <= 0.0)


def circles_of(prepared, grid, width, height):
    """Every dataset's screen circles of particle supports (x, y, radius; pixels)."""
    return [screen_circles(p.plan.view.astype(np.float64), p.kernel.support * p.plan.view[:, 3],
                           grid, width, height)
            for p in prepared]


def ray_ranges(prepared, circles, grid, width, height, iso):
    """(RANGE_TILE, (tiles_y, tiles_x, 2) first/stop slice) over all datasets, or None.

    A ray reads the grid within 1 column of its own (bilinear) and 1 more for iso normals:
    circles grow by that many grid columns and half a pixel. Iso rays also need the slice
    after the last occupied one (where the surface is left). (Pre-integrated rays need no
    more: an empty slice's field stays flat at 0 whatever its neighbours.)"""
    margin = (2.0 if iso else 1.0) * max(width / grid.res_x, height / grid.res_y) + 0.5
    tables = []
    for p, (cx, cy, r) in zip(prepared, circles):
        first, last = particle_slice_ranges(p.plan.pairs, p.plan.n_visible)
        table = tile_slice_ranges(cx, cy, r, first, last, width, height, RANGE_TILE, margin)
        if table is None:
            return None
        tables.append(table)
    table = tables[0].copy()
    for other in tables[1:]:
        table[..., 0] = np.minimum(table[..., 0], other[..., 0])
        table[..., 1] = np.maximum(table[..., 1], other[..., 1])
    if iso:
        table[..., 1] += 1
    return RANGE_TILE, table
