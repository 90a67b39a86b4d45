"""The scripting API: what the operators do, callable from `blender -b -P script.py` or bpy.

    import bpy
    bpy.ops.sph_volume.import_file(filepath="dump_00000.h5")
    bpy.ops.sph_volume.render_exr(filepath="/tmp/frame.exr")

or, from Python, ``render_to_exr(path, scene, obj)`` below, which returns the timings.
"""
from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Callable, Iterator, Optional, Sequence, Union

import bpy
import numpy as np

from ..gpu_shaders.render import Dataset, render_datasets
from ..sph_volume.frustum.camera import Camera, blender_lens
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.write.exr import write_exr
from ..sph_volume.datasets import camera_in_dataset
from ..sph_volume.reference import BACKGROUND_DEPTH
from ..sph_volume.write.png import to_srgb8, write_png
from ..sph_volume.settings import RenderSettings, auto_transfer, data_extent
from ..sph_volume.transfer import TransferFunction
from .properties import PAIR_BUDGET_UNIT
from .datasets import (create_dataset_object, dataset_objects, dataset_particles,
                       file_particles, object_motion, particle_hierarchy, particles_source,
                       similarity_parts)

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..gpu_shaders.render import RenderResult
    from ..sph_volume.lod.hierarchy import Hierarchy
    from ..sph_volume.particles import Particles


def import_dataset(filepath: str, fmt: Optional[str] = None,
                   context: Optional[bpy.types.Context] = None, name: Optional[str] = None,
                   series: bool = False, start_frame: int = 1, frames_per_step: float = 1.0,
                   mode: str = "hold", options: Optional[dict] = None, up_axis: str = "Z",
                   unit_scale: float = 1.0, timing: str = "numbers") -> bpy.types.Object:
    """Read an SPH file (or, with ``series``, the numbered files beside it as time steps)
    and link one dataset object for it; returns the object. ``options`` go to the reader
    (``particle_radius=``, ``types=``, ...); ``up_axis="Y"`` turns a Y-up file upright,
    ``unit_scale`` scales its lengths; ``timing`` is the series' (see io.series)."""
    return create_dataset_object(context or bpy.context, filepath, fmt, name, series,
                                 start_frame, frames_per_step, mode, options=options,
                                 up_axis=up_axis, unit_scale=unit_scale, timing=timing)


def scene_resolution(scene: bpy.types.Scene) -> tuple[int, int]:
    """(width, height) of the scene's render in pixels: its resolution times its
    resolution percentage, at least 1 each."""
    r = scene.render
    pct = r.resolution_percentage / 100.0
    return max(1, int(r.resolution_x * pct)), max(1, int(r.resolution_y * pct))


def camera_from_scene(scene: bpy.types.Scene, width: int, height: int,
                      depsgraph: Optional[bpy.types.Depsgraph] = None) -> Camera:
    """The scene camera as our Camera (for ``depsgraph``: its evaluated pose at that frame):
    perspective or orthographic, with lens shift and clip range; panoramic ones refused."""
    cam_obj = scene.camera
    if cam_obj is None:
        raise SPHVolumeError("the scene has no camera")
    if depsgraph is not None:
        cam_obj = cam_obj.evaluated_get(depsgraph)
    data = cam_obj.data
    lens = blender_lens(data.type, data.lens, data.ortho_scale, data.sensor_width,
                        data.sensor_height, data.sensor_fit, data.shift_x, data.shift_y,
                        width, height, name=cam_obj.name)
    m = np.array(cam_obj.matrix_world, dtype=np.float64)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
    return Camera(m[:3, 3], rot, near=data.clip_start, far=data.clip_end, **lens)


def render_settings(obj: bpy.types.Object, particles: Particles) -> RenderSettings:
    """RenderSettings from the dataset object's panel settings, with its transfer function
    (fitted to ``particles``' field values when the range is automatic); SPHVolumeError for
    an iso or hybrid mode without a non-zero iso value."""
    s = obj.sph_volume
    values = particles.scalar(s.field)
    extent = data_extent(particles)
    unit = s.unit_length if s.unit_length > 0 else extent / 10.0
    if s.auto_range:
        tf = auto_transfer(values, preset=s.colormap, scaling=s.scaling, unit_length=unit)
    else:
        tf = TransferFunction.preset(s.colormap, s.range_min, s.range_max, s.scaling, unit)
    tf.lut[:, 3] *= s.max_opacity / 0.9      # presets peak at 0.9
    iso = [v for v in s.iso_values if v != 0.0] if s.mode != "dvr" else []
    if s.mode != "dvr" and not iso:
        raise SPHVolumeError(f"'{obj.name}': iso and hybrid modes need at least one non-zero "
                             "iso value")
    return RenderSettings(field=s.field, kernel=s.kernel, grid_scale=s.grid_scale,
                          depth_scale=s.depth_scale, max_slices=s.max_slices,
                          lod_threshold=s.lod_threshold, memory_budget_mb=s.memory_budget_mb,
                          pair_budget=s.pair_budget_millions * PAIR_BUDGET_UNIT,
                          occlusion_transmittance=s.occlusion_transmittance,
                          terminate_transmittance=s.terminate_transmittance,
                          cull_every=s.cull_every, footprint=s.footprint,
                          min_footprint_voxels=s.min_footprint_voxels,
                          normalise=s.normalise, preintegrate=s.preintegrate,
                          mode=s.mode, iso_values=iso,
                          iso_colours=[tuple(s.iso_colour)] * len(iso), transfer=tf)


def find_dataset(scene: bpy.types.Scene,
                 obj: Optional[bpy.types.Object] = None) -> bpy.types.Object:
    """``obj`` when it is a dataset object, else the scene's first dataset object
    (SPHVolumeError when the scene has none)."""
    if obj is not None and obj.sph_volume.is_dataset:
        return obj
    found = dataset_objects(scene)
    if not found:
        raise SPHVolumeError("no SPH dataset in the scene: import one with File > Import")
    return found[0]


def render_objects(scene: bpy.types.Scene,
                   depsgraph: Optional[bpy.types.Depsgraph] = None) -> list[bpy.types.Object]:
    """The dataset objects a render of the scene draws: enabled for render (not
    hide_render) and in the view layer (its collections not excluded), in scene order."""
    find_dataset(scene)   # the clear message when there is none at all
    if depsgraph is not None and depsgraph.scene == scene:
        view_layer = depsgraph.view_layer   # (a companion's depsgraph: the scene's own layer)
    elif bpy.context.scene == scene and bpy.context.view_layer is not None:
        view_layer = bpy.context.view_layer
    else:
        view_layer = scene.view_layers[0]
    found = [o for o in dataset_objects(scene)
             if not o.hide_render and view_layer.objects.get(o.name) is not None]
    if not found:
        raise SPHVolumeError("every SPH dataset in the scene is disabled for render or "
                             "outside the view layer")
    return found


def camera_in_file_space(camera: Camera, rel: np.ndarray) -> Camera:
    """The camera seen from the data: world camera mapped back by the object's similarity
    motion ``rel`` (rotation R, uniform scale s, translation t): x_file = R^T (x - t) / s."""
    return camera_in_dataset(camera, similarity_parts(rel))


def render_dataset(scene: Optional[bpy.types.Scene] = None,
                   obj: Optional[bpy.types.Object] = None, frame: Optional[int] = None,
                   depsgraph: Optional[bpy.types.Depsgraph] = None,
                   stop_depth: Optional[ArrayLike] = None,
                   column_density: bool = False) -> tuple[RenderResult, dict[str, float]]:
    """Render from the scene camera at the scene resolution: (RenderResult, timings).

    ``obj``: that dataset alone; None: every dataset object the render draws
    (``render_objects``) together in one frame (render_datasets: shared slices, mixed in
    depth; the first one's grid, memory and culling settings rule the frame).
    ``frame`` picks the time step of a series (default: the scene's current frame);
    ``depsgraph`` (what a RenderEngine is given) supplies the evaluated camera and object
    poses of that frame, for renders whose frame the window's depsgraph has not evaluated;
    without one, the view layer is updated first (objects moved since, as Blender renders).
    ``stop_depth``: (height, width) top-down camera-space depth (Blender's Z pass) where
    the volume's rays end; ``column_density``: also each dataset's field x length along
    the ray. Depth, stop depth and column densities are in world units.

    A single dataset renders in the file's coordinates whenever the object was only moved,
    rotated or uniformly scaled (the camera is mapped instead of the particles), so the
    cached particles and their LOD hierarchy are reused as they are. Several datasets
    share one grid in the world camera's view: each chooses its level of detail in its
    own file space (camera mapped, cached hierarchy), then only the chosen particles move
    to the world (sph_volume.datasets)."""
    scene = scene or bpy.context.scene
    if depsgraph is None:   # evaluated first, as Blender's render is: a script's moves since
        # the last update (camera.location = ...) count without a view_layer.update() of its own
        in_context = bpy.context.scene == scene and bpy.context.view_layer is not None
        (bpy.context.view_layer if in_context else scene.view_layers[0]).update()
    objs = [find_dataset(scene, obj)] if obj is not None else render_objects(scene, depsgraph)
    frame = scene.frame_current if frame is None else frame
    t0 = time.perf_counter()
    width, height = scene_resolution(scene)
    world_camera = camera_from_scene(scene, width, height, depsgraph)
    posed = [o.evaluated_get(depsgraph) if depsgraph is not None else o for o in objs]
    views = [dataset_view(o, p, world_camera, frame) for o, p in zip(objs, posed)]
    settings = [render_settings(o, view[0]) for o, view in zip(objs, views)]
    t1 = time.perf_counter()
    hierarchies = [dataset_hierarchy(o, view[0], view[2], s)
                   for o, view, s in zip(objs, views, settings)]
    t2 = time.perf_counter()
    if len(objs) == 1:   # the file's own space: nothing moved
        particles, camera, _ = views[0]
        scale = world_scale(posed[0])
        layers = [Dataset(particles, settings[0], hierarchies[0], objs[0].name)]
        stop = None if stop_depth is None else np.asarray(stop_depth, np.float64) / scale
    else:
        camera, scale, stop = world_camera, 1.0, stop_depth
        # similarity moves: file particles (view[0]) with their motion; shears: in world
        layers = [Dataset(view[0], s, h, o.name, file_to_world(p))
                  for o, p, view, s, h in zip(objs, posed, views, settings, hierarchies)]
    result = render_datasets(layers, camera, width, height, stop, column_density)
    note_last_frame(objs, result)
    to_world_units(result, scale)
    timings = {"read": t1 - t0, "hierarchy": t2 - t1, **result.timings}
    return result, timings


def frame_summary(result: RenderResult) -> str:
    """One line for the panel: the frame's pairs, slices and the level of detail used."""
    st = result.stats
    lod = st.get("lod_threshold", 0.0)
    text = (f"Last frame: {st['pairs'] / 1e6:.2f}M pairs, {result.grid.res_z} slices "
            f"(depth {st.get('depth_scale', 1.0):.2f}), LOD {f'{lod:g}' if lod else 'off'}")
    return text + (" (over the pair budget)" if st.get("over_budget") else "")


def note_last_frame(objs: Sequence[bpy.types.Object], result: RenderResult) -> None:
    """Keep frame_summary on each dataset for the panel (not where Blender forbids
    writing data, as in some render contexts: the line is only a hint)."""
    text = frame_summary(result)
    for obj in objs:
        try:
            obj.sph_volume.last_frame = text
        except (AttributeError, RuntimeError):
            pass


def file_to_world(posed: bpy.types.Object) -> Optional[tuple[np.ndarray, float, np.ndarray]]:
    """(R, s, t) of a moved object's similarity motion; None when unmoved or sheared (its
    particles are then in world coordinates as they come)."""
    rel = object_motion(posed)
    return None if np.array_equal(rel, np.eye(4)) else similarity_parts(rel)


def world_scale(posed: bpy.types.Object) -> float:
    """The uniform scale of an object's similarity motion (1 for a shear: rendered in world)."""
    parts = similarity_parts(object_motion(posed))
    return 1.0 if parts is None else float(parts[1])


def to_world_units(result: RenderResult, scale: float) -> None:
    """Depth and column densities of a render made in a file's space, in world lengths."""
    if scale == 1.0:
        return
    depth = result.image.depth
    depth[depth != BACKGROUND_DEPTH] *= scale
    if result.column_density is not None:
        result.column_density *= scale


def dataset_view(obj: bpy.types.Object, posed: bpy.types.Object, camera: Camera,
                 frame: Optional[int]) -> tuple[Particles, Camera, Optional[str]]:
    """(particles, camera, source file or None) for a render of ``obj`` at ``frame`` by a
    world camera; ``posed`` is the object whose matrix_world counts (an evaluated copy).
    A similarity move maps the camera into the file's frame (cached particles, source
    file keys the hierarchy cache); a shear moves the particles instead."""
    rel = object_motion(posed)
    if similarity_parts(rel) is not None:
        return (file_particles(obj, frame), camera_in_file_space(camera, rel),
                particles_source(obj, frame))
    return dataset_particles(posed, frame), camera, None   # sheared: built in memory


def dataset_hierarchy(obj: bpy.types.Object, particles: Particles, source: Optional[str],
                      settings: RenderSettings) -> Optional[Callable[[], Hierarchy]]:
    """The LOD hierarchy for the render, as a function that loads or builds it: the frame
    asks for it only when it is over its pair budget (None when LOD is off)."""
    if settings.lod_threshold <= 0:
        return None
    fmt = obj.sph_volume.format
    return lambda: particle_hierarchy(particles, source, extra={"format": fmt})


def column_channels(result: RenderResult) -> dict[str, np.ndarray]:
    """EXR channels ColumnDensity.<dataset> of a render that integrated them, else none."""
    if result.column_density is None:
        return {}
    return {f"ColumnDensity.{layer.name}": values
            for layer, values in zip(result.datasets, result.column_density)}


def render_to_exr(filepath: Optional[str] = None, scene: Optional[bpy.types.Scene] = None,
                  obj: Optional[bpy.types.Object] = None,
                  png: Optional[bool] = None) -> dict[str, Union[str, float]]:
    """Render and write the EXR (and a PNG preview); returns {stage: seconds, 'exr': path}."""
    scene = scene or bpy.context.scene
    path = bpy.path.abspath(filepath or scene.sph_volume.output_path)
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    result, timings = render_dataset(scene, obj,
                                     column_density=scene.sph_volume.column_density_pass)
    t0 = time.perf_counter()
    bars = overlay.render_layers(result, *scene_resolution(scene))
    write_exr(path, result.image, extra_channels={**column_channels(result), **bars["exr"]})
    out = {"exr": path}
    if scene.sph_volume.write_preview if png is None else png:
        out["png"] = os.path.splitext(path)[0] + ".png"
        rgba = overlay.preview_rgba(result.image.rgba, bars["png"])
        write_png(out["png"], to_srgb8(rgba, background=(0.0, 0.0, 0.0)))
    timings["write"] = time.perf_counter() - t0
    out.update(timings)
    return out


# -- animations ------------------------------------------------------------------------

DEFAULT_FRAME_NAME = "frame_####.exr"


def frame_path(directory_or_pattern: Union[str, os.PathLike], frame: int) -> str:
    """The EXR path of ``frame``: a pattern's last run of '#' becomes the zero-padded frame
    number ("//out/cloud_####.exr" -> ".../cloud_0042.exr"); anything else is a folder that
    gets frame_0042.exr. Blender's "//" (relative to the .blend) is resolved."""
    path = bpy.path.abspath(os.fspath(directory_or_pattern))
    head, name = os.path.split(path)
    if "#" not in name:
        head, name = path, DEFAULT_FRAME_NAME
    end = name.rindex("#") + 1
    start = end
    while start > 0 and name[start - 1] == "#":
        start -= 1
    name = f"{name[:start]}{frame:0{end - start}d}{name[end:]}"
    return os.path.join(head, name)


def iter_render_animation(directory_or_pattern: Union[str, os.PathLike],
                          scene: Optional[bpy.types.Scene] = None,
                          obj: Optional[bpy.types.Object] = None,
                          frame_start: Optional[int] = None, frame_end: Optional[int] = None,
                          skip_existing: bool = True) -> Iterator[dict]:
    """Render frames one at a time; yields {'frame', 'exr', 'skipped', stage timings} after
    each. Each frame is a complete EXR (written to a temporary name, then renamed), so
    stopping between two yields, or an error in a frame, leaves every earlier frame whole.
    The scene's frame is restored when the generator ends or is closed."""
    scene = scene or bpy.context.scene
    if obj is not None:
        obj = find_dataset(scene, obj)
    else:   # every dataset the render draws, together (fails here when there is none)
        render_objects(scene)
    frame_start = scene.frame_start if frame_start is None else int(frame_start)
    frame_end = scene.frame_end if frame_end is None else int(frame_end)
    original = scene.frame_current
    try:
        for frame in range(frame_start, frame_end + 1):
            path = frame_path(directory_or_pattern, frame)
            if skip_existing and os.path.exists(path):
                yield {"frame": frame, "exr": path, "skipped": True}
                continue
            os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
            scene.frame_set(frame)      # poses, frame handlers (the step shown), drivers
            result, timings = render_dataset(
                scene, obj, frame, column_density=scene.sph_volume.column_density_pass)
            t0 = time.perf_counter()
            bars = overlay.render_layers(result, *scene_resolution(scene), frame=frame)
            write_exr(path, result.image,
                      extra_channels={**column_channels(result), **bars["exr"]})
            timings["write"] = time.perf_counter() - t0
            yield {"frame": frame, "exr": path, "skipped": False, **timings}
    finally:
        if scene.frame_current != original:
            scene.frame_set(original)


def render_animation(directory_or_pattern: Union[str, os.PathLike],
                     scene: Optional[bpy.types.Scene] = None,
                     obj: Optional[bpy.types.Object] = None, frame_start: Optional[int] = None,
                     frame_end: Optional[int] = None, skip_existing: bool = True,
                     should_stop: Optional[Callable[[], bool]] = None) -> dict:
    """Render frame_start..frame_end (default: the scene's range) to one EXR per frame
    (RGBA, Z, T); see ``frame_path`` for the names. Frames whose file exists are skipped
    when ``skip_existing``. ``should_stop()`` is asked between frames. Progress goes to the
    window manager's status bar where there is one. Returns {'written': [paths],
    'skipped': [paths], 'stopped': bool, 'frames': [per-frame dicts]}."""
    scene = scene or bpy.context.scene
    start = scene.frame_start if frame_start is None else int(frame_start)
    end = scene.frame_end if frame_end is None else int(frame_end)
    wm = getattr(bpy.context, "window_manager", None)
    out = {"written": [], "skipped": [], "stopped": False, "frames": []}
    if wm is not None:
        wm.progress_begin(0, max(1, end - start + 1))
    frames = iter_render_animation(directory_or_pattern, scene, obj, start, end, skip_existing)
    try:
        for i, info in enumerate(frames):
            out["frames"].append(info)
            out["skipped" if info["skipped"] else "written"].append(info["exr"])
            if wm is not None:
                wm.progress_update(i + 1)
            if should_stop is not None and should_stop():
                out["stopped"] = True
                break
    finally:
        frames.close()
        if wm is not None:
            wm.progress_end()
    return out


from . import overlay  # noqa: E402  (colour bars; it reads render_settings above)
from .bake import bake_openvdb  # noqa: E402,F401  (the scripting API's bake)
# (for scripts that must make the GPU context before they start threads of their own)
from ..gpu_shaders.device.context import ensure_gpu_context  # noqa: E402,F401
from .framing import frame_camera  # noqa: E402,F401  (the scripting API's framing)
from .slice_plane import (add_slice_plane, cut_to_csv,  # noqa: E402,F401  (slices, cuts)
                          render_slice_to_exr)
