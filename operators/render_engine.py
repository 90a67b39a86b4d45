"""The "SPH Volume" render engine: F12 and Render Animation draw the dataset's volume from the
scene camera at the scene resolution; each frame shows the time step mapped to it.

Blender hands the engine a GPU context (bl_use_gpu_context), so the gpu module works here
also in background mode. The pixels go into the Combined pass (RGBA, premultiplied, rows
bottom-up as Blender stores them); the Depth pass, when the view layer has one, gets Z.
From Blender 5.0 a still's multilayer EXR holds only the composited image, so the Depth pass
reaches a file through the compositor (Render Layers' Depth into a File Output node; tested
in test_render_engine.py); 4.5 writes it into the multilayer EXR itself.
Blender's own output settings write the files of an animation; for EXRs with the
transmittance channel and skipping of finished frames use sph_volume.render_animation."""
import bpy
import numpy as np

from ..sph_volume.errors import SPHVolumeError
from .api import render_dataset, scene_resolution


def image_to_rect(rgba):
    """(H, W, 4) top-down image -> flat float32 array of Blender's bottom-up rect rows."""
    return np.ascontiguousarray(np.asarray(rgba, dtype=np.float32)[::-1]).ravel()


class SPHVolumeRenderEngine(bpy.types.RenderEngine):
    bl_idname = "SPH_VOLUME"
    bl_label = "SPH Volume"
    bl_use_gpu_context = True
    bl_use_preview = False

    def update_render_passes(self, scene=None, renderlayer=None):
        """Tell the compositor which passes come out: Combined, and Depth when enabled."""
        self.register_pass(scene, renderlayer, "Combined", 4, "RGBA", "COLOR")
        if renderlayer.use_pass_z:
            self.register_pass(scene, renderlayer, "Depth", 1, "Z", "VALUE")

    def render(self, depsgraph):
        scene = depsgraph.scene
        width, height = scene_resolution(scene)
        if depsgraph.view_layer.use_pass_z:
            self.add_pass("Depth", 1, "Z", layer=depsgraph.view_layer.name)
        result = self.begin_result(0, 0, width, height)
        try:
            if self.test_break():
                return
            self.update_stats("SPH Volume", f"frame {scene.frame_current}: resampling")
            try:
                rendered, timings = render_dataset(scene, None, scene.frame_current, depsgraph)
            except (SPHVolumeError, OSError, ValueError) as exc:
                self.report({"ERROR"}, str(exc))
                return
            if self.test_break():
                return
            image = rendered.image
            layer = result.layers[0]
            layer.passes["Combined"].rect.foreach_set(image_to_rect(image.rgba))
            depth = layer.passes.get("Depth")
            if depth is not None:
                depth.rect.foreach_set(image_to_rect(image.depth[..., None]))
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())
            self.update_stats("SPH Volume", f"frame {scene.frame_current}: {stages}")
            self.update_progress(1.0)
        finally:
            self.end_result(result)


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
