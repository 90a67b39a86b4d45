"""Compile the GLSL sources in glsl/ into gpu shaders (cached per set of defines)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import gpu
import numpy as np

from ..sph_volume.plan import footprint
from .resample.mass_blocks_plan import BLOCK_SLICES
from ..sph_volume.plan.splatting import TEX_WIDTH
from ..sph_volume.transfer import MAX_LOG_RISE, MAX_MOMENT_RATIO, MAX_PIECE_TAU, MAX_PIECES

GLSL = Path(__file__).with_name("glsl")


def source(name):
    """The text of one GLSL file, by its path under glsl/ (e.g. "common/kernels.glsl")."""
    return (GLSL / name).read_text()


def sources(*parts):
    """GLSL files of glsl/ (names ending in .glsl) and literal snippets, joined in order."""
    return "".join(source(p) if p.endswith(".glsl") else p for p in parts)


def _defines(info, defines):
    for key, value in defines:
        info.define(key, str(value))


#: The per-instance data textures every resampling variant reads, in sampler slots 0, 1, ...
#: ("pairs" first: the instances' rows); the pixel-mass rule adds its boxes, and with the
#: atlas each tile's place.
DATA_TEXTURES = ("pairs", "particle_view", "particle_weight", "slice_depths")


@lru_cache(maxsize=None)
def resample_shader(kernel_id, support, tex_width, layered, rule=footprint.POINT,
                    table_shape=(1, 1), mass_tiles=False, emulate_point_clipping=False,
                    mass_per_pair=False, ray_blocks=False, depth_moment=False):
    """The splatting shader of one footprint rule (sph_volume/plan/footprint.py); ``layered``
    builds the gl_Layer variant (only where the backend's self-test showed it works:
    Metal's declares no layer output for Python shaders). ``table_shape`` = (line-table
    nodes, pixel-CDF nodes) of the footprint tables. ``mass_tiles`` (pixel-mass rule):
    fetch the pixel masses from the frame's atlas (pixel_tiles.py).
    ``emulate_point_clipping`` (pixel-mass rule, for tests): drop a point sprite whose
    centre is off the image, as a hardware GPU may. ``mass_per_pair`` (pixel-mass rule,
    the hardware profile: gpu_shaders/device/profile.py): an instanced quad per (particle,
    slice) pair straight into the slab, not a point sprite per block of slices.
    ``ray_blocks`` (a rule of footprint.SEGMENT_RULES, the software profile): a point
    sprite per particle and block of slices, like the pixel-mass rule's, not a quad per
    pair. ``depth_moment``: the ray rules also write the field's depth moment into B
    (sph_volume.reference.MOMENT_CHANNEL)."""
    if (mass_tiles or mass_per_pair) and rule != footprint.MASS:
        raise ValueError("only the pixel-mass rule reads the atlas or draws per pair")
    if ray_blocks and rule not in footprint.SEGMENT_RULES:
        raise ValueError("only the rules that average along the ray draw ray blocks")
    mass = rule == footprint.MASS
    # the software profile's point-sprite blocks (a particle in a block of slices each)
    blocks = (mass and not mass_per_pair) or bool(ray_blocks)
    # the rule segment_average integrates along the ray by (0: none in this shader)
    segment = rule if rule in footprint.SEGMENT_RULES else 0
    # the particle and slice as they are (the point rule's fragments and pixel masses
    # computed per fragment; the others read what the vertex shader made of them)
    raw = rule == footprint.POINT or (mass and not mass_tiles)
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, _table_defines(support, table_shape)
             + (("KERNEL", kernel_id), ("TEX_WIDTH", tex_width),
                ("LAYERED", int(bool(layered))), ("RULE", int(rule)), *RULE_DEFINES,
                ("MASS_TILES", int(mass_tiles)), ("MASS_PER_PAIR", int(bool(mass_per_pair))),
                ("EMULATE_POINT_CLIPPING", int(bool(emulate_point_clipping))),
                ("SEGMENT_RULE", int(segment)), ("RAW_PAIR", int(raw)),
                ("RAY_BLOCKS", int(bool(ray_blocks))), ("BLOCK_SLICES", BLOCK_SLICES),
                ("DEPTH_MOMENT", int(bool(depth_moment)))))
    iface = _ray_block_interface() if ray_blocks else \
        _resample_interface(rule, mass_tiles, segment, raw, mass_per_pair)
    _instanced_quad(info, iface, *resample_samplers(rule, mass_tiles, mass_per_pair,
                                                    ray_blocks))
    _view_push_constants(info)
    if not blocks and not mass:   # (the blocks' boxes come from the CPU)
        info.push_constant("FLOAT", "quad_margin")  # pixels around the support's box
    if layered and not blocks:   # (a block instance names its scratch layer)
        info.push_constant("INT", "layer_base")
    if blocks:   # the draw's first row (per scratch layer, without gl_Layer)
        info.push_constant("INT", "first_instance")
        info.push_constant("INT", "sprite_part")     # this draw's square of the box ...
        info.push_constant("INT", "sprite_parts")    # ... of sprite_parts^2 ...
        info.push_constant("FLOAT", "max_point")     # ... max_point pixels wide
    for slot, name in enumerate(_resample_targets(blocks)):
        info.fragment_out(slot, "VEC4", name)
    info.vertex_source(sources("common/texel_of.glsl", "common/view_rays.glsl",
                               *_resample_vertex(mass, blocks)))
    lateral = () if mass_tiles or not mass else (
        edge_nodes_glsl(), "resample/mass_lines.glsl", "resample/pixel_mass.glsl")
    info.fragment_source(sources("common/kernels.glsl", "common/view_rays.glsl",
                                 *(("resample/partial_column.glsl",)
                                   if segment == footprint.COLUMN else ()),
                                 *lateral, "resample/gauss_nodes.glsl",
                                 "resample/resample_frag.glsl"))
    return gpu.shader.create_from_info(info)


def _resample_vertex(mass, blocks):
    """The vertex stage's GLSL files: a point sprite per block instance (the pixel-mass or
    a ray rule's), else a quad per pair (the pixel-mass rule's or a ray rule's)."""
    if blocks:
        return ("resample/block_sprite.glsl",
                "resample/pixel_mass_vert.glsl" if mass else "resample/ray_block_vert.glsl")
    if mass:
        return ("resample/pair_of_instance.glsl", "resample/mass_lines.glsl",
                "resample/pixel_mass_quad_vert.glsl")
    return ("resample/pair_of_instance.glsl", "resample/support_quad.glsl",
            "resample/gauss_nodes.glsl", "resample/resample_vert.glsl")


def resample_samplers(rule, mass_tiles, mass_per_pair=False, ray_blocks=False):
    """The textures a resampling variant reads, in sampler slots 0, 1, ... ("pairs"
    first: the instances' rows). A pixel-mass instance is a particle in a block of
    slices with its slices' shares in depth (mass_shares_shader), or with
    ``mass_per_pair`` a (particle, slice) pair that computes its share itself; and either
    the atlas (``mass_tiles``) or what the fragments compute its pixel masses from. (A
    sampler a shader does not read is optimised away, and binding it then fails: only
    these.) Ray blocks read their particles' boxes too."""
    if ray_blocks:
        return DATA_TEXTURES + ("ray_boxes",)
    if rule != footprint.MASS:
        return DATA_TEXTURES
    own = ("mass_tiles", "pixel_masses") if mass_tiles else \
        ("particle_view", "line_tables", "pixel_cdf")
    shares = ("particle_view", "slice_depths", "line_tables") if mass_per_pair else \
        ("slice_shares", "slice_shares_4_5")
    names = ("pairs", "particle_weight", "mass_boxes") + shares + own
    return tuple(dict.fromkeys(names))   # (each once, in order)


@lru_cache(maxsize=None)
def mass_shares_shader(support, tex_width, table_shape):
    """The pass before the pixel-mass rule's draws: one fragment per instance row (a
    particle in a block of slices) writes each slice's share of the particle's mass in
    depth (two RGBA32F targets, slices 0-3 and 4-5)."""
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, _table_defines(support, table_shape) + (("TEX_WIDTH", tex_width),))
    info.vertex_in(0, "VEC2", "corner")
    for slot, name in enumerate(("pairs", "particle_view", "slice_depths", "line_tables")):
        info.sampler(slot, "FLOAT_2D", name)
    _view_push_constants(info)
    info.fragment_out(0, "VEC4", "shares")
    info.fragment_out(1, "VEC4", "shares_4_5")
    info.vertex_source(source("common/fullscreen_vert.glsl"))
    info.fragment_source(sources("common/texel_of.glsl", "common/view_rays.glsl",
                                 "resample/mass_lines.glsl",
                                 "resample/mass_shares_frag.glsl"))
    return gpu.shader.create_from_info(info)


def _resample_targets(blocks):
    """The fragment outputs: the pixel-mass rule's blocks write a block of slices, one
    target per slice (gpu_shaders/resample/mass_blocks_plan.py); the other variants one
    slice."""
    return tuple(f"block_sum{i}" for i in range(BLOCK_SLICES)) if blocks else ("frag_sum",)


@lru_cache(maxsize=None)
def mass_add_shader(layered):
    """Adds the pixel-mass blocks' scratch (BLOCK_SLICES 2D-array textures) into a slab's
    layers, one instance per layer (gl_Layer where ``layered``)."""
    iface = gpu.types.GPUStageInterfaceInfo("sph_mass_flush_iface")
    iface.flat("INT", "v_layer")
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, (("BLOCK_SLICES", BLOCK_SLICES), ("LAYERED", int(bool(layered))),
                    ("TEX_WIDTH", TEX_WIDTH)))
    info.vertex_in(0, "VEC2", "corner")
    info.vertex_out(iface)
    for slot in range(BLOCK_SLICES):
        info.sampler(slot, "FLOAT_2D_ARRAY", f"block_target{slot}")
    info.sampler(BLOCK_SLICES, "FLOAT_2D", "block_boxes")   # per block: its pixels' box
    info.push_constant("VEC2", "grid_res")
    info.push_constant("INT", "first_block")     # the boxes' first row's block
    info.push_constant("INT", "first_layer")     # from the slab's first resident slice
    info.push_constant("INT", "window_blocks")   # the scratch textures' layers
    if layered:
        info.push_constant("INT", "layer_offset")   # the dataset's first layer
    info.fragment_out(0, "VEC4", "frag_sum")
    info.vertex_source(sources("common/texel_of.glsl", "resample/mass_add_vert.glsl"))
    info.fragment_source(source("resample/mass_add_frag.glsl"))
    return gpu.shader.create_from_info(info)


def _ray_block_interface():
    """The flat values of a ray rule's block (ray_block_vert.glsl) for its fragments."""
    iface = gpu.types.GPUStageInterfaceInfo("sph_ray_block_iface")
    iface.flat("VEC2", "v_weights")
    iface.flat("VEC3", "v_ray_centre")   # the centre's x, y and spread, units of h
    iface.flat("VEC4", "v_faces_0_3")    # the block's faces, depth from the centre
    iface.flat("VEC3", "v_faces_4_6")
    iface.flat("INT", "v_drawn")         # the mask of the block's slices drawn
    iface.flat("VEC4", "v_box")          # the sprite's pixels (first x, y; stop x, y)
    return iface


def _resample_interface(rule, mass_tiles, segment, raw, mass_per_pair=False):
    """The flat values a resampling variant's vertex stage hands its fragments (named by
    its members: two layouts under one name can clash in the backend)."""
    members = (f"{int(rule == footprint.MASS)}{int(bool(mass_tiles))}{segment}{int(raw)}"
               f"{int(bool(mass_per_pair))}")
    iface = gpu.types.GPUStageInterfaceInfo(f"sph_resample_iface_{members}")
    iface.flat("VEC2", "v_weights")
    if rule == footprint.MASS and mass_per_pair:   # the pair's slice's share in depth
        iface.flat("FLOAT", "v_slice_share")
        iface.flat("VEC4", "v_box")
    elif rule == footprint.MASS:   # each slice of the block's share in depth
        iface.flat("VEC4", "v_slice_shares")
        iface.flat("VEC2", "v_slice_shares_45")
        iface.flat("VEC4", "v_box")
    if raw:
        iface.flat("VEC3", "v_centre")
        iface.flat("FLOAT", "v_inv_h")
        if rule == footprint.MASS:
            iface.flat("VEC2", "v_shares")   # pixel-mass and centre-ray shares
        else:
            iface.flat("VEC4", "v_depths")   # front, centre, back, thickness
    if segment:   # segment_average's, in units of h:
        iface.flat("VEC3", "v_ray_centre")    # the centre's x, y and spread
    if segment:   # the slice's faces, depth from the centre (the Gauss rules' nodes are
        # taken from them in the fragment stage, as the ray blocks' are)
        iface.flat("VEC2", "v_faces")
    if mass_tiles:
        iface.flat("VEC2", "v_tile")          # grid pixel -> atlas texel
    return iface


#: The footprint rules' numbers by name, for the GLSL (#if RULE == RULE_MASS ...).
RULE_DEFINES = (("RULE_POINT", footprint.POINT), ("RULE_GAUSS2", footprint.GAUSS2),
                ("RULE_GAUSS3", footprint.GAUSS3), ("RULE_COLUMN", footprint.COLUMN),
                ("RULE_MASS", footprint.MASS))


def _instanced_quad(info, iface, *data_textures):
    """A unit quad per instance (attribute ``corner``), ``iface`` to the fragment stage,
    and the 2D data textures it reads, in sampler slots 0, 1, ..."""
    info.vertex_in(0, "VEC2", "corner")
    info.vertex_out(iface)
    for slot, name in enumerate(data_textures):
        info.sampler(slot, "FLOAT_2D", name)


#: (line-table nodes, pixel-CDF nodes) of the footprint tables.
TABLE_SHAPE = (footprint.CDF_NODES, footprint.PIXEL_NODES)


def bind_view(shader, grid, skip=()):
    """Set _view_push_constants from the grid, but those named in ``skip``: constants a
    shader never reads are optimised away, and setting one then fails."""
    values = {"grid_res": (float(grid.res_x), float(grid.res_y)),
              "tan_xy": (grid.tan_x, grid.tan_y),
              "shift_xy": (grid.shift_x, grid.shift_y),   # the window's centre (lens shift)
              "perspective": 0.0 if grid.ortho else 1.0}
    for name, value in values.items():
        if name not in skip:
            shader.uniform_float(name, value)


def _view_push_constants(info, grid_res=True):
    """The grid's rays (view_rays.glsl); bind_view sets them (skip grid_res without it)."""
    if grid_res:
        info.push_constant("VEC2", "grid_res")
    info.push_constant("VEC2", "tan_xy")
    info.push_constant("VEC2", "shift_xy")     # the window's centre (lens shift)
    info.push_constant("FLOAT", "perspective")  # 1 pinhole, 0 orthographic


def _table_defines(support, table_shape):
    return (("SUPPORT", f"{float(support):.1f}"), ("CDF_NODES", table_shape[0]),
            ("PIXEL_NODES", table_shape[1]), ("EDGE_NODES", footprint.EDGE_NODES))


@lru_cache(maxsize=None)
def pixel_tiles_shader(support, tex_width, table_shape):
    """The pass that writes each pixel-mass particle's values in the pixels of its box
    into its K x K tile of the frame's R32F atlas (gpu_shaders/resample/pixel_tiles_plan.py):
    one quad over each band of equal tiles, each fragment one texel of one particle's
    tile."""
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, _table_defines(support, table_shape) + (("TEX_WIDTH", tex_width),))
    info.vertex_in(0, "VEC2", "corner")
    for slot, name in enumerate(("tile_particles", "mass_boxes", "particle_view",
                                 "particle_weight")):
        info.sampler(slot, "FLOAT_2D", name)
    info.sampler(5, "FLOAT_2D", "line_tables")
    info.sampler(6, "FLOAT_2D", "pixel_cdf")
    _view_push_constants(info)
    info.push_constant("INT", "tile_size")      # K: the band's tiles are K x K texels
    info.push_constant("INT", "tiles_per_row")
    info.push_constant("INT", "first_slot")     # the band's first slot
    info.push_constant("INT", "tile_count")     # the band's slots
    info.push_constant("INT", "first_row")      # the band's first atlas row
    info.fragment_out(0, "VEC4", "frag_mass")
    info.vertex_source(source("common/fullscreen_vert.glsl"))
    info.fragment_source(sources("common/texel_of.glsl", "common/view_rays.glsl",
                                 "resample/mass_lines.glsl",
                                 edge_nodes_glsl(), "resample/pixel_mass.glsl",
                                 "resample/pixel_tiles_frag.glsl"))
    return gpu.shader.create_from_info(info)


def _glsl_floats(name, values):
    return f"const float {name}[{len(values)}] = float[](" \
        + ", ".join(f"{float(v):.9e}" for v in values) + ");\n"


def edge_nodes_glsl():
    """Gauss-Legendre nodes and weights on [-1, 1] for the pixel-mass rule's edge
    correction (footprint.EDGE_NODES; float64 rounded to 9 digits) as GLSL constants."""
    x, w = np.polynomial.legendre.leggauss(footprint.EDGE_NODES)
    return _glsl_floats("EDGE_X", x) + _glsl_floats("EDGE_W", w)


@lru_cache(maxsize=None)
def raycast_shader(same_res, background_depth, depth_transmittance, terminate_transmittance,
                   dvr=True, iso_count=0, ambient=0.3, n_layers=1, stop_depth=False,
                   column=False, range_tile=0, preintegrate=False, depth_moments=False):
    """The slab ray caster of ``n_layers`` datasets sharing the slices (per-dataset value
    mappings and transfer functions come in textures); ``stop_depth`` reads a per-pixel
    view depth to stop at, ``column`` adds the column-density targets; ``range_tile`` > 0
    reads each range_tile x range_tile pixel tile's (first, stop) slice from slice_ranges;
    ``preintegrate`` integrates the tables over linear segments (tf_integrals; DVR), across
    each slice from its neighbours or, with ``depth_moments``, from its own depth moment
    (the grid's B: sph_volume.reference.MOMENT_CHANNEL)."""
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, (("DVR", int(bool(dvr))), ("ISO_COUNT", int(iso_count)),
                    ("AMBIENT", repr(float(ambient))), ("N_LAYERS", int(n_layers)),
                    ("STOP_DEPTH", int(bool(stop_depth))), ("COLUMN", int(bool(column))),
                    ("SAME_RES", int(bool(same_res))),
                    ("RANGES", int(range_tile > 0)), ("RANGE_TILE", max(int(range_tile), 1)),
                    ("PREINTEGRATE", int(bool(preintegrate and dvr))),
                    ("DEPTH_MOMENTS", int(bool(preintegrate and dvr and depth_moments))),
                    ("MAX_LOG_RISE", f"{MAX_LOG_RISE:.9e}"),
                    ("MAX_MOMENT_RATIO", f"{MAX_MOMENT_RATIO:.9e}"),
                    ("MAX_PIECE_TAU", f"{MAX_PIECE_TAU:.9e}"), ("MAX_PIECES", MAX_PIECES),
                    ("TERMINATE_TRANSMITTANCE", repr(float(terminate_transmittance))),
                    ("BACKGROUND_DEPTH", f"{float(background_depth):.1f}"),
                    ("DEPTH_TRANSMITTANCE", repr(float(depth_transmittance))),
                    ("TEX_WIDTH", TEX_WIDTH)))
    info.vertex_in(0, "VEC2", "corner")
    info.sampler(0, "FLOAT_2D_ARRAY", "grid")   # one layer per resident slice and dataset
    info.sampler(2, "FLOAT_2D", "prev_colour")
    info.sampler(3, "FLOAT_2D", "prev_aux")
    info.sampler(5, "FLOAT_2D", "slice_depths")
    info.sampler(6, "FLOAT_2D", "layer_params")
    info.sampler(1, "FLOAT_2D", "lut")          # row d: dataset d's table
    # (an unused sampler is optimised away, and binding it then fails)
    if iso_count:
        info.sampler(4, "FLOAT_1D", "iso_table")
    if stop_depth:
        info.sampler(7, "FLOAT_2D", "stop_depth")
    if column:
        info.sampler(8, "FLOAT_2D", "prev_column0")
        info.sampler(9, "FLOAT_2D", "prev_column1")
    if range_tile:
        info.sampler(10, "FLOAT_2D", "slice_ranges")
    if preintegrate and dvr:
        info.sampler(11, "FLOAT_2D", "tf_integrals")   # rows 2d, 2d + 1: dataset d
    info.push_constant("VEC2", "image_res")   # (its pixels: the grid's may differ)
    _view_push_constants(info, grid_res=False)
    info.push_constant("INT", "slice_begin")
    info.push_constant("INT", "slice_end")
    info.push_constant("INT", "layer_base")
    if n_layers > 1:
        info.push_constant("INT", "layer_stride")
    info.fragment_out(0, "VEC4", "frag_colour")
    info.fragment_out(1, "VEC4", "frag_aux")
    if column:
        info.fragment_out(2, "VEC4", "frag_column0")
        info.fragment_out(3, "VEC4", "frag_column1")
    info.vertex_source(source("common/fullscreen_vert.glsl"))
    info.fragment_source(source("raycast/raycast_frag.glsl"))
    return gpu.shader.create_from_info(info)


@lru_cache(maxsize=None)
def composite_shader():
    """Blends a rendered volume (colour + depth textures) into a viewport framebuffer."""
    iface = gpu.types.GPUStageInterfaceInfo("sph_volume_composite_iface")
    iface.smooth("VEC2", "uv")
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "corner")
    info.vertex_out(iface)
    info.sampler(0, "FLOAT_2D", "image")
    info.sampler(1, "FLOAT_2D", "depth_image")
    info.push_constant("FLOAT", "depth_unit")
    info.push_constant("FLOAT", "p22")
    info.push_constant("FLOAT", "p23")
    info.push_constant("INT", "use_depth")
    info.fragment_out(0, "VEC4", "frag_colour")
    info.depth_write("ANY")
    info.vertex_source(source("raycast/composite_vert.glsl"))
    info.fragment_source(source("raycast/composite_frag.glsl"))
    return gpu.shader.create_from_info(info)


@lru_cache(maxsize=None)
def opacity_tile_shader(tile, stop=False):
    """The occlusion map's reduction of the ray caster's transmittance to one texel per
    ``tile`` x ``tile`` pixels (culling/opacity.py). ``stop``: pixels whose scene surface
    lies in front of the next slab count as opaque (T = 0), read from the ray caster's
    stop-depth texture against the push constant ``front``."""
    info = gpu.types.GPUShaderCreateInfo()
    info.define("TILE", str(int(tile)))
    info.define("STOP", str(int(bool(stop))))
    info.vertex_in(0, "VEC2", "corner")
    info.sampler(0, "FLOAT_2D", "aux_image")
    if stop:
        info.sampler(1, "FLOAT_2D", "stop_depth")
        info.push_constant("FLOAT", "front")
    info.fragment_out(0, "VEC4", "frag_max")
    info.vertex_source(source("common/fullscreen_vert.glsl"))
    info.fragment_source(source("culling/opacity_tile_frag.glsl"))
    return gpu.shader.create_from_info(info)


@lru_cache(maxsize=None)
def scene_depth_shader():
    """The shader that rasterises scene triangles into their view depth (made once)."""
    iface = gpu.types.GPUStageInterfaceInfo("sph_scene_depth_iface")
    iface.smooth("FLOAT", "v_depth")
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC4", "clip")
    info.vertex_in(1, "FLOAT", "view_depth")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_depth")
    info.vertex_source(source("scene/scene_depth_vert.glsl"))
    info.fragment_source(source("scene/scene_depth_frag.glsl"))
    return gpu.shader.create_from_info(info)


@lru_cache(maxsize=None)
def overlay_shader(textured):
    """Draws a pixel rectangle of an overlay (the colour bar): a texture's texels one to one
    (``textured``), or a solid colour."""
    iface = gpu.types.GPUStageInterfaceInfo(f"sph_volume_overlay_iface_{int(textured)}")
    iface.smooth("VEC2", "texel")
    info = gpu.types.GPUShaderCreateInfo()
    _defines(info, (("TEXTURED", int(bool(textured))),))
    info.vertex_in(0, "VEC2", "corner")
    info.vertex_out(iface)
    info.push_constant("VEC4", "rect")
    info.push_constant("VEC2", "target_size")
    if textured:
        info.sampler(0, "FLOAT_2D", "image")
    else:
        info.push_constant("VEC4", "colour")
    info.fragment_out(0, "VEC4", "frag_colour")
    info.vertex_source(source("overlay/overlay_vert.glsl"))
    info.fragment_source(source("overlay/overlay_frag.glsl"))
    return gpu.shader.create_from_info(info)
