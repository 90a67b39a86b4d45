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
        self.order = np.argsort(slices, kind="stable")
        self.pairs = pairs[self.order]
        self.slices = self.pairs[:, 1].astype(np.int64)

    def particles_from(self, slice_index):
        """Particles with a pair in slice ``slice_index`` or behind it."""
        start = np.searchsorted(self.slices, slice_index, side="left")
        return np.unique(self.pairs[start:, 0].astype(np.int64))

    def for_slab(self, layout, i, culled=None):
        a, b = layout.resident(i)
        lo, hi = np.searchsorted(self.slices, [a, b], side="left")
        chunk = self.pairs[lo:hi]
        if culled is not None and len(chunk):
            chunk = chunk[~culled[chunk[:, 0].astype(np.int64)]]
        return chunk
