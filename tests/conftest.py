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
