"""GPU ray casting of the perspective grid, slab by slab, into RGBA + depth + transmittance.

Two pairs of 2D float textures ping-pong: each slab reads the colour, depth and
transmittance accumulated so far and writes the sum with its own slices."""
from __future__ import annotations

import gpu
import numpy as np

from ..sph_volume.reference import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE, Image
from ..sph_volume.splatting import TEX_WIDTH

from .shaders import raycast_shader
from .textures import lut_texture, read_pixels, slice_depth_texture, unit_quad


def shader_value_mapping(tf, field_scale):
    """(scale, offset) with t = scale * log2(v_grid) + offset (log) or scale * v_grid + offset,
    where v_grid = v / field_scale is what the grid texture holds."""
    scale, offset = tf.scale_offset
    if tf.scaling == "log":
        return scale / np.log2(10.0), offset + scale * np.log10(field_scale)
    return scale * field_scale, offset


class SlabRayCaster:
    """Composites slabs into the image; ``iso`` = (values, RGBA colours) of iso-surfaces in
    true field units, ``dvr`` whether the volume itself is drawn."""

    def __init__(self, grid, tf, width, height, field_scale, terminate_transmittance=0.0,
                 dvr=True, iso=((), ()), weight_scale=None):
        self.grid, self.tf, self.width, self.height = grid, tf, int(width), int(height)
        self.dvr = dvr
        same_res = (grid.res_x, grid.res_y) == (self.width, self.height)
        iso_values, iso_colours = iso
        self.shader = raycast_shader(tf.scaling == "log", len(tf.lut), tf.lut[0, 3] == 0.0,
                                     same_res, BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE,
                                     terminate_transmittance, dvr, len(iso_values),
                                     normalise=weight_scale is not None)
        self.weight_scale = weight_scale   # Shepard normalisation when given (volume_scale)
        self.iso_table = None
        if len(iso_values):   # texel 2n: (value in grid units, 0, 0, 0); 2n + 1: RGBA
            table = np.zeros((2 * len(iso_values), 4), np.float32)
            table[0::2, 0] = np.asarray(iso_values, np.float64) / field_scale
            table[1::2] = iso_colours
            self.iso_table = lut_texture(table)
        # buffer 0 starts as "nothing yet": no colour, background depth, transmittance 1
        zeros = np.zeros((self.height, self.width, 4), np.float32)
        aux0 = zeros.copy()
        aux0[..., 0], aux0[..., 1] = BACKGROUND_DEPTH, 1.0
        start = (self._texture(zeros), self._texture(aux0))
        spare = (self._texture(), self._texture())
        self.buffers = [(c, a, gpu.types.GPUFrameBuffer(color_slots=(c, a)))
                        for c, a in (start, spare)]
        self.current = 0
        self.batch = unit_quad(self.shader)
        self.lut = lut_texture(tf.lut)
        self.depth_tex = slice_depth_texture(grid, TEX_WIDTH)
        self.value_scale, self.value_offset = shader_value_mapping(tf, field_scale)

    def _texture(self, values=None):
        size = (self.width, self.height)
        if values is None:
            return gpu.types.GPUTexture(size, format="RGBA32F")
        return gpu.types.GPUTexture(size, format="RGBA32F",
                                    data=gpu.types.Buffer("FLOAT", values.size, values.ravel()))

    def composite(self, slab_texture, slice_begin, slice_end, layer_base):
        """Add slices [slice_begin, slice_end) held in slab_texture (layer 0 = layer_base)."""
        src = self.buffers[self.current]
        dst = self.buffers[1 - self.current]
        shader, grid = self.shader, self.grid
        with dst[2].bind():
            gpu.state.viewport_set(0, 0, self.width, self.height)
            gpu.state.blend_set("NONE")
            gpu.state.depth_test_set("NONE")
            shader.bind()
            shader.uniform_sampler("grid", slab_texture)
            shader.uniform_sampler("prev_colour", src[0])
            shader.uniform_sampler("prev_aux", src[1])
            shader.uniform_float("image_res", (float(self.width), float(self.height)))
            shader.uniform_float("tan_xy", (grid.tan_x, grid.tan_y))
            shader.uniform_float("shift_xy", (grid.shift_x, grid.shift_y))
            shader.uniform_float("perspective", 0.0 if grid.ortho else 1.0)
            shader.uniform_sampler("slice_depths", self.depth_tex)
            if self.dvr:   # (uniforms a shader does not use are optimised away)
                shader.uniform_sampler("lut", self.lut)
                shader.uniform_float("unit_length", self.tf.unit_length)
                shader.uniform_float("value_scale", float(self.value_scale))
                shader.uniform_float("value_offset", float(self.value_offset))
            if self.iso_table is not None:
                shader.uniform_sampler("iso_table", self.iso_table)
            if self.weight_scale is not None:
                shader.uniform_float("weight_scale", float(self.weight_scale))
            shader.uniform_int("slice_begin", int(slice_begin))
            shader.uniform_int("slice_end", int(slice_end))
            shader.uniform_int("layer_base", int(layer_base))
            self.batch.draw(shader)
        self.current = 1 - self.current

    def transmittance(self):
        """Transmittance so far, (height, width) bottom-up (for the occlusion map)."""
        return read_pixels(self.buffers[self.current][2], self.width, self.height, 4, slot=1)[..., 1]

    def image(self):
        fb = self.buffers[self.current][2]
        rgba = read_pixels(fb, self.width, self.height, 4, slot=0)
        extra = read_pixels(fb, self.width, self.height, 4, slot=1)
        return Image(rgba[::-1].copy(), extra[::-1, :, 0].copy(), extra[::-1, :, 1].copy())


def raycast(grid_texture, grid, tf, width, height, field_scale, terminate_transmittance=0.0):
    """Image (top-down) of a whole-grid texture as seen through ``tf`` at width x height."""
    caster = SlabRayCaster(grid, tf, width, height, field_scale, terminate_transmittance)
    caster.composite(grid_texture, 0, grid.res_z, 0)
    return caster.image()
