"""File > Import entries for every format sph_volume.io reads."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..sph_volume.errors import MAX_MESSAGE, SPHVolumeError, printable_line
from ..sph_volume.io import FORMATS, get_format, sniff
from ..sph_volume.io.options import PARTICLE_TYPES, reader_options
from .api import import_dataset

_FORMAT_ITEMS = [("AUTO", "Detect", "Pick the reader from the file's extension and contents")] + [
    (f.name, f.label or f.name, f.description) for f in FORMATS]


_TYPE_LABELS = {"darkmatter": "Dark Matter"}
_TYPE_TIPS = {"all": "Every SPH particle type in the file (sinks are read on their own)",
              "sinks": "Phantom's sink particles (point masses): h is the softening length, "
                       "else half the accretion radius"}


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
    series_timing: EnumProperty(name="Timing", items=[
        ("numbers", "File Numbers", "Steps spaced by the file numbers (snap_10 is ten steps "
                                    "after snap_0); a gap holds the last existing file"),
        ("files", "One per File", "Every existing file is the next step")])
    particle_types: EnumProperty(name="Particles", items=[
        ("DEFAULT", "Default", "The reader's default (gas)")] + [
        (t, _TYPE_LABELS.get(t, t.title()), _TYPE_TIPS.get(t, f"Phantom particle type '{t}'"))
        for t in PARTICLE_TYPES], description="Which particle types to read (Phantom dumps)")
    read_fields: StringProperty(name="Fields", default="",
                                description="Fields to read, comma separated, as the file "
                                            "names them (empty: all)")
    particle_radius: FloatProperty(name="Particle Radius", default=0.0, min=0.0,
                                   precision=5, description=(
                                       "Fluid files without h (SPlisHSPlasH .bgeo, VTK): the "
                                       "simulation's particle radius r, h = 2r. 0 estimates it "
                                       "from the stored density or the spacing"))
    rest_density: FloatProperty(name="Rest Density", default=1000.0, min=1e-30,
                                description="Fluid files without mass: m = rest density (2r)^3")
    h_convention: EnumProperty(name="h Convention", items=[
        ("AUTO", "Detect", "The file's densities decide where they exist, else the code's "
                           "documented convention"),
        ("support_2h", "Support 2h", "The stored value is h, the kernel reaches 0 at 2h"),
        ("support_h", "Support h", "The stored value is the full support (GADGET-2 HSML)")])
    up_axis: EnumProperty(name="Up Axis", items=[
        ("Z", "Z Up", "The file is Z-up like Blender"),
        ("Y", "Y Up", "Y-up file (SPlisHSPlasH, DualSPHysics): turned upright")])
    unit_scale: FloatProperty(name="Unit Scale", default=1.0, min=1e-30,
                              description="Blender units per file length unit")
    frame_camera: BoolProperty(
        name="Frame Camera", default=True,
        description="When the scene camera is inside the data or sees none of it, move it "
                    "so that the data fills the frame (as Frame Selected does). An animated "
                    "camera is never moved")

    def format_name(self):
        """The format chosen, or detected once (the options and the read both use it)."""
        return sniff(bpy.path.abspath(self.filepath)) if self.format == "AUTO" else self.format

    def reader_options(self, fmt_name):
        fmt = get_format(fmt_name, bpy.path.abspath(self.filepath))
        return reader_options(
            fmt, types=None if self.particle_types == "DEFAULT" else self.particle_types,
            fields=self.read_fields, particle_radius=typed(self.particle_radius),
            rest_density=typed(self.rest_density) if self.rest_density != 1000.0 else None,
            h_convention=None if self.h_convention == "AUTO" else self.h_convention)

    def execute(self, context):
        try:
            fmt = self.format_name()
            obj = import_dataset(self.filepath, fmt, context, series=self.series,
                                 start_frame=self.start_frame,
                                 frames_per_step=self.frames_per_step, mode=self.series_mode,
                                 options=self.reader_options(fmt), up_axis=self.up_axis,
                                 unit_scale=self.unit_scale, timing=self.series_timing)
        except (SPHVolumeError, OSError) as exc:
            self.report({"ERROR"}, one_line(exc))
            return {"CANCELLED"}
        if self.frame_camera:
            from .framing import frame_camera
            if frame_camera(obj, context.scene, force=False):
                self.report({"INFO"}, f"Camera '{context.scene.camera.name}' framed on the "
                                      "data (it was inside it or saw none of it)")
        for o in context.selected_objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        s = obj.sph_volume
        steps = f" in the first of {s.n_steps} steps" if s.series else ""
        self.report({"INFO"}, f"Imported {s.n_particles} particles{steps} as '{obj.name}'")
        for line in s.import_info.split("\n"):   # the series' gaps among them
            if line.startswith("warning"):
                self.report({"WARNING"}, line)
        return {"FINISHED"}


def typed(value):
    """The number as typed: Blender keeps float32 (0.015 -> 0.0149999997); its 7
    significant digits give the decimal back."""
    return float(f"{value:.7g}")


def one_line(exc, limit=MAX_MESSAGE):
    """A report: one printable line of at most ``limit`` characters."""
    return printable_line(exc, limit)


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
