"""The frame's pixel-mass boxes and atlas: each pixel-mass particle's box of pixels (from
the CPU, the quad of each of its pairs) and, where they fit, its values in the pixels of
its box, computed once on the GPU (pixel_tiles_frag.glsl) and fetched by every (particle,
slice) pair of the pixel-mass rule (gpu_shaders/resample/pixel_tiles_plan.py has the layout
and why)."""
from __future__ import annotations

import gpu

from ...sph_volume.plan.splatting import TEX_WIDTH

from ..shaders import TABLE_SHAPE, bind_view, pixel_tiles_shader
from ..device.textures import data_texture, drawing, unit_quad


class PixelTiles:
    """The boxes (RGBA32F: first pixel x, y; width, height) and, with a ``layout``, the
    atlas (R32F) and each tile's first texel (RG32F)."""

    def __init__(self, boxes, layout, n_particles, view_tex, weight_tex, grid, kernel, table):
        """``layout``: the boxes' atlas (pixel_tiles_plan.tile_layout), or None:
        the pairs' fragments compute the values. ``weight_tex``: the plan's
        shader_weights (pixel-mass and centre-ray shares); ``table(name)``: the
        resampler's uploaded footprint table of that name."""
        self.layout = layout
        self.box_rows = boxes.rows(n_particles)   # (the blocks' add pass reads them too)
        self.box_tex = data_texture(self.box_rows, TEX_WIDTH)
        self.widest = int(boxes.extent.max())   # pixels: the widest box's side
        if layout is None:
            return
        self.tile_tex = data_texture(layout.rows(n_particles), TEX_WIDTH, fmt="RG32F")
        self.atlas = gpu.types.GPUTexture(layout.atlas_res, format="R32F")
        self.atlas.clear(format="FLOAT", value=(0.0,))
        # slot -> plan index
        self.slot_tex = data_texture(boxes.particles[layout.slots, None], TEX_WIDTH,
                                     fmt="RG32F")
        shader = pixel_tiles_shader(kernel.support, TEX_WIDTH, TABLE_SHAPE)
        # (the framebuffer and every texture a draw reads are kept alive on self: one freed
        # while Vulkan still has the draw queued crashes Blender)
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.atlas,))
        with drawing(self.framebuffer, layout.atlas_res, shader):
            for name, texture in (("tile_particles", self.slot_tex),
                                  ("mass_boxes", self.box_tex), ("particle_view", view_tex),
                                  ("particle_weight", weight_tex),
                                  ("line_tables", table("line_tables")),
                                  ("pixel_cdf", table("pixel_cdf"))):
                shader.uniform_sampler(name, texture)
            bind_view(shader, grid)
            self.batch = unit_quad(shader)   # one quad over each band of equal tiles
            for band in layout.bands:
                gpu.state.viewport_set(0, band.first_row, layout.atlas_res[0], band.height)
                shader.uniform_int("tile_size", band.size)
                shader.uniform_int("tiles_per_row", band.per_row)
                shader.uniform_int("first_slot", band.first_slot)
                shader.uniform_int("tile_count", band.count)
                shader.uniform_int("first_row", band.first_row)
                self.batch.draw(shader)

    def bind(self, shader):
        """Hand the boxes (and the atlas, MASS_TILES) to a pixel-mass resampling shader."""
        shader.uniform_sampler("mass_boxes", self.box_tex)
        if self.layout is not None:
            shader.uniform_sampler("mass_tiles", self.tile_tex)
            shader.uniform_sampler("pixel_masses", self.atlas)
