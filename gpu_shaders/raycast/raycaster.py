"""GPU ray casting of the perspective grid, slab by slab, into RGBA + depth + transmittance
(and, when asked, each dataset's column density).

Two sets of 2D float textures ping-pong: each slab reads the colour, depth, transmittance
(and column sums) accumulated so far and writes the sum with its own slices."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import gpu
import numpy as np

from ...sph_volume.reference import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE, Image
from ...sph_volume.plan.splatting import TEX_WIDTH

from ..shaders import bind_view, raycast_shader
from ..device.textures import (data_texture, drawing, lut_rows_texture, lut_texture, read_pixels,
                       slice_depth_texture, table_texture, unit_quad)


def shader_value_mapping(tf, field_scale):
    """(scale, offset) with t = scale * log2(v_grid) + offset (log) or scale * v_grid + offset,
    where v_grid = v / field_scale is what the grid texture holds."""
    scale, offset = tf.scale_offset
    if tf.scaling == "log":
        return scale / np.log2(10.0), offset + scale * np.log10(field_scale)
    return scale * field_scale, offset


#: What a stop depth of "no surface" becomes in the float32 texture (beyond any grid).
FAR_AWAY = 1e30


@dataclass
class Shading:
    """How the ray caster sees one dataset's grid: its transfer function, the grid's field
    scale, and the Shepard weight scale (None: the plain SPH sum)."""

    tf: object
    field_scale: float
    weight_scale: Optional[float] = None

    def params(self):
        """Texels 2d, 2d + 1 of layer_params: (value scale, offset, 1 / unit_length, weight
        scale or 0), (table length, log scaling, table starts transparent, 0)."""
        scale, offset = shader_value_mapping(self.tf, self.field_scale)
        return [(scale, offset, 1.0 / self.tf.unit_length, self.weight_scale or 0.0),
                (len(self.tf.lut), self.tf.scaling == "log", self.tf.lut[0, 3] == 0.0, 0.0)]


class SlabRayCaster:
    """Composites slabs into the image. ``shadings``: one Shading per dataset sharing the slices
    (texture layer d * layer_stride + k - layer_base); ``iso`` = (values, RGBA colours) of
    iso-surfaces in true field units (one dataset only), ``dvr`` whether the volume itself
    is drawn; ``stop_depth`` (height, width) top-down view depths where rays end (inf: no
    surface); ``column_density`` adds each dataset's field x length along the ray;
    ``ranges`` = (tile, (tiles_y, tiles_x, 2) bottom-up (first, stop) slices): each ray
    loops only over its tile's slices (where values elsewhere add nothing);
    ``preintegrate`` integrates each table over the half slices (the field linear between
    slice centres): the slab texture must then hold a ghost slice on each side; with
    ``depth_moments`` each slice's profile is its own, from the grid's depth moment
    (reference.MOMENT_CHANNEL), and no ghost is read."""

    def __init__(self, grid, shadings, width, height, terminate_transmittance=0.0, dvr=True,
                 iso=((), ()), stop_depth=None, column_density=False, ranges=None,
                 preintegrate=False, depth_moments=False):
        self.grid, self.width, self.height = grid, int(width), int(height)
        self.shadings, self.dvr, self.columns = list(shadings), dvr, bool(column_density)
        same_res = (grid.res_x, grid.res_y) == (self.width, self.height)
        iso_values, iso_colours = iso
        self.shader = raycast_shader(same_res, BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE,
                                     terminate_transmittance, dvr, len(iso_values),
                                     n_layers=len(self.shadings), stop_depth=stop_depth is not None,
                                     column=self.columns,
                                     range_tile=ranges[0] if ranges is not None else 0,
                                     preintegrate=preintegrate, depth_moments=depth_moments)
        self.integrals = None
        if preintegrate and dvr:   # rows 2d, 2d + 1: extinction table, running integrals
            self.integrals = lut_rows_texture([table for look in self.shadings for table in
                                               (look.tf.extinction_table(),
                                                look.tf.integral_table())])
        self.ranges_tex = None
        if ranges is not None:   # exact small integers in float32
            table = np.clip(ranges[1], 0, grid.res_z).astype(np.float32)
            self.ranges_tex = gpu.types.GPUTexture(
                (table.shape[1], table.shape[0]), format="RG32F",
                data=gpu.types.Buffer("FLOAT", table.size, table.ravel()))
        self.iso_table = None
        if len(iso_values):   # texel 2n: (value in grid units, 0, 0, 0); 2n + 1: RGBA
            table = np.zeros((2 * len(iso_values), 4), np.float32)
            table[0::2, 0] = np.asarray(iso_values, np.float64) / self.shadings[0].field_scale
            table[1::2] = iso_colours
            self.iso_table = lut_texture(table)
        self.stop_tex = None
        if stop_depth is not None:   # GPU rows are bottom-up
            self.stop_tex = table_texture(np.minimum(stop_depth[::-1], FAR_AWAY))
        # buffer 0 starts as "nothing yet": no colour, background depth, transmittance 1,
        # no column
        zeros = np.zeros((self.height, self.width, 4), np.float32)
        aux0 = zeros.copy()
        aux0[..., 0], aux0[..., 1] = BACKGROUND_DEPTH, 1.0
        n_targets = 4 if self.columns else 2
        start = [self._texture(zeros), self._texture(aux0)]
        start += [self._texture(zeros) for _ in range(n_targets - 2)]
        spare = [self._texture() for _ in range(n_targets)]
        self.buffers = [(ts, gpu.types.GPUFrameBuffer(color_slots=tuple(ts)))
                        for ts in (start, spare)]
        self.current = 0
        self.batch = unit_quad(self.shader)
        self.lut = lut_rows_texture([look.tf.lut for look in self.shadings])
        self.params = data_texture([row for look in self.shadings for row in look.params()],
                                   TEX_WIDTH)
        self.depth_tex = slice_depth_texture(grid, TEX_WIDTH)

    def _texture(self, values=None):
        size = (self.width, self.height)
        if values is None:
            return gpu.types.GPUTexture(size, format="RGBA32F")
        return gpu.types.GPUTexture(size, format="RGBA32F",
                                    data=gpu.types.Buffer("FLOAT", values.size, values.ravel()))

    def composite(self, slab_texture, slice_begin, slice_end, layer_base, layer_stride=0):
        """Add slices [slice_begin, slice_end) held in slab_texture (dataset d's slice k at
        layer d * layer_stride + k - layer_base)."""
        src, _ = self.buffers[self.current]
        _, dst = self.buffers[1 - self.current]
        shader, grid = self.shader, self.grid
        with drawing(dst, (self.width, self.height), shader):
            shader.uniform_sampler("grid", slab_texture)
            shader.uniform_sampler("prev_colour", src[0])
            shader.uniform_sampler("prev_aux", src[1])
            shader.uniform_float("image_res", (float(self.width), float(self.height)))
            bind_view(shader, grid, skip=("grid_res",))
            shader.uniform_sampler("slice_depths", self.depth_tex)
            shader.uniform_sampler("layer_params", self.params)
            if self.dvr:   # (samplers a shader does not use are optimised away)
                shader.uniform_sampler("lut", self.lut)
            if self.integrals is not None:
                shader.uniform_sampler("tf_integrals", self.integrals)
            if self.iso_table is not None:
                shader.uniform_sampler("iso_table", self.iso_table)
            if self.stop_tex is not None:
                shader.uniform_sampler("stop_depth", self.stop_tex)
            if self.ranges_tex is not None:
                shader.uniform_sampler("slice_ranges", self.ranges_tex)
            if self.columns:
                shader.uniform_sampler("prev_column0", src[2])
                shader.uniform_sampler("prev_column1", src[3])
            shader.uniform_int("slice_begin", int(slice_begin))
            shader.uniform_int("slice_end", int(slice_end))
            shader.uniform_int("layer_base", int(layer_base))
            if len(self.shadings) > 1:
                shader.uniform_int("layer_stride", int(layer_stride))
            self.batch.draw(shader)
        self.current = 1 - self.current

    def _read(self, slot):
        return read_pixels(self.buffers[self.current][1], self.width, self.height, 4, slot=slot)

    def wait(self):
        """Block until every queued draw into the image is done (a 1-pixel read)."""
        read_pixels(self.buffers[self.current][1], 1, 1, 4)

    def aux_texture(self):
        """The current (depth, transmittance, tau) target, for the GPU occlusion map."""
        return self.buffers[self.current][0][1]

    def transmittance(self):
        """Transmittance so far, (height, width) bottom-up (for the occlusion map)."""
        return self._read(1)[..., 1]

    def image(self):
        """The image so far: RGBA, depth and transmittance, top row first."""
        rgba, extra = self._read(0), self._read(1)
        return Image(rgba[::-1].copy(), extra[::-1, :, 0].copy(), extra[::-1, :, 1].copy())

    def column_density(self):
        """(datasets, height, width) float64 top-down: each dataset's field x length along
        the ray, true units (the compensated float32 sum and its correction, scaled)."""
        if not self.columns:
            return None
        out = np.empty((len(self.shadings), self.height, self.width))
        targets = [self._read(2).astype(np.float64), self._read(3).astype(np.float64)]
        for d, look in enumerate(self.shadings):
            pair = targets[d // 2][::-1, :, 2 * (d % 2):2 * (d % 2) + 2]
            out[d] = (pair[..., 0] - pair[..., 1]) * look.field_scale
        return out


def raycast(grid_texture, grid, tf, width, height, field_scale, terminate_transmittance=0.0,
            preintegrate=False, depth_moments=False):
    """Image (top-down) of a whole-grid texture as seen through ``tf`` at width x height.
    The texture holds slices -1 .. res_z, an empty ghost slice at each end (``ghosted``
    makes it), as a slab texture does: pre-integration reads each slice's neighbours.
    ``preintegrate``, ``depth_moments``: as the render that made the grid did."""
    caster = SlabRayCaster(grid, [Shading(tf, field_scale)], width, height, terminate_transmittance,
                           preintegrate=preintegrate, depth_moments=depth_moments)
    caster.composite(grid_texture, 0, grid.res_z, -1)
    return caster.image()


def ghosted(values):
    """Grid values (res_z, ...) with an empty slice before and after: what raycast reads."""
    values = np.asarray(values, dtype=np.float32)
    empty = np.zeros_like(values[:1])
    return np.concatenate([empty, values, empty])
