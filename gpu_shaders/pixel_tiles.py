"""The frame's pixel-mass atlas: each pixel-mass particle's masses in the pixels of its box,
computed once on the GPU (pixel_tiles_frag.glsl) and fetched by every (particle, slice)
pair of the pixel-mass rule (sph_volume/pixel_tiles.py has the layout and why)."""
from __future__ import annotations

import gpu
import numpy as np

from ..sph_volume import footprint
from ..sph_volume.splatting import TEX_WIDTH

from .shaders import pixel_tiles_shader
from .textures import data_texture, unit_quad

#: Particles per instanced draw of the tile pass (one data texture of indices).
PARTICLES_PER_DRAW = TEX_WIDTH * 1024
TABLE_SHAPE = (footprint.SIGMA_NODES, footprint.BETA_NODES, footprint.CDF_NODES,
               footprint.PIXEL_NODES)


class PixelTiles:
    """The atlas (R32F) and the per-particle tile rows (RGBA32F: box x, y; atlas x, y)."""

    def __init__(self, layout, n_particles, view_tex, grid, kernel, table):
        """``table(name)``: the resampler's uploaded footprint table of that name."""
        self.layout = layout
        self.tile_tex = data_texture(layout.rows(n_particles), TEX_WIDTH)
        self.atlas = gpu.types.GPUTexture(layout.atlas_res, format="R32F")
        self.atlas.clear(format="FLOAT", value=(0.0,))
        shader = pixel_tiles_shader(kernel.support, TEX_WIDTH, TABLE_SHAPE)
        # (the framebuffer and every texture a draw reads are kept alive on self: one freed
        # while Vulkan still has the draw queued crashes Blender)
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.atlas,))
        self.id_textures = []
        with self.framebuffer.bind():
            gpu.state.viewport_set(0, 0, *layout.atlas_res)
            gpu.state.blend_set("NONE")
            gpu.state.depth_test_set("NONE")
            shader.bind()
            shader.uniform_sampler("particle_view", view_tex)
            shader.uniform_sampler("mass_tiles", self.tile_tex)
            shader.uniform_sampler("line_tables", table("line_tables"))
            shader.uniform_sampler("pixel_cdf", table("pixel_cdf"))
            shader.uniform_float("grid_res", (float(grid.res_x), float(grid.res_y)))
            shader.uniform_float("tan_xy", (grid.tan_x, grid.tan_y))
            shader.uniform_float("shift_xy", (grid.shift_x, grid.shift_y))
            shader.uniform_float("perspective", 0.0 if grid.ortho else 1.0)
            shader.uniform_float("atlas_res", tuple(float(r) for r in layout.atlas_res))
            shader.uniform_int("tile_size", layout.size)
            shader.uniform_int("particle_base", 0)
            self.batch = unit_quad(shader)
            ids = layout.particles.astype(np.float32)[:, None]
            for start in range(0, len(ids), PARTICLES_PER_DRAW):
                chunk = ids[start:start + PARTICLES_PER_DRAW]
                self.id_textures.append(data_texture(chunk, TEX_WIDTH, fmt="RG32F"))
                shader.uniform_sampler("tile_particles", self.id_textures[-1])
                self.batch.draw_instanced(shader, instance_count=len(chunk))

    def bind(self, shader):
        """Hand the atlas to a pixel-mass resampling shader (MASS_TILES)."""
        shader.uniform_sampler("mass_tiles", self.tile_tex)
        shader.uniform_sampler("pixel_masses", self.atlas)
        shader.uniform_int("tile_size", self.layout.size)
