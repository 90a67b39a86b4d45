"""Object properties panel of a dataset: its file and fields, and the render settings."""
import bpy

from ..gpu_shaders.device.capabilities import cached_capabilities
from ..gpu_shaders.device.profile import profile_for
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.settings import QUALITY_PRESETS
from .bake import estimate
from .frame_cost import estimate_line, frame_estimate
from .quality import current_preset
from .framing import camera_warning


_lines = {}   # (what, dataset, frame, camera, ...) -> a panel line (panels redraw often)


def _memo(context, what, make, *extra):
    """``make(obj, scene)``, remembered while the dataset, frame and camera stay put."""
    scene, obj = context.scene, context.object
    camera = scene.camera
    key = (what, obj.name, obj.sph_volume.filepath, scene.frame_current,
           tuple(map(tuple, obj.matrix_world)), scene.render.resolution_x,
           scene.render.resolution_y, camera.data.lens if camera else None,
           tuple(map(tuple, camera.matrix_world)) if camera else None, *extra)
    if key not in _lines:
        if len(_lines) > 64:
            _lines.clear()
        _lines[key] = make(obj, scene)
    return _lines[key]


def bake_estimate(context):
    """"Bake: nx x ny x nz voxels of 0.02, 120 MiB" for the current frame (or why not);
    with camera cascades "Bake: 4 cascades, 12.3M voxels of 0.01 to 0.08, 47 MiB"."""
    s = context.scene.sph_volume
    return _memo(context, "bake", _estimate_line, (s.vdb_voxel_size, s.vdb_cascades))


def _estimate_line(obj, scene):
    s = scene.sph_volume
    try:
        boxes, mib = estimate(obj, scene, s.vdb_voxel_size or None,
                              s.vdb_cascades and not s.vdb_voxel_size)
    except (SPHVolumeError, OSError, ValueError) as exc:
        return f"Bake: {exc}"
    if len(boxes) > 1:
        voxels = sum(b.voxels for b in boxes)
        return (f"Bake: {len(boxes)} cascades, {voxels / 1e6:,.1f}M voxels of "
                f"{boxes[0].voxel:.3g} to {boxes[-1].voxel:.3g}, {mib:,.0f} MiB dense grids")
    box = boxes[0]
    shape = " x ".join(str(n) for n in box.shape)
    return f"Bake: {shape} voxels of {box.voxel:.3g}, {mib:,.0f} MiB a dense grid"


class SPHVOLUME_PT_dataset(bpy.types.Panel):
    bl_label = "SPH Volume"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.sph_volume.is_dataset

    def draw(self, context):
        s = context.object.sph_volume
        layout = self.layout
        box = layout.box()
        box.label(text=bpy.path.basename(s.filepath), icon="FILE")
        box.label(text=f"{s.n_particles:,} particles, format {s.format or 'auto'}")
        box.label(text="Fields: " + s.fields.replace(",", ", "))
        for line in filter(None, s.import_info.split("\n")):   # what the reader inferred
            box.label(text=line, icon="ERROR" if line.startswith("warning") else "INFO")
        if s.series:
            box.label(text=f"Series: {s.n_steps} steps, {bpy.path.basename(s.series)}")
            box.label(text=f"Step {s.current_step + 1} of {s.n_steps} at frame "
                           f"{context.scene.frame_current}")
            if s.step_error:
                box.label(text=s.step_error, icon="ERROR")
            row = box.row(align=True)
            row.prop(s, "start_frame")
            row.prop(s, "frames_per_step")
            box.prop(s, "series_mode")
        col = layout.column()
        warning = _memo(context, "camera", lambda obj, scene: camera_warning(scene, obj))
        if warning:
            col.label(text=warning, icon="ERROR")
        col.operator("sph_volume.frame_camera", icon="CAMERA_DATA")
        col.prop(s, "field")
        col.prop(s, "kernel")
        col.prop(s, "scaling")
        col.prop(s, "auto_range")
        row = col.row(align=True)
        row.enabled = not s.auto_range
        row.prop(s, "range_min")
        row.prop(s, "range_max")
        col.prop(s, "colormap")
        col.prop(s, "max_opacity")
        col.prop(s, "unit_length")
        col.separator()
        row = col.row(align=True)   # (the preset the knobs are now shows pressed)
        current = current_preset(context.object)
        for name, (label, _, _) in QUALITY_PRESETS.items():
            row.operator("sph_volume.quality_preset", text=label,
                         depress=name == current).preset = name
        col.prop(s, "pair_budget_millions")
        col.prop(s, "lod_threshold")
        if s.last_frame:   # what the budget chose for the last render of this dataset
            col.label(text=s.last_frame, icon="INFO")
        col.label(text=_memo(context, "cost", estimate_line,
                             frame_estimate(context.scene, context.object),
                             s.pair_budget_millions, s.lod_threshold, s.grid_scale,
                             s.depth_scale, s.max_slices, s.footprint, s.kernel),
                  icon="TIME")
        col.operator("sph_volume.measure_view", icon="TIME")
        col.prop(s, "grid_scale")
        col.prop(s, "depth_scale")
        col.prop(s, "max_slices")
        col.prop(s, "memory_budget_mb")
        col.prop(s, "occlusion_transmittance")
        col.prop(s, "cull_every")
        col.prop(s, "terminate_transmittance")
        col.prop(s, "footprint")
        sub = col.row()
        sub.enabled = s.footprint == "point"   # voxel averaging keeps sub-voxel mass itself
        sub.prop(s, "min_footprint_voxels")
        col.prop(s, "normalise")
        sub = col.row()
        sub.enabled = s.mode != "iso" and s.footprint != "point"   # (voxel averages, DVR)
        sub.prop(s, "preintegrate")
        col.separator()
        col.prop(s, "mode")
        if s.mode != "dvr":
            col.prop(s, "iso_values")
            col.prop(s, "iso_colour")
        col.separator()
        col.prop(s, "colour_bar")
        row = col.row(align=True)
        row.prop(s, "colour_bar_exr")
        row.prop(s, "colour_bar_png")
        col.operator("sph_volume.add_slice_plane", icon="MESH_PLANE")
        col.separator()
        scene = context.scene.sph_volume
        col.prop(scene, "output_path")
        col.prop(scene, "write_preview")
        col.operator("sph_volume.render_exr", icon="RENDER_STILL")
        col.separator()
        col.prop(scene, "animation_output")
        col.prop(scene, "skip_existing")
        op = col.operator("sph_volume.render_animation", icon="RENDER_ANIMATION")
        op.skip_existing = scene.skip_existing
        col.prop(scene, "column_density_pass")
        col.separator()
        col.prop(scene, "vdb_output")
        col.prop(scene, "vdb_voxel_size")
        sub = col.row()
        sub.enabled = not scene.vdb_voxel_size
        sub.prop(scene, "vdb_cascades")
        col.prop(scene, "vdb_fields")
        col.label(text=bake_estimate(context), icon="INFO")
        col.operator("sph_volume.bake_openvdb", icon="VOLUME_DATA")
        col.operator("sph_volume.volume_to_mesh", icon="MESH_DATA")
        col.separator()
        if scene.composite_scene is None:
            col.operator("sph_volume.composite_enable", icon="NODE_COMPOSITING")
        else:
            col.label(text=f"Composited over the scene render by '{scene.composite_scene.name}'",
                      icon="NODE_COMPOSITING")
            col.operator("sph_volume.composite_disable", icon="X")
        col.separator()
        col.prop(scene, "viewport_preview")
        sub = col.column()
        sub.enabled = scene.viewport_preview
        sub.prop(scene, "viewport_scale")
        sub.prop(scene, "moving_scale")
        sub.prop(scene, "viewport_depth_test")
        caps = cached_capabilities()   # probed by the first render; drawing must not probe
        col.label(text=caps.describe() if caps else "GPU path: known after the first render",
                  icon="INFO")
        if caps:
            col.label(text=profile_for(caps.software).describe())


CLASSES = (SPHVOLUME_PT_dataset,)
