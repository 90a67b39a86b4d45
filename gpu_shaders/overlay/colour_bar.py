"""Draw a colour bar's layout (sph_volume.views.colour_bar) with the gpu module and blf: into
whatever framebuffer is bound (the viewport's, in a POST_PIXEL draw handler), or into a
GPUOffScreen read back as RGBA.

The bar's pixels go in as an RGBA32F texture drawn texel for texel (texelFetch, blending
off), so a float target holds exactly the transfer function's colours; the panel behind,
the tick marks and the text are blended (premultiplied into a cleared target), and lie
outside the bar's rectangle.
"""
from __future__ import annotations

import math
from collections import deque

import blf
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..device.textures import draw_into_offscreen
from ..shaders import overlay_shader

FONT = 0
TEXT_COLOUR = (1.0, 1.0, 1.0, 1.0)
PANEL_COLOUR = (0.0, 0.0, 0.0, 0.5)
UNIT_SQUARE = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
#: Batches and textures kept past their draw: one freed while Vulkan still has its draw
#: queued crashes Blender (as device/textures.py's point lists). A batch per shader; the
#: last few bars' textures.
_BATCHES = {}
_TEXTURES = deque(maxlen=8)


def _font_size(size):
    blf.size(FONT, size)


def text_width(font_size):
    """measure(text) for colour_bar_layout: blf's width of ``text`` at ``font_size``."""
    def measure(text):
        _font_size(font_size)
        return blf.dimensions(FONT, text)[0]
    return measure


def _rect(shader, rect, target_size):
    batch = _BATCHES.get(shader)
    if batch is None:
        batch = _BATCHES[shader] = batch_for_shader(shader, "TRI_STRIP",
                                                    {"corner": UNIT_SQUARE})
    shader.uniform_float("rect", tuple(float(v) for v in rect))
    shader.uniform_float("target_size", tuple(float(v) for v in target_size))
    batch.draw(shader)


def _solid(rect, colour, target_size):
    shader = overlay_shader(False)
    shader.bind()
    shader.uniform_float("colour", colour)
    _rect(shader, rect, target_size)


def _text(text, x, y, size):
    _font_size(size)
    blf.color(FONT, *TEXT_COLOUR)
    blf.position(FONT, x, y, 0.0)
    blf.draw(FONT, text)


def draw_colour_bar(layout, pixels, offset=(0, 0), target_size=None):
    """Draw ``layout`` with the bar's ``pixels`` (bar_pixels: rows bottom-up) into the bound
    framebuffer, its bottom-left corner at ``offset`` pixels; ``target_size`` (width,
    height) of the viewport (default: the current one). Text goes through the current
    matrix stack, which must map pixels (a POST_PIXEL handler's does)."""
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    rows, cols = layout.bar_rows, layout.bar_cols
    if pixels.shape != (rows, cols, 4):
        raise ValueError(f"pixels must have shape {(rows, cols, 4)}, got {pixels.shape}")
    size = target_size or tuple(gpu.state.viewport_get()[2:])
    ox, oy = offset
    x0, y0, x1, y1 = layout.bar
    flat = pixels.ravel()
    texture = gpu.types.GPUTexture((cols, rows), format="RGBA32F",
                                   data=gpu.types.Buffer("FLOAT", flat.size, flat))
    _TEXTURES.append(texture)
    saved = gpu.state.blend_get()
    try:
        gpu.state.blend_set("ALPHA")
        _solid((ox, oy, ox + layout.width, oy + layout.height), PANEL_COLOUR, size)
        for tick in layout.ticks:   # a pixel-high mark in the row the value falls in
            y = oy + min(math.floor(tick.y), y1 - 1)
            _solid((ox + x1, y, ox + x1 + layout.tick_length, y + 1), TEXT_COLOUR, size)
        gpu.state.blend_set("NONE")   # the bar's colours as they are
        shader = overlay_shader(True)
        shader.bind()
        shader.uniform_sampler("image", texture)
        _rect(shader, (ox + x0, oy + y0, ox + x1, oy + y1), size)
        gpu.state.blend_set("ALPHA")
        size_px = layout.font_size
        for tick in layout.ticks:   # centred on the mark: the digits' height is ~0.7 em
            _text(tick.label, ox + layout.label_x, oy + tick.y - 0.35 * size_px, size_px)
        for text, (x, y) in ((layout.title, layout.title_xy), (layout.time, layout.time_xy)):
            if text:
                _text(text, ox + x, oy + y, size_px)
    finally:
        gpu.state.blend_set(saved)


def render_colour_bar(layout, pixels):
    """The colour bar drawn into a float offscreen of the layout's size and read back:
    (height, width, 4) float32 premultiplied RGBA, rows bottom-up (as the layout's y)."""
    w, h = layout.width, layout.height
    image, _ = draw_into_offscreen(w, h, lambda: draw_colour_bar(layout, pixels, (0, 0),
                                                                  (w, h)))
    return image
