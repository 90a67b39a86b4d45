"""Depth slabs: the perspective grid cut along depth so one reused 3D texture holds it.

A slab is a run of ``slab_slices`` consecutive slices [k0, k1). The texture holds the slab
plus ``overlap`` ghost slices on each side (what a gradient stencil reaches across the
border), so neighbouring slabs see the same values there and no seam appears. Slabs are
processed front to back; the ray caster carries colour and transmittance from one to the
next. The GPU memory budget decides the slab depth.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SlabLayout:
    """The grid's slices cut into slabs of ``slab_slices``, with ``overlap`` ghosts each side."""

    res_z: int
    slab_slices: int     # core slices per slab
    overlap: int = 0     # ghost slices on each side

    def __post_init__(self):
        if self.slab_slices < 1:
            raise ValueError(f"a slab needs at least one slice, got {self.slab_slices}")

    @staticmethod
    def from_budget(res_x, res_y, res_z, budget_bytes, bytes_per_voxel=8, overlap=0,
                    max_depth=2048):
        """Slabs as deep as the budget allows (at least one core slice each)."""
        per_slice = res_x * res_y * bytes_per_voxel
        depth = int(budget_bytes // per_slice) - 2 * overlap
        depth = max(1, min(depth, res_z, max_depth - 2 * overlap))
        return SlabLayout(res_z, depth, overlap)

    @property
    def n_slabs(self):
        """How many slabs cover the grid's slices."""
        return -(-self.res_z // self.slab_slices)

    @property
    def texture_depth(self):
        """Layers of the reused 3D texture."""
        return min(self.slab_slices, self.res_z) + 2 * self.overlap

    def core(self, i):
        """Slices [k0, k1) whose samples slab i contributes to the image."""
        k0 = i * self.slab_slices
        return k0, min(k0 + self.slab_slices, self.res_z)

    def layer_base(self, i):
        """Grid slice held by texture layer 0 while slab i is resident."""
        return self.core(i)[0] - self.overlap

    def resident(self, i):
        """Slices [a, b) present in the texture for slab i (core plus ghosts, clipped)."""
        k0, k1 = self.core(i)
        return max(k0 - self.overlap, 0), min(k1 + self.overlap, self.res_z)


class SlabPairs:
    """The (particle, slice) pairs of a splat plan grouped by slab, without copying per slab.

    Pairs are sorted by slice once; a slab's pairs are then one contiguous range, so each
    particle reaches only the slabs it touches."""

    def __init__(self, pairs):
        slices = pairs[:, 1]
        # 16-bit keys where they fit (NumPy radix-sorts them), but only below 2^16 - 1, so
        # that a lookup's key clipped to 2^16 - 1 (the last slab's end) finds the same place
        small = len(slices) == 0 or slices.max() < 2 ** 16 - 1
        slices = slices.astype(np.uint16 if small else np.int64)
        self.order = np.argsort(slices, kind="stable")
        # (whole rows at a time: sph_volume/rows.py has why; this module stands alone)
        self.pairs = np.take(pairs, self.order, axis=0)
        self.slices = slices[self.order]

    def _key(self, slices):
        """Slice indices in the sorted slices' own type, clipped to it: searchsorted with
        any other type casts the whole array (every pair) for each lookup."""
        fits = np.iinfo(self.slices.dtype)
        return np.clip(np.asarray(slices, np.int64), fits.min, fits.max).astype(fits.dtype)

    def particles_from(self, slice_index):
        """Particles with a pair in slice ``slice_index`` or behind it."""
        start = np.searchsorted(self.slices, self._key(slice_index), side="left")
        return np.unique(self.pairs[start:, 0].astype(np.int64))

    def for_slab(self, layout, i, culled=None):
        """The pairs whose slices are resident in slab ``i`` (less the ``culled`` particles)."""
        a, b = layout.resident(i)
        lo, hi = np.searchsorted(self.slices, self._key([a, b]), side="left")
        chunk = self.pairs[lo:hi]
        if culled is not None and len(chunk) and culled.any():   # (else no copy)
            chunk = np.compress(~culled[chunk[:, 0].astype(np.int64)], chunk, axis=0)
        return chunk


def particle_slice_ranges(pairs, n_particles):
    """(first, last) slice of each particle's pairs; first > last for particles without
    any. ``pairs`` as a splat plan makes them: grouped by particle (slices need no order)."""
    first = np.full(n_particles, np.iinfo(np.int64).max, np.int64)
    last = np.full(n_particles, -1, np.int64)
    if len(pairs) == 0:
        return first, last
    pid = pairs[:, 0].astype(np.int64)
    k = pairs[:, 1].astype(np.int64)
    starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1]])
    if np.any(np.diff(pid[starts]) <= 0):
        raise ValueError("pairs are not grouped by particle")
    first[pid[starts]] = np.minimum.reduceat(k, starts)
    last[pid[starts]] = np.maximum.reduceat(k, starts)
    return first, last


#: Above this many (particle, tile) entries a frame's tile ranges are not worth their cost.
MAX_TILE_ENTRIES = 1 << 24


def tile_slice_ranges(cx, cy, radius, first, last, width, height, tile, margin=0.0):
    """Per screen tile of ``tile`` x ``tile`` pixels, (first slice, stop slice) of the
    particles whose screen circle (pixel units, bottom-up rows, grown by ``margin``
    pixels) reaches the tile: (tiles_y, tiles_x, 2) int64, first >= stop where none does.
    Conservative: a pixel's ray meets particles only in its tile's range. None when the
    circles cover too many tiles to be worth it (then every ray loops over all)."""
    tx, ty = -(-int(width) // tile), -(-int(height) // tile)
    out = np.empty((ty, tx, 2), np.int64)
    out[..., 0], out[..., 1] = np.iinfo(np.int64).max, 0
    some = np.flatnonzero(last >= first)
    # circles reaching the eye plane (infinite) cover every tile
    r = np.minimum(np.asarray(radius, float)[some], 2.0 * (width + height)) + margin
    x0 = np.clip(np.floor((cx[some] - r) / tile), 0, tx - 1).astype(np.int64)
    x1 = np.clip(np.floor((cx[some] + r) / tile), 0, tx - 1).astype(np.int64)
    y0 = np.clip(np.floor((cy[some] - r) / tile), 0, ty - 1).astype(np.int64)
    y1 = np.clip(np.floor((cy[some] + r) / tile), 0, ty - 1).astype(np.int64)
    inside = (cx[some] + r >= 0) & (cx[some] - r < width) & (cy[some] + r >= 0) \
        & (cy[some] - r < height)
    nx, ny = (x1 - x0 + 1) * inside, (y1 - y0 + 1) * inside
    counts = nx * ny
    if counts.sum() > MAX_TILE_ENTRIES:
        return None
    k0, k1 = out[..., 0].ravel(), out[..., 1].ravel()
    lo, hi = first[some], last[some] + 1
    one = counts == 1                     # most circles: one tile, no expansion needed
    np.minimum.at(k0, y0[one] * tx + x0[one], lo[one])
    np.maximum.at(k1, y0[one] * tx + x0[one], hi[one])
    many = np.flatnonzero(counts > 1)
    c = counts[many]
    owner = np.repeat(many, c)
    offset = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
    ix, iy = x0[owner] + offset % nx[owner], y0[owner] + offset // nx[owner]
    np.minimum.at(k0, iy * tx + ix, lo[owner])
    np.maximum.at(k1, iy * tx + ix, hi[owner])
    return np.stack([k0, k1], axis=-1).reshape(ty, tx, 2)
