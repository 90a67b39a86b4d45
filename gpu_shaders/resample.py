"""GPU resampling: splat (particle, slice) pairs into the resident slab's 3D texture.

All pairs of a slab go out in instanced draws of one quad, layered with gl_Layer into the
whole 3D texture (layer = slice - layer_base), blended additively (ONE, ONE) in float32.
Particle data is uploaded once per frame; each slab uploads only its own pair list."""
from __future__ import annotations

import gpu

from ..sph_volume.splatting import TEX_WIDTH

from .shaders import resample_shader
from .textures import data_texture, unit_quad

GRID_FORMAT = "RG32F"      # R: field sum, G: volume-weight sum (reference.GRID_CHANNELS)
BYTES_PER_VOXEL = 8
#: Pairs drawn per instanced call; each call's pair list fits one data texture.
PAIRS_PER_DRAW = TEX_WIDTH * 1024


class SlabResampler:
    """Owns the reused slab texture and the frame's particle textures."""

    def __init__(self, plan, grid, kernel, depth):
        self.grid = grid
        self.texture = gpu.types.GPUTexture((grid.res_x, grid.res_y, depth), format=GRID_FORMAT)
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.texture,))
        self.shader = resample_shader(kernel.glsl_id, kernel.support, TEX_WIDTH)
        self.batch = unit_quad(self.shader)
        self.view_tex = data_texture(plan.view, TEX_WIDTH)
        self.weight_tex = data_texture(plan.weights, TEX_WIDTH)
        self.pairs_drawn = 0

    def resample(self, pairs, layer_base):
        """Clear the texture and splat ``pairs`` (P, 2) whose slices are resident."""
        grid, shader = self.grid, self.shader
        with self.framebuffer.bind():
            self.framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            if len(pairs) == 0:
                return self.texture
            gpu.state.viewport_set(0, 0, grid.res_x, grid.res_y)
            gpu.state.blend_set("ADDITIVE_PREMULT")
            gpu.state.depth_test_set("NONE")
            shader.bind()
            shader.uniform_sampler("particle_view", self.view_tex)
            shader.uniform_sampler("particle_weight", self.weight_tex)
            shader.uniform_float("grid_res", (float(grid.res_x), float(grid.res_y)))
            shader.uniform_float("tan_xy", (grid.tan_x, grid.tan_y))
            shader.uniform_float("near", grid.near)
            shader.uniform_float("log_step", grid.log_step)
            shader.uniform_int("layer_base", int(layer_base))
            for start in range(0, len(pairs), PAIRS_PER_DRAW):
                chunk = pairs[start:start + PAIRS_PER_DRAW]
                pair_tex = data_texture(chunk, TEX_WIDTH, fmt="RG32F")
                shader.uniform_sampler("pairs", pair_tex)
                shader.uniform_int("pair_base", 0)
                self.batch.draw_instanced(shader, instance_count=len(chunk))
            gpu.state.blend_set("NONE")
        self.pairs_drawn += len(pairs)
        return self.texture


def resample(plan, grid, kernel):
    """The whole grid in one new 3D texture (one slab as deep as the grid)."""
    resampler = SlabResampler(plan, grid, kernel, grid.res_z)
    return resampler.resample(plan.pairs, 0)
