"""Rasterise the scene's opaque surfaces into a view-depth image: where the volume's rays stop.

One draw of every triangle with the depth test on, into an RGBA32F offscreen cleared to
BACKGROUND_DEPTH; the colour channel holds the interpolated view depth (float32), the depth
buffer only decides which surface is nearest."""
from __future__ import annotations

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..sph_volume.reference import BACKGROUND_DEPTH
from ..sph_volume.scene.occluders import clip_coordinates, no_surface
from .device.context import ensure_gpu_context
from .shaders import scene_depth_shader
from .device.textures import read_pixels


def scene_depth(camera, triangles, width, height):
    """(height, width) float64 top-down view depth of the nearest of ``triangles`` (M, 3, 3)
    world coordinates at each pixel centre; BACKGROUND_DEPTH where none is."""
    triangles = np.asarray(triangles, np.float64).reshape(-1, 3)
    if len(triangles) == 0:
        return no_surface((height, width))
    ensure_gpu_context()
    clip, depth = clip_coordinates(camera, triangles)
    shader = scene_depth_shader()
    batch = batch_for_shader(shader, "TRIS", {"clip": clip, "view_depth": depth})
    offscreen = gpu.types.GPUOffScreen(int(width), int(height), format="RGBA32F")
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(BACKGROUND_DEPTH, 0.0, 0.0, 0.0), depth=1.0)
            gpu.state.viewport_set(0, 0, int(width), int(height))
            gpu.state.blend_set("NONE")
            gpu.state.depth_mask_set(True)
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.face_culling_set("NONE")
            shader.bind()
            batch.draw(shader)
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            pixels = read_pixels(framebuffer, int(width), int(height), 4)
    finally:
        offscreen.free()
    return pixels[::-1, :, 0].astype(np.float64)
