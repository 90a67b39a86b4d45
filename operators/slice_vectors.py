"""Vectors on slice planes: arrows or streamlines of a vector field of the plane's dataset
(sph_volume.views.vectors), drawn on the plane in the 3D viewport (a POST_VIEW handler,
gpu_shaders/overlay/vectors.py) and into the render (render_slice_to_exr's Vectors layer).

The lines are made in the map's pixel coordinates, in the dataset's file space, as the map
is (slice_plane.plane_in_file_space), and cached by the map's key (plane matrix, frame,
settings) plus the vector settings that shape them, so a redraw or a recolour traces
nothing again. The viewport maps them onto the plane's local square [-1, 1]^2 and through
its matrix."""
from collections import deque

import bpy
import numpy as np

from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.views.vectors import (arrows, draw_segments, pixel_to_world, streamlines,
                                        vector_fields)
from . import slice_plane
from .datasets import file_particles
from .handlers import DrawHandler

#: Viewport lines float this fraction of the plane's half side off it, on the viewer's
#: side: lines exactly on the plane's triangles would z-fight with its texture.
LIFT = 1e-3
#: Arrowheads' sides, a fraction of the arrow's length (Arrows.polylines).
HEAD = 0.3

_cache = {}    # plane name -> (key, polylines in map pixels)
errors = {}    # plane name -> why its vectors could not be made (shown by the panel)
computed = {"count": 0}   # vector sets traced (tests check the cache with it)


def _key(plane, frame, shape):
    s = plane.sph_volume_slice
    return (slice_plane.map_key(plane, frame), shape, s.vectors, s.vector_field,
            float(s.vector_spacing))


def _vector_mode(plane):
    return "slice" if plane.sph_volume_slice.mode == "cross_section" else "projection"


def _check_field(plane, particles):
    s = plane.sph_volume_slice
    found = vector_fields(particles)
    if s.vector_field not in found:
        listed = ", ".join(f"{k} ({' '.join(v)})" for k, v in found.items()) or "none"
        slice_plane._fail("vector_field", f"'{s.vector_field}' is not a vector of "
                                          f"{s.dataset.name}'s file; vectors available: {listed}")


def plane_vectors(plane, shape=None, frame=None):
    """(polylines, shape): the plane's arrows or streamlines in pixel coordinates (x, y) of
    its map of ``shape`` (default: the plane's own), [] when its vectors are off. In
    projection (either map) the vector is the density-weighted mean along the line of
    sight, on the cross-section the Shepard-normalised one (as SPLASH draws them). Raises
    SPHVolumeError naming vector_field when the file has no such vector."""
    s = plane.sph_volume_slice
    frame = bpy.context.scene.frame_current if frame is None else frame
    shape = slice_plane.map_shape(plane, shape)
    if s.vectors == "none":
        return [], shape
    key = _key(plane, frame, shape)
    entry = _cache.get(plane.name)
    if entry is not None and entry[0] == key:
        return entry[1], shape
    particles, origin, u, v, shape = slice_plane.plane_in_file_space(plane, shape, frame)
    _check_field(plane, particles)
    args = (particles, origin, u, v, shape, s.vector_field, _vector_mode(plane))
    kernel = slice_plane.linked_dataset(plane).sph_volume.kernel
    if s.vectors == "arrows":   # (at most the map's side: arrows() asks it)
        spacing = min(float(s.vector_spacing), float(min(shape)))
        lines = arrows(*args, spacing_px=spacing, kernel=kernel).polylines(HEAD)
    else:
        lines = streamlines(*args, separation_px=float(s.vector_spacing), kernel=kernel)
    _cache[plane.name] = (key, lines)
    computed["count"] += 1
    return lines, shape


def refresh(plane, frame=None):
    """Make the plane's vectors if they are out of date; an error is kept for the panel."""
    try:
        plane_vectors(plane, frame=frame)
        errors.pop(plane.name, None)
    except (SPHVolumeError, OSError, ValueError) as exc:
        errors[plane.name] = str(exc)


def vector_status(plane):
    """(names of the file's vectors, message for the panel: "" when all is well)."""
    ds = slice_plane.linked_dataset(plane)
    found = vector_fields(file_particles(ds))
    if not found:
        return [], "No vector field in this file (no vx/vy/vz, Bx/By/Bz or <name>_x/_y/_z)"
    s = plane.sph_volume_slice
    if s.vector_field not in found:
        return list(found), f"No vector '{s.vector_field}'; this file has: {', '.join(found)}"
    return list(found), errors.get(plane.name, "") if s.vectors != "none" else ""


def world_lines(plane, lines, shape, eye=None):
    """``lines`` (map pixels of ``shape``) as world points on the plane: pixel_to_world on its
    local square [-1, 1]^2, through its matrix; lifted LIFT of its half side along the
    normal toward ``eye`` (a world point; None: on the plane)."""
    m = np.array(plane.matrix_world, dtype=np.float64)
    offset = np.zeros(3)
    if eye is not None:
        normal = np.cross(m[:3, 0], m[:3, 1])
        normal /= np.linalg.norm(normal)
        side = 1.0 if (np.asarray(eye, dtype=np.float64) - m[:3, 3]) @ normal >= 0 else -1.0
        offset = side * LIFT * np.linalg.norm(m[:3, 0]) * normal
    out = []
    for line in lines:
        local = pixel_to_world(line, (-1.0, -1.0, 0.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), shape)
        out.append(local @ m[:3, :3].T + m[:3, 3] + offset)
    return out


def viewport_lines(scene, eye=None):
    """[(plane name, world polylines, RGBA, width)] of every visible slice plane of ``scene``
    with vectors on, as the POST_VIEW handler draws them (Blender never calls draw handlers
    in background mode). A plane whose vectors fail is left out: the panel says why."""
    drawn = []
    for plane in slice_plane.slice_planes(scene):
        s = plane.sph_volume_slice
        if s.vectors == "none" or not plane.visible_get():
            continue
        try:
            lines, shape = plane_vectors(plane, frame=scene.frame_current)
        except (SPHVolumeError, OSError, ValueError):
            continue
        drawn.append((plane.name, world_lines(plane, lines, shape, eye),
                      tuple(s.vector_colour), float(s.vector_width)))
    return drawn


def vector_layer(plane, shape=None, frame=None):
    """The plane's vectors drawn with draw_segments into a (rows, cols, 4) float32
    premultiplied RGBA image of its map, rows top-down (as EXR stores them); None when off."""
    s = plane.sph_volume_slice
    if s.vectors == "none":
        return None
    lines, shape = plane_vectors(plane, shape, frame)
    rgba = np.zeros(tuple(shape) + (4,), np.float32)
    draw_segments(rgba, lines, tuple(s.vector_colour), float(s.vector_width), premultiplied=True)
    return rgba[::-1]   # pixel y = map row, bottom-up


# -- the viewport handler ------------------------------------------------------------------

_batches = deque(maxlen=16)   # kept past their draw: one freed while Vulkan still has it
                              # queued crashes Blender (as the colour bar's textures)
_batch_of = {}                # plane name -> (key, batch)


def draw_viewport_vectors(scene, eye):
    """Every visible slice plane's vectors drawn on it into the bound framebuffer, with the
    current (view) matrices, depth-tested against what is there; ``eye`` the viewer's world
    point. Returns the names of the planes drawn."""
    import gpu
    from ..gpu_shaders.overlay.vectors import draw_lines, line_batch
    previous = gpu.state.depth_test_get()
    gpu.state.depth_test_set("LESS_EQUAL")
    drawn = []
    try:
        for name, lines, colour, width in viewport_lines(scene, eye):
            # the points move with the plane's matrix (in the vectors' key) and with the
            # viewer's side of it (the lift of any point)
            key = (_cache[name][0], lines[0][0].tobytes() if lines else b"")
            entry = _batch_of.get(name)
            if entry is None or entry[0] != key:
                entry = _batch_of[name] = (key, line_batch(lines))
                _batches.append(entry[1])
            draw_lines(entry[1], colour, width)
            drawn.append(name)
    finally:
        gpu.state.depth_test_set(previous)
    return drawn


def draw_callback():
    """POST_VIEW: the slice planes' vectors in this viewport region."""
    context = bpy.context
    rv3d = context.region_data
    if context.scene is not None and rv3d is not None:
        draw_viewport_vectors(context.scene, np.array(rv3d.view_matrix.inverted().translation))


#: the draw callback in every 3D viewport, while the add-on is registered
drawing = DrawHandler(draw_callback, "POST_VIEW")


def register():
    drawing.add()


def unregister():
    drawing.remove()
    _cache.clear()
    errors.clear()
    _batch_of.clear()


CLASSES = ()
