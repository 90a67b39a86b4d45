"""Dataset objects: one Empty per SPH file, and the particles it stands for (cached).

Never one Blender vertex per particle: the particles live in NumPy, keyed by file; the Empty
only carries the file path, the render settings and a transform."""
import json
import os
import tempfile

import bpy
import numpy as np

from ..sph_volume.lod.hierarchy import build as build_hierarchy
from ..sph_volume.lod.cache import HierarchyCache
from ..sph_volume.io import read, sniff
from ..sph_volume.io._common import check_file
from ..sph_volume.io.options import inferred_summary
from ..sph_volume.io.series import Series, numbered_pattern
from ..sph_volume.particles import Particles

_cache = {}   # (abs path, format, options JSON, mtime_ns, size) -> Particles
_series = {}  # (source, format, start, frames per step, mode, timing, options) -> Series


def _key(filepath, fmt, options=None):
    path = os.path.abspath(bpy.path.abspath(filepath))
    st = os.stat(check_file(path))   # a ReaderError naming the file, not a raw [Errno 2]
    return (path, fmt, json.dumps(options or {}, sort_keys=True), st.st_mtime_ns, st.st_size)


def load_particles(filepath, fmt=None, options=None):
    """Particles of a file, read once per file version (path, size and mtime) and options.

    The format is resolved first, so an import (format detected) and a later render (format
    stored on the object) share one cache entry."""
    if fmt is None:
        fmt = sniff(os.path.abspath(bpy.path.abspath(filepath)))
    key = _key(filepath, fmt, options)
    if key not in _cache:
        for old in [k for k in _cache if k[:3] == key[:3]]:
            del _cache[old]            # an older version of the same file
        _cache[key] = read(key[0], format=fmt, **(options or {}))
    return _cache[key]


def clear_cache():
    _cache.clear()
    _hierarchies.clear()
    for series in _series.values():
        series.close()
    _series.clear()


def stored_options(settings):
    return json.loads(settings.reader_options) if settings.reader_options else {}


def open_series(settings):
    opts = stored_options(settings)
    key = (os.path.abspath(bpy.path.abspath(settings.series)), settings.format or None,
           settings.start_frame, settings.frames_per_step, settings.series_mode,
           settings.series_timing, json.dumps(opts, sort_keys=True))
    if key not in _series:
        _series[key] = Series(key[0], start_frame=key[2], frames_per_step=key[3], mode=key[4],
                              format=key[1], prefetch=True, timing=key[5], **opts)
    return _series[key]


def axis_matrix(up_axis="Z", unit_scale=1.0):
    """4x4 from the file's axes to Blender's: Y-up files (SPlisHSPlasH, DualSPHysics) turn
    +90 degrees about X so that their +Y becomes Blender's +Z; times the length unit."""
    m = np.eye(4)
    if up_axis == "Y":
        m[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    m[:3, :3] *= float(unit_scale)
    return m


def create_dataset_object(context, filepath, fmt=None, name=None, series=False,
                          start_frame=1, frames_per_step=1.0, mode="hold", options=None,
                          up_axis="Z", unit_scale=1.0, timing="numbers"):
    """Read the file (or the series' first step), then (only if that worked) link one Empty
    that stands for it. With ``series`` the file's numbered siblings are the time steps.
    ``options`` go to the reader; ``up_axis`` and ``unit_scale`` place the data in the
    scene (as the object's transform, so the file's coordinates stay exact)."""
    path = os.path.abspath(bpy.path.abspath(filepath))
    if fmt is None and os.path.isfile(path):
        fmt = sniff(path)   # one cache key for the import and every later read (issue 12)
    options = dict(options or {})
    warnings = []
    if series:
        source = numbered_pattern(filepath) if not os.path.isdir(filepath) else filepath
        steps = Series(source, start_frame=start_frame, frames_per_step=frames_per_step,
                       mode=mode, format=fmt, timing=timing, **options)
        missing = steps.missing_steps()
        warnings += steps.warnings
        particles = steps.read_step(0)
    else:
        particles = load_particles(filepath, fmt, options)
    lo, hi = particles.bounds()
    centre, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-30)
    obj = bpy.data.objects.new(name or os.path.splitext(os.path.basename(filepath))[0], None)
    obj.empty_display_type = "CUBE"
    settings = obj.sph_volume
    settings.is_dataset = True
    settings.filepath = filepath
    settings.format = fmt or particles.attributes.get("format", "")
    settings.reader_options = json.dumps(options, sort_keys=True)
    settings.n_particles = len(particles)
    settings.fields = ",".join(particles.field_names())
    settings.import_info = "\n".join(inferred_summary(particles)
                                     + [f"warning: {w}" for w in warnings])
    if series:
        settings.series = source
        settings.n_steps = len(steps)
        settings.start_frame, settings.frames_per_step = start_frame, frames_per_step
        settings.series_mode = mode
        settings.series_timing = timing
        settings.n_missing = len(missing)
    context.collection.objects.link(obj)
    # matrix_world is only updated on depsgraph evaluation; store the one we just set.
    # A Matrix, not nested lists: bpy reads a nested list as columns, which put the
    # translation in the bottom row and reset the location to the origin.
    # The import matrix leaves out the axis/unit conversion: it is the object's first
    # "move", applied to the particles like any later one (see dataset_particles).
    from mathutils import Matrix
    m0 = np.array(_matrix(centre, half))
    obj.matrix_world = Matrix((axis_matrix(up_axis, unit_scale) @ m0).tolist())
    settings.import_matrix = [v for row in m0.tolist() for v in row]
    return obj


def _matrix(centre, half):
    m = np.diag([half[0], half[1], half[2], 1.0])
    m[:3, 3] = centre
    return m.tolist()


def file_particles(obj, frame=None):
    """The object's particles in the file's own coordinates (cached per file version); for a
    series, the step mapped to ``frame`` (default: the scene's current frame)."""
    s = obj.sph_volume
    if s.series:
        scene_frame = bpy.context.scene.frame_current if frame is None else frame
        return open_series(s).read_frame(scene_frame)
    return load_particles(s.filepath, s.format or None, stored_options(s))


def object_motion(obj):
    """4x4 float64 map from file coordinates to world: the object's moves since import."""
    m0 = np.array(obj.sph_volume.import_matrix, dtype=np.float64).reshape(4, 4)
    rel = np.array(obj.matrix_world, dtype=np.float64) @ np.linalg.inv(m0)
    return np.eye(4) if np.allclose(rel, np.eye(4), rtol=0, atol=1e-6) else rel


def similarity_parts(rel):
    """(rotation, uniform scale, translation) when rel is a rotation times a uniform scale
    plus a translation, else None (shear or non-uniform scale)."""
    lin = rel[:3, :3]
    scale = abs(np.linalg.det(lin)) ** (1.0 / 3.0)
    rot = lin / scale
    if scale > 0 and np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) and np.linalg.det(rot) > 0:
        return rot, scale, rel[:3, 3]
    return None


def dataset_particles(obj, frame=None):
    """The object's particles in world space (the object's moves since import applied)."""
    particles = file_particles(obj, frame)
    rel = object_motion(obj)
    if np.array_equal(rel, np.eye(4)):
        return particles             # untouched: exact file coordinates, no float32 round trip
    lin = rel[:3, :3]
    scale = abs(np.linalg.det(lin)) ** (1.0 / 3.0)
    return Particles(particles.positions @ lin.T + rel[:3, 3], particles.smoothing_length * scale,
                     particles.mass, particles.density / scale ** 3, particles.fields,
                     source=particles.source, attributes=particles.attributes)


_hierarchies = {}   # id(Particles) -> (Particles, Hierarchy): one per file version or step


def hierarchy_cache_dir():
    """Where built hierarchies are kept between sessions: the extension's user folder
    (Blender's place for an extension's own data), or the temp folder outside one."""
    package = __package__.rsplit(".", 1)[0]
    try:
        return bpy.utils.extension_path_user(package, path="hierarchies", create=True)
    except (ValueError, AttributeError):   # not installed as an extension (tests, scripts)
        path = os.path.join(bpy.app.tempdir or tempfile.gettempdir(), "sph_volume_hierarchies")
        os.makedirs(path, exist_ok=True)
        return path


def particle_hierarchy(particles, source_path=None, extra=None):
    """The LOD hierarchy of a cached Particles object: from memory, else from the disk cache
    (memory-mapped; keyed by the file's content and the build settings), else built
    (about 2 s per million particles) and stored."""
    entry = _hierarchies.get(id(particles))
    if entry is None or entry[0] is not particles:
        if len(_hierarchies) > 4:   # a few steps of a series, not the whole series
            _hierarchies.clear()
        if source_path and os.path.isfile(source_path):
            hierarchy, _ = HierarchyCache(hierarchy_cache_dir()).get_or_build(
                source_path, particles=particles, extra=extra)
        else:
            hierarchy = build_hierarchy(particles)
        entry = _hierarchies[id(particles)] = (particles, hierarchy)
    return entry[1]


def particles_source(obj, frame=None):
    """The file the object's particles for ``frame`` come from (a series' step file)."""
    s = obj.sph_volume
    if s.series:
        series = open_series(s)
        frame = bpy.context.scene.frame_current if frame is None else frame
        return os.fspath(series.paths[series.existing_step(series.step_for_frame(frame))])
    return os.path.abspath(bpy.path.abspath(s.filepath))


def dataset_objects(scene):
    return [o for o in scene.objects if o.sph_volume.is_dataset]
