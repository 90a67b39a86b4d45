"""Frames of a series on Dask workers (farm/dask_frames.py), each with its own headless bpy.

A LocalCluster of two worker processes renders a small series; the frames must be the very
bytes tools/example_render_script.py writes in one process. One worker is killed while it
holds frames: no finished frame is lost or rewritten, and its frames are done elsewhere. A
re-run after deleting frames renders exactly those frames."""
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


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("series")
    for i in range(STEPS):
        write_npz(folder / f"snap_{i:04d}.npz", clustered_cloud(n=1500 + 500 * i, seed=70 + i))
    return folder


@pytest.fixture(scope="module")
def reference(data, tmp_path_factory):
    """{frame: EXR bytes} from the render script in one process (the route without Dask)."""
    out = tmp_path_factory.mktemp("one_process")
    cmd = [sys.executable, str(ROOT / "tools" / "example_render_script.py"),
           *script_args(data, out / "f_####.exr")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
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


def test_frames_survive_a_killed_worker_and_match_one_process(client, data, reference,
                                                              tmp_path):
    job = FrameJob(script_args(data, tmp_path / "f_####.exr"))
    assert list(job.frames()) == FRAMES
    pids = client.run(os.getpid)                       # worker address -> process id
    killed = {}

    def kill_a_busy_worker(first):
        """On the first finished frame: kill a worker that still holds frames."""
        if killed:
            return
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            busy = {w: keys for w, keys in client.processing().items() if keys}
            # prefer the worker that did not just answer: it is in the middle of a frame
            order = sorted(busy, key=lambda w: pids[w] == first["worker_pid"])
            if order:
                w = order[0]
                killed.update(pid=pids[w], frames={int(k.rsplit("-", 1)[1]) for k in busy[w]},
                              finished=stamps(files(tmp_path)))
                os.kill(pids[w], signal.SIGKILL)
                return
            time.sleep(0.01)

    report = render_frames(client, job, on_frame=kill_a_busy_worker)

    assert killed, "no worker held a frame to kill"
    assert killed["frames"] and killed["finished"]
    # (a frame the dead worker's Blender finished before it noticed counts as found)
    assert sorted(report["rendered"] + report["found"]) == FRAMES
    assert report["existing"] == []
    done = files(tmp_path)
    assert sorted(done) == FRAMES
    assert {f: p.read_bytes() for f, p in done.items()} == reference
    # frames finished before the kill are the same files, never written again
    assert {f: stamps(done)[f] for f in killed["finished"]} == killed["finished"]
    # the frames the dead worker held came from the other workers
    by_frame = {r["frame"]: r for r in report["results"]}
    assert all(by_frame[f]["worker_pid"] != killed["pid"] for f in killed["frames"])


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
