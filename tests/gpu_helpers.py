"""Import bpy (headless) and get a GPU context once for the tests that need Blender's gpu."""
import pytest

bpy = pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/test.sh")

from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402

ensure_gpu_context()


def reference_errors(particles, camera, settings, width, height, window=None):
    """(RMS, max, render, reference) of the GPU image against the continuous reference over
    ``window`` (x0, y0, x1, y1), both over the reference's RGB peak."""
    import numpy as np
    from sph_volume_render.gpu_shaders.render import render
    from sph_volume_render.sph_volume.reference.continuous import continuous_like
    res = render(particles, camera, width, height, settings)
    ref, conv = continuous_like(particles, settings, res.camera, width, height, window=window)
    assert conv.error_estimate < 2e-5, conv.summary()
    x0, y0, x1, y1 = window or (0, 0, width, height)
    d = res.image.rgba[y0:y1, x0:x1, :3] - ref.rgba[..., :3]
    peak = np.abs(ref.rgba[..., :3]).max()
    assert peak > 0.1
    return float(np.sqrt(np.mean(d ** 2)) / peak), float(np.abs(d).max() / peak), res, ref


def run_in_fresh_process(tmp_path, source, name="script.py"):
    """Run ``source`` as a script in a new Python (argument: the tools folder, for
    load_extension); returns its stdout + stderr. For GPU states that must not leak into
    this process (a forced per-slice path spoils later engine renders)."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    script = tmp_path / name
    script.write_text(source)
    tools = Path(__file__).resolve().parents[1] / "tools"
    out = subprocess.run([sys.executable, str(script), str(tools)], capture_output=True,
                         text=True, timeout=300, env=dict(os.environ))
    return out.stdout, out.stderr


def linear_extinction_table(top_opacity=0.05, rgb=(1.0, 0.5, 0.0)):
    """A 256-entry table of constant colour whose extinction -ln(1 - A) is linear in t up
    to the opacity ``top_opacity``: the optical depth is then linear in the field, so the
    mean over any profile is its mean's (what "a linear transfer function" claims)."""
    import numpy as np
    lut = np.zeros((256, 4), np.float32)
    lut[:, :3] = rgb
    lut[:, 3] = -np.expm1(-np.linspace(0.0, -np.log1p(-top_opacity), 256))
    return lut
