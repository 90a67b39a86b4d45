"""One frame: particles + camera + settings -> Image, through the GPU.

The stages and their timings (seconds) are kept apart so callers can report them:
select (level of detail in the particle hierarchy; CPU), plan (near/far fit, grid, splat
list; CPU), resample (GPU), raycast (GPU, with read-back).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..sph_volume.camera import fit_near_far
from ..sph_volume.hierarchy import build as build_hierarchy
from ..sph_volume.kernels import get_kernel
from ..sph_volume.lod import select
from ..sph_volume.perspective_grid import PerspectiveGrid
from ..sph_volume.settings import RenderSettings, auto_transfer, data_extent, slice_cap
from ..sph_volume.splatting import plan_splats

from .context import ensure_gpu_context
from .raycast import raycast
from .resample import GRID_FORMAT, resample
from .textures import read_3d


@dataclass
class RenderResult:
    image: object                 # sph_volume.reference.Image
    camera: object                # camera with fitted near/far
    grid: object                  # PerspectiveGrid
    plan: object                  # SplatPlan
    transfer: object              # TransferFunction used
    timings: dict = field(default_factory=dict)
    grid_texture: object = None   # kept only with keep_grid=True
    resampled: object = None      # the Particles that were splatted (the LOD selection)
    lod: dict = field(default_factory=dict)   # counts from the selection

    def read_grid(self):
        """The resampled grid in true units: (res_z, res_y, res_x, 2) float64."""
        raw = read_3d(self.grid_texture, self.grid.shape, 2).astype(np.float64)
        raw[..., 0] *= self.plan.field_scale
        raw[..., 1] *= self.plan.volume_scale
        return raw


def frame_grid(particles, camera, width, height, settings):
    """Fitted camera and perspective grid for one view (pure CPU)."""
    kernel = get_kernel(settings.kernel)
    cam, visible = fit_near_far(camera, particles.positions,
                                kernel.support * particles.smoothing_length)
    gx = max(1, int(round(width * settings.grid_scale)))
    gy = max(1, int(round(height * settings.grid_scale)))
    if not visible.any():   # nothing to see: one slice, no resampling work
        return cam, PerspectiveGrid.from_camera(cam, gx, gy, max_slices=1), visible
    grid = PerspectiveGrid.from_camera(cam, gx, gy, settings.depth_scale,
                                       slice_cap(settings, gx, gy))
    return cam, grid, visible


def level_of_detail(particles, camera, grid_res_y, settings, hierarchy=None):
    """(particles to resample, selection counts): the hierarchy's per-view selection, or
    the particles themselves when LOD is off. ``hierarchy`` is built here if not given
    (callers that render a dataset more than once pass a cached one)."""
    if settings.lod_threshold <= 0:
        return particles, {"resampled": len(particles), "represented": len(particles)}
    hierarchy = hierarchy if hierarchy is not None else build_hierarchy(particles)
    selection = select(hierarchy, camera, grid_res_y, settings.lod_threshold)
    return selection.particles(), selection.counts_report()


def render(particles, camera, width, height, settings=None, keep_grid=False, hierarchy=None):
    settings = settings or RenderSettings()
    # the image decides the aspect; the camera's vertical field of view is kept
    camera = replace(camera, aspect=float(width) / float(height))
    ensure_gpu_context()
    kernel = get_kernel(settings.kernel)
    t0 = time.perf_counter()
    grid_res_y = max(1, int(round(height * settings.grid_scale)))
    resampled, lod = level_of_detail(particles, camera, grid_res_y, settings, hierarchy)
    t_select = time.perf_counter()
    cam, grid, _ = frame_grid(resampled, camera, width, height, settings)
    plan = plan_splats(resampled, settings.field, cam, grid, kernel)
    tf = settings.transfer or auto_transfer(particles.scalar(settings.field),
                                            extent=data_extent(particles))
    t1 = time.perf_counter()
    texture = resample(plan, grid, kernel)
    t2 = time.perf_counter()
    image = raycast(texture, grid, tf, int(width), int(height), plan.field_scale,
                    settings.terminate_transmittance)
    t3 = time.perf_counter()
    timings = {"select": t_select - t0, "plan": t1 - t_select, "resample": t2 - t1,
               "raycast": t3 - t2}
    return RenderResult(image, cam, grid, plan, tf, timings, texture if keep_grid else None,
                        resampled, lod)
