"""The bake operators: Bake to OpenVDB (one step per timer tick: a progress bar, Esc
between steps) and Volume to Mesh (the baked volume's iso-surface as a mesh modifier)."""
import bpy
from bpy.props import BoolProperty

from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.write.cascades import grid_name
from .bake import SOURCE_KEY, bake_openvdb, baked_volume, iter_bake_openvdb, show_volume

_ERRORS = (SPHVolumeError, OSError, ValueError, RuntimeError)


def _dataset(context):
    obj = context.object
    return obj if obj is not None and obj.sph_volume.is_dataset else None


def _fields(scene):
    return tuple(f.strip() for f in scene.sph_volume.vdb_fields.split(",") if f.strip())


class SPHVOLUME_OT_bake_openvdb(bpy.types.Operator):
    """Bake the dataset's SPH field, averaged over each voxel, to OpenVDB files (one per time
    step) and show them as a Volume object with a material from the transfer function, so
    Cycles lights, shadows and scatters it (EEVEE lights it). Esc stops between steps;
    every file written is whole, and a re-run keeps them"""
    bl_idname = "sph_volume.bake_openvdb"
    bl_label = "Bake to OpenVDB"

    skip_existing: BoolProperty(name="Skip Existing", default=True,
                                description="Keep steps whose file exists (resume)")

    @classmethod
    def poll(cls, context):
        return _dataset(context) is not None

    def _args(self, context):
        s = context.scene.sph_volume
        return dict(filepath=s.vdb_output, obj=_dataset(context), scene=context.scene,
                    voxel_size=s.vdb_voxel_size or None, fields=_fields(context.scene),
                    skip_existing=self.skip_existing,
                    cascades=s.vdb_cascades and not s.vdb_voxel_size)

    def execute(self, context):
        try:
            out = bake_openvdb(**self._args(context))
        except _ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Baked {len(out['written'])} files "
                              f"({len(out['skipped'])} already there were kept)")
        return {"FINISHED"}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        args = self._args(context)
        args.pop("obj"), args.pop("scene")
        self._obj = _dataset(context)
        self._steps = iter_bake_openvdb(obj=self._obj, scene=context.scene, **args)
        self._done = []
        self._wm = context.window_manager
        self._wm.progress_begin(0, max(1, self._obj.sph_volume.n_steps or 1))
        self._timer = self._wm.event_timer_add(0.01, window=context.window)
        self._wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _finish(self, context, show=True):
        self._steps.close()
        self._wm.event_timer_remove(self._timer)
        self._wm.progress_end()
        if show and self._done:
            show_volume(self._obj, context.scene, [d["file"] for d in self._done],
                        [d["frame"] for d in self._done])

    def modal(self, context, event):
        if event.type == "ESC":
            self._finish(context, show=False)
            self.report({"WARNING"}, f"Stopped after {len(self._done)} steps")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            self._done.append(next(self._steps))
        except StopIteration:
            self._finish(context)
            self.report({"INFO"}, f"Baked {len(self._done)} steps")
            return {"FINISHED"}
        except _ERRORS as exc:
            self._finish(context, show=False)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._wm.progress_update(len(self._done))
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        self._finish(context, show=False)


class SPHVOLUME_OT_volume_to_mesh(bpy.types.Operator):
    """Add a Volume to Mesh modifier to the dataset's baked volume at its iso value: the
    free surface as a mesh, for a glass or water shader"""
    bl_idname = "sph_volume.volume_to_mesh"
    bl_label = "Surface Mesh from Bake"

    @classmethod
    def poll(cls, context):
        return _dataset(context) is not None

    def execute(self, context):
        obj = _dataset(context)
        try:
            mesh = volume_surface(obj, context.scene)
        except _ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{mesh.name}': the surface at {iso_value(obj):g}")
        volume = baked_volume(obj, context.scene).data
        if grid_name(obj.sph_volume.field, 1) in {g.name for g in volume.grids}:
            self.report({"WARNING"}, "Volume to Mesh reads one grid: the surface covers the "
                                     "finest camera cascade only (bake with a voxel size, "
                                     "or Camera Cascades off, for all of it)")
        return {"FINISHED"}


def iso_value(obj):
    """The dataset's first non-zero iso value in the bake's world units, else the middle of
    its (world) range, log or linear as the transfer function scales."""
    s = obj.sph_volume
    iso = [v for v in s.iso_values if v != 0.0]
    if iso:   # in the file's units, as the engine renders; the bake holds world density
        from .api import world_scale
        scale = world_scale(obj) ** 3 if s.field == "density" else 1.0
        return float(iso[0]) / scale
    from .volume_material import baked_transfer
    tf = baked_transfer(obj)
    if tf.scaling == "log":
        return float((tf.vmin * tf.vmax) ** 0.5)
    return 0.5 * (tf.vmin + tf.vmax)


def volume_surface(obj, scene):
    """A mesh object on the baked volume with a Volume to Mesh modifier at the iso value
    (made once, its threshold updated after)."""
    volume = baked_volume(obj, scene)
    if volume is None:
        raise SPHVolumeError(f"'{obj.name}' has no baked volume: Bake to OpenVDB first")
    name = f"{obj.name} surface"
    surface = bpy.data.objects.get(name)
    if surface is None:
        surface = bpy.data.objects.new(name, bpy.data.meshes.new(name))
        scene.collection.objects.link(surface)
        surface[SOURCE_KEY] = obj.name
    modifier = surface.modifiers.get("Volume to Mesh") or \
        surface.modifiers.new("Volume to Mesh", "VOLUME_TO_MESH")
    modifier.object = volume
    modifier.grid_name = obj.sph_volume.field
    modifier.threshold = iso_value(obj)
    return surface


CLASSES = (SPHVOLUME_OT_bake_openvdb, SPHVOLUME_OT_volume_to_mesh)
