"""The first minute (issue 33): a dataset imported into Blender's default scene is in the
camera's view, and the first F12 shows it. Judged with Blender's own projection
(bpy_extras.object_utils.world_to_camera_view), not ours."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy

from sph_volume_render.operators.api import render_dataset
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.particles import Particles

W, H = 64, 36


def big_cloud(path, n=3000, seed=4):
    """Particles over a 16-unit box around the origin, overlapping supports: Blender's
    default camera, at about (7.4, -6.9, 5.0), sits inside the data."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-8.0, 8.0, (n, 3))
    h = np.full(n, 0.8)
    write_npz(path, Particles(positions, h, np.full(n, 1.0), np.full(n, 0.7), {}))
    return path


def default_scene():
    bpy.ops.wm.read_factory_settings(use_empty=False)   # camera, cube, light
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    return scene


def support_points(obj):
    """Each support's extreme points across the camera's view (centre +- r along the
    camera's right and up axes) and towards it."""
    from sph_volume_render.operators.framing import supports
    positions, radii = supports(obj)
    cam = bpy.context.scene.camera.matrix_world
    right = np.array(cam.col[0][:3]) / np.linalg.norm(cam.col[0][:3])
    up = np.array(cam.col[1][:3]) / np.linalg.norm(cam.col[1][:3])
    back = np.array(cam.col[2][:3]) / np.linalg.norm(cam.col[2][:3])
    offsets = [right, -right, up, -up, back]
    return np.concatenate([positions + radii[:, None] * o for o in offsets])


def in_blenders_frame(scene, points):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    cam = scene.camera
    ndc = np.array([tuple(world_to_camera_view(scene, cam, Vector(p))) for p in points])
    return ndc


def test_import_into_the_default_scene_frames_the_camera_on_the_data(registered, tmp_path):
    scene = default_scene()
    before = np.array(scene.camera.matrix_world)
    assert bpy.ops.sph_volume.import_file(filepath=str(big_cloud(tmp_path / "c.npz"))) == \
        {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    after = np.array(scene.camera.matrix_world)
    assert not np.allclose(before[:3, 3], after[:3, 3])               # moved
    assert np.allclose(before[:3, :3], after[:3, :3], atol=1e-6)      # orientation kept
    ndc = in_blenders_frame(scene, support_points(obj))
    data = scene.camera.data
    assert np.all((ndc[:, :2] >= -1e-6) & (ndc[:, :2] <= 1 + 1e-6))   # every support in view
    assert np.all((ndc[:, 2] > data.clip_start) & (ndc[:, 2] < data.clip_end))
    # the first render sees the data: alpha at (nearly) every particle's projected centre
    result, _ = render_dataset(scene, obj)
    alpha = result.image.rgba[..., 3]
    from sph_volume_render.operators.framing import supports
    centres = in_blenders_frame(scene, supports(obj)[0])
    cols = np.clip((centres[:, 0] * W).astype(int), 0, W - 1)
    rows = np.clip(((1 - centres[:, 1]) * H).astype(int), 0, H - 1)
    assert (alpha[rows, cols] > 0.01).mean() > 0.95


def test_with_the_option_off_or_an_animated_camera_nothing_moves(registered, tmp_path):
    path = big_cloud(tmp_path / "c.npz")
    scene = default_scene()
    before = np.array(scene.camera.matrix_world)
    assert bpy.ops.sph_volume.import_file(filepath=str(path), frame_camera=False) == \
        {"FINISHED"}
    assert np.allclose(np.array(scene.camera.matrix_world), before)
    scene = default_scene()
    scene.camera.keyframe_insert("location", frame=1)
    before = np.array(scene.camera.matrix_world)
    assert bpy.ops.sph_volume.import_file(filepath=str(path)) == {"FINISHED"}
    assert np.allclose(np.array(scene.camera.matrix_world), before)
    with pytest.raises(RuntimeError, match="animated"):                # said, not done
        bpy.ops.sph_volume.frame_camera()
    assert np.allclose(np.array(scene.camera.matrix_world), before)


def test_a_camera_that_already_sees_the_data_from_outside_is_left_alone(registered, tmp_path):
    scene = default_scene()
    scene.camera.location = (40.0, -38.0, 27.0)     # the default direction, far out
    bpy.context.view_layer.update()
    before = np.array(scene.camera.matrix_world)
    assert bpy.ops.sph_volume.import_file(filepath=str(big_cloud(tmp_path / "c.npz"))) == \
        {"FINISHED"}
    assert np.allclose(np.array(scene.camera.matrix_world), before)
    assert bpy.ops.sph_volume.frame_camera() == {"FINISHED"}          # the button always does
    assert not np.allclose(np.array(scene.camera.matrix_world), before)


@pytest.mark.parametrize("fit", ["AUTO", "VERTICAL"])
def test_the_button_frames_a_camera_with_another_sensor_fit(registered, tmp_path, fit):
    scene = default_scene()
    scene.camera.data.sensor_fit = fit
    bpy.ops.sph_volume.import_file(filepath=str(big_cloud(tmp_path / "c.npz")),
                                   frame_camera=False)
    obj = bpy.context.view_layer.objects.active
    assert bpy.ops.sph_volume.frame_camera() == {"FINISHED"}
    ndc = in_blenders_frame(scene, support_points(obj))
    assert np.all((ndc[:, :2] >= -1e-6) & (ndc[:, :2] <= 1 + 1e-6))
    assert max(ndc[:, 0].max() - ndc[:, 0].min(), ndc[:, 1].max() - ndc[:, 1].min()) > 0.9
