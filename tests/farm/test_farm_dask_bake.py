"""OpenVDB bakes of a series on Dask workers (farm/dask_frames.py with the render script's
--bake), each step's .vdb baked in a worker's frame server.

The files must hold, voxel for voxel, what tools/example_render_script.py --bake writes in
one process (same names, same held-frame links, same grids). A worker killed after it
finished steps loses none of them (same inode and mtime), and a re-run bakes exactly the
missing steps. A worker and its Blender killed half-way through writing a step's file leave
no partial .vdb under a step's name. A bake without --voxel-size is refused in one line,
before any cluster or Blender starts."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/setup.sh")
distributed = pytest.importorskip("dask.distributed",
                                  reason="dask is not installed; run tools/setup.sh")

from farm.dask_frames import FrameJob, FrameServer, render_frame, render_frames  # noqa: E402
from tests.farm.test_farm_dask import (die_in_write_env, run_script_in_one_process,  # noqa: E402
                                       settle, stamps, worker_killer, workers_env,
                                       write_series)

ROOT = Path(__file__).resolve().parents[2]
STEPS, FRAMES_PER_STEP = 8, 2
STEP_FRAMES = [1 + FRAMES_PER_STEP * i for i in range(STEPS)]      # 1, 3, ..., 15
VOXEL = 0.4        # the clouds span about 15 units: grids of about 40^3


def bake_args(data, out, voxel=VOXEL):
    size = ["--voxel-size", str(voxel)] if voxel else []
    return ["--data", str(data / "snap_0000.npz"), "--series", "--frames-per-step",
            str(FRAMES_PER_STEP), "--bake", str(out), *size]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_series(tmp_path_factory.mktemp("series"), STEPS)


@pytest.fixture(scope="module")
def reference(data, tmp_path_factory):
    """The folder tools/example_render_script.py --bake fills in one process."""
    out = tmp_path_factory.mktemp("one_process")
    done = run_script_in_one_process(bake_args(data, out / "vdb" / "fluid.vdb"), out)
    assert f"{STEPS} written, 0 skipped" in done.stdout, done.stdout[-1000:]
    return out / "vdb"


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as c:
            yield c


def step_files(folder):
    return {f: folder / f"fluid_{f:04d}.vdb" for f in STEP_FRAMES}


def voxels(path):
    """{grid name: (class, voxel size, first active index, active count, values over the
    active bounding box)} of a .vdb, read with Blender's openvdb."""
    from sph_volume_render.operators.bake import openvdb_module
    grids, _ = openvdb_module().readAll(str(path))
    out = {}
    for g in grids:
        lo, hi = g.evalActiveVoxelBoundingBox()
        values = np.zeros(tuple(b - a + 1 for a, b in zip(lo, hi)), np.float32)
        g.copyToArray(values, ijk=lo)
        out[g.name] = (str(g.gridClass), tuple(g.transform.voxelSize()), tuple(lo),
                       g.activeVoxelCount(), values)
    return out


def assert_same_bake(folder, reference, leftovers=()):
    """The same file names (steps and the links of their held frames), each link the file
    of its step, every grid the same voxel for voxel (the bytes differ: OpenVDB writes a
    fresh UUID into every file); ``leftovers``: other names the folder may hold."""
    assert sorted(set(os.listdir(folder)) - set(leftovers)) == sorted(os.listdir(reference))
    for name in os.listdir(reference):
        frame = int(name[len("fluid_"):-len(".vdb")])
        step = max(f for f in STEP_FRAMES if f <= frame)
        assert os.path.samefile(folder / name, step_files(folder)[step]), name
    for f, path in step_files(folder).items():
        mine, theirs = voxels(path), voxels(step_files(reference)[f])
        assert list(mine) == list(theirs) == ["density"], f
        for name, (cls, size, lo, count, values) in theirs.items():
            assert mine[name][:4] == (cls, size, lo, count), (f, name)
            assert count > 1000 and np.array_equal(mine[name][4], values), (f, name)


def test_a_dask_bake_is_the_one_process_bake_voxel_for_voxel(client, data, reference,
                                                             tmp_path):
    job = FrameJob(bake_args(data, tmp_path / "vdb" / "fluid.vdb"))
    assert job.frames() == STEP_FRAMES
    report = render_frames(client, job)
    assert report["rendered"] == STEP_FRAMES and report["existing"] == []
    assert len({r["worker_pid"] for r in report["results"]}) == 2, "one worker baked all"
    assert all(r["file"] == str(step_files(tmp_path / "vdb")[r["frame"]])
               for r in report["results"])
    assert_same_bake(tmp_path / "vdb", reference)


def test_a_killed_worker_loses_no_finished_step_and_a_rerun_bakes_the_missing(
        client, data, reference, tmp_path):
    """Kill a worker once it has baked two steps and holds more: the steps finished before
    the kill keep their files (inode, mtime), all steps are there at the end; a re-run
    after two steps' files are deleted bakes exactly those two, and a step whose file is
    there is skipped by the frame server too (not only left out by render_frames)."""
    out = tmp_path / "vdb"
    job = FrameJob(bake_args(data, out / "fluid.vdb"))
    on_frame, killed = worker_killer(client)

    report = render_frames(client, job, on_frame=on_frame)

    assert killed, "no worker finished two steps while holding another"
    assert sorted(report["rendered"] + report["found"]) == STEP_FRAMES
    settle(client)
    assert {f: stamps(step_files(out))[f] for f in killed["stamps"]} == killed["stamps"]
    assert_same_bake(out, reference)
    gone = [STEP_FRAMES[1], STEP_FRAMES[5]]
    for f in gone:
        step_files(out)[f].unlink()
    kept = stamps({f: p for f, p in step_files(out).items() if f not in gone})

    again = render_frames(client, job)

    assert again["rendered"] == gone and again["found"] == []
    assert again["existing"] == [f for f in STEP_FRAMES if f not in gone]
    assert stamps({f: step_files(out)[f] for f in kept}) == kept
    assert_same_bake(out, reference)
    direct = client.submit(render_frame, job, STEP_FRAMES[0], pure=False).result()
    assert direct["skipped"] is True
    assert stamps({f: step_files(out)[f] for f in kept}) == kept


def test_a_farm_bake_without_a_voxel_size_is_refused_in_one_line(data, tmp_path,
                                                                  monkeypatch):
    """render_on_dask.py says so in one line naming --bake's file and --voxel-size, and
    exits before a cluster starts; FrameJob refuses the job; a frame server started
    without it (not through FrameJob) refuses to start."""
    out = tmp_path / "vdb" / "fluid.vdb"
    cmd = [sys.executable, str(ROOT / "farm" / "render_on_dask.py"), "--local", "1", "--",
           *bake_args(data, out, voxel=None)]
    # (its own Blender user folder, should it ever get as far as starting one)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 1, (done.stdout[-500:], done.stderr[-1000:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--bake {out}" in lines[0] and "--voxel-size" in lines[0]
    assert "distributed" not in done.stderr and not out.parent.exists()
    job = FrameJob(bake_args(data, out, voxel=None))
    with pytest.raises(ValueError, match="needs --voxel-size"):
        job.frames()
    monkeypatch.setenv("BLENDER_USER_RESOURCES", str(tmp_path / "user"))
    with pytest.raises(RuntimeError, match="did not start: ValueError: .*needs --voxel-size"):
        FrameServer(job)


@pytest.mark.parametrize("name", ["/tmp/x/fluid.vdb", "/tmp/x/fluid_.vdb", "/tmp/x/fluid"])
@pytest.mark.parametrize("frames", [(5, 5), (3, 12)])
def test_step_files_are_named_as_the_bake_names_them(name, frames):
    from sph_volume_render.operators.bake import file_for_frame
    job = FrameJob(["--bake", name, "--voxel-size", "1", "--frames", *map(str, frames)])
    for frame in job.frames():
        assert job.frame_file(frame) == file_for_frame(name, frame, frames[0] != frames[1])


# Loaded by the frame servers of the test below (PYTHONPATH): the first time a frame server
# writes a .vdb for step DIE_IN, it writes half of it, then kills its Dask worker and
# itself: a node lost in the middle of a write. (openvdb is imported late, after
# bpy.utils.expose_bundled_modules: an import hook wraps its write as it loads.)
DIE_IN_WRITE = """
import importlib.abc
import importlib.util
import os
import signal
import sys

MARK = os.environ.get("SPH_TEST_DIE_WRITING")


def half_then_die(real):
    def write(path, *args, **kwargs):
        real(path, *args, **kwargs)
        if not os.path.basename(str(path)).startswith(os.environ["SPH_TEST_DIE_IN"]):
            return
        try:
            fd = os.open(MARK, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:        # once: the step's second try is let through
            return
        os.truncate(path, os.path.getsize(path) // 2)
        os.write(fd, os.path.abspath(str(path)).encode())
        os.close(fd)
        os.kill(os.getppid(), signal.SIGKILL)      # the Dask worker
        os.kill(os.getpid(), signal.SIGKILL)       # and this Blender
    return write


class WrapOpenVDB(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != "openvdb":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None:
            return None
        exec_module = spec.loader.exec_module

        def exec_and_wrap(module):
            exec_module(module)
            module.write = half_then_die(module.write)
        spec.loader.exec_module = exec_and_wrap
        return spec


if MARK:
    sys.meta_path.insert(0, WrapOpenVDB())
"""


def test_a_worker_killed_mid_write_leaves_no_partial_step(client, data, reference,
                                                          tmp_path):
    """A worker and its Blender die with step 7's .vdb half written: the half file is a
    temporary of another name, the step's own file is baked again whole (not found)."""
    out = tmp_path / "vdb"
    env, mark = die_in_write_env(tmp_path, DIE_IN_WRITE, "fluid_0007")

    with workers_env(client, env):
        report = render_frames(client, FrameJob(bake_args(data, out / "fluid.vdb")))

    assert mark.exists(), "no frame server died writing step 7"
    half = Path(mark.read_text())
    assert half.parent == out and half.exists()
    from sph_volume_render.operators.bake import openvdb_module
    with pytest.raises(RuntimeError):    # cut off: OpenVDB cannot read it (stream failure)
        openvdb_module().readAll(str(half))
    assert sorted(report["rendered"] + report["found"]) == STEP_FRAMES
    assert 7 in report["rendered"]       # baked again whole, not found half-written
    assert not half.name.endswith(".vdb")
    assert_same_bake(out, reference, leftovers={half.name})
