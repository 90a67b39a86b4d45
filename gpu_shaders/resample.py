"""GPU resampling: splat a SplatPlan into a 3D texture with the perspective grid's layout.

All (particle, slice) pairs go out in instanced draws of one quad, layered with gl_Layer
into the whole 3D texture, blended additively (ONE, ONE) in float32."""
from __future__ import annotations

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..sph_volume.splatting import TEX_WIDTH

from .shaders import resample_shader
from .textures import data_texture

GRID_FORMAT = "RG32F"      # R: field sum, G: volume-weight sum (reference.GRID_CHANNELS)
#: Pairs drawn per instanced call; each call's pair list fits one data texture.
PAIRS_PER_DRAW = TEX_WIDTH * 1024


def _quad(shader):
    return batch_for_shader(shader, "TRI_STRIP",
                            {"corner": [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]})


def resample(plan, grid, kernel):
    """A new GRID_FORMAT 3D texture of size (res_x, res_y, res_z) holding the grid."""
    texture = gpu.types.GPUTexture((grid.res_x, grid.res_y, grid.res_z), format=GRID_FORMAT)
    framebuffer = gpu.types.GPUFrameBuffer(color_slots=(texture,))
    shader = resample_shader(kernel.glsl_id, kernel.support, TEX_WIDTH)
    batch = _quad(shader)
    with framebuffer.bind():
        framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
        if plan.n_pairs == 0:
            return texture
        gpu.state.viewport_set(0, 0, grid.res_x, grid.res_y)
        gpu.state.blend_set("ADDITIVE_PREMULT")
        gpu.state.depth_test_set("NONE")
        view_tex = data_texture(plan.view, TEX_WIDTH)
        weight_tex = data_texture(plan.weights, TEX_WIDTH)
        shader.bind()
        shader.uniform_sampler("particle_view", view_tex)
        shader.uniform_sampler("particle_weight", weight_tex)
        shader.uniform_float("grid_res", (float(grid.res_x), float(grid.res_y)))
        shader.uniform_float("tan_xy", (grid.tan_x, grid.tan_y))
        shader.uniform_float("near", grid.near)
        shader.uniform_float("log_step", grid.log_step)
        for start in range(0, plan.n_pairs, PAIRS_PER_DRAW):
            chunk = plan.pairs[start:start + PAIRS_PER_DRAW]
            pair_tex = data_texture(chunk, TEX_WIDTH, fmt="RG32F")
            shader.uniform_sampler("pairs", pair_tex)
            shader.uniform_int("pair_base", 0)
            batch.draw_instanced(shader, instance_count=len(chunk))
        gpu.state.blend_set("NONE")
    return texture
