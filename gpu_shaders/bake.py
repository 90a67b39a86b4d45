"""The SPH field averaged over each voxel of a world-aligned box, on the GPU (for OpenVDB
bakes, operators/bake.py).

An orthographic camera looking down the world's -z axis, its window the box's x-y face and
its pixels the voxels, makes the perspective grid exactly the box: parallel rays, linear
slices one voxel thick. The renderer's voxel-averaged footprint ("area": pixel masses up
to 1.5 voxels, exact column integrals along z) then gives each voxel the field's average
over its cube, so particles smaller than a voxel keep their mass. The grid is read back
and reordered to world (i, j, k)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..sph_volume.settings import EXACT_MODE, RenderSettings
from ..sph_volume.frustum.camera import Camera
from ..sph_volume.frustum.perspective_grid import PerspectiveGrid
from .render import render


def box_camera(box):
    """The orthographic camera over ``box`` (VoxelBox) and its grid: pixel (i, j) of slice
    k is voxel (i, j, nz - 1 - k) (slices run from the top face down)."""
    nx, ny, nz = box.shape
    lo, hi = box.lo, box.hi
    centre = 0.5 * (lo + hi)
    eye = np.array([centre[0], centre[1], hi[2] + box.voxel])
    near, far = box.voxel, box.voxel * (1 + nz)
    camera = Camera.look_at(eye, eye - np.array([0.0, 0.0, 1.0]), up=(0.0, 1.0, 0.0),
                            aspect=nx / ny, near=near, far=far, ortho_height=ny * box.voxel)
    grid = PerspectiveGrid(nx, ny, nz, camera.tan_x, camera.tan_y, near, far, ortho=True)
    return camera, grid


def bake_settings(kernel="cubic_spline", field="density", normalise=False,
                  memory_budget_mb=None):
    """Exact mode with voxel averages: no LOD, culling or termination, one voxel per slice."""
    settings = RenderSettings(**dict(EXACT_MODE, depth_scale=1.0, pair_budget=0),
                              footprint="area", kernel=kernel, field=field,
                              normalise=normalise)
    if memory_budget_mb is not None:
        settings = replace(settings, memory_budget_mb=memory_budget_mb)
    return settings


def voxel_averages(particles, box, field="density", kernel="cubic_spline", normalise=False,
                   memory_budget_mb=None):
    """(nx, ny, nz) float32: ``field`` averaged over each voxel of ``box`` (world space, as
    ``particles``). ``normalise``: Shepard-normalised (the kernel-weighted mean, as for a
    velocity component), 0 where no particle reaches."""
    camera, grid = box_camera(box)
    nx, ny, nz = box.shape
    settings = bake_settings(kernel, field, normalise, memory_budget_mb)
    res = render(particles, camera, nx, ny, settings, keep_grid=True, grid=grid)
    values = res.read_grid()                        # (nz, ny, nx, 2): field sum, weight sum
    if normalise:
        weight = values[..., 1]
        out = np.where(weight > 0.0, values[..., 0] / np.where(weight > 0, weight, 1.0), 0.0)
    else:
        out = values[..., 0]
    return np.ascontiguousarray(out[::-1].transpose(2, 1, 0), dtype=np.float32)
