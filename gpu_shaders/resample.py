"""GPU resampling: splat (particle, slice) pairs into the resident slab's 3D texture.

All pairs of a slab go out in instanced draws of one quad, layered with gl_Layer into the
whole 3D texture (layer = slice - layer_base), blended additively (ONE, ONE) in float32.
Particle data is uploaded once per frame; each slab uploads only its own pair list."""
from __future__ import annotations

import gpu
import numpy as np

from ..sph_volume.splatting import TEX_WIDTH

from .shaders import resample_shader
from .textures import data_texture, layer_framebuffer, unit_quad

GRID_FORMAT = "RG32F"      # R: field sum, G: volume-weight sum (reference.GRID_CHANNELS)
BYTES_PER_VOXEL = 8
#: Pairs drawn per instanced call; each call's pair list fits one data texture.
PAIRS_PER_DRAW = TEX_WIDTH * 1024


def layered_rendering_supported():
    """Whether gl_Layer written by the vertex shader routes into a whole-3D-texture target.

    Measured on Blender's OpenGL backend; on Vulkan and Metal the renderer draws each slice
    into a single-layer attachment instead (same pairs, same order: the same grid)."""
    return gpu.platform.backend_type_get() == "OPENGL"


class SlabResampler:
    """Owns the reused slab texture and the frame's particle textures."""

    def __init__(self, plan, grid, kernel, depth, layered=None):
        self.grid = grid
        self.depth = depth
        self.layered = layered_rendering_supported() if layered is None else layered
        self.texture = gpu.types.GPUTexture((grid.res_x, grid.res_y, depth), format=GRID_FORMAT)
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.texture,))
        self.shader = resample_shader(kernel.glsl_id, kernel.support, TEX_WIDTH)
        self.batch = unit_quad(self.shader)
        self.view_tex = data_texture(plan.view, TEX_WIDTH)
        self.weight_tex = data_texture(plan.weights, TEX_WIDTH)
        self.pairs_drawn = 0

    def resample(self, pairs, layer_base):
        """Clear the texture and splat ``pairs`` (P, 2), sorted by slice, whose slices are
        resident (layer = slice - layer_base)."""
        if self.layered:
            self._draw(self.framebuffer, pairs, layer_base)
        else:   # one single-layer attachment per slice; gl_Layer is then always 0
            slices = pairs[:, 1].astype(np.int64)
            for layer in range(self.depth):
                lo, hi = np.searchsorted(slices, [layer_base + layer, layer_base + layer + 1])
                self._draw(layer_framebuffer(self.texture, layer), pairs[lo:hi],
                           layer_base + layer)
        self.pairs_drawn += len(pairs)
        return self.texture

    def _draw(self, framebuffer, pairs, layer_base):
        grid, shader = self.grid, self.shader
        with framebuffer.bind():
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            if len(pairs) == 0:
                return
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
