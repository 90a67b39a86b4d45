"""Render an SPH snapshot or time series to EXR from a script (a render farm's way in).

With Blender (the extension installed and enabled; arguments after ``--``):

    blender -b scene.blend -P tools/example_render_script.py -- \\
        --data /data/snap_0000.h5 --series --out //frames/snap_####.exr

With the ``bpy`` module (the extension loaded from this checkout):

    python tools/example_render_script.py --data /data/snap_0000.h5 --series \\
        --out /tmp/frames/snap_####.exr --frames 1 24

With ``--bake out.vdb`` it bakes the field to OpenVDB instead (``api.bake_openvdb``).

The scene's camera is used; a scene without one gets a camera looking at the data. One
EXR per frame (R, G, B, A premultiplied, Z depth, T transmittance), each written whole;
frames already written are skipped, so re-running after an interruption resumes.
"""
import argparse
import importlib
import os
import sys
import tempfile
from pathlib import Path


def script_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    ap = argparse.ArgumentParser(description="Render SPH data to EXR frames")
    ap.add_argument("--data", help="snapshot to import (the first step with --series); "
                                   "omit to render the dataset already in the .blend")
    ap.add_argument("--series", action="store_true",
                    help="import the numbered files beside --data as time steps")
    ap.add_argument("--start-frame", type=int, default=1, help="frame of the first step")
    ap.add_argument("--frames-per-step", type=float, default=1.0)
    ap.add_argument("--field", default="density")
    ap.add_argument("--scaling", choices=("log", "linear"), default="log")
    ap.add_argument("--range", type=float, nargs=2, metavar=("MIN", "MAX"),
                    help="field range of the transfer function (default: automatic)")
    ap.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    ap.add_argument("--frames", type=int, nargs=2, metavar=("START", "END"),
                    help="frame range (default: the scene's, or the series' steps)")
    ap.add_argument("--out", default="//sph_frames/frame_####.exr",
                    help="EXR pattern (#### = frame number) or folder")
    ap.add_argument("--still", action="store_true", help="one EXR of the current frame only")
    ap.add_argument("--overwrite", action="store_true", help="re-render existing frames")
    ap.add_argument("--bake", metavar="VDB",
                    help="bake to OpenVDB instead (one .vdb per step; existing ones kept)")
    ap.add_argument("--voxel-size", type=float,
                    help="the bake's voxel size (default: from the scene camera)")
    return ap.parse_args(argv)


def extension_api():
    """The extension's `operators.api` module: the installed extension if Blender has it
    enabled, else this checkout loaded and registered (the bpy-module case)."""
    import addon_utils
    for mod in addon_utils.modules():
        if mod.__name__.split(".")[-1] == "sph_volume_render":
            if not addon_utils.check(mod.__name__)[1]:
                addon_utils.enable(mod.__name__, default_set=True)
            return importlib.import_module(mod.__name__ + ".operators.api")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import load_extension
    ext = load_extension.load()
    if not hasattr(__import__("bpy").types.Object, "sph_volume"):
        ext.register()
    return importlib.import_module("sph_volume_render.operators.api")


def ensure_camera(scene, obj):
    """The scene's camera, or a new one looking at the dataset's box from the front."""
    import bpy
    from mathutils import Vector
    if scene.camera is not None:
        return scene.camera
    cam = bpy.data.objects.new("SPH Camera", bpy.data.cameras.new("SPH Camera"))
    scene.collection.objects.link(cam)
    centre, size = obj.location.copy(), max(obj.scale) * 2.0
    cam.location = centre + Vector((0.0, -2.2 * size, 0.8 * size))
    cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.clip_end = 100.0 * size
    scene.camera = cam
    bpy.context.view_layer.update()
    return cam


def prepare(args, temp_prefix="sph_script_"):
    """The scene this script renders, up to its first render: (api module, scene, dataset
    object). farm/frame_server.py calls this too, so farm frames are this script's frames."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix=temp_prefix))
    import bpy
    api = extension_api()
    scene = bpy.context.scene
    if args.data:
        obj = api.import_dataset(args.data, series=args.series, start_frame=args.start_frame,
                                 frames_per_step=args.frames_per_step)
    else:
        obj = api.find_dataset(scene)
    s = obj.sph_volume
    s.field, s.scaling = args.field, args.scaling
    if args.range:
        s.auto_range = False
        s.range_min, s.range_max = args.range
    if args.resolution:
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100
    ensure_camera(scene, obj)
    return api, scene, obj


def bake_frames(args):
    """The frames --bake is given: --frames, or None (the bake's own choice: every step of
    a series, else the current frame). farm/frame_server.py asks this too."""
    return None if not args.frames else range(args.frames[0], args.frames[1] + 1)


def check_farm_bake(args):
    """A bake spread over farm tasks needs --voxel-size: each task would otherwise take the
    camera's voxel size at its own first step, and the series' files would be different
    grids (one process takes the first step's for all, so it needs none)."""
    if args.bake and not args.voxel_size:
        raise ValueError(f"--bake {args.bake} on a farm needs --voxel-size: a voxel size from "
                         "the camera at each task's step would make each file another grid")


def main():
    args = script_args()
    api, scene, obj = prepare(args)
    import bpy
    s = obj.sph_volume
    if args.bake:
        out = api.bake_openvdb(bpy.path.abspath(args.bake), obj, scene, args.voxel_size,
                               frames=bake_frames(args), skip_existing=not args.overwrite)
        print(f"{len(out['written'])} written, {len(out['skipped'])} skipped: "
              + ", ".join(out["files"]))
        return
    if args.still:
        out = api.render_to_exr(bpy.path.abspath(args.out.replace("#", "0")), scene, obj)
        print(f"wrote {out['exr']}")
        return
    if args.frames:
        start, end = args.frames
    elif s.series:
        start = s.start_frame
        end = int(round(s.start_frame + (s.n_steps - 1) * s.frames_per_step))
    else:
        start, end = scene.frame_start, scene.frame_end
    out = api.render_animation(args.out, scene, obj, start, end,
                               skip_existing=not args.overwrite)
    for info in out["frames"]:
        what = "skipped (exists)" if info["skipped"] else \
            f"{info['resample'] + info['raycast']:.2f} s on the GPU"
        print(f"frame {info['frame']}: {info['exr']} {what}")
    print(f"{len(out['written'])} written, {len(out['skipped'])} skipped")


if __name__ == "__main__":
    main()
    import bpy
    if not bpy.app.binary_path:
        # the bpy module can hang at process exit (GPU worker threads); leave once done
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
