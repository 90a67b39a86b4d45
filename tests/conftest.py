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
