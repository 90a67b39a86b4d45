"""The occlusion map's coarse level on the GPU: one reduction pass over the ray caster's
transmittance into a texture of one texel per TILE x TILE pixels, and a read-back of only
that (1/64 of the pixels at TILE 8). The coarser levels are made from it on the CPU; they
equal gpu_shaders.culling.occlusion.opacity_mipmap's levels log2(TILE) and up exactly (a block is
opaque iff its largest T is below the threshold; outside the image counts as opaque in
both)."""
from __future__ import annotations

import gpu

from .occlusion import opacity_mipmap
from ..shaders import opacity_tile_shader
from ..device.textures import drawing, read_pixels, unit_quad

#: Pixels per side of a texel of the level read back (its mip level is log2 of this).
TILE = 4
FIRST_LEVEL = TILE.bit_length() - 1


class OpacityTiles:
    """Reduces a (width, height) transmittance target to its TILE level, once per cull."""

    def __init__(self, width, height, tile=TILE, stop_texture=None):
        self.tile = tile
        self.size = (-(-int(width) // tile), -(-int(height) // tile))
        self.stop_texture = stop_texture
        self.shader = opacity_tile_shader(tile, stop_texture is not None)
        self.batch = unit_quad(self.shader)
        self.texture = gpu.types.GPUTexture(self.size, format="RGBA32F")
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.texture,))

    def max_transmittance(self, aux_texture, front=None):
        """(rows, cols) bottom-up: the largest T of each tile (with a stop texture: 0 where
        the surface is at or in front of the depth ``front``)."""
        w, h = self.size
        with drawing(self.framebuffer, (w, h), self.shader):
            self.shader.uniform_sampler("aux_image", aux_texture)
            if self.stop_texture is not None:
                self.shader.uniform_sampler("stop_depth", self.stop_texture)
                self.shader.uniform_float("front", float(front))
            self.batch.draw(self.shader)
        return read_pixels(self.framebuffer, w, h, 4)[..., 0]

    def levels(self, aux_texture, t_opaque, front=None):
        """opacity_mipmap's levels from log2(tile) up (boolean, bottom-up)."""
        return opacity_mipmap(self.max_transmittance(aux_texture, front), t_opaque)
