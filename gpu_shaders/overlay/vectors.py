"""Arrows and streamlines (sph_volume.views.vectors) drawn as lines with Blender's gpu module.

For a viewport draw handler: ``line_batch`` makes the batch once (when the lines change),
``draw_lines`` draws it in the handler::

    lines = line_batch(world_polylines)            # POST_VIEW: 3D points on the plane
    handle = bpy.types.SpaceView3D.draw_handler_add(
        draw_lines, (lines, (1, 1, 1, 1), 1.5), "WINDOW", "POST_VIEW")

Points are 3D world coordinates for POST_VIEW (``sph_volume.views.vectors.pixel_to_world``
puts pixel coordinates on the plane) or 2D region pixels for POST_PIXEL (rows bottom-up, as
the GPU counts them: image pixel (x, y) of a plane whose axis_v points up is region
(x0 + s x, y0 + s y)). The lines are Blender's built-in POLYLINE_UNIFORM_COLOR shader:
``LINES`` of any width, antialiased, on every backend (OpenGL, Vulkan, Metal), where
``gpu.state.line_width_set`` is not.
"""
from __future__ import annotations

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

SHADER = "POLYLINE_UNIFORM_COLOR"


def line_vertices(polylines):
    """(2 S, D) float32: the ends of every segment of ``polylines`` (each (n, 2) or (n, 3),
    all of one D), pairwise as ``LINES`` wants them."""
    pairs = []
    for k, line in enumerate(polylines):
        p = np.asarray(line, dtype=np.float32)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ValueError(f"polylines[{k}] must have shape (n, 2) or (n, 3), got {p.shape}")
        if len(p) >= 2:
            pairs.append(np.stack([p[:-1], p[1:]], axis=1).reshape(-1, p.shape[1]))
    if not pairs:
        return np.zeros((0, 3), np.float32)
    if len({q.shape[1] for q in pairs}) > 1:
        raise ValueError("polylines must all be 2D (region pixels) or all 3D (world)")
    return np.ascontiguousarray(np.concatenate(pairs))


def line_batch(polylines):
    """(shader, batch) of ``polylines`` as ``LINES``, for :func:`draw_lines`; the batch is
    None when there are no segments."""
    shader = gpu.shader.from_builtin(SHADER)
    vertices = line_vertices(polylines)
    if len(vertices) == 0:
        return shader, None
    return shader, batch_for_shader(shader, "LINES", {"pos": vertices})


def draw_lines(lines, colour, width=1.0):
    """Draw ``lines`` (``line_batch``'s pair, or polylines to batch now) in ``colour`` (RGBA,
    straight alpha) ``width`` pixels wide, alpha-blended over the bound framebuffer, with
    the current matrices (a draw handler's, or those a caller loaded)."""
    shader, batch = lines if isinstance(lines, tuple) else line_batch(lines)
    if batch is None:
        return
    colour = tuple(float(c) for c in colour)
    if len(colour) == 3:
        colour += (1.0,)
    _, _, w, h = gpu.state.viewport_get()
    shader.bind()
    shader.uniform_float("color", colour)
    shader.uniform_float("lineWidth", float(width))
    shader.uniform_float("viewportSize", (float(w), float(h)))
    previous = gpu.state.blend_get()
    gpu.state.blend_set("ALPHA")
    try:
        batch.draw(shader)
    finally:
        gpu.state.blend_set(previous)
