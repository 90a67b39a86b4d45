"""Viewport preview: the volume drawn into perspective 3D viewports from their own view and
projection matrices, composited (premultiplied) over the scene and depth-tested against it.

- ``draw_volume`` draws one dataset for explicit matrices into whatever framebuffer is
  bound (the viewport's in a draw handler, a GPUOffScreen in tests and scripts).
- ``VolumeCache`` redoes only what a change requires: new particles (a new frame's step)
  or a new camera / image size / resampling setting -> resample and ray cast; a new
  transfer function only -> ray cast the kept grid again; nothing new -> the last image.
- The draw handler picks the resolution with sph_volume.frustum.viewport.Refinement (coarse while
  the view moves) and schedules the redraw that refines it once the view settles.

Blender never calls draw handlers in background mode: tests call draw_volume directly.
"""
import dataclasses

import bpy
import gpu
import numpy as np

from ..gpu_shaders.raycast.raycaster import ghosted, raycast
from ..gpu_shaders.render import render
from ..gpu_shaders.resample.resampler import GRID_FORMATS
from ..gpu_shaders.shaders import composite_shader
from ..gpu_shaders.device.textures import array_texture, unit_quad
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.frustum.viewport import Refinement, camera_from_matrices, scaled_size, view_key
from .api import camera_in_file_space, dataset_hierarchy, render_settings
from .handlers import DrawHandler
from .datasets import (dataset_particles, file_particles, object_motion, particles_source,
                       similarity_parts)


#: settings that only the ray cast reads; every other field (of today's RenderSettings or
#: a later one) counts as a resampling setting, which is the safe side
_RAYCAST_ONLY = ("transfer", "terminate_transmittance")


def _frozen(value):
    if isinstance(value, np.ndarray):
        return value.tobytes()
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _camera_key(camera, width, height, settings):
    resampling = tuple((f.name, _frozen(getattr(settings, f.name)))
                       for f in dataclasses.fields(settings) if f.name not in _RAYCAST_ONLY)
    return (camera.position.tobytes(), camera.rotation.tobytes(), camera.fov_y, camera.aspect,
            camera.near, camera.far, int(width), int(height), resampling)


def _property_values(group):
    """Every property of a PropertyGroup as a comparable tuple (arrays as tuples)."""
    values = []
    for prop in group.bl_rna.properties:
        if prop.identifier == "rna_type":
            continue
        value = getattr(group, prop.identifier)
        if prop.type in {"BOOLEAN", "INT", "FLOAT"} and getattr(prop, "array_length", 0):
            value = tuple(value)
        elif prop.type in {"POINTER", "COLLECTION"}:
            value = repr(value)
        values.append((prop.identifier, value))
    return tuple(values)


def _transfer_key(tf, settings):
    return (tf.lut.tobytes(), tf.vmin, tf.vmax, tf.scaling, tf.unit_length,
            settings.terminate_transmittance)


class VolumeCache:
    """The last preview of one dataset in one viewport, and what it was made from.

    ``render_fn`` / ``raycast_fn`` default to the GPU passes (tests count calls through
    them). ``resamples`` and ``raycasts`` count the work done."""

    def __init__(self, render_fn=None, raycast_fn=None):
        self.render_fn = render_fn or render
        self.raycast_fn = raycast_fn or raycast
        self.resamples = 0
        self.raycasts = 0
        self.clear()

    def clear(self):
        self.result = None          # RenderResult of the last resampling
        self._grid_texture = None   # its grid as a 3D texture (for a new ray cast only)
        self.image = None           # sph_volume.reference.Image last produced
        self._particles = None
        self._camera_key = None
        self._transfer_key = None
        self._textures = None       # (image, colour texture, depth texture)
        self._settings_memo = None

    def settings_for(self, obj, particles):
        """render_settings(obj, particles), recomputed only when the object's settings or
        the particles change (the automatic range is a percentile over all particles)."""
        key = (id(particles), _property_values(obj.sph_volume))
        if self._settings_memo is None or self._settings_memo[0] != key \
                or self._settings_memo[1] is not particles:
            self._settings_memo = (key, particles, render_settings(obj, particles))
        return self._settings_memo[2]

    def get(self, particles, camera, width, height, settings, hierarchy=None, keep_grid=True):
        """The Image of ``particles`` seen by ``camera`` at width x height under settings.

        ``keep_grid``: keep the resampled grid of a new render, so that a later change of
        the transfer function only ray casts again (costs one read-back per slice)."""
        camera_key = _camera_key(camera, width, height, settings)
        tf = settings.transfer
        if self.result is not None and particles is self._particles \
                and camera_key == self._camera_key:
            transfer_key = _transfer_key(tf or self.result.transfer, settings)
            if transfer_key == self._transfer_key:
                return self.image
            # raycast() is the DVR pass; other modes (iso, hybrid) render again
            if self._grid_texture is not None and getattr(settings, "mode", "dvr") == "dvr":
                self.image = self.raycast_fn(self._grid_texture, self.result.grid,
                                             tf or self.result.transfer, int(width),
                                             int(height), self.result.plan.field_scale,
                                             settings.terminate_transmittance,
                                             bool(self.result.stats.get("preintegrated")),
                                             bool(self.result.stats.get("depth_moments")))
                self.raycasts += 1
                self._transfer_key = transfer_key
                return self.image
        self.result = self._grid_texture = None    # free the old grid before the new one
        self.result = self.render_fn(particles, camera, width, height, settings,
                                     keep_grid=keep_grid, hierarchy=hierarchy)
        self.resamples += 1
        self._particles, self._camera_key = particles, camera_key
        self._transfer_key = _transfer_key(self.result.transfer, settings)
        self._grid_texture = self._kept_grid(self.result) if keep_grid else None
        self.image = self.result.image
        return self.image

    @staticmethod
    def _kept_grid(result):
        """The whole grid, ghosted, as one 2D-array texture for raycast() (RG32F, or RGBA32F
        with the depth moment), or None
        when it is not complete (occlusion culling skipped particles or slabs behind opaque
        pixels: a less opaque transfer function would show the holes) or there is none."""
        values = getattr(result, "grid_values", None)
        stats = getattr(result, "stats", {}) or {}
        if values is None or stats.get("particles_culled", 0) \
                or stats.get("slabs_rendered", 1) < stats.get("slabs", 1):
            return None
        return array_texture(ghosted(values), GRID_FORMATS[values.shape[-1] > 2].name)

    def textures(self, image):
        """(colour, depth) GPU textures of ``image``, uploaded once per image (bottom-up)."""
        if self._textures is None or self._textures[0] is not image:
            h, w = image.transmittance.shape
            rgba = np.ascontiguousarray(image.rgba[::-1], dtype=np.float32).ravel()
            depth = np.zeros((h, w, 4), np.float32)
            depth[..., 0] = image.depth[::-1]
            depth = depth.ravel()
            colour = gpu.types.GPUTexture((w, h), format="RGBA32F",
                                          data=gpu.types.Buffer("FLOAT", rgba.size, rgba))
            depth_tex = gpu.types.GPUTexture((w, h), format="RGBA32F",
                                             data=gpu.types.Buffer("FLOAT", depth.size, depth))
            self._textures = (image, colour, depth_tex)
        return self._textures[1], self._textures[2]


def composite(colour, depth, projection_matrix, depth_unit=1.0, depth_test=True):
    """Blend a premultiplied colour texture over the bound framebuffer's whole viewport,
    depth-tested (LESS_EQUAL, no depth writes) when ``depth_test``."""
    shader = composite_shader()
    p = np.asarray(projection_matrix, dtype=np.float64).reshape(4, 4)
    batch = unit_quad(shader)
    saved = (gpu.state.blend_get(), gpu.state.depth_test_get(), gpu.state.depth_mask_get())
    try:
        gpu.state.blend_set("ALPHA_PREMULT")
        gpu.state.depth_test_set("LESS_EQUAL" if depth_test else "NONE")
        gpu.state.depth_mask_set(False)
        shader.bind()
        shader.uniform_sampler("image", colour)
        shader.uniform_sampler("depth_image", depth)
        shader.uniform_float("depth_unit", float(depth_unit))
        shader.uniform_float("p22", float(p[2, 2]))
        shader.uniform_float("p23", float(p[2, 3]))
        shader.uniform_int("use_depth", int(bool(depth_test)))
        batch.draw(shader)
    finally:
        gpu.state.blend_set(saved[0])
        gpu.state.depth_test_set(saved[1])
        gpu.state.depth_mask_set(saved[2])


def draw_volume(particles, view_matrix, projection_matrix, width, height, settings,
                cache=None, factor=1.0, motion=None, hierarchy=None, depth_test=True,
                keep_grid=True):
    """Render ``particles`` as seen through Blender view/projection matrices (perspective)
    and composite the volume over the bound framebuffer, whose viewport is width x height.

    ``factor`` scales the preview's resolution (sph_volume.frustum.viewport.Refinement picks it);
    ``motion``: the object's file-to-world similarity (object_motion) when ``particles``
    are in file coordinates (the camera is then mapped into the file's frame);
    ``keep_grid``: see VolumeCache.get. Returns the
    Image drawn (top-down, at the preview's resolution)."""
    cache = cache if cache is not None else VolumeCache()
    camera = camera_from_matrices(view_matrix, projection_matrix)
    depth_unit = 1.0
    if motion is not None:
        camera = camera_in_file_space(camera, motion)
        depth_unit = similarity_parts(motion)[1]
    w, h = scaled_size(width, height, factor)
    viewport = gpu.state.viewport_get()
    try:
        image = cache.get(particles, camera, w, h, settings, hierarchy, keep_grid)
    finally:
        gpu.state.viewport_set(*viewport)   # the passes set their own viewports
    colour, depth = cache.textures(image)
    composite(colour, depth, projection_matrix, depth_unit, depth_test)
    return image


# -- the draw handler ------------------------------------------------------------------

_caches = {}       # (region pointer, object name) -> VolumeCache
_refinement = {}   # region pointer -> Refinement
_world = {}        # object name -> (file Particles, motion bytes, world Particles)


def _tag_viewports():
    wm = bpy.context.window_manager
    for window in (wm.windows if wm is not None else ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()
    return None     # a one-shot timer


def _preview_particles(obj, frame):
    """(particles, motion or None, source file or None): file coordinates when the object's move
    is a similarity (the camera is mapped instead), else world particles (kept per motion)."""
    rel = object_motion(obj)
    if similarity_parts(rel) is not None:
        return (file_particles(obj, frame), None if np.array_equal(rel, np.eye(4)) else rel,
                particles_source(obj, frame))
    base = file_particles(obj, frame)
    entry = _world.get(obj.name)
    if entry is None or entry[0] is not base or entry[1] != rel.tobytes():
        entry = _world[obj.name] = (base, rel.tobytes(), dataset_particles(obj, frame))
    return entry[2], None, None


def draw_callback():
    context = bpy.context
    scene, region, rv3d = context.scene, context.region, context.region_data
    if scene is None or region is None or rv3d is None or not rv3d.is_perspective:
        return
    if not scene.sph_volume.viewport_preview:
        return
    prefs = scene.sph_volume
    width, height = region.width, region.height
    view = np.array(rv3d.view_matrix, dtype=np.float64)
    projection = np.array(rv3d.window_matrix, dtype=np.float64)
    state = _refinement.setdefault(region.as_pointer(), Refinement(prefs.moving_scale))
    state.moving_factor = prefs.moving_scale
    factor = state.factor(view_key(view, projection, width, height)) * prefs.viewport_scale
    for obj in scene.objects:
        if not obj.sph_volume.is_dataset or not obj.visible_get():
            continue
        cache = _caches.setdefault((region.as_pointer(), obj.name), VolumeCache())
        try:
            particles, motion, source = _preview_particles(obj, scene.frame_current)
            settings = cache.settings_for(obj, particles)
            hierarchy = dataset_hierarchy(obj, particles, source, settings)
            # keep the grid (a read-back) only once the view has settled
            draw_volume(particles, view, projection, width, height, settings, cache, factor,
                        motion, hierarchy, prefs.viewport_depth_test,
                        keep_grid=not state.needs_refine())
        except (SPHVolumeError, OSError, ValueError):
            continue    # the panel shows step errors; a preview never raises into the UI
    if state.needs_refine() and not bpy.app.timers.is_registered(_tag_viewports):
        bpy.app.timers.register(_tag_viewports, first_interval=state.remaining() + 0.02)


def clear_caches():
    for cache in _caches.values():
        cache.clear()
    _caches.clear()
    _refinement.clear()
    _world.clear()


#: the draw callback in every 3D viewport, while the add-on is registered
drawing = DrawHandler(draw_callback, "POST_VIEW")


def register():
    drawing.add()


def unregister():
    drawing.remove()
    if bpy.app.timers.is_registered(_tag_viewports):
        bpy.app.timers.unregister(_tag_viewports)
    clear_caches()


CLASSES = ()
