"""GPU ray casting of a resampled perspective grid into RGBA + depth + transmittance."""
from __future__ import annotations

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..sph_volume.reference import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE, Image

from .shaders import raycast_shader
from .textures import lut_texture, read_pixels


def shader_value_mapping(tf, field_scale):
    """(scale, offset) with t = scale * log2(v_grid) + offset (log) or scale * v_grid + offset,
    where v_grid = v / field_scale is what the grid texture holds."""
    scale, offset = tf.scale_offset
    if tf.scaling == "log":
        return scale / np.log2(10.0), offset + scale * np.log10(field_scale)
    return scale * field_scale, offset


def raycast(grid_texture, grid, tf, width, height, field_scale, terminate_transmittance=0.0):
    """Image (top-down) of the grid texture as seen through ``tf`` at width x height pixels."""
    same_res = (grid.res_x, grid.res_y) == (width, height)
    shader = raycast_shader(tf.scaling == "log", len(tf.lut), tf.lut[0, 3] == 0.0, same_res,
                            BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE, terminate_transmittance)
    colour = gpu.types.GPUTexture((width, height), format="RGBA32F")
    aux = gpu.types.GPUTexture((width, height), format="RGBA32F")
    framebuffer = gpu.types.GPUFrameBuffer(color_slots=(colour, aux))
    batch = batch_for_shader(shader, "TRI_STRIP",
                             {"corner": [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]})
    lut = lut_texture(tf.lut)
    value_scale, value_offset = shader_value_mapping(tf, field_scale)
    with framebuffer.bind():
        framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
        gpu.state.viewport_set(0, 0, width, height)
        gpu.state.blend_set("NONE")
        gpu.state.depth_test_set("NONE")
        shader.bind()
        shader.uniform_sampler("grid", grid_texture)
        shader.uniform_sampler("lut", lut)
        shader.uniform_float("image_res", (float(width), float(height)))
        shader.uniform_float("tan_xy", (grid.tan_x, grid.tan_y))
        shader.uniform_float("near", grid.near)
        shader.uniform_float("log_step", grid.log_step)
        shader.uniform_float("slice_growth", float(np.expm1(grid.log_step)))
        shader.uniform_float("unit_length", tf.unit_length)
        shader.uniform_float("value_scale", float(value_scale))
        shader.uniform_float("value_offset", float(value_offset))
        batch.draw(shader)
    rgba = read_pixels(framebuffer, width, height, 4, slot=0)
    extra = read_pixels(framebuffer, width, height, 4, slot=1)
    return Image(rgba[::-1].copy(), extra[::-1, :, 0].copy(), extra[::-1, :, 1].copy())
