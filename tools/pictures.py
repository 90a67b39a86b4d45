"""Make the README's pictures of real data, headless, through the extension as a user would:
  docs/dam_break_tank.png   SPlisHSPlasH dam-break frame (iso-surface + volume, SPH Volume
                            engine) composited over a Cycles render of a tank
  docs/phantom_log_density.png  Phantom snapshot, log density (SPH Volume engine)
  docs/dam_break_baked.png  the dam-break frame baked to OpenVDB, lit by a sun in Cycles
  docs/phantom_views.png    the Phantom snapshot as SPLASH draws it: a cross-section and a
                            column-density projection, each with its colour bar, units and
                            time; and a slice of the dam-break frame with its streamlines
Run: bash tools/pictures.sh  (needs ../shared/data, written by those codes' own tools)."""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sph_volume_pics_"))
sys.path.insert(0, str(ROOT / "tools"))

import load_extension  # noqa: E402


def look_at(obj, target):
    from mathutils import Vector
    obj.rotation_euler = (Vector(target) - obj.location).to_track_quat("-Z", "Y").to_euler()


def add_camera(scene, location, target, lens=35.0):
    import bpy
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.data.lens = lens
    look_at(cam, target)
    scene.camera = cam
    return cam


def add_box(name, centre, size, material):
    import bpy
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=centre)
    box = bpy.context.object
    box.name = name
    box.scale = size
    box.data.materials.append(material)
    return box


def tank_material():
    import bpy
    mat = bpy.data.materials.new("tank")
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.55, 0.57, 0.6, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.35
    return mat


def add_tank(x=(-2.02, 2.02), y=(-0.76, 0.76), height=0.9, wall=0.03):
    """Floor, back and side walls, a low front lip: the fluid's domain, open to the camera."""
    mat = tank_material()
    cx, cy = sum(x) / 2, sum(y) / 2
    lx, ly = x[1] - x[0], y[1] - y[0]
    add_box("floor", (cx, cy, -wall / 2), (lx + 2 * wall, ly + 2 * wall, wall), mat)
    add_box("back", (cx, y[1] + wall / 2, height / 2), (lx + 2 * wall, wall, height), mat)
    add_box("left", (x[0] - wall / 2, cy, height / 2), (wall, ly, height), mat)
    add_box("right", (x[1] + wall / 2, cy, height / 2), (wall, ly, height), mat)
    add_box("lip", (cx, y[0] - wall / 2, 0.06), (lx + 2 * wall, wall, 0.12), mat)


def add_light(scene):
    import bpy
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (0.7, 0.3, 0.9)
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.33, 0.38, 1)
    scene.world = world


def dam_break(out, width, height, samples):
    import bpy
    from sph_volume_render.operators import api, scene_composite
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    path = DATA / "splishsplash" / "dam_break_frame_9_6859_particles.bgeo"
    fluid = api.import_dataset(str(path), up_axis="Y")     # SPlisHSPlasH is Y-up
    s = fluid.sph_volume
    # the free surface at half the rest density, the fluid's density inside it
    s.field, s.mode, s.colormap, s.scaling = "density", "hybrid", "ocean", "linear"
    rest = 1000.0   # SPlisHSPlasH default rest density (the reader assumes it too)
    s.auto_range, s.range_min, s.range_max = False, 0.3 * rest, 1.05 * rest
    s.iso_values = (0.5 * rest, 0.0, 0.0, 0.0)
    s.iso_colour = (0.35, 0.6, 0.95, 0.45)
    s.unit_length, s.max_opacity = 0.4, 0.6
    add_tank()
    add_light(scene)
    add_camera(scene, (0.6, -3.6, 2.1), (-0.9, 0.0, 0.2))
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.device = samples, "CPU"
    finish(scene, width, height, out / "dam_break_tank.png")
    scene_composite.enable_composite(scene)
    return render_png(scene, out / "dam_break_tank.png")


def phantom(out, width, height):
    import bpy
    from sph_volume_render.operators import api
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    gas = api.import_dataset(str(DATA / "phantom" / "adiabatic_00000.h5"))
    s = gas.sph_volume
    s.field, s.scaling, s.colormap = "density", "log", "fire"
    s.auto_range, s.range_min, s.range_max = False, 0.03, 1.3   # shock: 0.125 | 1
    s.unit_length, s.max_opacity = 0.25, 0.9
    add_camera(scene, (0.35, -0.95, 0.35), (-0.05, 0.0, 0.0), lens=30.0)
    scene.render.engine = "SPH_VOLUME"
    finish(scene, width, height, out / "phantom_log_density.png")
    return render_png(scene, out / "phantom_log_density.png")


def dam_break_baked(out, width, height, samples):
    """The dam-break frame baked to OpenVDB and lit by Cycles: a sun, the fluid's shadow in
    the tank (issue 31's picture)."""
    import bpy
    from sph_volume_render.operators import api
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    path = DATA / "splishsplash" / "dam_break_frame_9_6859_particles.bgeo"
    fluid = api.import_dataset(str(path), up_axis="Y")     # SPlisHSPlasH is Y-up
    s = fluid.sph_volume
    s.field, s.colormap, s.scaling = "density", "ocean", "linear"
    s.auto_range, s.range_min, s.range_max = False, 300.0, 1050.0
    s.unit_length, s.max_opacity = 0.01, 0.95
    add_tank()
    add_light(scene)
    # a low sun from the left: the fluid's shadow falls across the tank's floor
    scene.objects["Sun"].rotation_euler = (0.0, -1.05, 0.35)
    add_camera(scene, (0.6, -3.6, 2.1), (-0.9, 0.0, 0.2))
    with tempfile.TemporaryDirectory() as tmp:
        api.bake_openvdb(str(Path(tmp) / "dam_break.vdb"), fluid, scene, voxel_size=0.015)
        scene.render.engine = "CYCLES"
        scene.cycles.samples, scene.cycles.device = samples, "CPU"
        finish(scene, width, height, out / "dam_break_baked.png")
        return render_png(scene, out / "dam_break_baked.png")


#: The views figure: panels this many pixels tall, their maps this many wide.
VIEW_ROWS, VIEW_COLS = 300, 170
BAR_BACKGROUND = (0.02, 0.02, 0.025)


def slice_panel(ds, mode, location, rotation, half_sides, vectors=None,
                colour=(1.0, 0.55, 0.1, 1.0)):
    """A slice plane of ``ds`` (world ``location``, ``rotation``, local half sides) as the
    user makes one: its map in the dataset's colours, its vectors over it, its colour bar
    (field, units, time) beside it. (rows, cols, 4) premultiplied linear, rows top-down."""
    import bpy
    import numpy as np
    from sph_volume_render.gpu_shaders.overlay.colour_bar import render_colour_bar
    from sph_volume_render.operators import overlay, slice_plane, slice_vectors
    from sph_volume_render.sph_volume.views.colour_bar import over
    plane = slice_plane.add_slice_plane(bpy.context, ds, mode)
    plane.location, plane.rotation_euler = location, rotation
    plane.scale = (*half_sides, 1.0)
    if vectors:
        s = plane.sph_volume_slice
        s.vectors, s.vector_spacing, s.vector_width = vectors, 14.0, 1.2
        s.vector_colour = colour
    bpy.context.view_layer.update()
    shape = (VIEW_ROWS, VIEW_COLS)
    values, field, particles = slice_plane.slice_map(plane, shape)
    tf = slice_plane.map_transfer(plane, values, field, particles)
    image = slice_plane.map_preview(values, tf, (slice_vectors.vector_layer(plane, shape),))
    layout, pixels = overlay.colour_bar(ds, tf, VIEW_ROWS - 16, field,
                                        slice_plane.map_kind(plane))
    bar = render_colour_bar(layout, pixels)[::-1]   # rows top-down
    column = np.zeros((VIEW_ROWS, layout.width + 8, 4), np.float32)
    top = (VIEW_ROWS - layout.height) // 2
    column[top:top + layout.height, 4:4 + layout.width] = bar
    background = np.ones_like(column)
    background[..., :3] = BAR_BACKGROUND
    return np.concatenate([image, over(column, background)], axis=1)


def views(out):
    """The README's views figure: the Phantom shock tube (its tube along the maps' rows, the
    dense gas above) cut through z = 0 and projected along z, and a horizontal slice of the
    dam-break frame with its streamlines (the Phantom file's velocities are all 0: t = 0)."""
    import bpy
    import numpy as np
    from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
    from sph_volume_render.operators import api
    from sph_volume_render.sph_volume.write.png import to_srgb8, write_png
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_gpu_context()   # the colour bars are drawn with gpu + blf into an offscreen
    t0 = time.perf_counter()
    gas = api.import_dataset(str(DATA / "phantom" / "adiabatic_00000.h5"))
    s = gas.sph_volume
    s.field, s.scaling, s.colormap = "density", "log", "fire"
    s.auto_range, s.range_min, s.range_max = False, 0.05, 2.5   # shock: 0.125 | 1
    half = (0.16, 0.16 * VIEW_ROWS / VIEW_COLS)   # y across, x along the rows (turned 90)
    panels = [slice_panel(gas, mode, (0.0, 0.0, 0.0), (0.0, 0.0, np.pi / 2), half)
              for mode in ("cross_section", "projection")]
    path = DATA / "splishsplash" / "dam_break_frame_9_6859_particles.bgeo"
    fluid = api.import_dataset(str(path), up_axis="Y")     # SPlisHSPlasH is Y-up
    f = fluid.sph_volume
    f.field, f.colormap, f.scaling = "speed", "ocean", "linear"   # SPLASH: speed, and vectors
    f.auto_range, f.range_min, f.range_max = False, 0.0, 5.0
    m = np.array(fluid.matrix_world)
    centre = m[:3, 3]
    panels.append(slice_panel(fluid, "cross_section", (centre[0], centre[1], 0.12),
                              (0.0, 0.0, np.pi / 2), (0.45, 0.45 * VIEW_ROWS / VIEW_COLS),
                              vectors="streamlines"))
    image = np.concatenate(panels, axis=1)
    write_png(out / "phantom_views.png", to_srgb8(image))
    return out / "phantom_views.png", time.perf_counter() - t0


def finish(scene, width, height, path):
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_mode = "PNG", "RGB"
    scene.render.filepath = str(path)


def render_png(scene, path):
    import bpy
    t0 = time.perf_counter()
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return path, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--samples", type=int, default=32, help="Cycles samples of the tank")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--only", nargs="+", choices=("tank", "phantom", "baked", "views"),
                    help="make only these pictures")
    args = ap.parse_args()
    if not DATA.is_dir():
        sys.exit(f"the real data files are not at {DATA}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ext = load_extension.load()
    ext.register()
    pictures = {"tank": lambda: dam_break(out, args.width, args.height, args.samples),
                "phantom": lambda: phantom(out, args.width, args.height),
                "baked": lambda: dam_break_baked(out, args.width, args.height, args.samples),
                "views": lambda: views(out)}
    for name in args.only or pictures:
        path, seconds = pictures[name]()
        print(f"{path} ({seconds:.1f} s)")
    ext.unregister()


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
