"""Small helpers between NumPy arrays and gpu textures (and the traps around them)."""
from __future__ import annotations

from contextlib import contextmanager

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

QUAD_CORNERS = [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]


def unit_quad(shader):
    """A two-triangle strip over [-1, 1]^2 (attribute ``corner``)."""
    return batch_for_shader(shader, "TRI_STRIP", {"corner": QUAD_CORNERS})


@contextmanager
def drawing(framebuffer, size, shader, blend="NONE"):
    """``framebuffer`` bound with a viewport of ``size`` (width, height), ``blend``
    ("ADDITIVE_PREMULT": splats summed in float32), no depth test and ``shader`` bound;
    blending off again after."""
    with framebuffer.bind():
        gpu.state.viewport_set(0, 0, *size)
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set("NONE")
        shader.bind()
        yield
        gpu.state.blend_set("NONE")


#: Point lists made so far, by (shader, vertices): kept, not evicted (one freed while
#: Vulkan still has its draw queued crashes Blender); sizes are powers of two, so a process
#: holds a few, at most twice the largest draw (8 bytes a point).
_POINT_LISTS = {}


def point_list(shader, count):
    """A batch of at least ``count`` points at the origin (attribute ``corner``), for
    ``draw_range(shader, elem_count=count)``: one point sprite per vertex, its row
    gl_VertexID. Not an instanced single point: llvmpipe runs an instanced draw's vertex
    stage once per instance, a lone vertex in its SIMD lanes, and a point list's in
    batches of vertices (the pixel-mass blocks' draws 7.3 -> 3.8 ms on a sub-pixel
    frame)."""
    size = 1 << max(int(count - 1).bit_length(), 10)
    key = (shader, size)
    if key not in _POINT_LISTS:
        _POINT_LISTS[key] = batch_for_shader(shader, "POINTS",
                                             {"corner": np.zeros((size, 2), np.float32)})
    return _POINT_LISTS[key]


def data_texture(rows, tex_width, fmt="RGBA32F"):
    """Pack (N, C) float32 rows into a 2D float texture tex_width wide, row-major."""
    rows = np.asarray(rows, dtype=np.float32)
    channels = {"RGBA32F": 4, "RG32F": 2}[fmt]
    n = max(len(rows), 1)
    height = -(-n // tex_width)
    width = tex_width if height > 1 else n
    packed = np.zeros((height * width, channels), np.float32)
    packed[:len(rows), :rows.shape[1]] = rows[:, :channels]
    buf = gpu.types.Buffer("FLOAT", packed.size, packed.ravel())
    return gpu.types.GPUTexture((width, height), format=fmt, data=buf)


#: Instances per draw of the chunked instanced draws: each draw's rows fit one data texture.
ROWS_PER_DRAW = 1024


def draw_instanced_rows(batch, shader, sampler, rows, tex_width, fmt="RG32F"):
    """One instance per row of ``rows``, in draws of tex_width x ROWS_PER_DRAW rows, each
    draw's rows uploaded as the data texture ``sampler``. Returns the textures: keep them
    until the draws are done (one freed while Vulkan still has its draw queued crashes
    Blender)."""
    textures = []
    per_draw = tex_width * ROWS_PER_DRAW
    for start in range(0, len(rows), per_draw):
        chunk = rows[start:start + per_draw]
        textures.append(data_texture(chunk, tex_width, fmt=fmt))
        shader.uniform_sampler(sampler, textures[-1])
        batch.draw_instanced(shader, instance_count=len(chunk))
    return textures


def table_texture(table):
    """A (rows, columns) float64 table as an R32F 2D texture, columns wide (texelFetch only)."""
    table = np.ascontiguousarray(np.atleast_2d(table), dtype=np.float32)
    rows, cols = table.shape
    return gpu.types.GPUTexture((cols, rows), format="R32F",
                                data=gpu.types.Buffer("FLOAT", table.size, table.ravel()))


def neighbour_table_texture(table, axes=2):
    """A (rows, columns) float64 table, each texel holding its interpolation neighbours:
    axes 1, RG32F (T[j, i], T[j, i + 1]); axes 2, RGBA32F (T[j, i], T[j, i + 1],
    T[j + 1, i], T[j + 1, i + 1]), the last column and row repeated. A linear or
    bilinear lookup is then one texel fetch instead of two or four (the same float32
    values, the same sums): on llvmpipe texel fetches are most of a table lookup's cost."""
    t = np.ascontiguousarray(np.atleast_2d(table), dtype=np.float32)
    right = np.concatenate([t[:, 1:], t[:, -1:]], axis=1)
    parts = [t, right]
    if axes == 2:
        parts += [np.concatenate([p[1:], p[-1:]], axis=0) for p in (t, right)]
    packed = np.ascontiguousarray(np.stack(parts, axis=-1))
    rows, cols = t.shape
    return gpu.types.GPUTexture((cols, rows), format="RGBA32F" if axes == 2 else "RG32F",
                                data=gpu.types.Buffer("FLOAT", packed.size, packed.ravel()))


def slice_depth_texture(grid, tex_width):
    """Per slice k = -1 .. res_z (one ghost each side, for gradients at the ends), at texel
    index k + 1: front, centre and back depth and the thickness, computed in float64 and only
    then rounded (float32 exp on the GPU put voxel centres 1-4 ulp of depth off)."""
    k = np.arange(-1, grid.res_z + 1, dtype=np.float64)
    front, back = grid.depth(k), grid.depth(k + 1.0)
    rows = np.column_stack([front, grid.depth(k + 0.5), back, back - front])
    return data_texture(rows, tex_width)


def lut_texture(lut):
    """A 1D RGBA32F texture of a transfer function's table (entries, 4)."""
    lut = np.ascontiguousarray(lut, dtype=np.float32)
    return gpu.types.GPUTexture(len(lut), format="RGBA32F",
                                data=gpu.types.Buffer("FLOAT", lut.size, lut.ravel()))


def lut_rows_texture(luts):
    """Transfer tables (each (n_i, 4)) as the rows of one RGBA32F 2D texture, as wide as the
    longest (shorter rows padded with their last entry; each dataset's own length is passed
    beside it)."""
    size = max(len(lut) for lut in luts)
    rows = np.empty((len(luts), size, 4), np.float32)
    for row, lut in zip(rows, luts):
        row[:len(lut)], row[len(lut):] = lut, lut[-1]
    return gpu.types.GPUTexture((size, len(luts)), format="RGBA32F",
                                data=gpu.types.Buffer("FLOAT", rows.size, rows.ravel()))


def array_texture(values, fmt="RG32F"):
    """A 2D-array texture holding ``values`` (layers, height, width, channels) float32."""
    values = np.ascontiguousarray(values, dtype=np.float32)
    layers, height, width = values.shape[:3]
    flat = values.ravel()
    return gpu.types.GPUTexture((width, height), layers=layers, format=fmt,
                                data=gpu.types.Buffer("FLOAT", flat.size, flat))


def layer_framebuffer(texture, layer):
    """A framebuffer whose colour slot is one layer of a 2D-array texture (or whose slots
    are that layer of each of a list of them, in order).

    (Of a 2D array, not a 3D texture: on Vulkan, read_color of a 3D-texture layer reads
    layer 0, and such single-layer views are not valid on strict drivers.)

    bpy 4.5 reads the attachment dict's "texture" and "layer" values swapped (measured:
    {"texture": tex, "layer": k} raises TypeError there); try the documented form first."""
    textures = texture if isinstance(texture, (list, tuple)) else [texture]

    def slots(texture_key, layer_key):
        dicts = tuple({texture_key: t, layer_key: layer} for t in textures)
        return dicts if len(dicts) > 1 else dicts[0]
    try:
        return gpu.types.GPUFrameBuffer(color_slots=slots("texture", "layer"))
    except TypeError:   # bpy 4.5: the two values swapped
        return gpu.types.GPUFrameBuffer(color_slots=slots("layer", "texture"))


def read_layers(framebuffers, width, height, channels):
    """(layers, height, width, channels) float32 of each framebuffer's first slot: one
    read per layer (texture.read() of a 2D array returns layer 0 only), into one array."""
    out = np.empty((len(framebuffers), height, width, channels), np.float32)
    for i, framebuffer in enumerate(framebuffers):
        out[i] = read_pixels(framebuffer, width, height, channels)
    return out


def read_pixels(framebuffer, width, height, channels=4, slot=0):
    """(height, width, channels) float32, bottom-up as the GPU stores rows.

    Reads into our own flat Buffer: np.asarray on the multi-dimensional Buffer that
    read_color returns by default has Fortran strides and scrambles pixels."""
    buf = gpu.types.Buffer("FLOAT", width * height * channels)
    with framebuffer.bind():
        framebuffer.read_color(0, 0, width, height, channels, slot, "FLOAT", data=buf)
    return np.array(buf, dtype=np.float32).reshape(height, width, channels)


def draw_into_offscreen(width, height, draw, view=None, projection=None, depth=None):
    """(pixels, what ``draw()`` returned): ``draw`` run in a cleared RGBA32F offscreen of
    ``width`` x ``height`` (depth cleared to ``depth`` where given) with the model-view
    ``view`` and ``projection`` matrices loaded (mathutils; None: identity, and pixel
    coordinates 0..width, 0..height), read back as (height, width, 4) float32 bottom-up."""
    from mathutils import Matrix
    if projection is None:
        projection = Matrix(((2.0 / width, 0, 0, -1.0), (0, 2.0 / height, 0, -1.0),
                             (0, 0, 1, 0), (0, 0, 0, 1)))
    offscreen = gpu.types.GPUOffScreen(width, height, format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            clear = {} if depth is None else {"depth": depth}
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0), **clear)
            gpu.state.viewport_set(0, 0, width, height)
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_matrix(view if view is not None else Matrix.Identity(4))
                gpu.matrix.load_projection_matrix(projection)
                drawn = draw()
            return read_pixels(framebuffer, width, height), drawn
    finally:
        offscreen.free()
