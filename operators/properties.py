"""Blender properties: the settings a dataset object carries, and the scene's output path.

Tooltips state what each knob costs and buys (texts shared with sph_volume.settings)."""
import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from ..sph_volume.kernels import KERNELS
from ..sph_volume.settings import DEFAULT_PAIR_BUDGET, TOOLTIPS, RenderSettings

#: Pairs per unit of the panel's Pair Budget (millions): RenderSettings.pair_budget is
#: pair_budget_millions x this.
PAIR_BUDGET_UNIT = 1e6

# Blender keeps only pointers to dynamic enum strings: hold them here so they stay alive
_field_items = {}


def _fields_of(self, context):
    names = [n for n in self.fields.split(",") if n] or ["density"]
    items = _field_items.setdefault(self.fields, [(n, n, f"Render the SPH field of '{n}'")
                                                  for n in names])
    return items


class SPHVolumeDataset(bpy.types.PropertyGroup):
    is_dataset: BoolProperty(default=False, options={"HIDDEN"})
    filepath: StringProperty(name="File", subtype="FILE_PATH",
                             description="The SPH snapshot this object stands for")
    format: StringProperty(name="Format", description="Reader used for the file")
    n_particles: IntProperty(name="Particles", description="Particles read from the file")
    series: StringProperty(name="Series", subtype="FILE_PATH",
                           description="Numbered pattern (snap_####.h5) or folder of a time "
                                       "series; empty = the single file")
    n_steps: IntProperty(name="Steps", description="Time steps in the series")
    n_missing: IntProperty(name="Missing Steps", description="Steps whose file does not exist")
    current_step: IntProperty(name="Step", description="Time step shown at the current frame "
                                                      "(0-based; updated on every frame change)")
    step_error: StringProperty(name="Step Error", description="Why the current frame's step "
                                                              "could not be read")
    start_frame: IntProperty(name="Start Frame", default=1,
                             description="Frame at which the series' first step is shown")
    frames_per_step: FloatProperty(name="Frames per Step", default=1.0, min=1e-3,
                                   description="Frames between consecutive steps")
    series_mode: EnumProperty(name="Between Steps", items=[
        ("hold", "Hold", "Show the last step that started (no step is shown early)"),
        ("nearest", "Nearest", "Show the step whose start frame is nearest")])
    fields: StringProperty(name="Fields", description="Scalar fields in the file (comma separated)")
    reader_options: StringProperty(name="Reader Options", options={"HIDDEN"},
                                   description="JSON of the reader options chosen at import "
                                               "(every later read uses the same)")
    import_info: StringProperty(name="Import Info", description="What the reader chose or "
                                "inferred (h, mass, density, conventions) and its warnings, "
                                "one per line")
    last_frame: StringProperty(name="Last Frame", options={"SKIP_SAVE"},
                               description="What the last render of this dataset drew: "
                                           "particle-slice pairs, slices, the LOD used")
    series_timing: EnumProperty(name="Timing", items=[
        ("numbers", "File Numbers", "Steps spaced by the file numbers: a gap holds the last "
                                    "existing file"),
        ("files", "One per File", "Every existing file is one step")])
    import_matrix: FloatVectorProperty(size=16, options={"HIDDEN"},
                                       description="Object matrix at import: moving the object "
                                                   "moves the data relative to it")

    field: EnumProperty(name="Field", items=_fields_of, description=TOOLTIPS["field"])
    kernel: EnumProperty(name="Kernel", items=[(k, k.replace("_", " ").title(), "")
                                               for k in KERNELS],
                         description=TOOLTIPS["kernel"])
    scaling: EnumProperty(name="Scaling", items=[
        ("log", "Log", "log10 of the field between the range's ends (for data spanning decades)"),
        ("linear", "Linear", "The field itself between the range's ends")], default="log")
    auto_range: BoolProperty(name="Auto Range", default=True,
                             description="Range from the 0.1 and 99.9 percentiles of the "
                                         "particles' values of the field")
    range_min: FloatProperty(name="Min", default=1e-3, description="Field value mapped to the "
                             "start of the transfer function")
    range_max: FloatProperty(name="Max", default=1.0, description="Field value mapped to its end")
    colormap: EnumProperty(name="Colours", items=[("fire", "Fire", "black, red, yellow, white"),
                                                  ("ocean", "Ocean", "deep blue, cyan, white"),
                                                  ("grey", "Grey", "black to white")])
    max_opacity: FloatProperty(name="Opacity", default=0.9, min=0.0, max=1.0,
                               description="Opacity at the top of the range, per unit length")
    unit_length: FloatProperty(name="Opacity Length", default=0.0, min=0.0, unit="LENGTH",
                               description="Path length over which the opacity applies; "
                                           "0 = 1/10 of the data's extent")
    grid_scale: FloatProperty(name="Grid Scale", default=1.0, min=0.05, max=2.0,
                              description=TOOLTIPS["grid_scale"])
    depth_scale: FloatProperty(name="Depth Scale", default=0.0, min=0.0, max=16.0,
                               description=TOOLTIPS["depth_scale"])
    lod_threshold: FloatProperty(name="LOD Threshold", default=1.0, min=0.0, max=16.0,
                                 description=TOOLTIPS["lod_threshold"])
    pair_budget_millions: FloatProperty(name="Pair Budget (millions)", min=0.0,
                                        default=DEFAULT_PAIR_BUDGET / PAIR_BUDGET_UNIT, precision=2,
                                        description=TOOLTIPS["pair_budget"])
    max_slices: IntProperty(name="Max Slices", default=1024, min=1, max=100000,
                            description=TOOLTIPS["max_slices"])
    memory_budget_mb: FloatProperty(name="Slab Memory (MiB)", default=256.0, min=0.01,
                                    description=TOOLTIPS["memory_budget_mb"])
    occlusion_transmittance: FloatProperty(name="Occlusion Threshold", default=1e-3, min=0.0,
                                           max=0.5, precision=4,
                                           description=TOOLTIPS["occlusion_transmittance"])
    terminate_transmittance: FloatProperty(name="Ray Termination", min=0.0, max=0.5,
                                           default=RenderSettings.terminate_transmittance,
                                           precision=5, step=0.001,
                                           description=TOOLTIPS["terminate_transmittance"])
    cull_every: IntProperty(name="Cull Every", default=1, min=1, max=64,
                            description=TOOLTIPS["cull_every"])
    footprint: EnumProperty(name="Footprint", description=TOOLTIPS["footprint"], items=[
        ("average", "Voxel Average", "Kernel averaged over each voxel's depth along the ray "
                                     "(pixel masses under 0.4 pixel): exact columns along "
                                     "pixel-centre rays, no particle lost between pixels"),
        ("point", "Point", "Kernel at voxel centres (the paper's resampling): closest to "
                           "the pixel-centre image under non-linear transfer functions; "
                           "particles under a pixel can vanish between pixel centres"),
        ("area", "Voxel Average, Pixel Area", "Pixel masses up to 2 pixels: the mass exact "
                                              "at every size, each pixel's column its "
                                              "area's mean (box-filtered under a linear "
                                              "table); slower where particles are 1-2 "
                                              "pixels"),
        ("ray", "Voxel Average, Centre Rays", "Kernel averaged over each voxel's depth along "
                                              "the pixel-centre ray at every size: the "
                                              "continuous reference's picture; particles "
                                              "under a pixel can fall between the rays")],
        default=RenderSettings.footprint)
    min_footprint_voxels: FloatProperty(name="Min Footprint", min=0.0, max=4.0,
                                        default=RenderSettings.min_footprint_voxels,
                                        description=TOOLTIPS["min_footprint_voxels"])
    normalise: BoolProperty(name="Shepard Normalisation", default=False,
                            description=TOOLTIPS["normalise"])
    preintegrate: BoolProperty(name="Pre-integrate Table", default=RenderSettings.preintegrate,
                               description=TOOLTIPS["preintegrate"])
    mode: EnumProperty(name="Mode", description=TOOLTIPS["mode"], items=[
        ("dvr", "Volume", "Direct volume rendering"),
        ("iso", "Iso-surfaces", "Surfaces at the iso values"),
        ("hybrid", "Hybrid", "Surfaces inside the volume")])
    iso_values: FloatVectorProperty(name="Iso Values", size=4, default=(0.0, 0.0, 0.0, 0.0),
                                    description="Field values of up to 4 surfaces (0 = unused)")
    iso_colour: FloatVectorProperty(name="Iso Colour", size=4, subtype="COLOR", min=0.0,
                                    max=1.0, default=(0.8, 0.8, 0.85, 1.0),
                                    description="Colour and opacity of the surfaces")
    colour_bar: BoolProperty(name="Colour Bar", default=False,
                             description="Draw this dataset's transfer function as a colour "
                                         "bar, with the field's units and the snapshot's "
                                         "time, over the 3D viewport")
    colour_bar_exr: BoolProperty(name="In the EXR", default=False,
                                 description="Write the colour bar as its own RGBA layer "
                                             "(ColourBar.<dataset>.R, G, B, A) in the "
                                             "rendered EXR")
    colour_bar_png: BoolProperty(name="In the PNG Preview", default=False,
                                 description="Draw the colour bar over the PNG preview")


class SPHVolumeScene(bpy.types.PropertyGroup):
    output_path: StringProperty(name="Output", default="//sph_volume.exr", subtype="FILE_PATH",
                                description="EXR file the render is written to (RGBA, Z, T)")
    write_preview: BoolProperty(name="PNG Preview", default=True,
                                description="Also write an 8-bit sRGB PNG beside the EXR")
    animation_output: StringProperty(
        name="Frames", default="//sph_frames/frame_####.exr", subtype="FILE_PATH",
        description="EXR per frame of an animation: #### becomes the frame number; a folder "
                    "gets frame_####.exr. Each file is written whole (temporary name, then "
                    "renamed), so an interrupted animation keeps every finished frame")
    skip_existing: BoolProperty(
        name="Skip Existing", default=True,
        description="Do not render frames whose EXR already exists (resume an interrupted "
                    "animation); off = render and overwrite every frame")
    viewport_preview: BoolProperty(
        name="Viewport Preview", default=False,
        description="Draw the volume in perspective 3D viewports. Costs one resampling per "
                    "view change (coarse while the view moves, refined when it settles) and "
                    "one ray cast per transfer-function change")
    viewport_scale: FloatProperty(
        name="Preview Resolution", default=0.5, min=0.05, max=1.0, subtype="FACTOR",
        description="Preview pixels per viewport pixel once the view settles. 1 = sharp, "
                    "0.5 = 4x fewer pixels and columns to resample")
    moving_scale: FloatProperty(
        name="While Moving", default=0.25, min=0.05, max=1.0, subtype="FACTOR",
        description="Fraction of the preview resolution drawn while the view moves: lower = "
                    "more responsive, blurrier until the view settles")
    viewport_depth_test: BoolProperty(
        name="Depth Test", default=True,
        description="Hide the volume behind scene geometry (at the depth where the volume "
                    "reaches half opacity); off = draw it over everything")
    column_density_pass: BoolProperty(
        name="Column Density Pass", default=False,
        description="Render a Column Density pass per dataset: its field integrated along "
                    "each pixel's ray (field x length), for quantitative maps. Turns "
                    "occlusion culling off (hidden particles still add to the column)")
    vdb_output: StringProperty(
        name="OpenVDB", default="//sph_vdb/volume.vdb", subtype="FILE_PATH",
        description="OpenVDB file of a bake (a series gets one per step: volume_0001.vdb, "
                    "...). Each is written whole (temporary name, then renamed); files "
                    "already there are kept, so a re-run resumes")
    vdb_voxel_size: FloatProperty(
        name="Voxel Size", default=0.0, min=0.0, precision=4, unit="LENGTH",
        description="Voxel side of the bake in world units. 0 = from the scene camera: "
                    "camera cascades of about a pixel at each depth (or, with them off, one "
                    "grid of a pixel at the nearest particle it sees), never more than "
                    "256^3 voxels. Halving it gives 8x the voxels, memory and bake time")
    vdb_cascades: BoolProperty(
        name="Camera Cascades", default=True,
        description="With no voxel size: voxels coarser with distance from the camera "
                    "(twice the size each time the depth doubles, up to 6 grids, each "
                    "active only in its own part of space), about a pixel everywhere; off "
                    "= one grid of the nearest pixel's size")
    vdb_fields: StringProperty(
        name="Fields", default="density",
        description="Scalar fields to bake, comma-separated, one grid each (velocity comes "
                    "as a vector grid when the file has one)")
    composite_scene: PointerProperty(
        type=bpy.types.Scene, name="Volume Scene",
        description="Companion scene that renders this scene's SPH volume with the SPH Volume "
                    "engine for the compositor (set up by Composite Over Scene)")
    composite_source: PointerProperty(
        type=bpy.types.Scene, name="Volume Of",
        description="The scene whose datasets, camera and surfaces this companion renders")


CLASSES = (SPHVolumeDataset, SPHVolumeScene)


def register_properties():
    bpy.types.Object.sph_volume = PointerProperty(type=SPHVolumeDataset)
    bpy.types.Scene.sph_volume = PointerProperty(type=SPHVolumeScene)


def unregister_properties():
    del bpy.types.Object.sph_volume
    del bpy.types.Scene.sph_volume
