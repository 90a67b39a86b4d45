"""Shared test setup.

- Blender's user resources go to a temporary folder (set before anything imports bpy).
- The checkout is importable as the extension package ``sph_volume_render`` (GPU and
  Blender tests use that, as Blender does) and its pure core as plain ``sph_volume``
  (what a script outside Blender does).
"""
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sph_volume_bl_user_"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import load_extension  # noqa: E402

load_extension.load()

import re  # noqa: E402

from tests import reference_cache  # noqa: E402

reference_cache.install()   # the float64 references once per test command (tools/test.sh)

import pytest  # noqa: E402

# A test module touches the GPU or Blender when it uses the bpy helpers, the registered
# extension or the extension package; tools/test.sh runs those on every backend (-m gpu)
# and the rest once. The farm's tests (tests/farm/) run once too: they test processes,
# queues and faults, and their frames are the render engine's, tested on every backend.
_TOUCHES_GPU = re.compile(r"gpu_helpers|\bregistered\b|import bpy|sph_volume_render|blender_scene")
_ONCE = ("farm",)


def pytest_configure(config):
    config.addinivalue_line("markers", "gpu: touches the GPU or bpy (run on every backend)")


def pytest_collection_modifyitems(config, items):
    touches = {}
    for item in items:
        path = Path(str(item.fspath))
        if path not in touches:
            once = path.relative_to(ROOT / "tests").parts[0] in _ONCE
            touches[path] = not once and bool(_TOUCHES_GPU.search(path.read_text()))
        if touches[path]:
            item.add_marker(pytest.mark.gpu)


@pytest.fixture
def registered():
    """The extension registered in headless bpy for one test (and unregistered after)."""
    from tests.gpu_helpers import bpy  # noqa: F401  (skips without bpy; sets up the GPU)
    import sph_volume_render as ext
    ext.register()
    yield
    ext.unregister()


@pytest.fixture(scope="session")
def cloud_file(tmp_path_factory):
    """A small clustered cloud written in the .npz layout, shared by the Blender tests."""
    from sph_volume.demo import clustered_cloud
    from sph_volume.io.npz import write_npz
    from tests.blender_scene import CLOUD_PARTICLES
    path = tmp_path_factory.mktemp("data") / "cloud.npz"
    write_npz(path, clustered_cloud(n=CLOUD_PARTICLES, seed=9))
    return path


# bpy can hang at process exit (a C++ static destructor waits on its GPU worker threads,
# seen with bpy 4.5 on llvmpipe). Once pytest has reported, leave without running them.
_exit_status = None


def pytest_sessionfinish(session, exitstatus):
    global _exit_status
    _exit_status = int(exitstatus)


def pytest_unconfigure(config):
    if "bpy" in sys.modules and _exit_status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)
