"""Render the bundled demo dataset through the extension, headless, to EXR and PNG.

The dataset is made by our own code (sph_volume.demo.clustered_cloud: clumps in a halo,
h and rho from the SPH density sum), written in the documented .npz layout, imported with
the File > Import operator and rendered with the "Render SPH Volume to EXR" operator."""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sph_volume_demo_"))
sys.path.insert(0, str(ROOT / "tools"))

import load_extension  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--particles", type=int, default=20000)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--out", default=str(ROOT / "out"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    import bpy
    from mathutils import Vector

    ext = load_extension.load()
    from sph_volume_render.sph_volume.demo import clustered_cloud
    from sph_volume_render.sph_volume.io.npz import write_npz

    t = time.perf_counter()
    data = out / f"demo_cloud_{args.particles}.npz"
    made = not data.exists()
    if made:   # generated once, then reused
        write_npz(data, clustered_cloud(n=args.particles))
    t_make = time.perf_counter() - t

    ext.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.sph_volume.import_file(filepath=str(data))
    dataset = scene.objects[0]
    dataset.sph_volume.field = "density"
    # the halo below the range stays clear; the clumps glow
    import numpy as np
    rho = np.load(data)["density"]
    dataset.sph_volume.auto_range = False
    dataset.sph_volume.range_min, dataset.sph_volume.range_max = np.quantile(rho, [0.3, 0.999])
    dataset.sph_volume.unit_length = 0.3    # world units over which the opacity applies
    cam_data = bpy.data.cameras.new("Camera")
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (1.8, -3.4, 1.3)
    cam.rotation_euler = (Vector((0, 0, 0)) - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = args.width, args.height
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()

    from sph_volume_render.operators.api import render_to_exr
    result = render_to_exr(str(out / "demo.exr"), scene, dataset, png=True)
    print(f"demo dataset: {args.particles} particles {'made' if made else 'reused'}: {data} "
          f"({t_make:.2f} s)")
    print("time split (s): " + ", ".join(f"{k} {result[k]:.3f}" for k in
                                          ("read", "hierarchy", "select", "plan", "resample",
                                           "raycast", "write")))
    print(f"EXR: {result['exr']}")
    print(f"PNG: {result['png']}")
    ext.unregister()


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
