"""Viewport preview: refinement state machine and camera-from-matrices (pure), the cache
that redoes only what a change needs, and draw_volume into a GPUOffScreen compared with
the render engine's image for the same camera.

Small on purpose (llvmpipe on 2 shared cores): images <= 48x36, <= 2000 particles."""
import math
from dataclasses import replace

import numpy as np
import pytest

from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.frustum.viewport import (Refinement, camera_from_matrices,
                                                   scaled_size, view_key, window_depth)

W, H = 40, 30
#: draw_volume with the camera's matrices vs the render engine: the same shaders (the
#: viewport's composite pass samples the volume's texels at their centres), but the
#: matrices are float32 (mathutils), so the derived camera differs from the lens-derived
#: one by ~1e-7 relative. Measured in RGBA (premultiplied, values up to 0.73): 5.7e-7
#: (bpy 4.5 and 5.3 on llvmpipe; 5.4e-7 on lavapipe), a moved object 7.5e-7 (all three);
#: bound 5e-6. (The camera 1e-5 off along its x fails it at 3.2e-5, which the 1e-4 before
#: let pass.)
VIEWPORT_TOLERANCE = 5e-6


# -- pure logic -------------------------------------------------------------------------

class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_refinement_is_coarse_while_moving_and_full_once_settled():
    clock = FakeClock()
    state = Refinement(moving_factor=0.25, settle_seconds=0.25, clock=clock)  # exact binary
    assert state.factor("a") == 0.25 and state.needs_refine()   # a first view starts coarse
    assert state.remaining() == 0.25
    clock.t += 0.125
    assert state.factor("a") == 0.25 and state.remaining() == 0.125
    clock.t += 0.125
    assert state.factor("a") == 1.0 and not state.needs_refine() and state.remaining() == 0
    clock.t += 5.0
    assert state.factor("a") == 1.0                             # still: stays sharp
    assert state.factor("b") == 0.25 and state.needs_refine()   # moved: coarse again
    for i in range(10):                                         # keeps moving: coarse
        clock.t += 0.125
        assert state.factor(("b", i)) == 0.25
    clock.t += 0.125
    assert state.factor(("b", 9)) == 0.25                       # 0.125 s still
    clock.t += 0.125
    assert state.factor(("b", 9)) == 1.0                        # 0.25 s still: settled
    state.reset()
    assert not state.needs_refine() and state.factor("c", now=0.0) == 0.25
    with pytest.raises(ValueError):
        Refinement(moving_factor=0.0)


def test_view_key_ignores_float_noise_and_sees_real_moves():
    v = np.eye(4)
    p = np.diag([2.0, 2.5, -1.0, 0.0])
    assert view_key(v, p, 40, 30) == view_key(v + 1e-9, p, 40, 30)
    assert view_key(v, p, 40, 30) != view_key(v + 1e-3, p, 40, 30)
    assert view_key(v, p, 40, 30) != view_key(v, p, 41, 30)


def test_scaled_size():
    assert scaled_size(400, 300, 1.0) == (400, 300)
    assert scaled_size(400, 300, 0.25) == (100, 75)
    assert scaled_size(10, 6, 0.1) == (4, 4)
    assert scaled_size(3, 2, 0.1) == (3, 2)


def _gl_matrices(camera):
    """The OpenGL view and projection matrices of our Camera (what Blender computes)."""
    view = np.eye(4)
    view[:3, :3] = camera.rotation.T
    view[:3, 3] = -camera.rotation.T @ camera.position
    n, f = camera.near, camera.far
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = 1 / camera.tan_x, 1 / camera.tan_y
    proj[0, 2], proj[1, 2] = camera.shift_x / camera.tan_x, camera.shift_y / camera.tan_y
    proj[2, 2], proj[2, 3], proj[3, 2] = -(f + n) / (f - n), -2 * f * n / (f - n), -1.0
    return view, proj


def test_camera_from_matrices_inverts_the_gl_matrices():
    cam = Camera.look_at((1.0, -6.0, 2.0), (0.1, 0.2, 0.3), fov_y=0.7, aspect=1.6,
                         near=0.05, far=300.0)
    got = camera_from_matrices(*_gl_matrices(cam))
    assert np.allclose(got.position, cam.position) and np.allclose(got.rotation, cam.rotation)
    assert math.isclose(got.fov_y, 0.7) and math.isclose(got.aspect, 1.6)
    assert math.isclose(got.near, 0.05) and math.isclose(got.far, 300.0, rel_tol=1e-9)
    ortho = np.diag([0.2, 0.3, -0.01, 1.0])
    with pytest.raises(ValueError, match="perspective"):
        camera_from_matrices(np.eye(4), ortho)
    # an off-centre projection (lens shift in the camera view) keeps its shift: points land
    # where OpenGL puts them
    shifted = Camera.look_at((1.0, -6.0, 2.0), (0.1, 0.2, 0.3), fov_y=0.7, aspect=1.6,
                             near=0.05, far=300.0, shift_x=0.12, shift_y=-0.07)
    view, proj = _gl_matrices(shifted)
    got = camera_from_matrices(view, proj)
    points = np.random.default_rng(2).normal(size=(20, 3))
    clip = np.c_[points, np.ones(20)] @ (proj @ view).T
    assert np.allclose(got.to_ndc(got.to_view(points)), clip[:, :2] / clip[:, 3:], atol=1e-9)
    assert np.abs(got.to_ndc(got.to_view(points)) - cam.to_ndc(cam.to_view(points))).max() > 0.1
    proj = _gl_matrices(cam)[1]
    assert np.isclose(window_depth(0.05, proj), 0.0) and np.isclose(window_depth(300.0, proj), 1)
    assert window_depth(1e10, proj) == 1.0


# -- in Blender -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def blender():
    from tests.gpu_helpers import bpy
    return bpy


def _scene(bpy, path):
    from tests.blender_scene import add_camera, empty_scene, set_resolution
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(path))
    obj = scene.objects[0]
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5
    set_resolution(scene, W, H)
    cam = add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    return scene, obj, cam


def _engine_image(bpy, scene, path):
    from sph_volume_render.sph_volume.write.exr import read_exr
    scene.render.engine = "SPH_VOLUME"
    s = scene.render.image_settings
    s.file_format, s.color_depth, s.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    ch = read_exr(path)
    return np.stack([ch[c] for c in "RGBA"], axis=-1)


def _matrices(bpy, cam):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return (np.array(cam.matrix_world.inverted(), dtype=np.float64),
            np.array(cam.calc_matrix_camera(depsgraph, x=W, y=H), dtype=np.float64))


def _draw_offscreen(draw, clear_depth=1.0):
    """Run draw() with a cleared RGBA32F GPUOffScreen bound; its pixels top-down."""
    import gpu
    offscreen = gpu.types.GPUOffScreen(W, H, format="RGBA32F")
    buf = gpu.types.Buffer("FLOAT", W * H * 4)
    with offscreen.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=clear_depth)
        drawn = draw()
        fb.read_color(0, 0, W, H, 4, 0, "FLOAT", data=buf)
    offscreen.free()
    return np.array(buf, dtype=np.float32).reshape(H, W, 4)[::-1], drawn


def _preview_inputs(obj):
    from sph_volume_render.operators.datasets import file_particles, object_motion
    from sph_volume_render.operators.viewport import VolumeCache
    particles = file_particles(obj, 1)
    settings = VolumeCache().settings_for(obj, particles)
    rel = object_motion(obj)
    return particles, settings, None if np.array_equal(rel, np.eye(4)) else rel


def test_viewport_drawing_with_the_camera_matrices_equals_the_render_engine(
        blender, registered, cloud_file, tmp_path):
    from sph_volume_render.operators.viewport import draw_volume
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    engine = _engine_image(bpy, scene, tmp_path / "engine.exr")
    assert engine[..., 3].max() > 0.1
    view, proj = _matrices(bpy, cam)
    particles, settings, motion = _preview_inputs(obj)
    pixels, image = _draw_offscreen(
        lambda: draw_volume(particles, view, proj, W, H, settings, motion=motion))
    assert image.rgba.shape == (H, W, 4)
    assert np.abs(pixels - engine).max() <= VIEWPORT_TOLERANCE, np.abs(pixels - engine).max()
    # geometry in front of everything (depth buffer cleared to 0) hides the volume ...
    hidden, _ = _draw_offscreen(
        lambda: draw_volume(particles, view, proj, W, H, settings, motion=motion),
        clear_depth=0.0)
    assert hidden.max() == 0.0
    # ... unless the depth test is off
    shown, _ = _draw_offscreen(
        lambda: draw_volume(particles, view, proj, W, H, settings, motion=motion,
                            depth_test=False), clear_depth=0.0)
    assert np.abs(shown - engine).max() <= VIEWPORT_TOLERANCE, np.abs(shown - engine).max()


def test_viewport_of_a_moved_object_equals_the_render_engine(blender, registered, cloud_file,
                                                              tmp_path):
    from sph_volume_render.operators.viewport import draw_volume
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    obj.rotation_euler = (0.3, -0.2, 0.9)
    obj.scale = [0.8 * v for v in obj.scale]
    obj.location.x += 0.3
    bpy.context.view_layer.update()
    engine = _engine_image(bpy, scene, tmp_path / "moved.exr")
    view, proj = _matrices(bpy, cam)
    particles, settings, motion = _preview_inputs(obj)
    assert motion is not None
    pixels, _ = _draw_offscreen(
        lambda: draw_volume(particles, view, proj, W, H, settings, motion=motion))
    assert engine[..., 3].max() > 0.1
    assert np.abs(pixels - engine).max() <= VIEWPORT_TOLERANCE, np.abs(pixels - engine).max()


def bilinear_upscale(image, width, height):
    """CPU bilinear resampling (clamp to edge) of a top-down (h, w, C) image to height x
    width, pixel centres onto pixel centres: what a linearly filtered texture fetch at the
    viewport's pixel centres gives."""
    h, w = image.shape[:2]

    def taps(n_out, n_in):
        s = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0, n_in - 1)
        i0 = np.minimum(np.floor(s).astype(int), max(n_in - 2, 0))
        return i0, np.minimum(i0 + 1, n_in - 1), s - i0

    x0, x1, fx = taps(width, w)
    y0, y1, fy = taps(height, h)
    rows = image[:, x0] * (1 - fx)[None, :, None] + image[:, x1] * fx[None, :, None]
    return rows[y0] * (1 - fy)[:, None, None] + rows[y1] * fy[:, None, None]


def test_coarse_preview_is_upscaled_to_the_viewport(blender, registered, cloud_file):
    """Half resolution drawn into the full viewport equals the CPU bilinear upscale, pixel
    by pixel. At factor 0.5 the bilinear weights are 1/4 and 3/4, exact in a GPU's 8-bit
    sub-texel weights, so only float32 rounding remains: measured 2.1e-7, we allow 1e-6.
    A nearest-texel, flipped or one-texel-shifted upscale is off by > 0.01."""
    from sph_volume_render.operators.viewport import draw_volume
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    view, proj = _matrices(bpy, cam)
    particles, settings, motion = _preview_inputs(obj)
    # depth test off: the depth pass takes the nearest texel's depth, which would hide some
    # upscaled edge pixels behind the cleared depth buffer; only the colour is tested here
    pixels, image = _draw_offscreen(
        lambda: draw_volume(particles, view, proj, W, H, settings, factor=0.5, motion=motion,
                            depth_test=False))
    assert image.rgba.shape == (H // 2, W // 2, 4)
    assert pixels[..., 3].max() > 0.1
    expected = bilinear_upscale(image.rgba.astype(np.float64), W, H)
    assert np.abs(pixels - expected).max() < 1e-6, np.abs(pixels - expected).max()
    # the wrong upscales this tells apart
    nearest = np.repeat(np.repeat(image.rgba, 2, axis=0), 2, axis=1)
    assert np.abs(nearest - expected).max() > 0.01
    assert np.abs(expected[::-1] - expected).max() > 0.01
    assert np.abs(np.roll(expected, 2, axis=1) - expected).max() > 0.01


def test_cache_redoes_only_what_a_change_needs(blender, registered, cloud_file):
    from sph_volume_render.gpu_shaders.raycast.raycaster import raycast
    from sph_volume_render.gpu_shaders.render import render
    from sph_volume_render.operators.viewport import VolumeCache
    from sph_volume_render.sph_volume.transfer import TransferFunction
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    particles, settings, _ = _preview_inputs(obj)
    calls = {"render": 0, "raycast": 0}

    def counting_render(*a, **k):
        calls["render"] += 1
        return render(*a, **k)

    def counting_raycast(*a, **k):
        calls["raycast"] += 1
        return raycast(*a, **k)

    cache = VolumeCache(counting_render, counting_raycast)
    camera = Camera.look_at((0.5, -5.0, 1.5), (0.0, 0.2, 0.0), fov_y=0.6, aspect=W / H,
                            near=0.01, far=100.0)
    first = cache.get(particles, camera, W, H, settings)
    assert calls == {"render": 1, "raycast": 0}
    assert cache.get(particles, camera, W, H, settings) is first          # nothing changed
    assert calls == {"render": 1, "raycast": 0}
    # a new transfer function: one ray cast of the kept grid, no resampling
    tf = settings.transfer
    new_tf = TransferFunction.preset("grey", tf.vmin, tf.vmax * 0.5, tf.scaling,
                                     tf.unit_length * 0.5)
    recast = cache.get(particles, camera, W, H, replace(settings, transfer=new_tf))
    assert calls == {"render": 1, "raycast": 1}
    full = render(particles, camera, W, H, replace(settings, transfer=new_tf))
    assert full.stats["particles_culled"] == 0
    assert full.stats["preintegrated"]
    assert np.abs(recast.rgba - full.image.rgba).max() < 1e-5
    assert np.abs(recast.rgba - first.rgba).max() > 0.05
    # a linear table too (its slices' slopes are used), then the first table again
    linear = TransferFunction.preset("fire", 0.0, tf.vmax, "linear", tf.unit_length)
    recast = cache.get(particles, camera, W, H, replace(settings, transfer=linear))
    full = render(particles, camera, W, H, replace(settings, transfer=linear))
    assert calls == {"render": 1, "raycast": 2}
    assert np.abs(recast.rgba - full.image.rgba).max() < 1e-5
    cache.get(particles, camera, W, H, replace(settings, transfer=new_tf))
    assert calls == {"render": 1, "raycast": 3}
    # a new camera: resample; new particles (another frame's step): resample
    moved = replace(camera, position=camera.position + (0.05, 0.0, 0.0))
    cache.get(particles, moved, W, H, replace(settings, transfer=new_tf))
    assert calls == {"render": 2, "raycast": 3}
    from sph_volume_render.sph_volume.particles import Particles
    other = Particles(particles.positions, particles.smoothing_length, particles.mass,
                      particles.density, particles.fields)
    cache.get(other, moved, W, H, replace(settings, transfer=new_tf))
    assert calls == {"render": 3, "raycast": 3}
    # a render without a kept grid (the coarse one while moving): a transfer change resamples
    cache.get(other, camera, W, H, settings, keep_grid=False)
    cache.get(other, camera, W, H, replace(settings, transfer=new_tf), keep_grid=False)
    assert calls == {"render": 5, "raycast": 3}
    assert cache.resamples == 5 and cache.raycasts == 3


def test_a_centre_rays_grid_is_recast_with_its_depth_moments(blender, registered, cloud_file):
    """Centre Rays frames keep the depth-moment channel in the kept grid (RGBA32F), and a
    transfer change ray casts it from each slice's own moment as the render did: the
    recast is a full render's image (bound 1e-5, as above) for a log and a linear table;
    without the moment channel it would be far off (the grid's slopes from neighbours)."""
    from sph_volume_render.gpu_shaders.raycast.raycaster import raycast
    from sph_volume_render.gpu_shaders.render import render
    from sph_volume_render.operators.viewport import VolumeCache
    from sph_volume_render.sph_volume.transfer import TransferFunction
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    particles, settings, _ = _preview_inputs(obj)
    settings = replace(settings, footprint="ray")
    casts = []
    cache = VolumeCache(render, lambda *a, **k: casts.append(a[-1]) or raycast(*a, **k))
    camera = Camera.look_at((0.5, -5.0, 1.5), (0.0, 0.2, 0.0), fov_y=0.6, aspect=W / H,
                            near=0.01, far=100.0)
    first = cache.get(particles, camera, W, H, settings)
    assert cache.result.stats["depth_moments"] and cache.result.grid_values.shape[-1] == 4
    tf = settings.transfer
    for new_tf in (TransferFunction.preset("grey", tf.vmin, tf.vmax * 0.5, tf.scaling,
                                           tf.unit_length * 0.5),
                   TransferFunction.preset("fire", 0.0, tf.vmax, "linear", tf.unit_length)):
        recast = cache.get(particles, camera, W, H, replace(settings, transfer=new_tf))
        full = render(particles, camera, W, H, replace(settings, transfer=new_tf))
        assert np.abs(recast.rgba - full.image.rgba).max() < 1e-5
        assert np.abs(recast.rgba - first.rgba).max() > 0.05
        neighbours = raycast(cache._grid_texture, full.grid, new_tf, W, H,
                             full.plan.field_scale, settings.terminate_transmittance, True,
                             False)
        assert np.abs(neighbours.rgba - full.image.rgba).max() > 1e-4   # (10x the bound)
    assert casts == [True, True] and cache.raycasts == 2


def test_draw_handler_callback_draws_coarse_then_refines(blender, registered, cloud_file,
                                                         monkeypatch):
    """Blender never calls draw handlers in background mode: call the callback with a
    stand-in context (real scene, fake region and region_data) inside an offscreen."""
    from types import SimpleNamespace

    from mathutils import Matrix

    from sph_volume_render.operators import viewport
    bpy = blender
    scene, obj, cam = _scene(bpy, cloud_file)
    view, proj = _matrices(bpy, cam)
    fake_bpy = SimpleNamespace(app=bpy.app, types=bpy.types, context=SimpleNamespace(
        scene=scene, window_manager=None,
        region=SimpleNamespace(width=W, height=H, as_pointer=lambda: 12345),
        region_data=SimpleNamespace(is_perspective=True, view_matrix=Matrix(view.tolist()),
                                    window_matrix=Matrix(proj.tolist()))))
    monkeypatch.setattr(viewport, "bpy", fake_bpy)
    nothing, _ = _draw_offscreen(viewport.draw_callback)
    assert nothing.max() == 0.0                       # preview off by default
    scene.sph_volume.viewport_preview = True
    scene.sph_volume.viewport_scale = 1.0
    scene.sph_volume.moving_scale = 0.5
    coarse, _ = _draw_offscreen(viewport.draw_callback)
    cache = viewport._caches[(12345, obj.name)]
    assert cache.image.rgba.shape == (H // 2, W // 2, 4) and coarse[..., 3].max() > 0.1
    assert bpy.app.timers.is_registered(viewport._tag_viewports)   # the refining redraw
    viewport._refinement[12345].settle_seconds = 0.0
    sharp, _ = _draw_offscreen(viewport.draw_callback)
    assert cache.image.rgba.shape == (H, W, 4) and cache.resamples == 2
    assert sharp[..., 3].max() > 0.1
    _draw_offscreen(viewport.draw_callback)            # unchanged view: nothing redone
    assert cache.resamples == 2 and cache.raycasts == 0
