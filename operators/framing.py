"""Frame the scene camera on a dataset (issue 33): the *Frame Camera on Dataset* button,
the import's *Frame Camera* option and ``api.frame_camera``. The maths is
sph_volume/frustum/framing.py; this module reads and writes the Blender camera."""
from __future__ import annotations

from typing import Optional

import bpy

from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.kernels import get_kernel
from ..sph_volume.frustum.camera import in_frustum
from ..sph_volume.frustum.framing import frame_supports, inside_supports
from .datasets import dataset_particles

#: Where a camera is made when the scene has none: Blender's default camera's pose.
DEFAULT_CAMERA = ((7.3589, -6.9258, 4.9583), (1.1093, 0.0, 0.8149))


def is_animated(cam_obj: bpy.types.Object) -> bool:
    """Whether the camera's pose is keyed, driven or constrained (then never moved here)."""
    anim = cam_obj.animation_data
    if anim is not None and (anim.drivers or (anim.action is not None and any(
            c.data_path in ("location", "rotation_euler", "rotation_quaternion",
                            "rotation_axis_angle", "scale", "delta_location")
            for c in getattr(anim.action, "fcurves", ())))):
        return True
    if anim is not None and anim.action is not None and \
            not hasattr(anim.action, "fcurves"):   # Blender 5 layered actions: keyed at all
        return True
    return bool(cam_obj.constraints) or cam_obj.parent is not None


def supports(obj: bpy.types.Object):
    """(world positions, support radii) of the dataset's particles at this frame."""
    particles = dataset_particles(obj)
    return particles.positions, get_kernel(obj.sph_volume.kernel).support * \
        particles.smoothing_length


def camera_trouble(scene: bpy.types.Scene, obj: bpy.types.Object) -> Optional[str]:
    """"inside" when the scene camera starts inside the data's supports, "blind" when it
    sees none of them, else None."""
    from .api import camera_from_scene, scene_resolution
    positions, radii = supports(obj)
    width, height = scene_resolution(scene)
    camera = camera_from_scene(scene, width, height)
    if inside_supports(camera.position, positions, radii):
        return "inside"
    if not in_frustum(camera, camera.to_view(positions), radii).any():
        return "blind"
    return None


def scene_camera(scene: bpy.types.Scene) -> bpy.types.Object:
    """The scene camera; one at Blender's default pose when the scene has none."""
    if scene.camera is None:
        data = bpy.data.cameras.new("Camera")
        cam_obj = bpy.data.objects.new("Camera", data)
        scene.collection.objects.link(cam_obj)
        cam_obj.location, cam_obj.rotation_euler = DEFAULT_CAMERA
        scene.camera = cam_obj
        bpy.context.view_layer.update()
    return scene.camera


def frame_camera(obj: bpy.types.Object, scene: Optional[bpy.types.Scene] = None,
                 force: bool = True) -> bool:
    """Move the scene camera (made if missing) so that the dataset fills its frame, as
    Frame Selected does: orientation and lens kept, the clip range fitted. Never moves a
    keyed, driven, constrained or parented camera; ``force`` False (the import) moves only
    an existing camera, and only when it is inside the data or sees none of it. Returns
    whether the camera moved."""
    from .api import camera_from_scene, scene_resolution
    scene = scene or bpy.context.scene
    if not force and scene.camera is None:   # (the import adds no camera; the button does)
        return False
    cam_obj = scene_camera(scene)
    if is_animated(cam_obj):
        if force:
            raise SPHVolumeError(f"camera '{cam_obj.name}' is animated, constrained or "
                                 "parented: it is left where it is")
        return False
    if not force and camera_trouble(scene, obj) is None:
        return False
    positions, radii = supports(obj)
    width, height = scene_resolution(scene)
    camera = camera_from_scene(scene, width, height)
    data = cam_obj.data
    if camera.is_ortho:
        f = frame_supports(camera.rotation, 0, 0, positions, radii,
                           ortho_aspect=width / height)
        data.ortho_scale = f.ortho_scale
    else:
        f = frame_supports(camera.rotation, camera.tan_x, camera.tan_y, positions, radii)
    m = cam_obj.matrix_world.copy()
    m.translation = [float(v) for v in f.eye]
    cam_obj.matrix_world = m
    data.clip_start, data.clip_end = float(f.clip_start), float(f.clip_end)
    bpy.context.view_layer.update()
    return True


class SPHVOLUME_OT_frame_camera(bpy.types.Operator):
    """Move the scene camera so that the dataset fills its frame (as View > Frame Selected
    does for meshes): its orientation and lens kept, its clip range fitted. An animated
    camera is left alone"""
    bl_idname = "sph_volume.frame_camera"
    bl_label = "Frame Camera on Dataset"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.sph_volume.is_dataset

    def execute(self, context):
        try:
            frame_camera(context.object, context.scene)
        except SPHVolumeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


def camera_warning(scene: bpy.types.Scene, obj: bpy.types.Object) -> Optional[str]:
    """A line for the panel when the camera is inside the data or sees none of it."""
    if scene.camera is None:
        return "No scene camera: Frame Camera on Dataset makes one"
    try:
        trouble = camera_trouble(scene, obj)
    except (SPHVolumeError, OSError, ValueError):
        return None
    return {"inside": "The camera is inside the data: every ray starts in it",
            "blind": "The camera sees none of the data"}.get(trouble)


CLASSES = (SPHVOLUME_OT_frame_camera,)
