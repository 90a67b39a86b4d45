"""The "Render SPH volume to EXR" operator: scene camera, scene resolution, one EXR."""
import bpy
from bpy.props import StringProperty

from ..sph_volume.errors import SPHVolumeError
from .api import render_to_exr


class SPHVOLUME_OT_render_exr(bpy.types.Operator):
    """Render the SPH dataset from the scene camera at the scene resolution to an EXR file"""
    bl_idname = "sph_volume.render_exr"
    bl_label = "Render SPH Volume to EXR"

    filepath: StringProperty(name="File", subtype="FILE_PATH", default="",
                             description="EXR to write; empty = the scene's SPH output path")

    def execute(self, context):
        obj = context.active_object
        try:
            out = render_to_exr(self.filepath or None, context.scene,
                                obj if obj is not None and obj.sph_volume.is_dataset else None)
        except (SPHVolumeError, OSError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        stages = ", ".join(f"{k} {out[k]:.2f} s" for k in ("read", "hierarchy", "select", "plan",
                                                            "resample", "raycast", "write"))
        self.report({"INFO"}, f"Wrote {out['exr']} ({stages})")
        return {"FINISHED"}


CLASSES = (SPHVOLUME_OT_render_exr,)
