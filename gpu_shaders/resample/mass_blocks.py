"""The software profile's block scratch: the pixel-mass rule's and the column rule's
instances draw a block of slices each, one colour target per slice
(gpu_shaders/resample/mass_blocks_plan.py has why), into BLOCK_SLICES 2D-array textures;
then one pass adds them into the slab's layers. Per window of blocks: clear, the shares
pass (pixel masses only: each instance's slices' shares in depth), draw, add."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gpu
import numpy as np

from . import mass_blocks_plan as mass_blocks
from .mass_blocks_plan import BLOCK_SLICES
from ...sph_volume.plan.splatting import TEX_WIDTH

from ..shaders import TABLE_SHAPE, bind_view, mass_add_shader, mass_shares_shader
from ..device.textures import ROWS_PER_DRAW, data_texture, drawing, layer_framebuffer, unit_quad

#: Instances per rows texture (one shares pass and one draw each).
ROWS_PER_TEXTURE = TEX_WIDTH * ROWS_PER_DRAW


@dataclass
class BlockRule:
    """One rule's pairs of a slab to draw in blocks: ``draw_instances(framebuffer, rows,
    shares, first, count)`` draws ``count`` instances from row ``first`` of a rows
    texture (with its shares' two textures, or None without ``shares_pass``: the ray
    rules') into a scratch framebuffer; ``boxes``: the rule's boxes, rows per plan
    particle (pixel_tiles_plan.PixelBoxes.rows): each block's add pass draws only its
    particles' pixels."""

    pairs: np.ndarray
    draw_instances: Callable
    boxes: np.ndarray
    shares_pass: bool = True


class BlockTargets:
    """The scratch of one dataset's slab resampler (``slab_depth`` slices from its
    ``layer_offset`` in the slab texture), the pixel masses' shares pass and the pass that
    adds the scratch into the slab. ``view_tex``, ``depth_tex``, ``line_tables``: the
    resampler's particle, slice-depth and line-table textures; ``grid_format``: the slab's
    (resampler.GRID_FORMATS), which the scratch's voxels are too."""

    def __init__(self, grid, slab_depth, layered, layer_offset, kernel, view_tex,
                 depth_tex, line_tables, grid_format):
        self.grid, self.layered, self.layer_offset = grid, layered, int(layer_offset)
        self.res = (grid.res_x, grid.res_y)
        self.slab_depth = int(slab_depth)
        self.channels = grid_format.channels
        self.window_blocks = mass_blocks.window_blocks(
            slab_depth, self.res[0] * self.res[1] * grid_format.bytes_per_voxel)
        # (made per frame: kept from one render to the next, the render engine's F12
        # and viewport images came out wrong on OpenGL; tests/operators/test_render_engine.py)
        self.textures = [gpu.types.GPUTexture(self.res, layers=self.window_blocks,
                                              format=grid_format.name)
                         for _ in range(BLOCK_SLICES)]
        self._framebuffers = {}   # scratch layer (None: all, layered) -> framebuffer
        self.shader = mass_add_shader(layered)
        self.batch = unit_quad(self.shader)
        self.shares_shader = mass_shares_shader(kernel.support, TEX_WIDTH, TABLE_SHAPE)
        self.shares_batch = unit_quad(self.shares_shader)
        self.share_inputs = {"particle_view": view_tex, "slice_depths": depth_tex,
                             "line_tables": line_tables}
        self._alive = []   # every texture a queued draw reads (freed early, Vulkan crashes)

    def draw(self, rules, layer_base, slab_target):
        """Draw every block rule's pairs of a slab (first resident slice ``layer_base``),
        window by window: each window's scratch is cleared once, every rule's blocks in
        it drawn in ``rules``' order, and the scratch added into the slab once (a clear
        and an add per rule cost 2x the frame at 512^2). ``rules``: BlockRule each;
        ``slab_target(layer)`` is the slab's framebuffer for a layer (relative to the
        slab; the layered one whatever the layer where ``layered``)."""
        windows = {}   # window -> its rules' (rule, rows, instance range), reaches
        span = BLOCK_SLICES * self.window_blocks
        for rule in rules:
            blocks = mass_blocks.mass_blocks(rule.pairs, layer_base)
            rows = blocks.rows(self.window_blocks)
            for (lo, hi), layers, reach in mass_blocks.windows(blocks, self.window_blocks,
                                                               self.slab_depth, rule.boxes):
                draws, reaches = windows.setdefault(layers[0] // span, ([], []))
                draws.append((rule, rows, lo, hi))
                reaches.append((layers, reach))
        self._alive = []
        for window in sorted(windows):
            draws, reaches = windows[window]
            for texture in self.textures:
                texture.clear(format="FLOAT", value=(0.0,) * self.channels)
            for rule, rows, lo, hi in draws:
                self._draw_instances(rule, rows, lo, hi)
            layers, reach = mass_blocks.union_reach(reaches)
            self._add_into_slab(*layers, data_texture(reach, TEX_WIDTH), slab_target)

    def _draw_instances(self, rule, rows, lo, hi):
        """Instances [lo, hi) of ``rows`` of ``rule`` into the scratch, a rows texture
        (and for pixel masses its shares) at a time."""
        for start in range(lo, hi, ROWS_PER_TEXTURE):
            chunk = rows[start:min(start + ROWS_PER_TEXTURE, hi)]
            rows_tex = data_texture(chunk, TEX_WIDTH)
            # (once for every target's draw)
            shares = self._shares(rows_tex) if rule.shares_pass else None
            self._alive += [rows_tex, *(shares or ())]
            for framebuffer, first, count in self._targets(chunk):
                rule.draw_instances(framebuffer, rows_tex, shares, first, count)

    def _shares(self, rows_tex):
        """Each instance's slices' shares in depth (slices 0-3, 4-5 of its block), one
        fragment per row of ``rows_tex``, in two RGBA32F textures of its size."""
        size = (rows_tex.width, rows_tex.height)
        shares = [gpu.types.GPUTexture(size, format="RGBA32F") for _ in range(2)]
        framebuffer = gpu.types.GPUFrameBuffer(color_slots=tuple(shares))
        self._alive.append(framebuffer)
        shader = self.shares_shader
        with drawing(framebuffer, size, shader):
            shader.uniform_sampler("pairs", rows_tex)
            for name, texture in self.share_inputs.items():
                shader.uniform_sampler(name, texture)
            bind_view(shader, self.grid, skip=("shift_xy",))
            self.shares_batch.draw(shader)
        return shares

    def _targets(self, rows):
        """(scratch framebuffer, first row, rows) of ``rows``' draws: all at once with
        gl_Layer, else one per scratch layer."""
        if self.layered:
            yield self._framebuffer(None), 0, len(rows)
            return
        layer = rows[:, 3].astype(np.int64)
        bounds = mass_blocks.run_starts(layer)
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            yield self._framebuffer(int(layer[lo])), int(lo), int(hi - lo)

    def _framebuffer(self, layer):
        if layer not in self._framebuffers:
            self._framebuffers[layer] = (
                gpu.types.GPUFrameBuffer(color_slots=tuple(self.textures)) if layer is None
                else layer_framebuffer(self.textures, layer))
        return self._framebuffers[layer]

    def _add_into_slab(self, first, stop, boxes, slab_target):
        """Add the scratch's slices into slab layers [first, stop) (blend ONE, ONE), each
        block's over its box (``boxes``: a texture, one row per block from the first)."""
        self._alive.append(boxes)
        shader = self.shader
        passes = [(first, stop - first)] if self.layered else \
            [(layer, 1) for layer in range(first, stop)]
        for layer, count in passes:
            with drawing(slab_target(layer), self.res, shader, "ADDITIVE_PREMULT"):
                for slot, texture in enumerate(self.textures):
                    shader.uniform_sampler(f"block_target{slot}", texture)
                shader.uniform_sampler("block_boxes", boxes)
                shader.uniform_float("grid_res", tuple(float(r) for r in self.res))
                shader.uniform_int("first_block", first // BLOCK_SLICES)
                shader.uniform_int("first_layer", layer)
                shader.uniform_int("window_blocks", self.window_blocks)
                if self.layered:
                    shader.uniform_int("layer_offset", self.layer_offset)
                self.batch.draw_instanced(self.shader, instance_count=count)
