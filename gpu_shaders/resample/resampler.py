"""GPU resampling: splat (particle, slice) pairs into the resident slab's 2D-array texture.

The slab is a 2D-array texture (one layer per slice), not a 3D texture: a single-layer
attachment of a 2D array is a valid view on OpenGL, Vulkan and Metal, and a per-layer
framebuffer reads back the right layer on all of them (3D-texture layers read layer 0 on
Vulkan). Where the backend's self-test says gl_Layer works (capabilities.py), all pairs of
a slab go out in instanced draws layered into the whole array (layer = slice -
layer_base); elsewhere each slice is drawn into its own single-layer attachment. Either
way the pairs of a slice are drawn in the same order, blended additively (ONE, ONE) in
float32, so both paths give the same sums bit for bit. Particle data is uploaded once per
frame; each slab uploads only its own pair list."""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import NamedTuple

import gpu
import numpy as np

from ...sph_volume.plan import footprint
from . import pixel_tiles_plan as pixel_tiles
from ...sph_volume.plan.splatting import TEX_WIDTH
from ...sph_volume.rows import take_rows

from ..device.capabilities import capabilities
from ..device.profile import device_profile
from .mass_blocks import BlockRule, BlockTargets
from .pixel_tiles import PixelTiles
from ..shaders import TABLE_SHAPE, bind_view, resample_samplers, resample_shader
from ..device.textures import (data_texture, draw_instanced_rows, drawing, layer_framebuffer,
                       neighbour_table_texture, point_list, read_layers, read_pixels,
                       slice_depth_texture, unit_quad)


class GridFormat(NamedTuple):
    """The slab texture's voxels: R the field sum, G the volume-weight sum
    (reference.GRID_CHANNELS), and with the depth moment B (reference.MOMENT_CHANNEL)."""

    name: str
    bytes_per_voxel: int
    channels: int


#: Without and with the depth-moment channel (no three-channel float target is renderable
#: everywhere: the fourth channel stays 0).
GRID_FORMATS = {False: GridFormat("RG32F", 8, 2), True: GridFormat("RGBA32F", 16, 4)}
_CHANNELS = {f.name: f.channels for f in GRID_FORMATS.values()}
#: Layers of a 2D-array texture every backend we meet allows (OpenGL's guaranteed minimum).
MAX_ARRAY_LAYERS = 2048
#: Widest particle box (pixels) whose ray-rule pairs the software profile draws in
#: blocks (gpu_shaders/device/profile.py; wider ones a quad per pair). On the 1M cloud
#: (llvmpipe, defaults) blocks of every size took 1.5x the quads' frame at 512^2, where
#: the particles are twice as wide in pixels as at 256^2; up to 16 pixels they are 0.8x
#: at 256^2 and 0.93x at 512^2 (benchmarks/results/bench_scale_2026-12-24*.md).
RAY_BLOCK_MAX_BOX = 16
#: Pixels of margin around a pair's quad (the box of the rays that meet the support): far
#: above float32 rounding of its corners (1e-5 px at 4096 px), so every pixel centre whose
#: ray can meet the support stays inside, and the image is the same as with a 1-pixel
#: margin (gpu_shaders.render.SPEED.tight_quads off), for fewer fragments. The pixel-mass
#: rule draws every pixel whose area the support reaches: half a pixel more.
QUAD_MARGIN = {**dict.fromkeys(footprint.RAY_RULES, 0.01), footprint.MASS: 0.51}


class RayBoxes(NamedTuple):
    """The ray blocks' boxes of a frame (SlabResampler._ray_block_boxes)."""

    rows: np.ndarray       # (particles, 4) float32: first pixel x, y; width, height
    texture: object        # the rows on the GPU
    sprite_parts: int      # sprites per side that cover the widest box drawn in blocks
    small: np.ndarray      # (particles,) bool: a box small enough for blocks


@dataclass
class PointRules:
    """What the pixel-mass point sprites must respect: the widest point the device draws
    whole, and whether a point whose centre leaves the image is dropped (a hardware GPU
    may; llvmpipe never does, so the tests turn it on to see it)."""

    max_point_size: float | None = None   # None: the device's probed limit
    clip_by_centre: bool = False


POINT_RULES = PointRules()


#: Pixel masses once per particle into an atlas (pixel_tiles.py), fetched by each pair;
#: False: computed by every pair's fragments (the same values; for comparisons).
ATLAS_PIXEL_MASSES = True


#: The footprint tables the pixel-mass rule samples (shaders.resample_samplers names which
#: variant reads which), and how they are made (float64, then rounded).
TABLES = {"line_tables": footprint.line_tables,
          "pixel_cdf": footprint.pixel_cdf_table}
#: Axes each table is interpolated along (textures.neighbour_table_texture's packing).
TABLE_AXES = {"line_tables": 1, "pixel_cdf": 2}


@lru_cache(maxsize=None)
def table_texture(name, kernel):
    """A footprint table's texture, made once per process like the shaders that read it
    (the pixel CDF alone took 3 ms a frame to pack and upload, 2% of a small frame)."""
    return neighbour_table_texture(TABLES[name](kernel), TABLE_AXES[name])


def slab_texture(res_x, res_y, depth, depth_moments=False):
    """A cleared 2D-array texture of ``depth`` layers (one per resident slice), with the
    depth-moment channel where ``depth_moments``."""
    texture = gpu.types.GPUTexture((res_x, res_y), layers=depth,
                                   format=GRID_FORMATS[bool(depth_moments)].name)
    clear(texture)
    return texture


def clear(texture):
    """Zero every layer (a framebuffer clear on Vulkan touches layer 0 only)."""
    texture.clear(format="FLOAT", value=(0.0,) * _CHANNELS[texture.format])


def check_float_blending(caps):
    """Refuse a backend that cannot add float32 values by blending (resampling needs it)."""
    if not caps.float_blending:
        raise RuntimeError(f"this GPU backend ({caps.describe()}) does not add float32 "
                           "values with blending; SPH resampling needs it")


class SlabResampler:
    """The frame's particle textures of one dataset, and the slab texture it splats into:
    its own, or (several datasets in one frame) ``depth`` layers of a shared one from
    ``layer_offset`` on, which the caller clears once per slab. ``depth_moments``: the ray
    rules also write the field's depth moment (the texture must have the channel)."""

    def __init__(self, plan, grid, kernel, depth, layered=None, texture=None, layer_offset=0,
                 tight_quads=True, depth_texture=None, depth_moments=False):
        self.grid = grid
        self.margins = QUAD_MARGIN if tight_quads else dict.fromkeys(QUAD_MARGIN, 1.0)
        self.depth = depth
        caps = capabilities()
        check_float_blending(caps)
        # pixel masses and ray rules as six-slice point-sprite blocks (software) or a quad
        # per pair (gpu_shaders/device/profile.py)
        profile = device_profile()
        self.mass_blocks = profile.pixel_mass_blocks
        # (point sampling draws no ray rule that averages along the ray)
        self.ray_blocks = profile.ray_block_rules if plan.footprint != "point" else ()
        self.layered = caps.layered if layered is None else layered
        self.depth_moments = bool(depth_moments)
        self.texture = texture if texture is not None else slab_texture(
            grid.res_x, grid.res_y, depth, depth_moments)
        self.layer_offset = int(layer_offset)
        self.framebuffer = gpu.types.GPUFrameBuffer(color_slots=(self.texture,)) \
            if self.layered else None
        self._layer_framebuffers = None
        # one shader per footprint rule (compiled once per process)
        self.kernel = kernel
        self.mass_share = plan.mass_share
        self.centre_ray_share = plan.centre_ray_share
        self.view = plan.view
        self.h = plan.view[:, 3].astype(np.float64)
        self.length_factor = plan.weights[:, 3].astype(np.float64)
        self.thickness = np.diff(grid.slice_edges())
        self.footprint = plan.footprint
        self.view_tex = data_texture(plan.view, TEX_WIDTH)
        self.weight_tex = data_texture(plan.shader_weights(), TEX_WIDTH)
        self.pixel_tiles = self._pixel_tiles(plan)
        self.max_point = POINT_RULES.max_point_size or caps.max_point_size
        # a box wider than the widest point is drawn as sprite_parts^2 squares
        self.sprite_parts = 1 if self.pixel_tiles is None else \
            max(1, -(-self.pixel_tiles.widest // int(self.max_point)))
        self._block_targets = None   # the blocks' scratch (mass_blocks.py), on first use
        self._ray_boxes = None       # (rows, texture, sprite parts), on first use
        self._shares = None          # _has_shares, on first use
        self._shaders = {}   # rule -> shader, made on first use
        self._quads = {}     # ray rule -> its instanced quad
        # the grid's slice depths (a frame's ray caster and resamplers share one upload)
        self.depth_tex = depth_texture if depth_texture is not None else \
            slice_depth_texture(grid, TEX_WIDTH)
        self.pairs_drawn = 0

    def resample(self, pairs, layer_base):
        """Clear the texture and splat ``pairs`` (P, 2), sorted by slice, whose slices are
        resident (layer = slice - layer_base)."""
        clear(self.texture)
        return self.draw(pairs, layer_base)

    def draw(self, pairs, layer_base):
        """``resample`` without the clear (the texture shared by several datasets). The
        ray rules first, then the pixel-mass rule (its pairs, or its blocks on the
        software profile), then on the software profile the ray rules' blocks: on the
        layered and the per-slice path every voxel sums in the same order."""
        particle = pairs[:, 0].astype(np.int64)
        drawn = self._drawn_by_rule(pairs, particle)   # once per slab, for either path
        pixel_mass_pairs = drawn.pop(footprint.MASS, None) if self.mass_blocks else None
        ray_block_pairs = self._split_ray_blocks(particle, drawn)
        if self.layered:   # gl_Layer = slice - base lands in this dataset's layers
            self._draw_rules(self.framebuffer, pairs, drawn, layer_base - self.layer_offset)
        else:   # one single-layer attachment per slice that has pairs
            slices = pairs[:, 1].astype(np.int64)
            bounds = np.searchsorted(slices, layer_base + np.arange(self.depth + 1))
            for layer in np.flatnonzero(np.diff(bounds)):
                lo, hi = bounds[layer], bounds[layer + 1]
                self._draw_rules(self.layer_framebuffers()[layer], pairs[lo:hi],
                                 {key: mask[lo:hi] for key, mask in drawn.items()})
        blocks = []
        if pixel_mass_pairs is not None and pixel_mass_pairs.any():
            blocks.append(BlockRule(take_rows(pairs, pixel_mass_pairs),
                                    partial(self._draw_block, footprint.MASS),
                                    self.pixel_tiles.box_rows))
        blocks += [BlockRule(take_rows(pairs, mask), partial(self._draw_block, rule),
                             self._ray_block_boxes().rows, shares_pass=False)
                   for rule, mask in ray_block_pairs.items() if mask.any()]
        if blocks:
            self._blocks().draw(blocks, layer_base, self._slab_target)
        self.pairs_drawn += len(pairs)
        return self.texture

    def _slab_target(self, layer):
        """The framebuffer that draws into slab layer ``layer`` (the layered one routes by
        gl_Layer)."""
        return self.framebuffer if self.layered else self.layer_framebuffers()[layer]

    def _blocks(self):
        """The blocks' scratch, made when a slab first has pairs drawn in blocks."""
        if self._block_targets is None:
            self._block_targets = BlockTargets(self.grid, self.depth, self.layered,
                                               self.layer_offset, self.kernel, self.view_tex,
                                               self.depth_tex, self._table("line_tables"),
                                               GRID_FORMATS[self.depth_moments])
        return self._block_targets

    def _split_ray_blocks(self, particle, drawn):
        """Per ray rule the profile draws in blocks, the pairs of ``drawn`` (rule -> mask;
        ``particle``: each pair's plan index)
        whose particle's box is at most RAY_BLOCK_MAX_BOX pixels wide, taken out of
        ``drawn``: where a quad is a few pixels, its set-up is most of its cost, which
        the blocks share six ways; a wider box's fragments are the cost, and a block
        shades its whole box for every slice where a pair's quad is its slice's part."""
        rules = [rule for rule in footprint.SEGMENT_RULES
                 if rule in self.ray_blocks and rule in drawn]
        if not rules:
            return {}
        small = self._ray_block_boxes().small[particle]
        split = {}
        for rule in rules:
            split[rule] = drawn[rule] & small
            drawn[rule] = drawn[rule] & ~small
        return split

    def _ray_block_boxes(self):
        """The ray blocks' boxes (rows per plan particle: every pixel whose ray can meet
        its support at any depth, the ray rules' margin; zeros without a ray-rule share),
        their texture, the sprites per side that cover the widest drawn in blocks, and
        which particles' boxes are small enough for blocks; made when a slab first has
        ray-rule pairs."""
        if self._ray_boxes is None:
            # (only particles with a ray-rule share have ray-rule pairs)
            rays = np.flatnonzero(self._has_shares()[1])
            first, last = pixel_tiles.support_boxes(take_rows(self.view, rays), self.grid,
                                                    self.kernel.support,
                                                    self.margins[footprint.COLUMN])
            extent = last - first + 1
            small = np.zeros(len(self.view), bool)
            small[rays] = extent.max(axis=1) <= RAY_BLOCK_MAX_BOX
            rows = pixel_tiles.PixelBoxes(rays, first, extent).rows(len(self.view))
            widest = int(extent[small[rays]].max(initial=1))
            parts = max(1, -(-widest // int(self.max_point)))
            self._ray_boxes = RayBoxes(rows, data_texture(rows, TEX_WIDTH), parts, small)
        return self._ray_boxes

    def _shader(self, rule, in_blocks=False):
        """A rule's shader (compiled once per process), looked up when a slab first draws
        with it: its blocks' (``in_blocks``) or its quads'."""
        if (rule, in_blocks) not in self._shaders:
            rays = in_blocks and rule in footprint.SEGMENT_RULES
            blocks = (rule == footprint.MASS and self.mass_blocks) or rays
            self._shaders[rule, in_blocks] = resample_shader(
                self.kernel.glsl_id, self.kernel.support, TEX_WIDTH, self.layered, rule,
                TABLE_SHAPE, self._tiled(rule), blocks and POINT_RULES.clip_by_centre,
                mass_per_pair=rule == footprint.MASS and not self.mass_blocks,
                ray_blocks=rays,
                depth_moment=self.depth_moments and rule in footprint.SEGMENT_RULES)
        return self._shaders[rule, in_blocks]

    def _quad(self, rule):
        """A rule's instanced quad (the software profile's pixel-mass blocks draw point
        lists instead: textures.point_list)."""
        if rule not in self._quads:
            self._quads[rule] = unit_quad(self._shader(rule))
        return self._quads[rule]

    def _drawn_by_rule(self, pairs, particle):
        """Per rule, which of ``pairs`` (``particle``: their plan indices) it draws
        (footprint.pairs_by_variant)."""
        thickness = self.thickness[pairs[:, 1].astype(np.int64)]
        massive, rays = self._has_shares()
        return footprint.rule_masks(
            footprint.ray_rules(self.h[particle], thickness, self.length_factor[particle],
                                self.footprint),
            massive[particle], rays[particle], self.footprint)

    def _has_shares(self):
        """Per plan particle (made once, gathered per pair): whether it has a pixel-mass
        share, and whether it has a ray-rule share."""
        if self._shares is None:
            self._shares = (self.mass_share > 0.0, footprint.ray_rule_shares(
                self.mass_share, self.centre_ray_share) > 0.0)
        return self._shares

    def _pixel_tiles(self, plan):
        """The frame's pixel-mass boxes and atlas (once per frame), or None: no particle
        has pixel masses. The atlas is left out where too many particles would not fit it
        (or ATLAS_PIXEL_MASSES is off): then each pair's fragments compute the values."""
        if self.footprint == "point":
            return None
        boxes = pixel_tiles.pixel_boxes(plan.view, plan.mass_share, self.grid,
                                        self.kernel.support, self.margins[footprint.MASS])
        if boxes is None:
            return None
        layout = pixel_tiles.tile_layout(boxes) if ATLAS_PIXEL_MASSES else None
        return PixelTiles(boxes, layout, len(plan.view), self.view_tex, self.weight_tex,
                          self.grid, self.kernel, self._table)

    def _tiled(self, rule):
        """Whether ``rule`` reads its pixel masses from the frame's atlas."""
        return (rule == footprint.MASS and self.pixel_tiles is not None
                and self.pixel_tiles.layout is not None)

    def _table(self, name):
        return table_texture(name, self.kernel)

    def layer_framebuffers(self):
        """One framebuffer per layer, made once and reused by every slab."""
        if self._layer_framebuffers is None:
            self._layer_framebuffers = [layer_framebuffer(self.texture, self.layer_offset + k)
                                        for k in range(self.depth)]
        return self._layer_framebuffers

    def wait(self):
        """Block until every queued splat into the slab texture is done (a 1-pixel read)."""
        read_pixels(self.framebuffer or self.layer_framebuffers()[0], 1, 1, 2)

    def read_layers(self, first, stop):
        """Layers [first, stop) of the slab texture: (stop - first, res_y, res_x, 2), or
        4 channels with the depth moment."""
        return read_layers(self.layer_framebuffers()[first:stop], self.grid.res_x,
                           self.grid.res_y, GRID_FORMATS[self.depth_moments].channels)

    def _draw_rules(self, framebuffer, pairs, drawn, layer_base=0):
        """Each rule's pairs with its own shader, in a fixed order: every voxel sums its
        contributions in the same order on the layered and the per-slice path."""
        for rule, mask in drawn.items():
            self._draw(framebuffer, take_rows(pairs, mask), rule, layer_base)

    def _draw(self, framebuffer, pairs, rule, layer_base=0):
        """A rule's pairs, one instance each (the pixel-mass rule's on the hardware
        profile: its quads are its particles' boxes)."""
        if len(pairs) == 0:
            return
        shader, batch = self._shader(rule), self._quad(rule)
        with self._bound(framebuffer, shader, rule):
            if rule == footprint.MASS:
                self.pixel_tiles.bind(shader)
            else:
                shader.uniform_float("quad_margin", self.margins[rule])
            if self.layered:   # (per slice, the attachment picks the layer)
                shader.uniform_int("layer_base", int(layer_base))
            self._pair_textures = draw_instanced_rows(batch, shader, "pairs", pairs,
                                                      TEX_WIDTH)

    def _draw_block(self, rule, framebuffer, rows, shares, first, count):
        """``count`` block instances of ``rule`` (pixel masses or a ray rule: a particle in a
        block of slices each, mass_blocks.py) from row ``first`` of ``rows``, their
        texture; ``shares`` the pixel masses' slices' shares in depth (the shares pass's
        two textures); a point sprite each."""
        shader = self._shader(rule, in_blocks=True)
        with self._bound(framebuffer, shader, rule, in_blocks=True):
            if rule == footprint.MASS:
                self.pixel_tiles.bind(shader)
                parts = self.sprite_parts
                for name, texture in zip(("slice_shares", "slice_shares_4_5"), shares):
                    shader.uniform_sampler(name, texture)
            else:
                boxes = self._ray_block_boxes()
                parts = boxes.sprite_parts
                shader.uniform_sampler("ray_boxes", boxes.texture)
            shader.uniform_sampler("pairs", rows)
            shader.uniform_int("first_instance", int(first))
            shader.uniform_int("sprite_parts", parts)
            shader.uniform_float("max_point", float(self.max_point))
            gpu.state.program_point_size_set(True)
            for part in range(parts ** 2):
                shader.uniform_int("sprite_part", part)
                point_list(shader, count).draw_range(shader, elem_start=0, elem_count=count)
            gpu.state.program_point_size_set(False)

    @contextmanager
    def _bound(self, framebuffer, shader, rule, in_blocks=False):
        """``framebuffer`` bound for additive splats with ``shader``, the frame's
        particle, slice and table textures and the view handed to it."""
        tiled = self._tiled(rule)
        per_pair = rule == footprint.MASS and not self.mass_blocks
        rays = in_blocks and rule in footprint.SEGMENT_RULES
        frame_textures = {"particle_view": self.view_tex, "particle_weight": self.weight_tex,
                          "slice_depths": self.depth_tex}
        with drawing(framebuffer, (self.grid.res_x, self.grid.res_y), shader,
                     "ADDITIVE_PREMULT"):
            for name in resample_samplers(rule, tiled, per_pair, rays):
                if name in frame_textures:
                    shader.uniform_sampler(name, frame_textures[name])
                elif name in TABLES:
                    shader.uniform_sampler(name, self._table(name))
            # (from the atlas no ray is traced: the lens shift is in the boxes; a pair's
            # share in depth needs the pixels' size)
            skip = ("shift_xy",) if tiled and per_pair else \
                ("shift_xy", "tan_xy", "perspective") if tiled else ()
            bind_view(shader, self.grid, skip=skip)
            yield
