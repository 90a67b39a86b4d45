"""Render a series' frames on Dask workers, each with its own headless Blender.

    from dask.distributed import Client, LocalCluster
    from farm.dask_frames import FrameJob, render_frames

    job = FrameJob(["--data", "/data/snap_0000.h5", "--series",
                    "--out", "/data/frames/snap_####.exr", "--resolution", "960", "540"])
    with LocalCluster(n_workers=2, threads_per_worker=1) as cluster, Client(cluster) as client:
        report = render_frames(client, job, range(1, 241))

The arguments are those of tools/example_render_script.py. One task per frame; the first
task a worker runs starts a Blender (farm/frame_server.py) that stays up for the worker's
later frames of the same job, so Blender's start, the GPU context and the import are paid
once per worker. Frames are whole EXR files (temporary name, then rename), so:

* a worker that dies loses only the frame it was rendering; Dask gives that task to another
  worker, and the frames already written stay as they are;
* ``render_frames`` submits only the frames whose file is missing, so a re-run after an
  interruption renders exactly what is missing (``overwrite=True`` renders everything).

With the render script's ``--bake out.vdb --voxel-size V`` a task bakes one time step's
.vdb instead, the file the script's own --bake writes for that step; the same rules hold
(whole files, existing steps skipped). A bake without --voxel-size is refused.

Dask is the scheduler; this module only says what one task is. On SLURM or PBS, make the
Client from dask-jobqueue (docs/farm.md). Workers need one thread each (Blender renders one
frame at a time) and this repository on their PYTHONPATH.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Optional, Sequence

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "tools") not in sys.path:   # the render script's own argument parser
    sys.path.insert(0, str(ROOT / "tools"))
SERVER = ROOT / "farm" / "frame_server.py"


@dataclass(frozen=True)
class FrameJob:
    """What to render: tools/example_render_script.py's arguments (the part after "--").

    ``blender``: a Blender executable to run the frames in (the extension installed there),
    with ``blendfile`` opened first; by default the workers' own Python runs them with the
    ``bpy`` module and this checkout's extension."""
    script_args: Sequence[str]
    blender: Optional[str] = None
    blendfile: Optional[str] = None

    def __post_init__(self):     # hashable: a worker keeps one Blender per job
        object.__setattr__(self, "script_args", tuple(str(a) for a in self.script_args))

    def command(self):
        args = list(self.script_args)
        if self.blender is None:
            return [sys.executable, str(SERVER), "--", *args]
        blend = [self.blendfile] if self.blendfile else []
        return [self.blender, "-b", *blend, "--python-exit-code", "1", "--python",
                str(SERVER), "--", *args]

    def parsed(self):
        """The arguments as the render script reads them (its own parser), parsed once."""
        return self._parsed

    @cached_property
    def _parsed(self):
        import example_render_script
        saved = sys.argv
        sys.argv = ["render", "--", *self.script_args]
        try:
            args = example_render_script.script_args()
        finally:
            sys.argv = saved
        example_render_script.check_farm_bake(args)    # before any worker starts a Blender
        return args

    def _absolute(self, path):
        """``path`` as bpy.path.abspath reads it: '//' is the blend file's folder."""
        if path.startswith("//"):
            base = os.path.dirname(os.path.abspath(self.blendfile)) if self.blendfile else ""
            path = os.path.join(base, path[2:])
        return os.path.abspath(path)

    def frame_file(self, frame):
        """The file of ``frame``: with --bake, the step's .vdb as operators.bake.file_for_frame
        names it (a sequence's <stem>_<frame>.vdb when the bake has several frames); else
        the EXR as operators.api.frame_path names it (a pattern's last run of '#' becomes the
        zero-padded frame, a folder gets frame_####.exr). Both without bpy."""
        if self.parsed().bake:
            root, ext = os.path.splitext(self._absolute(self.parsed().bake))
            if len(self.frames()) == 1:
                return root + (ext or ".vdb")
            return f"{root.rstrip('_')}_{frame:04d}{ext or '.vdb'}"
        head, name = os.path.split(self._absolute(self.parsed().out))
        if "#" not in name:
            head, name = os.path.join(head, name), "frame_####.exr"
        end = name.rindex("#") + 1
        start = len(name[:end].rstrip("#"))
        return os.path.join(head, f"{name[:start]}{frame:0{end - start}d}{name[end:]}")

    def frames(self):
        """The frames the script itself would render, where the arguments say it: --frames,
        or the frames of a --series (read from the file names, not the data); with --bake,
        the frames it bakes: --frames, or each step's first frame."""
        return self._frames

    @cached_property
    def _frames(self):     # (frame_file asks for every frame: the folder is listed once)
        args = self.parsed()
        if args.frames:
            return range(args.frames[0], args.frames[1] + 1)
        if args.series and args.data:
            from sph_volume.io.series import Series, numbered_pattern
            data = args.data if os.path.isdir(args.data) else numbered_pattern(args.data)
            s = Series(data, start_frame=args.start_frame, frames_per_step=args.frames_per_step)
            if args.bake:      # as operators.bake.bake_frames picks them
                return sorted({int(round(s.frame_for_step(i))) for i in range(len(s))})
            return range(s.start_frame, int(round(s.end_frame)) + 1)
        raise ValueError("say which frames: pass frames=..., or --frames or --series")


class FrameServer:
    """A farm/frame_server.py child of this worker process, kept for later frames."""

    def __init__(self, job: FrameJob):
        self.proc = subprocess.Popen(job.command(), stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, bufsize=1)
        hello = self._answer()
        if hello.get("status") != "ready":
            self.close()
            raise RuntimeError(f"the frame server did not start: {hello.get('error')}\n"
                               f"{hello.get('traceback', '')}")

    def alive(self):
        return self.proc.poll() is None

    def _answer(self):
        # The server writes only JSON lines on this pipe; its chatter goes to stderr.
        line = self.proc.stdout.readline()
        if not line:
            code = self.proc.wait()
            return {"status": "failed", "error": f"the frame server exited ({code})"}
        return json.loads(line)

    def render(self, frame):
        self.proc.stdin.write(f"{int(frame)}\n")
        self.proc.stdin.flush()
        reply = self._answer()
        if reply.get("status") != "done":
            raise RuntimeError(f"frame {frame}: {reply.get('error')}\n"
                               f"{reply.get('traceback', '')}")
        return reply

    def close(self):
        if self.alive():
            self.proc.stdin.close()      # the server leaves at the end of its input
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


# One server per job in each worker process; a lock because a worker with several threads
# must still hand one Blender one frame at a time.
_servers: dict = {}
_lock = threading.Lock()
_KEEP = 2      # servers kept per worker (a few jobs sharing workers), the oldest closed first


def _server_for(job):
    server = _servers.get(job)
    if server is None or not server.alive():
        _servers.pop(job, None)
        server = _servers[job] = FrameServer(job)   # (dicts keep insertion order)
        while len(_servers) > _KEEP:
            _servers.pop(next(iter(_servers))).close()
    return server


def render_frame(job: FrameJob, frame: int) -> dict:
    """A Dask task: render one frame in this worker's Blender for ``job``."""
    with _lock:
        server = _server_for(job)
        reply = server.render(frame)
    return {**reply, "worker_pid": os.getpid()}


def missing_frames(job: FrameJob, frames):
    return [f for f in frames if not os.path.exists(job.frame_file(f))]


def render_frames(client, job: FrameJob, frames=None, overwrite=False, on_frame=None):
    """Render ``frames`` (default: ``job.frames()``) on the client's workers. Returns
    {'rendered': frames this run rendered, 'found': frames a task found written when it
    came to them (by another run, or by the Blender of a worker killed just after it
    finished them), 'existing': frames not submitted because their file existed,
    'results': per-frame dicts, 'seconds': wall time}. ``on_frame(result)`` is called as
    each frame comes back."""
    from dask.distributed import as_completed

    if overwrite and not job.parsed().overwrite:   # the Blender decides: tell it
        job = replace(job, script_args=(*job.script_args, "--overwrite"))
    frames = list(job.frames() if frames is None else frames)
    todo = frames if job.parsed().overwrite else missing_frames(job, frames)
    todo_set = set(todo)
    t0 = time.perf_counter()
    # fresh keys: a frame is a side effect (a file), never a result to reuse from a
    # previous run that the scheduler may still remember
    # retries=1: a frame whose Blender crashed is tried once more, in a fresh Blender
    run = uuid.uuid4().hex[:8]
    # Each frame's future is let go as soon as its result is here: a finished frame's
    # result lives on the worker that rendered it, and while a client holds the future, the
    # scheduler recomputes it when that worker dies, which renders the finished frame again
    # (with overwrite, or wherever its file was moved away meanwhile).
    futures = as_completed([client.submit(render_frame, job, f, key=f"sph-frame-{run}-{f}",
                                          pure=False, retries=1) for f in todo])
    results = []
    for future in futures:
        result = future.result()
        future.release()
        results.append(result)
        if on_frame is not None:
            on_frame(result)
    results.sort(key=lambda r: r["frame"])
    return {"rendered": [r["frame"] for r in results if not r["skipped"]],
            "found": [r["frame"] for r in results if r["skipped"]],
            "existing": [f for f in frames if f not in todo_set],
            "results": results, "seconds": time.perf_counter() - t0}
