"""One frame: particles + camera + settings -> Image, through the GPU.

The stages and their timings (seconds) are kept apart so callers can report them:
select (level of detail in the particle hierarchy; CPU), plan (near/far fit, grid, splat
list, slab layout; CPU), then per depth slab, front to back: resample (GPU), raycast (GPU),
and every few slabs cull (opacity mipmap of what is already opaque; CPU).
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
from ..sph_volume.settings import RenderSettings, auto_transfer, data_extent
from ..sph_volume.splatting import plan_splats, with_min_footprint

from .context import ensure_gpu_context
from ..sph_volume.occlusion import occluded, opacity_mipmap, screen_circles
from ..sph_volume.slabs import SlabLayout, SlabPairs
from .raycast import SlabRayCaster
from .resample import BYTES_PER_VOXEL, SlabResampler


@dataclass
class RenderResult:
    image: object                 # sph_volume.reference.Image
    camera: object                # camera with fitted near/far
    grid: object                  # PerspectiveGrid
    plan: object                  # SplatPlan
    transfer: object              # TransferFunction used
    timings: dict = field(default_factory=dict)
    grid_values: object = None    # (res_z, res_y, res_x, 2) float32, only with keep_grid=True
    resampled: object = None      # the Particles that were splatted (the LOD selection)
    lod: dict = field(default_factory=dict)     # counts from the selection
    stats: dict = field(default_factory=dict)   # slabs, pairs drawn, particles culled

    def read_grid(self):
        """The resampled grid in true units: (res_z, res_y, res_x, 2) float64."""
        raw = self.grid_values.astype(np.float64)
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
    grid = PerspectiveGrid.from_camera(cam, gx, gy, settings.depth_scale, settings.max_slices)
    return cam, grid, visible


def level_of_detail(particles, camera, grid_res_y, settings, hierarchy=None):
    """(particles to resample, selection counts): the hierarchy's per-view selection, or
    the particles themselves when LOD is off. ``hierarchy`` is built here if not given
    (callers that render a dataset more than once pass a cached one)."""
    if settings.lod_threshold <= 0 or len(particles) == 0:
        return particles, {"resampled": len(particles), "represented": len(particles)}
    hierarchy = hierarchy if hierarchy is not None else build_hierarchy(particles)
    selection = select(hierarchy, camera, grid_res_y, settings.lod_threshold)
    return selection.particles(), selection.counts_report()


def render(particles, camera, width, height, settings=None, keep_grid=False, hierarchy=None):
    """One frame through depth slabs, front to back, with occlusion culling.

    keep_grid: also read back every slab's core slices into ``RenderResult.grid_values``
    (tests and benchmarks; costs a read-back per slice)."""
    settings = settings or RenderSettings()
    # the image decides the aspect; the camera's vertical field of view is kept
    camera = replace(camera, aspect=float(width) / float(height))
    ensure_gpu_context()
    kernel = get_kernel(settings.kernel)
    t0 = time.perf_counter()
    grid_res_y = max(1, int(round(height * settings.grid_scale)))
    resampled, lod = level_of_detail(particles, camera, grid_res_y, settings, hierarchy)
    t_select = time.perf_counter()
    resampled = with_min_footprint(resampled, camera, grid_res_y, settings.min_footprint_voxels,
                                   settings.depth_scale)
    cam, grid, _ = frame_grid(resampled, camera, width, height, settings)
    plan = plan_splats(resampled, settings.field, cam, grid, kernel, settings.footprint)
    tf = settings.transfer or auto_transfer(particles.scalar(settings.field),
                                            extent=data_extent(particles))
    iso = settings.iso_table()
    # iso normals reach two slices across a slab border: keep them resident as ghosts
    layout = SlabLayout.from_budget(grid.res_x, grid.res_y, grid.res_z,
                                    settings.memory_budget_mb * 2 ** 20, BYTES_PER_VOXEL,
                                    overlap=2 if iso[0] else 0)
    slab_pairs = SlabPairs(plan.pairs)
    culling = settings.occlusion_transmittance > 0 and layout.n_slabs > 1
    if culling:   # screen footprints, only needed to test particles against opaque pixels
        circles = screen_circles(plan.view.astype(np.float64), kernel.support * plan.view[:, 3],
                                 grid, int(width), int(height))
    t1 = time.perf_counter()
    resampler = SlabResampler(plan, grid, kernel, layout.texture_depth)
    caster = SlabRayCaster(grid, tf, width, height, plan.field_scale,
                           settings.terminate_transmittance, settings.mode != "iso", iso,
                           plan.volume_scale if settings.normalise else None)
    culled = np.zeros(plan.n_visible, bool)
    grid_values = np.zeros(grid.shape + (2,), np.float32) if keep_grid else None
    t_resample = t_raycast = t_cull = 0.0
    slabs_done = 0
    # in pure DVR with a transfer function that starts transparent, slices no particle
    # reaches add nothing: the ray caster skips them (iso crossings need every slice)
    skip_empty = settings.mode == "dvr" and tf.lut[0, 3] == 0.0
    for i in range(layout.n_slabs):
        ta = time.perf_counter()
        pairs = slab_pairs.for_slab(layout, i, culled)
        texture = resampler.resample(pairs, layout.layer_base(i))
        tb = time.perf_counter()
        k0, k1 = layout.core(i)
        if skip_empty:
            occupied = pairs[:, 1] if len(pairs) else np.zeros(0)
            k0, k1 = (max(k0, int(occupied.min())), min(k1, int(occupied.max()) + 1)) \
                if len(occupied) else (k0, k0)
        if k1 > k0:
            caster.composite(texture, k0, k1, layout.layer_base(i))
        tc = time.perf_counter()
        k0, k1 = layout.core(i)
        t_resample, t_raycast = t_resample + tb - ta, t_raycast + tc - tb
        slabs_done += 1
        if keep_grid:
            base = layout.layer_base(i)
            grid_values[k0:k1] = resampler.read_layers(k0 - base, k1 - base)
        last = i == layout.n_slabs - 1
        if culling and not last and (i + 1) % settings.cull_every == 0:
            levels = opacity_mipmap(caster.transmittance(), settings.occlusion_transmittance)
            if levels[-1][0, 0]:      # every pixel opaque: nothing behind can show
                culled[slab_pairs.particles_from(layout.core(i + 1)[0])] = True
                break
            culled |= occluded(levels, *circles)
            t_cull += time.perf_counter() - tc
    image = caster.image()
    t3 = time.perf_counter()
    timings = {"select": t_select - t0, "plan": t1 - t_select, "resample": t_resample,
               "raycast": t_raycast + (t3 - tc), "cull": t_cull}
    stats = {"slabs": layout.n_slabs, "slabs_rendered": slabs_done,
             "slab_slices": layout.slab_slices, "pairs": plan.n_pairs,
             "pairs_drawn": resampler.pairs_drawn, "particles_culled": int(culled.sum())}
    return RenderResult(image, cam, grid, plan, tf, timings, grid_values, resampled, lod, stats)
