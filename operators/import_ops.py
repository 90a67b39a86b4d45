"""File > Import entries for every format sph_volume.io reads."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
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
    series: BoolProperty(name="Time Series", default=False,
                         description="Import the numbered files beside this one (snap_0000, "
                                     "snap_0001, ...) as the steps of one animated dataset")
    start_frame: IntProperty(name="Start Frame", default=1,
                             description="Frame that shows the series' first step")
    frames_per_step: FloatProperty(name="Frames per Step", default=1.0, min=1e-3)
    series_mode: EnumProperty(name="Between Steps", items=[
        ("hold", "Hold", "Show the last step that started"),
        ("nearest", "Nearest", "Show the step whose start frame is nearest")])

    def execute(self, context):
        try:
            obj = import_dataset(self.filepath, None if self.format == "AUTO" else self.format,
                                 context, series=self.series, start_frame=self.start_frame,
                                 frames_per_step=self.frames_per_step, mode=self.series_mode)
        except (SPHVolumeError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for o in context.selected_objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        s = obj.sph_volume
        steps = f" in the first of {s.n_steps} steps" if s.series else ""
        self.report({"INFO"}, f"Imported {s.n_particles} particles{steps} as '{obj.name}'")
        if s.n_missing:
            self.report({"WARNING"}, f"{s.n_missing} steps of the series are missing")
        return {"FINISHED"}


def menu_label_extensions(fmt):
    """'.h5, .hdf5' for ordinary extensions; a name pattern (Phantom's dump_00042) shown as
    an example instead of its glob."""
    shown = [e if e.startswith(".") else "name_00000" for e in fmt.extensions]
    return ", ".join(dict.fromkeys(shown))


def menu_import(self, context):
    for f in FORMATS:
        exts = menu_label_extensions(f)
        op = self.layout.operator(SPHVOLUME_OT_import_file.bl_idname,
                                  text=f"SPH: {f.label or f.name} ({exts})")
        op.format = f.name


CLASSES = (SPHVOLUME_OT_import_file,)
MENUS = ((bpy.types.TOPBAR_MT_file_import, menu_import),)
