"""The "SPH Volume" render engine: F12 and Render Animation draw the volume of every dataset
enabled for render from the scene camera at the scene resolution; each frame shows the
time step mapped to it.

Blender hands the engine a GPU context (bl_use_gpu_context), so the gpu module works here
also in background mode. Passes (rows bottom-up as Blender stores them): Combined (RGBA,
premultiplied), Depth when the view layer has one, Transmittance, and with the scene's
Column Density Pass one "Column Density <dataset>" each, and a "Colour Bar <dataset>" (RGBA)
for each dataset whose colour bar goes "In the EXR". From Blender 5.0 a still's
multilayer EXR holds only the composited image; pass_output.add_pass_output writes every
pass through the compositor on 4.5 and 5.x alike.

In a companion scene (scene_composite.py) the engine renders the datasets of the scene it
composites over, and stops the rays at that scene's surfaces (its background set, in the
same depsgraph). Blender's own output settings write the files of an animation; for EXRs
with the transmittance channel and skipping of finished frames use
sph_volume.render_animation."""
import time

import bpy
import numpy as np

from ..gpu_shaders.scene_depth import scene_depth
from ..sph_volume.errors import SPHVolumeError
from . import overlay
from .api import camera_from_scene, render_dataset, render_objects, scene_resolution
from .scene_composite import composite_source, is_companion
from .scene_geometry import scene_triangles


def image_to_rect(rgba):
    """(H, W, 4) top-down image -> flat float32 array of Blender's bottom-up rect rows."""
    return np.ascontiguousarray(np.asarray(rgba, dtype=np.float32)[::-1]).ravel()


def column_density_pass(name):
    """Render pass name of a dataset's column density (the field integrated along the ray)."""
    return f"Column Density {name}"


class SPHVolumeRenderEngine(bpy.types.RenderEngine):
    bl_idname = "SPH_VOLUME"
    bl_label = "SPH Volume"
    bl_use_gpu_context = True
    bl_use_preview = False

    def update_render_passes(self, scene=None, renderlayer=None):
        """Tell the compositor which passes come out: Combined, Depth when enabled,
        Transmittance, and a Column Density per dataset."""
        self.register_pass(scene, renderlayer, "Combined", 4, "RGBA", "COLOR")
        if renderlayer.use_pass_z:
            self.register_pass(scene, renderlayer, "Depth", 1, "Z", "VALUE")
        for name in extra_passes(scene):
            self.register_pass(scene, renderlayer, name, 1, "X", "VALUE")
        for name in colour_bar_passes(scene):
            self.register_pass(scene, renderlayer, name, 4, "RGBA", "COLOR")

    def render(self, depsgraph):
        scene = depsgraph.scene
        width, height = scene_resolution(scene)
        layer_name = depsgraph.view_layer.name
        if depsgraph.view_layer.use_pass_z:
            self.add_pass("Depth", 1, "Z", layer=layer_name)
        for name in extra_passes(scene):
            self.add_pass(name, 1, "X", layer=layer_name)
        for name in colour_bar_passes(scene):
            self.add_pass(name, 4, "RGBA", layer=layer_name)
        result = self.begin_result(0, 0, width, height)
        try:
            if self.test_break():
                return
            self.update_stats("SPH Volume", f"frame {scene.frame_current}: resampling")
            try:
                rendered, timings = render_for_engine(scene, depsgraph, width, height)
            except (SPHVolumeError, OSError, ValueError) as exc:
                self.report({"ERROR"}, str(exc))
                return
            if self.test_break():
                return
            fill_passes(result.layers[0], rendered)   # (Blender's render layers)
            fill_colour_bars(result.layers[0], rendered, width, height, scene.frame_current)
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())
            self.update_stats("SPH Volume", f"frame {scene.frame_current}: {stages}")
            self.update_progress(1.0)
        finally:
            self.end_result(result)


def extra_passes(scene):
    """Names of the one-channel passes after Combined and Depth: Transmittance, and with the
    scene's Column Density Pass on, one per dataset the render draws."""
    source = composite_source(scene)
    names = ["Transmittance"]
    if source.sph_volume.column_density_pass:
        try:
            names += [column_density_pass(o.name) for o in render_objects(source)]
        except SPHVolumeError:     # no dataset yet: the render itself will say so
            pass
    return names


def colour_bar_pass(name):
    """Render pass name of a dataset's colour bar (RGBA, the bar over transparent black)."""
    return f"Colour Bar {name}"


def colour_bar_passes(scene):
    """The RGBA colour-bar passes: one per dataset the render draws with "In the EXR" on."""
    try:
        objs = render_objects(composite_source(scene))
    except SPHVolumeError:     # no dataset yet: the render itself will say so
        return []
    return [colour_bar_pass(o.name) for o in objs if o.sph_volume.colour_bar_exr]


def fill_colour_bars(layer, rendered, width, height, frame):
    """Each colour-bar pass from overlay.render_layers, the layers render_to_exr writes."""
    channels = overlay.render_layers(rendered, width, height, frame=frame)["exr"]
    for dataset in rendered.datasets:
        target = layer.passes.get(colour_bar_pass(dataset.name))
        if target is not None and f"ColourBar.{dataset.name}.R" in channels:
            rgba = np.stack([channels[f"ColourBar.{dataset.name}.{c}"] for c in "RGBA"], -1)
            target.rect.foreach_set(image_to_rect(rgba))


def render_for_engine(scene, depsgraph, width, height):
    """(RenderResult, timings) of a frame; a companion scene stops the rays at the surfaces
    of the scene it composites over (its background set, in the same depsgraph)."""
    source = composite_source(scene)
    stop_depth = None
    if is_companion(scene):
        t0 = time.perf_counter()
        camera = camera_from_scene(source, width, height, depsgraph)
        stop_depth = scene_depth(camera, scene_triangles(depsgraph), width, height)
        surfaces = time.perf_counter() - t0
    rendered, timings = render_dataset(source, None, scene.frame_current, depsgraph,
                                       stop_depth=stop_depth,
                                       column_density=source.sph_volume.column_density_pass)
    if stop_depth is not None:
        timings = {"surfaces": surfaces, **timings}
    return rendered, timings


def fill_passes(layer, rendered):
    image = rendered.image
    layer.passes["Combined"].rect.foreach_set(image_to_rect(image.rgba))
    one_channel = {"Depth": image.depth, "Transmittance": image.transmittance}
    columns = rendered.column_density if rendered.column_density is not None else ()
    for name, values in zip((d.name for d in rendered.datasets), columns):
        one_channel[column_density_pass(name)] = values
    for name, values in one_channel.items():
        target = layer.passes.get(name)
        if target is not None:
            target.rect.foreach_set(image_to_rect(np.asarray(values)[..., None]))


def compatible_panels():
    """Blender's own panels that make sense with this engine (camera, output, dimensions)."""
    names = ("RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output",
             "RENDER_PT_encoding", "DATA_PT_lens", "DATA_PT_camera", "DATA_PT_context_camera",
             "RENDER_PT_stamp", "RENDER_PT_color_management")
    return [getattr(bpy.types, n) for n in names if hasattr(bpy.types, n)]


def register():
    for panel in compatible_panels():
        if hasattr(panel, "COMPAT_ENGINES"):
            panel.COMPAT_ENGINES.add(SPHVolumeRenderEngine.bl_idname)


def unregister():
    for panel in compatible_panels():
        if hasattr(panel, "COMPAT_ENGINES"):
            panel.COMPAT_ENGINES.discard(SPHVolumeRenderEngine.bl_idname)


CLASSES = (SPHVolumeRenderEngine,)
