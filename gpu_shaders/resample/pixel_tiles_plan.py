"""Where the pixel-mass rule keeps each particle's pixel masses: one tile per particle.

A particle's mass in a pixel (footprint.py, RULE_MASS of resample_frag.glsl; blended with
the pixel-centre ray's column in the blend band) depends on the particle and the pixel
only; each slice takes a share of it in depth. So the pixel masses are computed once per
particle per frame into a tile of a float32 atlas (one texel per pixel of the particle's
box), and every (particle, slice) pair fetches them: one texel per fragment instead of
about 36 (the 2D cumulative table's corners and the oblique edge correction). The boxes
are computed here in float64 and handed to both passes: the tile pass (one quad per band
of equal tiles, each texel finding its slot's particle) writes each box, and each pair's
quad is its particle's box, so the tile a pair reads is the one the particle's pass wrote,
pixel for pixel."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Texels the atlas may hold (float32: 128 MiB); above it, or above the GPU's texture
#: size, pixel masses are computed per pair fragment as before (the same values).
MAX_TEXELS = 1 << 25
#: Widest atlas (OpenGL's and Vulkan's guaranteed minimum texture size is far below what
#: every GPU we meet has; 16384 is what Blender's gpu module allows everywhere we ran).
MAX_SIDE = 16384


@dataclass
class PixelBoxes:
    """Particles' boxes of pixels: for the pixel-mass particles the pixels whose area each
    one's support can reach (float64 here: every pass that draws a particle's pixel masses
    draws exactly these); the ray blocks keep theirs in the same form (resampler.py)."""

    particles: np.ndarray   # (M,) int64: the boxes' particles (plan indices)
    first: np.ndarray       # (M, 2) int64: each box's first pixel (x, y)
    extent: np.ndarray      # (M, 2) int64: each box's width and height in pixels

    def rows(self, n_particles):
        """(n_particles, 4) float32 rows for the shaders: (first x, first y, width,
        height); zeros for particles without pixel masses. Every value is an integer
        below 2^24, exact in float32."""
        return _plan_rows(n_particles, self.particles, np.hstack([self.first, self.extent]))


@dataclass
class TileBand:
    """The atlas rows [first_row, first_row + height) holding the tiles of one size: K x K
    texels each, ``per_row`` to a row, of slots [first_slot, first_slot + count)."""

    size: int
    first_slot: int
    count: int
    first_row: int
    height: int
    per_row: int


@dataclass
class TileLayout:
    """Where each pixel-mass particle's tile of pixel masses lies in the frame's atlas.
    A tile is K x K texels, K its box's longer side (beyond the box its texels stay 0, the
    masses there); tiles of one K share a band of rows, so small boxes are not padded to
    the widest (707k sub-pixel boxes of 1-3 px: 2.6M texels, not 6.4M)."""

    boxes: PixelBoxes
    atlas: np.ndarray       # (M, 2) int64: each box's tile's first texel (x, y)
    slots: np.ndarray       # (M,) int64: the boxes in slot order (by tile size)
    bands: list             # TileBand per tile size, smallest first
    atlas_res: tuple        # (width, height) of the atlas in texels

    def rows(self, n_particles):
        """(n_particles, 2) float32 rows: each tile's first texel (zeros for particles
        without pixel masses)."""
        return _plan_rows(n_particles, self.boxes.particles, self.atlas)


def _plan_rows(n_particles, particles, values):
    """(n_particles, C) float32 rows: ``values`` at the plan indices ``particles``, zeros
    elsewhere (no pixel-mass pair reads those)."""
    rows = np.zeros((n_particles, values.shape[1]), np.float32)
    rows[particles] = values
    return rows


def support_boxes(view, grid, support, margin):
    """Per particle, the first and last pixel (x, y) whose area its support can reach:
    the box of the rays that meet the sphere of radius support h over its whole depth
    (each pixel-mass pair's quad), ``margin`` pixels wider (at least
    half a pixel: a pixel's area reaches half a pixel beyond its centre), float64."""
    p = np.asarray(view, np.float64)
    radius = support * p[:, 3]
    lo, hi = grid.plane_box(p, radius, np.maximum(p[:, 2] - radius, 0.5 * p[:, 2]))
    # the pixels j whose centre j + 1/2 lies in [lo - margin, hi + margin]
    first = np.ceil(grid.plane_to_pixel(lo) - margin - 0.5)
    last = np.floor(grid.plane_to_pixel(hi) + margin - 0.5)
    return first.astype(np.int64), last.astype(np.int64)


def pixel_boxes(view, mass_share, grid, support, margin):
    """The boxes (support_boxes) of the particles with a pixel-mass share, or None."""
    particles = np.flatnonzero(np.asarray(mass_share) > 0.0)
    if len(particles) == 0:
        return None
    first, last = support_boxes(np.take(view, particles, axis=0), grid, support, margin)
    return PixelBoxes(particles, first, last - first + 1)


def tile_layout(boxes):
    """The atlas layout of the boxes, or None where it would not fit (MAX_TEXELS,
    MAX_SIDE) and the shader computes the masses per fragment."""
    size = boxes.extent.max(axis=1)
    slots = np.argsort(size, kind="stable")
    sizes, counts = np.unique(size[slots], return_counts=True)
    texels = int(np.sum(counts * sizes * sizes))
    if texels > MAX_TEXELS or sizes.max() > MAX_SIDE:
        return None
    # about square: each band is one quad, rasterised in 4 x 4 blocks (a strip K texels
    # tall left a quarter of each block empty; 20% slower on llvmpipe), and each band's
    # height a multiple of 4 so that no block straddles two bands
    width = int(min(MAX_SIDE, max(sizes.max(), np.ceil(np.sqrt(texels)))))
    atlas = np.zeros((len(slots), 2), np.int64)
    bands, first_slot, row = [], 0, 0
    for k, count in zip(sizes.tolist(), counts.tolist()):
        per_row = width // k
        cell = np.arange(count)
        atlas[slots[first_slot:first_slot + count]] = np.column_stack(
            [cell % per_row * k, row + cell // per_row * k])
        rows = -(-count // per_row)
        height = -(-rows * k // 4) * 4
        bands.append(TileBand(k, first_slot, count, row, height, per_row))
        first_slot, row = first_slot + count, row + height
    if row > MAX_SIDE or width * row > MAX_TEXELS:
        return None
    return TileLayout(boxes, atlas, slots, bands, (width, row))
