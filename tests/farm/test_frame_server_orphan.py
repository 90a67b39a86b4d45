"""A farm/frame_server.py whose parent (the Dask worker) is killed leaves at once, rather
than holding a GPU for frames nobody will ask for. Its stdin stays open here (this test
holds the pipe), so only the orphan watch can end it."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/setup.sh")

from farm.dask_frames import FrameJob  # noqa: E402
from sph_volume.io.npz import write_npz  # noqa: E402
from sph_volume.particles import Particles  # noqa: E402

#: The watch looks every 0.5 s; Blender's exit takes a moment more.
EXIT_WITHIN_S = 20.0

#: A worker stand-in: starts the server on this process's stdin and stdout, says its pid
#: on stderr, and waits to be killed.
PARENT = """
import subprocess, sys, time
server = subprocess.Popen(sys.argv[1:])
print(server.pid, file=sys.stderr, flush=True)
time.sleep(600)
"""


def gone(pid):
    """Whether ``pid`` has exited (a zombie nobody reaped counts as exited)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process states from /proc")
def test_a_server_whose_worker_is_killed_exits(tmp_path):
    for i in range(2):   # a series: the first step's read starts a prefetch of the next
        p = Particles(np.random.default_rng(i).normal(0, 0.2, (200, 3)), np.full(200, 0.06),
                      np.ones(200), np.full(200, 5.0), {})
        write_npz(tmp_path / f"s_{i:03d}.npz", p)
    job = FrameJob(["--data", str(tmp_path / "s_000.npz"), "--series",
                    "--resolution", "16", "12", "--out", str(tmp_path / "f_####.exr")])
    stdin_r, stdin_w = os.pipe()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    parent = subprocess.Popen([sys.executable, "-c", PARENT, *job.command()], stdin=stdin_r,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env)
    os.close(stdin_r)
    server = None
    try:
        server = int(parent.stderr.readline())
        hello = json.loads(parent.stdout.readline())
        assert hello["status"] == "ready", hello
        assert hello["pid"] == server and not gone(server)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=30)
        deadline = time.monotonic() + EXIT_WITHIN_S
        while not gone(server) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert gone(server), f"the frame server {server} outlived its worker"
    finally:
        os.close(stdin_w)
        if parent.poll() is None:
            parent.kill()
        if server is not None and not gone(server):
            os.kill(server, signal.SIGKILL)
