"""The pixel-mass rule's pairs drawn a block of slices at a time.

A pixel-mass particle (footprint.MASS) deposits the same pixel masses in every slice it
spans, times each slice's share of its mass in depth. Sub-pixel particles span many thin
slices (about 7 in exact mode), and on llvmpipe each instanced quad costs about the same
whatever it writes: drawing one quad per (particle, slice) pair made those particles the
slowest part of a frame. So one instance draws a particle into BLOCK_SLICES slices at once,
one colour attachment per slice (multiple render targets), and carries a mask of the slices
its pairs name. Blender's gpu module attaches a texture to a framebuffer once only, so the
slices of a block cannot be layers of the slab texture itself: the blocks are drawn into
BLOCK_SLICES scratch array textures (slice i of block b in texture i, layer b of the
window) and then added into the slab's layers (gpu_shaders/resample/mass_blocks.py).

Everything here is integers: which instances, which slices, which scratch layer."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Slices one instance writes: the colour attachments Blender's gpu module allows a
#: framebuffer (6; measured on llvmpipe, one quad into 6 targets costs 1.1-1.3x one
#: into one).
BLOCK_SLICES = 6
#: The scratch holds a quarter of the slab's slices or SCRATCH_BYTES, whichever is more
#: (more blocks per window: fewer clears, draws and adds; it is GPU memory beside the
#: slab's, which memory_budget_mb sizes).
SCRATCH_FRACTION = 0.25
SCRATCH_BYTES = 32 << 20


@dataclass
class MassBlocks:
    """One slab's pixel-mass pairs as (particle, block) instances, sorted by block then
    particle (the order each voxel's sum is taken in, on either drawing path)."""

    particle: np.ndarray   # (B,) int64 plan index
    block: np.ndarray      # (B,) int64: slices layer_base + block * BLOCK_SLICES + i
    mask: np.ndarray       # (B,) int64: bit i set where the pair of slice i is drawn
    layer_base: int        # the slab's first resident slice

    def rows(self, window_blocks):
        """(B, 4) float32 instance rows: particle, the block's first slice, its mask and
        its layer in the scratch (block modulo the window's blocks). Integers below 2^24,
        exact in float32."""
        first = self.layer_base + self.block * BLOCK_SLICES
        return np.column_stack([self.particle, first, self.mask,
                                self.block % window_blocks]).astype(np.float32)


def mass_blocks(pairs, layer_base):
    """The pixel-mass ``pairs`` (P, 2) (particle, slice) of a slab whose first resident
    slice is ``layer_base``, grouped into blocks of BLOCK_SLICES slices from it."""
    particle = np.asarray(pairs[:, 0]).astype(np.int64)
    block, slot = np.divmod(np.asarray(pairs[:, 1]).astype(np.int64) - int(layer_base),
                            BLOCK_SLICES)
    stride = int(particle.max(initial=0)) + 1
    key = block * stride + particle
    # a stable sort, not np.unique: the pairs come sorted by slice, so the keys are
    # BLOCK_SLICES sorted runs per block (2x faster: 1.8 -> 0.8 ms on a sub-pixel frame)
    order = np.argsort(key, kind="stable")
    key = key[order]
    starts = run_starts(key)
    # a particle names each slice once, so its block's mask is the sum of its bits
    bits = np.r_[0, np.cumsum(np.left_shift(1, slot[order]))]
    keys = key[starts[:-1]]
    return MassBlocks(keys % stride, keys // stride, np.diff(bits[starts]), int(layer_base))


def window_blocks(slab_depth, slice_bytes):
    """Blocks per scratch window (the scratch textures' layers) for a slab of
    ``slab_depth`` slices of ``slice_bytes`` each: SCRATCH_FRACTION of the slab or
    SCRATCH_BYTES, whichever holds more, at least one block, at most the slab."""
    blocks = -(-int(slab_depth) // BLOCK_SLICES)
    slices = max(slab_depth * SCRATCH_FRACTION, SCRATCH_BYTES // max(int(slice_bytes), 1))
    return max(1, min(blocks, int(slices) // BLOCK_SLICES))


def windows(blocks, per_window, slab_depth, boxes):
    """Per scratch window that has instances: the instances' index range, the slab
    layers [first, stop) to add the scratch into (relative to the slab's first slice:
    the window's blocks from its first to its last with instances) and per block of
    them the box of pixels its particles reach ((n, 4) float32: first x, y, stop x, y;
    zeros for a block without instances: the add draws nothing there).
    ``boxes``: (particles, 4), each plan particle's box as its first pixel (x, y), width
    and height (pixel_tiles.PixelBoxes.rows)."""
    if len(blocks.block) == 0:
        return
    starts = run_starts(blocks.block)
    block_of_run = blocks.block[starts[:-1]]
    # each block's box: the union of its particles' boxes
    reach = np.take(boxes, blocks.particle, axis=0)   # (rows at a time: sph_volume/rows.py)
    block_box = np.hstack([np.minimum.reduceat(reach[:, :2], starts[:-1]),
                           np.maximum.reduceat(reach[:, :2] + reach[:, 2:], starts[:-1])])
    window = block_of_run // per_window
    for w in np.unique(window):
        runs = np.flatnonzero(window == w)
        lo, hi = starts[runs[0]], starts[runs[-1] + 1]
        first_block = int(block_of_run[runs[0]])
        span = np.zeros((int(block_of_run[runs[-1]]) - first_block + 1, 4), np.float32)
        span[block_of_run[runs] - first_block] = block_box[runs]
        first = first_block * BLOCK_SLICES
        stop = min((first_block + len(span)) * BLOCK_SLICES, int(slab_depth))
        yield (int(lo), int(hi)), (first, stop), span


def union_reach(reaches):
    """One window's add pass for several rules' blocks: from each rule's ((first, stop),
    block boxes) of that window (``windows``), the slab layers [first, stop) that cover
    them all and per block from the first the union of the boxes (zeros where no rule's
    block has instances)."""
    first = min(layers[0] for layers, _ in reaches)
    stop = max(layers[1] for layers, _ in reaches)
    first_block = first // BLOCK_SLICES
    union = np.zeros((-(-stop // BLOCK_SLICES) - first_block, 4), np.float32)
    for (lo, _), boxes in reaches:
        for block, box in enumerate(boxes, lo // BLOCK_SLICES - first_block):
            if not box.any():
                continue
            mine = union[block]
            union[block] = box if not mine.any() else \
                np.r_[np.minimum(mine[:2], box[:2]), np.maximum(mine[2:], box[2:])]
    return (first, stop), union


def run_starts(values):
    """Where each run of equal ``values`` starts, and len(values) at the end."""
    return np.flatnonzero(np.r_[True, np.diff(values) != 0, True]) if len(values) \
        else np.zeros(1, np.int64)
