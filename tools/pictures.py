"""Make the README's pictures of real data, headless, through the extension as a user would:
  docs/dam_break_tank.png   SPlisHSPlasH dam-break frame (iso-surface + volume, SPH Volume
                            engine) composited over a Cycles render of a tank
  docs/phantom_log_density.png  Phantom snapshot, log density (SPH Volume engine)
  docs/dam_break_baked.png  the dam-break frame baked to OpenVDB, lit by a sun in Cycles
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
    ap.add_argument("--only", nargs="+", choices=("tank", "phantom", "baked"),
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
                "baked": lambda: dam_break_baked(out, args.width, args.height, args.samples)}
    for name in args.only or pictures:
        path, seconds = pictures[name]()
        print(f"{path} ({seconds:.1f} s)")
    ext.unregister()


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
