"""Helpers for tests that drive the extension inside headless bpy."""
import numpy as np

from tests.gpu_helpers import bpy

#: Particles in the shared small dataset of the Blender-layer tests (conftest's cloud_file).
CLOUD_PARTICLES = 2000


def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def imported(path):
    """(scene, dataset object) after importing ``path`` into the current scene."""
    scene = bpy.context.scene
    assert bpy.ops.sph_volume.import_file(filepath=str(path)) == {"FINISHED"}
    return scene, [o for o in scene.objects if o.sph_volume.is_dataset][-1]


def add_camera(scene, location, target, lens=50.0, clip=(0.01, 1000.0)):
    from mathutils import Vector

    data = bpy.data.cameras.new("cam")
    data.lens, data.clip_start, data.clip_end = lens, *clip
    obj = bpy.data.objects.new("cam", data)
    scene.collection.objects.link(obj)
    obj.location = location
    direction = Vector(target) - Vector(location)
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = obj
    bpy.context.view_layer.update()
    return obj


def set_resolution(scene, width, height):
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100


def camera_matrix(obj):
    return np.array(obj.matrix_world, dtype=np.float64)
