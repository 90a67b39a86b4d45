"""Frames of a series on Dask workers (farm/dask_frames.py), each with its own headless bpy.

A LocalCluster of two worker processes renders a small series; the frames must be the very
bytes tools/example_render_script.py writes in one process. A worker is killed after it
finished frames, holding more: no finished frame is lost or rewritten, and its frames are
done elsewhere. A worker and its Blender killed half-way through writing a frame leave no
partial frame file. A re-run after deleting frames renders exactly those frames."""
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/setup.sh")
distributed = pytest.importorskip("dask.distributed",
                                  reason="dask is not installed; run tools/setup.sh")

from farm.dask_frames import FrameJob, render_frames  # noqa: E402
from sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume.io.npz import write_npz  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
STEPS, FRAMES_PER_STEP = 4, 3            # frames 1..10
FRAMES = list(range(1, 1 + (STEPS - 1) * FRAMES_PER_STEP + 1))


def script_args(data, out):
    return ["--data", str(data / "snap_0000.npz"), "--series", "--frames-per-step",
            str(FRAMES_PER_STEP), "--resolution", "96", "72", "--out", str(out)]


def write_series(folder, steps):
    """``steps`` snapshots snap_0000.npz ... of growing clustered clouds in ``folder``."""
    for i in range(steps):
        write_npz(folder / f"snap_{i:04d}.npz", clustered_cloud(n=1500 + 500 * i, seed=70 + i))
    return folder


def run_script_in_one_process(args, out):
    """tools/example_render_script.py with ``args`` in a process of its own (the route
    without Dask); its completed process, checked for success."""
    # faulthandler: a crash of the script prints its stack (once seen: -11, no output)
    cmd = [sys.executable, "-X", "faulthandler",
           str(ROOT / "tools" / "example_render_script.py"), *args]
    # its own Blender user folder, as a farm node has: not the one this process's bpy holds
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(out / "user"))
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, (done.returncode, done.stdout[-1000:], done.stderr[-2000:])
    return done


def die_in_write_env(tmp_path, hook_source, stem):
    """(environment, mark) for frame servers that load ``hook_source`` as sitecustomize and
    die half-way through writing the first file named ``stem``...; ``mark`` then holds its
    path."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(hook_source)
    mark = tmp_path / "died_writing"
    env = {"PYTHONPATH": os.pathsep.join([str(hook), os.environ.get("PYTHONPATH", "")]),
           "SPH_TEST_DIE_WRITING": str(mark), "SPH_TEST_DIE_IN": stem}
    return env, mark


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_series(tmp_path_factory.mktemp("series"), STEPS)


@pytest.fixture(scope="module")
def reference(data, tmp_path_factory):
    """{frame: EXR bytes} from the render script in one process (the route without Dask)."""
    out = tmp_path_factory.mktemp("one_process")
    run_script_in_one_process(script_args(data, out / "f_####.exr"), out)
    return {f: (out / f"f_{f:04d}.exr").read_bytes() for f in FRAMES}


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as c:
            yield c


def files(folder):
    return {int(p.stem.split("_")[1]): p for p in folder.glob("f_*.exr")}


def stamps(paths):
    return {f: (p.stat().st_ino, p.stat().st_mtime_ns) for f, p in paths.items()}


def read_back(path):
    """The channels of an EXR as OpenEXR reads them ({} for a cut-off file: OpenEXR only
    warns)."""
    from sph_volume.write.exr import read_exr
    return read_exr(path)


def assert_only_whole_frames(folder, reference, allowed_leftovers=()):
    """Every frame's file is there and whole (reads back as the one-process frame), and the
    folder holds nothing else named like an output frame (a partial file or a temporary
    with the frames' name); ``allowed_leftovers``: other names that may remain."""
    names = set(os.listdir(folder))
    finals = {f"f_{f:04d}.exr" for f in FRAMES}
    assert finals <= names, sorted(finals - names)
    for f in FRAMES:
        channels = read_back(folder / f"f_{f:04d}.exr")
        assert set("RGBAZT") <= set(channels) and channels["A"].shape == (72, 96), f
        assert (folder / f"f_{f:04d}.exr").read_bytes() == reference[f], f
    assert names - finals == set(allowed_leftovers)


def worker_killer(client, finished=2):
    """(on_frame, killed): an on_frame callback for render_frames that SIGKILLs the first
    worker to have finished ``finished`` frames while it holds more, once the scheduler has
    let the finished frames' keys go; ``killed`` then says its pid, the frames it had
    finished and held, and the (inode, mtime) of every file finished before the kill."""
    pids = client.run(os.getpid)                       # worker address -> process id
    address = {pid: w for w, pid in pids.items()}
    arrived, killed = [], {}

    def remembered(dask_scheduler, keys):
        return [k for k in keys if k in dask_scheduler.tasks]

    def kill_a_worker_with_finished_frames(result):
        arrived.append(result)
        w = address.get(result["worker_pid"])
        mine = [r["frame"] for r in arrived if r["worker_pid"] == result["worker_pid"]]
        held = client.processing().get(w, []) if w else []
        if killed or len(mine) < finished or not held:
            return
        # the finished frames' keys (render_frames lets each go once it has its result):
        # give that message time to reach the scheduler before the kill
        run = held[0].rsplit("-", 1)[0]
        done_keys = [f"{run}-{r['frame']}" for r in arrived]
        deadline = time.monotonic() + 3
        while client.run_on_scheduler(remembered, keys=done_keys) and \
                time.monotonic() < deadline:
            time.sleep(0.01)
        killed.update(pid=result["worker_pid"], finished=mine,
                      held={int(k.rsplit("-", 1)[1]) for k in held},
                      stamps=stamps({r["frame"]: Path(r["file"]) for r in arrived}))
        os.kill(result["worker_pid"], signal.SIGKILL)

    return kill_a_worker_with_finished_frames, killed


def settle(client, seconds=10):
    """Wait until no worker is processing anything (what the scheduler recomputes for a
    dead worker runs before a test looks at the files)."""
    deadline = time.monotonic() + seconds
    while any(client.processing().values()) and time.monotonic() < deadline:
        time.sleep(0.05)


@pytest.mark.parametrize("overwrite", [False, True], ids=["resume", "overwrite"])
def test_a_killed_worker_loses_none_of_its_frames_and_none_is_rendered_again(
        client, data, reference, tmp_path, overwrite):
    """Kill a worker once it has finished frames and holds more: the frames it (and the
    other) finished stay the very files they were (same inode, same mtime: not written
    again, not even with overwrite=True, where only the scheduler forgetting finished
    frames keeps them from being recomputed), and every frame is there at the end."""
    job = FrameJob(script_args(data, tmp_path / "f_####.exr"))
    on_frame, killed = worker_killer(client)

    report = render_frames(client, job, overwrite=overwrite, on_frame=on_frame)

    assert killed, "no worker finished two frames while holding another"
    assert len(killed["finished"]) >= 2 and killed["held"]
    # (a frame the dead worker's Blender finished before it noticed counts as found)
    assert sorted(report["rendered"] + report["found"]) == FRAMES
    assert report["existing"] == []
    assert_only_whole_frames(tmp_path, reference)
    settle(client)     # let anything recomputed for the dead worker run before looking
    # frames finished before the kill are the same files, never written again
    now = stamps(files(tmp_path))
    assert {f: now[f] for f in killed["stamps"]} == killed["stamps"]
    # the frames the dead worker held came from the other workers
    by_frame = {r["frame"]: r for r in report["results"]}
    assert all(by_frame[f]["worker_pid"] != killed["pid"] for f in killed["held"])


# Loaded by the frame servers of the test below (PYTHONPATH): the first time a frame
# server writes frame DIE_IN's file, it writes half of it, then kills its Dask worker and
# itself: a node lost in the middle of a write.
DIE_IN_WRITE = """
import os
import signal

MARK = os.environ.get("SPH_TEST_DIE_WRITING")
if MARK:
    import OpenEXR

    _File = OpenEXR.File

    class File:
        def __init__(self, *args, **kwargs):
            self._file = _File(*args, **kwargs)

        def __enter__(self):
            self._file.__enter__()
            return self

        def __exit__(self, *exc):
            return self._file.__exit__(*exc)

        def __getattr__(self, name):
            return getattr(self._file, name)

        def write(self, path):
            self._file.write(path)
            if not os.path.basename(str(path)).startswith(os.environ["SPH_TEST_DIE_IN"]):
                return
            try:
                fd = os.open(MARK, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:        # once: the frame's second try is let through
                return
            os.truncate(path, os.path.getsize(path) // 2)
            os.write(fd, os.path.abspath(str(path)).encode())
            os.close(fd)
            os.kill(os.getppid(), signal.SIGKILL)      # the Dask worker
            os.kill(os.getpid(), signal.SIGKILL)       # and this Blender

    OpenEXR.File = File
"""


def every_worker_up(client, timeout=120):
    """The addresses of all the cluster's workers, once each answers. A worker killed by
    an earlier test comes back under its nanny in its own time: a variable set while it
    restarts misses it, and it renders the job's frames without it (CI once failed so)."""
    deadline = time.monotonic() + timeout
    while True:
        pids = client.run(os.getpid, on_error="ignore")      # the dead ones do not answer
        if len(pids) == len(client.cluster.workers):
            return list(pids)
        assert time.monotonic() < deadline, f"only {len(pids)} workers came back"
        time.sleep(0.1)


@contextlib.contextmanager
def workers_env(client, env):
    """Environment variables set in every worker for the block, once all the cluster's
    workers are up: the frame servers they start meanwhile inherit them. Restored after in
    the workers still alive (a killed worker's replacement never had them)."""
    # nested, so it is sent by value: as a module-level function (sent by name) the
    # broadcast failed with CommClosedError on both workers here (cause not pinned down)
    def _set_env(values):
        saved = {k: os.environ.get(k) for k in values}
        for k, v in values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return saved

    saved = client.run(_set_env, env, workers=every_worker_up(client))
    try:
        yield
    finally:      # (a worker killed just before may still be listed: nothing to restore)
        alive = client.scheduler_info()["workers"]
        for w, values in saved.items():
            if w in alive:
                client.run(_set_env, values, workers=[w], on_error="ignore")


def test_a_worker_killed_mid_write_leaves_no_partial_frame(client, data, reference,
                                                           tmp_path):
    out = tmp_path / "frames"
    env, mark = die_in_write_env(tmp_path, DIE_IN_WRITE, "f_0004")

    with workers_env(client, env):
        report = render_frames(client, FrameJob(script_args(data, out / "f_####.exr")))

    # the fault happened: a worker and its Blender died with frame 4's file half written
    assert mark.exists(), "no frame server died writing frame 4"
    half = Path(mark.read_text())
    assert half.parent == out and half.exists()
    assert "A" not in read_back(half), "the file left by the kill is not partial"
    assert sorted(report["rendered"] + report["found"]) == FRAMES
    # no partial frame: every frame whole, the cut-off file a temporary of another name
    assert_only_whole_frames(out, reference, allowed_leftovers={half.name})
    assert not half.name.endswith(".exr")
    assert 4 in report["rendered"]           # written again whole, not found half-written


def test_a_rerun_renders_exactly_the_missing_frames(client, data, reference, tmp_path):
    job = FrameJob(script_args(data, tmp_path / "f_####.exr"))
    first = render_frames(client, job)
    assert sorted(first["rendered"]) == FRAMES
    for f in (2, 7):
        (tmp_path / f"f_{f:04d}.exr").unlink()
    kept = stamps(files(tmp_path))

    again = render_frames(client, job)

    assert again["rendered"] == [2, 7] and again["found"] == []
    assert again["existing"] == [f for f in FRAMES if f not in (2, 7)]
    assert {f: stamps(files(tmp_path))[f] for f in kept} == kept
    assert {f: p.read_bytes() for f, p in files(tmp_path).items()} == reference
    assert render_frames(client, job)["rendered"] == []        # nothing left to do


def test_a_crashed_blender_is_replaced_and_its_frame_tried_again(client, data, reference,
                                                               tmp_path):
    job = FrameJob(script_args(data, tmp_path / "f_####.exr"))
    crashed = {}

    def kill_its_blender(first):
        if not crashed:
            crashed.update(server=first["pid"], worker=first["worker_pid"])
            os.kill(first["pid"], signal.SIGKILL)      # the frame server, not the worker

    report = render_frames(client, job, on_frame=kill_its_blender)

    assert sorted(report["rendered"] + report["found"]) == FRAMES
    assert {f: p.read_bytes() for f, p in files(tmp_path).items()} == reference
    later = [r for r in report["results"] if r["worker_pid"] == crashed["worker"]]
    assert any(r["pid"] != crashed["server"] for r in later), \
        "the worker whose Blender died rendered nothing in a new one"


@pytest.mark.parametrize("pattern", ["/tmp/x/snap_####.exr", "/tmp/x/a#b_##.exr",
                                     "/tmp/x/folder", "/tmp/x/f_#.exr"])
def test_frame_files_are_named_as_the_api_names_them(pattern):
    from sph_volume_render.operators.api import frame_path
    job = FrameJob(["--out", pattern])
    for frame in (1, 42, 12345):
        assert job.frame_file(frame) == frame_path(pattern, frame)
