"""The scripting API renders the scene as it is now: a script that moves the camera or a
dataset and renders at once (no ``view_layer.update()`` in between, the object matrices
still the old ones) gets the image of the new poses, as Blender's own render operator
would, for stills and animations alike.

Small on purpose (llvmpipe on 2 shared cores): 40x30 pixels, the shared 2000 particles."""
import numpy as np

from tests.blender_scene import add_camera, bpy, camera_matrix, empty_scene, set_resolution

from sph_volume_render.operators.api import render_animation, render_dataset, render_to_exr
from sph_volume_render.sph_volume.write.exr import read_exr

W, H = 40, 30
CAMERA, TARGET = (0.5, -5.0, 1.5), (0.0, 0.2, 0.0)


def _scene(cloud_file):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    obj = scene.objects[0]
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5          # fairly opaque: clear images to compare
    set_resolution(scene, W, H)
    camera = add_camera(scene, CAMERA, TARGET)   # (updates the view layer once)
    return scene, obj, camera


def _rgba(path):
    ch = read_exr(path)
    return np.stack([ch[c] for c in "RGBA"], axis=-1)


def _still(scene, obj, path):
    render_to_exr(str(path), scene, obj, png=False)
    return _rgba(path)


def _moved_closer(camera):
    """The camera 40 % nearer the data, as a script sets it: the matrix stays stale."""
    before = camera_matrix(camera)
    camera.location = [t + 0.6 * (c - t) for c, t in zip(CAMERA, TARGET)]
    # the fault this file is about: nothing has evaluated the move yet
    assert np.array_equal(camera_matrix(camera), before)


def _assert_new_view(first, moved, updated):
    assert updated[..., 3].max() > 0.1                   # the data is in view
    assert np.abs(updated - first).max() > 0.05          # and the view changed
    assert np.array_equal(moved, updated)


def test_a_still_renders_the_camera_where_a_script_just_moved_it(registered, cloud_file,
                                                                  tmp_path):
    scene, obj, camera = _scene(cloud_file)
    first = _still(scene, obj, tmp_path / "first.exr")
    _moved_closer(camera)

    moved = _still(scene, obj, tmp_path / "moved.exr")

    bpy.context.view_layer.update()
    _assert_new_view(first, moved, _still(scene, obj, tmp_path / "updated.exr"))


def test_render_dataset_draws_a_dataset_where_a_script_just_moved_it(registered, cloud_file):
    """render_dataset of every dataset the render draws (obj=None), the dataset moved."""
    scene, obj, _ = _scene(cloud_file)
    first = render_dataset(scene)[0].image.rgba
    before = np.array(obj.matrix_world)
    obj.location = (obj.location.x + 0.4, obj.location.y, obj.location.z - 0.3)
    obj.rotation_euler = (0.0, 0.0, 0.8)
    assert np.array_equal(np.array(obj.matrix_world), before)     # stale until evaluated

    moved = render_dataset(scene)[0].image.rgba

    bpy.context.view_layer.update()
    _assert_new_view(first, moved, render_dataset(scene)[0].image.rgba)


def test_an_animation_renders_the_camera_where_a_script_just_moved_it(registered, cloud_file,
                                                                      tmp_path):
    scene, obj, camera = _scene(cloud_file)
    scene.frame_set(1)
    render_animation(str(tmp_path / "first_#.exr"), scene, obj, 1, 1)
    _moved_closer(camera)

    out = render_animation(str(tmp_path / "moved_#.exr"), scene, obj, 1, 1)

    assert [p.rsplit("_", 1)[1] for p in out["written"]] == ["1.exr"]
    bpy.context.view_layer.update()
    render_animation(str(tmp_path / "updated_#.exr"), scene, obj, 1, 1)
    _assert_new_view(*(_rgba(tmp_path / f"{n}_1.exr") for n in ("first", "moved", "updated")))
