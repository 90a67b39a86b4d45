"""Shared test setup: repository on sys.path, Blender's user resources in a temp folder."""
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# keep headless bpy out of the user's home: set before anything imports bpy
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sph_volume_bl_user_"))
