"""Scene surfaces as seen by the camera: world triangles -> clip coordinates for a depth
rasteriser, and the per-pixel depth at which they stop the volume's rays.

Depth is what Blender's Z pass holds for Cycles and EEVEE alike (measured): the distance
along the view axis, not along the ray. Everything is camera-relative float64 before it is
rounded to float32, so scenes far from the origin keep their digits.
"""
from __future__ import annotations

import numpy as np

from ..reference import BACKGROUND_DEPTH


def clip_coordinates(camera, world_points):
    """(N, 4) float32 homogeneous clip coordinates of world points and (N,) float32 view
    depths, for a rasteriser whose near and far planes are the camera's clip range (what
    Blender clips scene geometry to). Pinhole or orthographic, with lens shift: the window
    of camera.py, x_ndc = (x / g(z) - shift_x) / tan_x, so clip x = (x - shift_x g) / tan_x
    with w = g(z) (z for a pinhole, 1 for an orthographic camera)."""
    view = camera.to_view(np.asarray(world_points, dtype=np.float64).reshape(-1, 3))
    depth = view[:, 2]
    n, f = camera.clip if camera.clip is not None else (camera.near, camera.far)
    g = camera.plane_scale(depth)
    clip = np.empty((len(view), 4), np.float64)
    clip[:, 0] = (view[:, 0] - camera.shift_x * g) / camera.tan_x
    clip[:, 1] = (view[:, 1] - camera.shift_y * g) / camera.tan_y
    if camera.is_ortho:
        clip[:, 2] = (2.0 * depth - (f + n)) / (f - n)
    else:
        clip[:, 2] = (depth * (f + n) - 2.0 * f * n) / (f - n)
    clip[:, 3] = g
    return clip.astype(np.float32), depth.astype(np.float32)


def no_surface(shape):
    """A stop-depth image with no surface anywhere (rays run to the far end)."""
    return np.full(shape, BACKGROUND_DEPTH, np.float64)


def composite_over(volume_rgba, scene_rgba):
    """The volume (premultiplied RGBA, rays stopped at the scene's surfaces) over the scene's
    render (premultiplied RGBA): V + (1 - alpha_V) S. With the volume's alpha = 1 - T of the
    part in front, this is emission in front plus the scene attenuated by that part."""
    v = np.asarray(volume_rgba, np.float64)
    return v + (1.0 - v[..., 3:4]) * np.asarray(scene_rgba, np.float64)
