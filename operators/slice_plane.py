"""Slice planes: a plane object linked to a dataset shows the dataset's cross-section (or
projection) on itself, as an image texture of its material, and renders it to EXR; and a
1D cut along a line, written to CSV. The maps are sph_volume.views' (exact, float64); this
module maps the plane and the line from world space into the dataset's file space.

The plane is its mesh's local square [-1, 1]^2 (z = 0), as Add Slice Plane makes it: map
row j, column i has its centre at local (-1 + 2 (i + 0.5) / cols, -1 + 2 (j + 0.5) / rows);
the texture's rows are bottom-up (Blender's images), the EXR's top-down.
"""
import os
import time

import bpy
import numpy as np
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.settings import auto_transfer
from ..sph_volume.views import cross_section, line_cut, projection
from ..sph_volume.views.colour_bar import over
from ..sph_volume.write.exr import write_channels
from ..sph_volume.write.png import to_srgb8, write_png
from .api import render_settings
from .datasets import dataset_particles, file_particles, object_motion, similarity_parts
from .handlers import add_handlers, remove_handlers

MODES = (("cross_section", "Cross-Section", "The SPH field on the plane"),
         ("projection", "Projection", "The field integrated along the plane's normal, "
                                      "through all the data (column density for density)"),
         ("weighted", "Weighted Projection", "The density-weighted mean of the field along "
                                             "the plane's normal (as SPLASH draws one)"))
VECTORS = (("none", "Off", "No vectors"),
           ("arrows", "Arrows", "Arrows of the in-plane vector on a regular grid"),
           ("streamlines", "Streamlines", "Evenly spaced streamlines of the in-plane vector "
                                          "(Jobard & Lefer, as SPLASH draws them)"))
#: Least seconds between two recomputations while the plane moves (a drag sends many
#: depsgraph updates); the last one is made by a timer once the plane rests.
MIN_INTERVAL = 0.2
#: A fitted log colour range spans at most this many decades below its top.
MAP_DECADES = 4


def _is_dataset(self, obj):
    return obj.sph_volume.is_dataset


class SPHVolumeSlice(bpy.types.PropertyGroup):
    dataset: PointerProperty(type=bpy.types.Object, name="Dataset", poll=_is_dataset,
                             description="The SPH dataset this plane shows a map of")
    mode: EnumProperty(name="Map", items=MODES, default="cross_section")
    field: StringProperty(name="Field", default="",
                          description="Field to map; empty = the dataset's field")
    resolution: IntProperty(name="Resolution", default=128, min=2, max=4096,
                            description="Map columns along the plane's local x; rows follow "
                                        "from the plane's aspect")
    colour_bar: BoolProperty(name="Colour Bar", default=False,
                             description="Draw the map's colour bar, with its units and the "
                                         "snapshot's time, over the 3D viewport")
    vectors: EnumProperty(name="Vectors", items=VECTORS, default="none",
                          description="Draw a vector field of the dataset on the plane, in "
                                      "the viewport and in the render (its own EXR layer)")
    vector_field: StringProperty(name="Vector", default="velocity",
                                 description="The vector field: velocity, B or any <name> "
                                             "the file has as <name>_x/_y/_z")
    vector_spacing: FloatProperty(name="Spacing", default=16.0, min=2.0, max=512.0,
                                  description="Pixels of the plane's map between arrows, "
                                              "or between streamlines")
    vector_colour: FloatVectorProperty(name="Colour", subtype="COLOR", size=4, min=0.0,
                                       max=1.0, default=(1.0, 1.0, 1.0, 1.0))
    vector_width: FloatProperty(name="Width", default=1.5, min=0.5, max=10.0,
                                description="Line width in pixels (of the viewport, and of "
                                            "the map in the render)")


def _fail(name, message):
    raise SPHVolumeError(f"{name}: {message}")


def linked_dataset(plane):
    if plane is None or not hasattr(plane, "sph_volume_slice"):
        _fail("plane", "not an object")
    ds = plane.sph_volume_slice.dataset
    if ds is None or not ds.sph_volume.is_dataset:
        _fail("plane", f"'{plane.name}' is not linked to an SPH dataset")
    return ds


def _file_space(ds, frame):
    """(particles, to_file(points, vector=False)) in which the maps are made: the file's own
    coordinates when the dataset moved by a similarity (as the renders decide), else world.
    Points map through the exact inverse of the object's motion (object_motion): its
    similarity parts R^T / s differ from that by the float32 noise of Blender's matrices,
    ~1e-7."""
    rel = object_motion(ds)
    if similarity_parts(rel) is None:
        return dataset_particles(ds, frame), lambda p, vector=False: np.asarray(p, float)
    inverse = np.linalg.inv(rel)

    def to_file(p, vector=False):
        p = np.asarray(p, dtype=np.float64)
        return p @ inverse[:3, :3].T + (0.0 if vector else inverse[:3, 3])
    return file_particles(ds, frame), to_file


def map_shape(plane, shape=None):
    if shape is not None:
        return tuple(shape)
    m = np.array(plane.matrix_world, dtype=np.float64)[:3, :3]
    aspect = np.linalg.norm(m[:, 1]) / max(np.linalg.norm(m[:, 0]), 1e-300)
    cols = plane.sph_volume_slice.resolution
    return max(1, int(round(cols * aspect))), cols


def orthogonal(u, v):
    """v made orthogonal to u in float64: Blender's float32 matrices (the plane's, the
    dataset's) leave the plane's sides orthogonal to ~1e-7 only, cross_section asks 1e-9."""
    return v - (v @ u) / (u @ u) * u


def plane_in_file_space(plane, shape=None, frame=None):
    """(particles, origin, axis_u, axis_v, shape) of the plane's map at ``frame``, in the
    space the maps are made in (``_file_space``)."""
    ds = linked_dataset(plane)
    frame = bpy.context.scene.frame_current if frame is None else frame
    particles, to_file = _file_space(ds, frame)
    m = np.array(plane.matrix_world, dtype=np.float64)
    origin = to_file(m[:3, :3] @ (-1.0, -1.0, 0.0) + m[:3, 3])
    u, v = (to_file(2.0 * m[:3, k], vector=True) for k in (0, 1))
    return particles, origin, u, orthogonal(u, v), map_shape(plane, shape)


def slice_map(plane, shape=None, frame=None):
    """(values (rows, cols) float64, field, particles) of the plane's map at ``frame``."""
    ds = linked_dataset(plane)
    s = plane.sph_volume_slice
    particles, origin, u, v, shape = plane_in_file_space(plane, shape, frame)
    field = s.field or ds.sph_volume.field
    args = (particles, origin, u, v, shape, field)
    if s.mode == "cross_section":
        values = cross_section(*args, kernel=ds.sph_volume.kernel)
    else:
        values = projection(*args, weighted=s.mode == "weighted", kernel=ds.sph_volume.kernel)
    return values, field, particles


def map_kind(plane):
    """What the map's values are, for their units: "column" (a projection) or "value"."""
    return "column" if plane.sph_volume_slice.mode == "projection" else "value"


def map_transfer(plane, values, field, particles):
    """The transfer function that colours the map: the dataset's where the map shows its
    field's values, else one fitted to the map (a projection's columns)."""
    ds = linked_dataset(plane)
    s = ds.sph_volume
    if plane.sph_volume_slice.mode != "projection" and field == s.field:
        try:
            return render_settings(ds, particles).transfer
        except SPHVolumeError:   # (iso modes without iso values): fitted below
            pass
    sample = values if plane.sph_volume_slice.mode == "projection" else particles.scalar(field)
    tf = auto_transfer(sample, preset=s.colormap, scaling=s.scaling)
    if tf.scaling == "log" and tf.vmin < tf.vmax * 10.0 ** -MAP_DECADES:
        # a map's edge pixels hold the kernels' last tails (1e-12 of the peak): colours
        # spread over those decades leave the data itself one colour
        tf = auto_transfer(np.clip(sample, tf.vmax * 10.0 ** -MAP_DECADES, None),
                           preset=s.colormap, scaling="log")
    return tf


# -- the texture ---------------------------------------------------------------------------

_cache = {}   # plane name -> key of the map its image shows
shown = {}    # plane name -> (key, transfer function, field, kind) of that map
_last = {"time": 0.0}
computed = {"count": 0}   # maps made (tests check the cache with it)


#: Settings of the plane's vectors (slice_vectors.py): they do not change its map.
VECTOR_SETTINGS = ("vectors", "vector_field", "vector_spacing", "vector_colour", "vector_width")


def map_key(plane, frame):
    """What the plane's map depends on: its matrix, the frame, its and its dataset's
    settings (the vectors' aside)."""
    from .viewport import _property_values
    ds = plane.sph_volume_slice.dataset
    own = tuple(p for p in _property_values(plane.sph_volume_slice)
                if p[0] not in VECTOR_SETTINGS)
    return (tuple(map(tuple, plane.matrix_world)), frame, own,
            None if ds is None else (ds.name, tuple(map(tuple, ds.matrix_world)),
                                     _property_values(ds.sph_volume)))


def plane_image(plane, rows, cols):
    """The plane's float image (made, or remade at a new size)."""
    name = f"SPH Slice {plane.name}"
    image = bpy.data.images.get(name)
    if image is not None and tuple(image.size) != (cols, rows):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, cols, rows, alpha=True, float_buffer=True)
    return image


def update_slice(plane, frame=None, force=False):
    """Remake the plane's texture when its matrix, frame or settings changed since the last
    one (or ``force``); returns whether it did."""
    frame = bpy.context.scene.frame_current if frame is None else frame
    key = map_key(plane, frame)
    if not force and _cache.get(plane.name) == key:
        return False
    values, field, particles = slice_map(plane, frame=frame)
    tf = map_transfer(plane, values, field, particles)
    rgba = map_preview(values, tf)[::-1]   # rows bottom-up: map row j at v = j
    image = plane_image(plane, *values.shape)
    image.pixels.foreach_set(np.ascontiguousarray(rgba).ravel())
    image.update()
    _material(plane, image)
    _cache[plane.name] = key
    shown[plane.name] = (key, tf, field, map_kind(plane))
    computed["count"] += 1
    return True


def _material(plane, image):
    mat = plane.active_material
    if mat is None or mat.get("sph_volume_slice") is None:
        mat = bpy.data.materials.new(f"SPH Slice {plane.name}")
        mat["sph_volume_slice"] = True
        if mat.node_tree is None:   # (4.5; 5.x materials always have their nodes)
            mat.use_nodes = True
        nodes = mat.node_tree.nodes
        nodes.clear()
        tex = nodes.new("ShaderNodeTexImage")
        tex.interpolation = "Closest"   # a map's pixels, not a photograph
        emit = nodes.new("ShaderNodeEmission")
        out = nodes.new("ShaderNodeOutputMaterial")
        mat.node_tree.links.new(tex.outputs["Color"], emit.inputs["Color"])
        mat.node_tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
        plane.data.materials.clear()
        plane.data.materials.append(mat)
    for node in mat.node_tree.nodes:
        if node.bl_idname == "ShaderNodeTexImage" and node.image is not image:
            node.image = image


def slice_planes(scene):
    return [o for o in scene.objects
            if getattr(o, "sph_volume_slice", None) is not None
            and o.sph_volume_slice.dataset is not None]


def update_all(scene, throttle=True):
    """Every slice plane of the scene brought up to date; while updates come faster than
    MIN_INTERVAL (a drag), a timer makes the last one."""
    now = time.monotonic()
    if throttle and now - _last["time"] < MIN_INTERVAL:
        if not bpy.app.timers.is_registered(_deferred):
            bpy.app.timers.register(_deferred, first_interval=MIN_INTERVAL)
        return
    _last["time"] = now
    from . import slice_vectors
    for plane in slice_planes(scene):
        try:
            update_slice(plane, scene.frame_current)
        except (SPHVolumeError, OSError, ValueError):
            continue   # a plane off the data or a missing step: the panel says why
        slice_vectors.refresh(plane, scene.frame_current)


def _deferred():
    if bpy.context.scene is not None:
        update_all(bpy.context.scene, throttle=False)
    return None


# -- scripting -----------------------------------------------------------------------------

def render_slice_to_exr(plane, filepath, shape=None, frame=None, png=False):
    """Write the plane's map to ``filepath``: a float32 channel named after the field (rows
    top-down; values in the file's units); where the map has room for it (at least
    overlay.MIN_HEIGHT rows, wider than the bar), the colour bar's RGBA layer ColourBar.R,
    G, B, A; with the plane's vectors on, their RGBA layer Vectors.R, G, B, A (premultiplied,
    transparent between the lines). ``png``: also the map in its colours with the vectors
    and the bar over it, as 8-bit sRGB beside the EXR (``.png``). Returns {"exr": path,
    "field": name, "colour_bar": bool, "vectors": lines drawn, "png": path or None}."""
    from . import slice_vectors
    values, field, particles = slice_map(plane, shape, frame)
    rows, cols = values.shape
    channels = {field: np.ascontiguousarray(values[::-1], dtype=np.float32)}
    tf = map_transfer(plane, values, field, particles)
    bar = _bar_layer(plane, tf, field, frame, rows, cols)
    vectors = slice_vectors.vector_layer(plane, values.shape, frame)
    for name, layer in (("ColourBar", bar), ("Vectors", vectors)):
        if layer is not None:
            channels.update({f"{name}.{c}": np.ascontiguousarray(layer[..., i])
                             for i, c in enumerate("RGBA")})
    path = bpy.path.abspath(os.fspath(filepath))
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    write_channels(path, channels)
    png_path = None
    if png:
        png_path = os.path.splitext(path)[0] + ".png"
        write_png(png_path, to_srgb8(map_preview(values, tf, (vectors, bar))))
    lines = 0 if vectors is None else len(slice_vectors.plane_vectors(plane, values.shape,
                                                                      frame)[0])
    return {"exr": path, "field": field, "colour_bar": bar is not None, "vectors": lines,
            "png": png_path}


def _bar_layer(plane, tf, field, frame, rows, cols):
    """The map's colour-bar layer ((rows, cols, 4), rows top-down), or None where it has no
    room for one."""
    from . import overlay
    try:
        bar = overlay.colour_bar(linked_dataset(plane), tf, overlay.overlay_height(rows),
                                 field, map_kind(plane), frame)
    except ValueError:   # a map too short for a bar: the values alone
        return None
    if bar[0].width + 8 > cols:   # (it would be cut off at the left)
        return None
    return overlay.colour_bar_image([bar], cols, rows)


def map_preview(values, tf, layers=()):
    """The map in ``tf``'s colours, opaque, with the premultiplied ``layers`` (rows top-down,
    None: none) over it in turn: (rows, cols, 4) premultiplied, rows top-down."""
    rgba = np.ones(values.shape + (4,), np.float32)
    rgba[..., :3] = tf.lookup(tf.normalise(values))[..., :3]
    rgba = rgba[::-1]
    for layer in layers:
        if layer is not None:
            rgba = over(layer, rgba)
    return rgba


def cut_to_csv(obj, start, end, samples, filepath, fields=("density",), frame=None):
    """Write the fields along the world-space segment ``start`` -> ``end`` at ``samples``
    evenly spaced points (both ends included) to CSV: columns distance (world units from
    start), x, y, z (world) and each field (the exact SPH sum, in the file's units).
    Returns the path."""
    if obj is None or not obj.sph_volume.is_dataset:
        _fail("obj", f"{getattr(obj, 'name', obj)!r} is not an SPH dataset")
    frame = bpy.context.scene.frame_current if frame is None else frame
    a, b = (np.asarray(p, dtype=np.float64) for p in (start, end))
    for name, p in (("start", a), ("end", b)):
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            _fail(name, f"must be a finite 3-vector, got {p.tolist()}")
    particles, to_file = _file_space(obj, frame)
    _, _, values = line_cut(particles, to_file(a), to_file(b), samples, tuple(fields),
                            obj.sph_volume.kernel)
    s = np.linspace(0.0, 1.0, int(samples))
    world = a + s[:, None] * (b - a)
    table = np.column_stack([s * np.linalg.norm(b - a), world] + [values[f] for f in fields])
    path = bpy.path.abspath(os.fspath(filepath))
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    np.savetxt(path, table, delimiter=",", fmt="%.17g", comments="",
               header=",".join(("distance", "x", "y", "z") + tuple(fields)))
    return path


# -- the operator and the handlers ---------------------------------------------------------

class SPHVOLUME_OT_add_slice_plane(bpy.types.Operator):
    """Add a plane through the active dataset's centre that shows its cross-section (or
    projection) as a texture; move, rotate and animate it freely"""
    bl_idname = "sph_volume.add_slice_plane"
    bl_label = "Add Slice Plane"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="Map", items=MODES, default="cross_section")

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.sph_volume.is_dataset

    def execute(self, context):
        ds = context.active_object
        plane = add_slice_plane(context, ds, self.mode)
        try:
            update_slice(plane, force=True)
        except (SPHVolumeError, OSError, ValueError) as exc:
            self.report({"WARNING"}, str(exc))
        return {"FINISHED"}


def add_slice_plane(context, ds, mode="cross_section"):
    """A plane object at the dataset's centre, its size the dataset's box, linked to it."""
    mesh = bpy.data.meshes.new(f"{ds.name} slice")
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, corner in zip(uv.data, ((0, 0), (1, 0), (1, 1), (0, 1))):
        loop.uv = corner
    plane = bpy.data.objects.new(f"{ds.name} slice", mesh)
    context.collection.objects.link(plane)
    m = np.array(ds.matrix_world, dtype=np.float64)   # the Empty's cube spans the data's box
    side = max(np.linalg.norm(m[:3, 0]), np.linalg.norm(m[:3, 1]))
    plane.location = m[:3, 3]
    plane.scale = (side, side, side)
    plane.sph_volume_slice.dataset = ds
    plane.sph_volume_slice.mode = mode
    context.view_layer.update()
    return plane


@bpy.app.handlers.persistent
def on_depsgraph_update(scene, depsgraph=None):
    update_all(scene)


@bpy.app.handlers.persistent
def on_frame_change(scene, depsgraph=None):
    update_all(scene, throttle=False)   # playback: every frame shows its own map


class SPHVOLUME_PT_slice(bpy.types.Panel):
    bl_label = "SPH Slice"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and obj.sph_volume_slice.dataset is not None

    def draw(self, context):
        from .slice_vectors import vector_status
        s = context.object.sph_volume_slice
        for name in ("dataset", "mode", "field", "resolution", "colour_bar"):
            self.layout.prop(s, name)
        try:
            names, message = vector_status(context.object)
        except (SPHVolumeError, OSError, ValueError) as exc:
            names, message = [], str(exc)
        col = self.layout.column()
        row = col.row()
        row.prop(s, "vectors")
        # a file without vectors: nothing to choose (but what is on can be turned off)
        row.enabled = bool(names) or s.vectors != "none"
        sub = col.column()
        sub.enabled = bool(names) and s.vectors != "none"
        for name in ("vector_field", "vector_spacing", "vector_colour", "vector_width"):
            sub.prop(s, name)
        if message:
            col.label(text=message, icon="INFO" if not names else "ERROR")


HANDLERS = ((bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
            (bpy.app.handlers.frame_change_post, on_frame_change))


def register():
    bpy.types.Object.sph_volume_slice = PointerProperty(type=SPHVolumeSlice)
    add_handlers(HANDLERS)


def unregister():
    remove_handlers(HANDLERS)
    if bpy.app.timers.is_registered(_deferred):
        bpy.app.timers.unregister(_deferred)
    del bpy.types.Object.sph_volume_slice
    _cache.clear()
    shown.clear()


CLASSES = (SPHVolumeSlice, SPHVOLUME_OT_add_slice_plane, SPHVOLUME_PT_slice)
