"""One headless Blender that renders frames on request: the bpy side of farm/dask_frames.py.

    python farm/frame_server.py -- <tools/example_render_script.py arguments>
    blender -b scene.blend --python-exit-code 1 -P farm/frame_server.py -- <same arguments>

It sets the scene up once, the way tools/example_render_script.py does (import, field,
range, resolution, camera), then reads frame numbers from stdin, one per line, and renders
each with the scripting API's ``render_animation`` (one whole EXR per frame, written under a
temporary name and renamed; an existing frame is skipped unless --overwrite). With
``--bake out.vdb --voxel-size V`` it bakes each requested step's .vdb instead, the file the
script's own --bake writes for that step (``bake_openvdb``, also whole files, also skipped
when there). It answers on stdout with one JSON line per request; everything else Blender
or the extension prints goes to stderr, so those lines stay parseable. It exits at the end
of stdin, and also when the process that started it is gone (a killed Dask worker must not
leave a Blender behind, holding a GPU, rendering frames nobody asked for any more).

Keeping one Blender per worker for many frames pays Blender's start, the GPU context, the
import and the hierarchy build once, not per frame.
"""
import json
import os
import sys
import threading
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import example_render_script as script  # noqa: E402  (its argument parser and helpers)

READY = "ready"


def leave_when_orphaned(parent, poll_s=0.5):
    """Exit at once if ``parent`` stops being our parent (it died; we were re-parented)."""
    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(3)
    threading.Thread(target=watch, daemon=True).start()


def prepare(args):
    """The scene of tools/example_render_script.py (its own prepare()), so frames made here
    are the frames that script makes (tests/farm/test_farm_dask.py compares the bytes)."""
    return script.prepare(args, temp_prefix="sph_farm_")


def renderer(api, args, scene, obj):
    """One frame's EXR, as the render script's animation writes it."""
    def render(frame):
        out = api.render_animation(args.out, scene, obj, frame, frame,
                                   skip_existing=not args.overwrite)
        info = out["frames"][0]
        return {"file": info["exr"], "exr": info["exr"], "skipped": info["skipped"]}
    return render


def baker(api, args, scene, obj):
    """One step's .vdb, the very file the render script's --bake writes for it: the same
    frames (so the same names: a sequence's <stem>_<frame>.vdb when there are several),
    the fixed --voxel-size, and links for the frames the step holds (its show_volume
    makes them). Each file is written under a temporary name and renamed (write_vdb)."""
    import bpy
    bake = sys.modules[api.bake_openvdb.__module__]
    steps = bake.bake_frames(obj, scene, script.bake_frames(args))
    path = bpy.path.abspath(args.bake)
    many = len(steps) > 1
    following = dict(zip(steps, steps[1:]))

    def bake_step(frame):
        out = api.bake_openvdb(path, obj, scene, args.voxel_size, frames=[frame],
                               skip_existing=not args.overwrite, volume_object=False,
                               sequence=many)
        if frame in following:
            nxt = following[frame]
            bake.link_held_frames(out["files"] + [bake.file_for_frame(path, nxt, many)],
                                  [frame, nxt])
        return {"file": out["files"][0], "skipped": bool(out["skipped"])}
    return bake_step


def serve(answer, parent):
    args = script.script_args()
    script.check_farm_bake(args)    # a fixed voxel size, or each step's file another grid
    api, scene, obj = prepare(args)
    step = (baker if args.bake else renderer)(api, args, scene, obj)
    # the GPU context before the orphan watch's thread: Blender 4.5 makes it with a
    # throw-away render, which must not have another Python thread running beside it
    # (a parent that died meanwhile is seen at the watch's first look)
    api.ensure_gpu_context()
    leave_when_orphaned(parent)
    answer({"status": READY, "pid": os.getpid()})
    for line in sys.stdin:
        if not line.strip():
            continue
        frame = int(line)
        t0 = time.perf_counter()
        try:
            reply = step(frame)
        except Exception as exc:   # report it and stay up: the next frame may be fine
            answer({"status": "error", "frame": frame, "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc()})
            continue
        answer({"status": "done", "frame": frame, **reply,
                "seconds": time.perf_counter() - t0, "pid": os.getpid()})


def main():
    # Answers go to the real stdout; fd 1 itself is pointed at stderr for everything else
    # (Blender's C code prints to fd 1 too, and a half line of it would spoil a JSON line).
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    parent = os.getppid()

    def answer(message):
        try:
            answers.write(json.dumps(message) + "\n")
            answers.flush()
        except OSError:           # nobody reads any more: the worker is gone
            os._exit(3)

    try:
        serve(answer, parent)
    except BaseException as exc:    # set-up failed: say why before leaving
        answer({"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc()})
        status = 1
    else:
        status = 0
    answers.flush()
    sys.stderr.flush()
    os._exit(status)    # the bpy module can hang at exit (GPU worker threads)


if __name__ == "__main__":
    main()
