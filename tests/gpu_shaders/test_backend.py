"""The GPU backend this run got, its self-tested capabilities, and the same image on every
backend.

tools/test.sh runs the suite three times: bpy 4.5 on OpenGL, bpy 5.3 on Vulkan (lavapipe)
and on OpenGL (llvmpipe), and tells each run which backend it must get in
SPH_VOLUME_EXPECT_BACKEND, so a run that silently fell back to OpenGL fails here."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

import gpu

from sph_volume_render.gpu_shaders.device import capabilities as caps_module
from sph_volume_render.gpu_shaders.device.capabilities import capabilities, probe_shader

ROOT = Path(__file__).resolve().parents[2]


def test_the_run_got_the_backend_it_was_started_for():
    """tools/test.sh and tools/gpu_check.sh name the backend each run must get; a run they
    did not start (SPH_VOLUME_EXPECT_BACKEND unset or empty) asked for none, CI or not."""
    expected = os.environ.get("SPH_VOLUME_EXPECT_BACKEND", "").strip()
    if not expected:
        pytest.skip("SPH_VOLUME_EXPECT_BACKEND is unset (set by tools/test.sh and "
                    "tools/gpu_check.sh): this run asked for no backend, none to check")
    got = gpu.platform.backend_type_get()
    assert got == expected, f"SPH_VOLUME_EXPECT_BACKEND asked for {expected}, the run got {got}"


def test_software_drivers_pass_both_self_tests():
    """llvmpipe (OpenGL) and lavapipe (Vulkan) both route gl_Layer and blend float32
    (measured); a "no" here would send every run down the slower per-slice path."""
    caps = capabilities()
    assert caps.layered and caps.float_blending
    assert caps.backend in caps.describe().upper()


def test_layered_self_test_says_no_when_gl_layer_is_not_written(monkeypatch):
    """The probe must look at the layers, not at whether the draw ran: a shader that never
    writes gl_Layer puts both instances into layer 0, which the probe has to reject."""
    monkeypatch.setattr(caps_module, "probe_shader", lambda layered: probe_shader(False))
    assert caps_module.probe_layered() is False


def test_float_blending_self_test_sees_a_lost_low_bit(monkeypatch):
    """A target that keeps only half precision loses 0.25 + 2^-20; the probe must notice.
    Simulated by making the expected value unreachable for the real float32 sum."""
    monkeypatch.setattr(caps_module, "SMALL", 2.0 ** -30)   # 0.25 + 2^-30 == 0.25 in float32
    assert caps_module.probe_float_blending() is False


RENDER_SCRIPT = r"""
import json, os, sys
sys.path.insert(0, sys.argv[1])
import load_extension
load_extension.load()
import bpy, gpu
import numpy as np
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
from sph_volume_render.gpu_shaders.device.capabilities import capabilities
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.settings import RenderSettings
ensure_gpu_context()
cloud = clustered_cloud(n=1500, seed=3)
camera = Camera.look_at((0.5, -3.0, 0.8), (0, 0, 0), fov_y=np.radians(45), near=1e-3, far=1e3)
images = {}
for name, kw in (("dvr", {}), ("hybrid", {"mode": "hybrid", "iso_values": (30.0,)}),
                 ("average", {"footprint": "average"})):
    settings = RenderSettings(lod_threshold=0.0, memory_budget_mb=0.05, **kw)
    res = render(cloud, camera, 40, 30, settings, keep_grid=(name != "hybrid"))
    images[name] = res.image.rgba
    if name != "hybrid":
        images[name + "_grid"] = res.grid_values
np.savez(sys.argv[2], **images)
print(json.dumps({"backend": gpu.platform.backend_type_get(),
                  "layered": capabilities().layered, "slabs": res.stats["slabs"]}), flush=True)
os._exit(0)
"""


def render_in_subprocess(tmp_path, icd, name):
    script = tmp_path / "render.py"
    script.write_text(RENDER_SCRIPT)
    out = tmp_path / f"{name}.npz"
    env = dict(os.environ, VK_ICD_FILENAMES=icd)
    run = subprocess.run([sys.executable, str(script), str(ROOT / "tools"), str(out)],
                         capture_output=True, text=True, timeout=300, env=env)
    lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
    assert lines, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(lines[-1]), dict(np.load(out))


def lavapipe_icd():
    icd = os.environ.get("SPH_VOLUME_LVP_ICD") or next(
        iter(sorted(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json"))), None)
    if icd is None:
        assert os.environ.get("CI") != "true", "CI installs mesa-vulkan-drivers (tools/setup.sh)"
        pytest.skip("lavapipe (mesa-vulkan-drivers) is not installed")
    return str(icd)


def test_vulkan_and_opengl_render_the_same_grid_and_images(tmp_path):
    """The same frames (many slabs; DVR point-sampled and voxel-averaged, hybrid) on Vulkan
    and OpenGL. Both draw the same
    pairs in the same order into float32 targets; what differs is each shader compiler's
    float32 exp, sqrt and operation order, a few ulp (2^-24 = 6e-8) per value. Measured on
    lavapipe vs llvmpipe: grid 2.1e-7 of its peak, images 1.5e-7; both bounded at 1e-6."""
    vulkan, a = render_in_subprocess(tmp_path, lavapipe_icd(), "vulkan")
    opengl, b = render_in_subprocess(tmp_path, "/nonexistent", "opengl")
    assert opengl["backend"] == "OPENGL"
    if bpy.app.version >= (5, 0, 0):   # bpy 4.5 draws through OpenGL even with a driver
        assert vulkan["backend"] == "VULKAN"
    assert vulkan["slabs"] > 1
    for grid in ("dvr_grid", "average_grid"):
        peak = np.abs(a[grid]).max(axis=(0, 1, 2))
        assert np.all(peak > 0)
        assert np.all(np.abs(a[grid] - b[grid]).max(axis=(0, 1, 2)) <= 1e-6 * peak), grid
    for name in ("dvr", "hybrid", "average"):
        assert a[name][..., 3].max() > 0.1
        assert np.abs(a[name] - b[name]).max() <= 1e-6, name
