"""What this GPU backend really does, found by drawing, not by its name.

Backends differ where it matters to us (see the shared notes, "Vulkan"): whether a vertex
shader's gl_Layer routes into a layered framebuffer (OpenGL yes; Metal only when Blender's
own create-info asks for it, which Python cannot), and whether float32 targets blend
additively at all. Each answer comes from a tiny draw whose right result is known, run once
per process on first use and cached:

- layered: two instances, instance i writing i + 1 into layer i of a two-layer RG32F
  array; each layer read back through its own single-layer framebuffer.
- float_blending: 1 + 1 with ONE, ONE blending into RG32F (and 0.25 + 2^-20 kept exactly,
  which a half-float or clamped target would lose).
- max_point_size: the widest point sprite drawn whole (every pixel of an S x S target
  covered by one point of size S), of 256, 64, 16, 4; the pixel-mass sprites are split to
  fit it (pixel_mass_vert.glsl).
- software: the device reports itself a software rasteriser (llvmpipe, lavapipe,
  SwiftShader); profile.py picks the paths made for it.
A shader that fails to compile counts as "no"."""
from __future__ import annotations

from dataclasses import dataclass

import gpu
import numpy as np

from gpu_extras.batch import batch_for_shader

from .textures import drawing, layer_framebuffer, read_pixels, unit_quad

_PROBE_VERT = """
void main()
{
  gl_Position = vec4(corner, 0.0, 1.0);
  v_value = value + float(gl_InstanceID);
#if LAYERED
  gl_Layer = gl_InstanceID;
#endif
}
"""
_PROBE_FRAG = "void main() { frag_value = vec4(v_value, 2.0 * v_value, 0.0, 0.0); }"
SMALL = 2.0 ** -20   # survives 0.25 + SMALL only in a true float32 sum


@dataclass(frozen=True)
class Capabilities:
    """What this process's GPU backend does, each answer from a probe draw."""

    backend: str            # what Blender reports: OPENGL, VULKAN, METAL
    renderer: str
    layered: bool           # gl_Layer from the vertex shader routes into layers
    float_blending: bool    # additive blending into RG32F is exact float32
    max_point_size: float = 64.0   # the widest point sprite drawn whole (probed)
    software: bool = False  # a software rasteriser (Blender's device type SOFTWARE)

    def describe(self):
        """One line for the panel and logs."""
        path = "layered (gl_Layer)" if self.layered else "per-slice attachments"
        blend = "float blending ok" if self.float_blending else "NO float blending"
        kind = "software" if self.software else "hardware"
        return (f"{self.backend.title()} on {self.renderer} ({kind}): {path}, {blend}, "
                f"points up to {self.max_point_size:g} px")


def probe_shader(layered):
    """The probe's shader, or None when this backend cannot compile it."""
    iface = gpu.types.GPUStageInterfaceInfo("sph_probe_iface")
    iface.flat("FLOAT", "v_value")
    info = gpu.types.GPUShaderCreateInfo()
    info.define("LAYERED", str(int(bool(layered))))
    info.vertex_in(0, "VEC2", "corner")
    info.vertex_out(iface)
    info.push_constant("FLOAT", "value")
    info.fragment_out(0, "VEC4", "frag_value")
    info.vertex_source(_PROBE_VERT)
    info.fragment_source(_PROBE_FRAG)
    try:
        return gpu.shader.create_from_info(info)
    except Exception:   # noqa: BLE001 - any compile or link failure means "not available"
        return None


def _draw(framebuffer, shader, value, instances, times=1):
    with drawing(framebuffer, (2, 2), shader, "ADDITIVE_PREMULT"):
        shader.uniform_float("value", value)
        batch = unit_quad(shader)
        for _ in range(times):
            batch.draw_instanced(shader, instance_count=instances)


def _layers(texture, n):
    return [read_pixels(layer_framebuffer(texture, k), 2, 2, 2) for k in range(n)]


_POINT_VERT = """
void main()
{
  gl_Position = vec4(corner, 0.0, 1.0);
  gl_PointSize = size;
}
"""
POINT_SIZES = (256, 64, 16, 4)


def probe_max_point_size():
    """The widest of POINT_SIZES whose point sprite covers its whole S x S square (1 when
    none does)."""
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "corner")
    info.push_constant("FLOAT", "size")
    info.fragment_out(0, "VEC4", "frag_value")
    info.vertex_source(_POINT_VERT)
    info.fragment_source("void main() { frag_value = vec4(1.0); }")
    try:
        shader = gpu.shader.create_from_info(info)
    except Exception:   # noqa: BLE001 - any compile or link failure: no sprites at all
        return 1.0
    batch = batch_for_shader(shader, "POINTS", {"corner": np.zeros((1, 2), np.float32)})
    for size in POINT_SIZES:
        texture = gpu.types.GPUTexture((size, size), layers=1, format="RG32F")
        texture.clear(format="FLOAT", value=(0.0, 0.0))
        framebuffer = layer_framebuffer(texture, 0)
        with drawing(framebuffer, (size, size), shader, "NONE"):
            shader.uniform_float("size", float(size))
            gpu.state.program_point_size_set(True)
            batch.draw(shader)
            gpu.state.program_point_size_set(False)
        if np.all(read_pixels(framebuffer, size, size, 2)[..., 0] == 1.0):
            return float(size)
    return 1.0


def probe_layered():
    """Whether gl_Layer written by the vertex shader routes each instance into its layer."""
    shader = probe_shader(layered=True)
    if shader is None:
        return False
    texture = gpu.types.GPUTexture((2, 2), layers=2, format="RG32F")
    texture.clear(format="FLOAT", value=(0.0, 0.0))
    _draw(gpu.types.GPUFrameBuffer(color_slots=(texture,)), shader, 1.0, instances=2)
    got = _layers(texture, 2)
    return all(np.array_equal(got[k], np.broadcast_to([k + 1.0, 2 * (k + 1.0)], got[k].shape))
               for k in range(2))


def probe_float_blending():
    """Whether ONE, ONE blending into RG32F adds exactly in float32."""
    shader = probe_shader(layered=False)
    texture = gpu.types.GPUTexture((2, 2), layers=1, format="RG32F")
    checks = ((1.0, 2, 2.0), (SMALL, 1, 0.25 + SMALL))   # (value, draws, expected R)
    for value, draws, expected in checks:
        texture.clear(format="FLOAT", value=(0.25 if draws == 1 else 0.0, 0.0))
        _draw(layer_framebuffer(texture, 0), shader, value, instances=1, times=draws)
        got = _layers(texture, 1)[0][..., 0].astype(np.float64)
        if not np.all(got == expected):   # compared in float64: no rounding hides a loss
            return False
    return True


_cached = None


def capabilities():
    """This process's answers (needs a GPU context; see context.ensure_gpu_context)."""
    global _cached
    if _cached is None:
        _cached = Capabilities(gpu.platform.backend_type_get(), gpu.platform.renderer_get(),
                               probe_layered(), probe_float_blending(),
                               probe_max_point_size(),
                               gpu.platform.device_type_get() == "SOFTWARE")
    return _cached


def cached_capabilities():
    """The answers if a render has probed them already, else None (for UI code that must not
    draw)."""
    return _cached
