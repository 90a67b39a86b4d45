"""What the scene camera's next frame of a dataset will cost (issue 33): its particle-slice
pairs and slices, planned as the render plans them (the pair budget's detail, the fitted
grid), and its time on this device, measured on small previews of that very view (*Measure
This View*): the time depends on what the data does there (its opacity and early
termination, the slices it needs), which a preview of it shows and a formula does not."""
from __future__ import annotations

import time
from typing import Optional

import bpy

from ..gpu_shaders.render import fit_grid
from ..sph_volume.datasets import Dataset
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.kernels import get_kernel
from ..sph_volume.plan.frame_budget import frame_detail

#: The two previews: these fractions of the frame's width and height.
PREVIEWS = (0.25, 0.5)

#: Dataset name -> (the view it was measured for, the frame's estimated seconds).
_measured = {}


def frame_plan(scene: bpy.types.Scene, obj: bpy.types.Object) -> tuple[float, int]:
    """(estimated pairs, slices) of the scene camera's frame of ``obj`` alone."""
    from .api import camera_from_scene, dataset_view, render_settings, scene_resolution
    width, height = scene_resolution(scene)
    world_camera = camera_from_scene(scene, width, height)
    particles, camera, _ = dataset_view(obj, obj, world_camera, scene.frame_current)
    settings = render_settings(obj, particles)
    grid_res_y = max(1, int(round(height * settings.grid_scale)))
    detail, _ = frame_detail([Dataset(particles, settings)], camera, grid_res_y)
    radii = get_kernel(settings.kernel).support * particles.smoothing_length
    _, grid, _ = fit_grid(particles.positions, radii, camera, width, height, settings,
                          detail.depth_scale)
    return detail.estimated_pairs, grid.res_z


def view_key(scene: bpy.types.Scene, obj: bpy.types.Object) -> tuple:
    """What a measurement holds for: the frame, image size, camera and dataset poses and
    the dataset's settings."""
    cam = scene.camera
    s = obj.sph_volume
    return (scene.frame_current, scene.render.resolution_x, scene.render.resolution_y,
            scene.render.resolution_percentage,
            tuple(map(tuple, cam.matrix_world)) if cam else None,
            cam.data.lens if cam else None, tuple(map(tuple, obj.matrix_world)),
            tuple(getattr(s, p.identifier) for p in s.bl_rna.properties
                  if p.identifier not in ("rna_type", "last_frame", "iso_values",
                                          "iso_colour", "import_matrix")))


def preview_seconds(scene: bpy.types.Scene, obj: bpy.types.Object, fraction: float,
                    runs: int) -> float:
    """The best time of ``runs`` renders of the view at ``fraction`` of its size."""
    from .api import render_dataset
    render = scene.render
    percentage = render.resolution_percentage
    render.resolution_percentage = max(1, int(round(percentage * fraction)))
    try:
        best = float("inf")
        for _ in range(runs):
            t0 = time.perf_counter()
            render_dataset(scene, obj)
            best = min(best, time.perf_counter() - t0)
    finally:
        render.resolution_percentage = percentage
    return best


def measure_view(scene: bpy.types.Scene, obj: bpy.types.Object) -> float:
    """Time the view at a quarter and at half its size (about a sixth of the frame's own
    time) and extrapolate to its full size as the power of the size those two show,
    t(1) = t(1/2)^2 / t(1/4); remembered for this view."""
    quarter = preview_seconds(scene, obj, PREVIEWS[0], 2)   # (the first run compiles)
    half = preview_seconds(scene, obj, PREVIEWS[1], 1)
    seconds = half * max(half / max(quarter, 1e-9), 1.0)
    _measured[obj.name] = (view_key(scene, obj), seconds)
    return seconds


def frame_estimate(scene: bpy.types.Scene, obj: bpy.types.Object) -> Optional[float]:
    """The measured estimate of this very view, or None (not measured, or moved since)."""
    key, seconds = _measured.get(obj.name, (None, None))
    return seconds if key == view_key(scene, obj) else None


def estimate_line(obj: bpy.types.Object, scene: bpy.types.Scene) -> str:
    """"Next frame: 1.76M pairs, 179 slices, about 2.1 s here" (or what is missing)."""
    try:
        pairs, slices = frame_plan(scene, obj)
    except (SPHVolumeError, OSError, ValueError) as exc:
        return f"Next frame: {exc}"
    line = f"Next frame: {pairs / 1e6:.2f}M pairs, {slices} slices"
    seconds = frame_estimate(scene, obj)
    if seconds is None:
        return line + " (Measure This View for its time)"
    return line + f", about {seconds:.2g} s here"


class SPHVOLUME_OT_measure_view(bpy.types.Operator):
    """Render this view at a quarter and at half its size (about a sixth of the frame's
    time) and say from them what the full frame will cost on this device"""
    bl_idname = "sph_volume.measure_view"
    bl_label = "Measure This View"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.sph_volume.is_dataset \
            and context.scene.camera is not None

    def execute(self, context):
        try:
            seconds = measure_view(context.scene, context.object)
        except (SPHVolumeError, OSError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"This view's frame: about {seconds:.2g} s on this device")
        return {"FINISHED"}


CLASSES = (SPHVOLUME_OT_measure_view,)
