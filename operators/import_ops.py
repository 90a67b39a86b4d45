"""File > Import entries for every format sph_volume.io reads."""
import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.io import FORMATS
from .api import import_dataset

_FORMAT_ITEMS = [("AUTO", "Detect", "Pick the reader from the file's extension and contents")] + [
    (f.name, f.label or f.name, f.description) for f in FORMATS]


class SPHVOLUME_OT_import_file(bpy.types.Operator, ImportHelper):
    """Import an SPH snapshot as one dataset object (an Empty carrying its render settings)"""
    bl_idname = "sph_volume.import_file"
    bl_label = "Import SPH Snapshot"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=";".join(sorted({f"*{e}" for f in FORMATS
                                                         for e in f.extensions})),
                                options={"HIDDEN"})
    format: EnumProperty(name="Format", items=_FORMAT_ITEMS, default="AUTO")

    def execute(self, context):
        try:
            obj = import_dataset(self.filepath, None if self.format == "AUTO" else self.format,
                                 context)
        except (SPHVolumeError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for o in context.selected_objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        self.report({"INFO"}, f"Imported {obj.sph_volume.n_particles} particles as '{obj.name}'")
        return {"FINISHED"}


def menu_import(self, context):
    for f in FORMATS:
        exts = ", ".join(f.extensions)
        op = self.layout.operator(SPHVOLUME_OT_import_file.bl_idname,
                                  text=f"SPH: {f.label or f.name} ({exts})")
        op.format = f.name


CLASSES = (SPHVOLUME_OT_import_file,)
MENUS = ((bpy.types.TOPBAR_MT_file_import, menu_import),)
