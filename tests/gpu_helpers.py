"""Import bpy (headless) and get a GPU context once for the tests that need Blender's gpu."""
import pytest

bpy = pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/test.sh")

from sph_volume_render.gpu_shaders.context import ensure_gpu_context  # noqa: E402

ensure_gpu_context()
