"""One frame: particles + camera + settings -> Image, through the GPU; or several datasets
sharing one grid (``render_datasets``), mixed slice by slice inside the volume.

The stages and their timings (seconds) are kept apart so callers can report them:
select (level of detail in the particle hierarchy; CPU), plan (near/far fit, grid, splat
list, slab layout; CPU), then per depth slab, front to back: resample (GPU), raycast (GPU),
and every few slabs cull (opacity mipmap of what is already opaque; CPU).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..sph_volume.frustum.camera import fit_near_far
from ..sph_volume.kernels import get_kernel
from ..sph_volume.datasets import (Dataset, camera_in_dataset, check_datasets, moved,
                                   moved_settings, stop_depths)
from ..sph_volume.plan.frame_budget import frame_detail
from ..sph_volume.frustum.perspective_grid import PerspectiveGrid
from ..sph_volume.reference import MOMENT_CHANNEL
from ..sph_volume.settings import RenderSettings, auto_transfer, data_extent
from ..sph_volume.plan.splatting import plan_splats, with_min_footprint

from .device.context import ensure_gpu_context
from .culling.occlusion import occluded, opacity_mipmap
from .slabs import SlabLayout, SlabPairs
from .culling.opacity import FIRST_LEVEL, OpacityTiles
from .raycast.raycaster import Shading, SlabRayCaster
from .resample.resampler import (GRID_FORMATS, MAX_ARRAY_LAYERS, SlabResampler, clear,
                                 slab_texture)
from .raycast.skipping import circles_of, ray_ranges, zero_adds_nothing

__all__ = ["Dataset", "DatasetResult", "RenderResult", "render", "render_datasets", "frame_grid"]


@dataclass
class SpeedPaths:
    """Switches of the speed paths (issue 14), all on by default; tests and benchmarks turn
    them off to compare. Each gives the same image (see tests/gpu_shaders/test_speed_paths.py)."""

    gpu_mipmap: bool = True        # opacity map reduced on the GPU, only a coarse level read
    cull_auto_off: bool = True     # no more cull steps after one that culled nothing new
    skip_empty_slabs: bool = True  # slabs without pairs neither resampled nor cast
    column_ranges: bool = True     # rays loop only over their tile's occupied slices
    drop_uncovered: bool = True    # point-footprint pairs whose quad holds no pixel centre
    tight_quads: bool = True       # quads without the 1-pixel margin (resample.QUAD_MARGIN)


SPEED = SpeedPaths()

#: Centre Rays frames carry each slice's depth moment for pre-integration (_depth_moments);
#: tests and benchmarks turn it off to compare with the neighbours' slopes.
DEPTH_MOMENTS = True


def _true_grid(grid_values, plan):
    raw = grid_values.astype(np.float64)
    raw[..., 0] *= plan.field_scale
    raw[..., 1] *= plan.volume_scale
    if raw.shape[-1] > MOMENT_CHANNEL:
        raw[..., MOMENT_CHANNEL] *= plan.field_scale
    return raw


@dataclass
class DatasetResult:
    """One dataset's part of a frame."""

    name: str
    settings: object              # RenderSettings it was resampled with (common space)
    plan: object                  # SplatPlan
    transfer: object              # TransferFunction used (opacity length in common units)
    resampled: object             # the Particles that were splatted (LOD selection, moved)
    lod: dict = field(default_factory=dict)
    grid_values: object = None    # (res_z, res_y, res_x, 2 or 4) float32, only with keep_grid=True

    def read_grid(self):
        """The resampled grid in true units: (res_z, res_y, res_x, 2) float64 (4 with the
        depth moment: reference.MOMENT_CHANNEL)."""
        return _true_grid(self.grid_values, self.plan)


@dataclass
class RenderResult:
    """One frame: its image, the camera and grid it was made with, and each dataset's part."""

    image: object                 # sph_volume.reference.Image
    camera: object                # camera with fitted near/far
    grid: object                  # PerspectiveGrid
    plan: object                  # SplatPlan (the first dataset's)
    transfer: object              # TransferFunction used (the first dataset's)
    timings: dict = field(default_factory=dict)
    grid_values: object = None    # (res_z, res_y, res_x, 2 or 4) float32, only with keep_grid=True
    resampled: object = None      # the Particles that were splatted (the LOD selection)
    lod: dict = field(default_factory=dict)     # counts from the selection
    stats: dict = field(default_factory=dict)   # slabs, pairs drawn, particles culled
    datasets: list = field(default_factory=list)  # DatasetResult per dataset, in order
    column_density: object = None  # (datasets, H, W) float64 top-down, when asked for

    def read_grid(self):
        """The resampled grid in true units: (res_z, res_y, res_x, 2) float64 (4 with the
        depth moment: reference.MOMENT_CHANNEL)."""
        return _true_grid(self.grid_values, self.plan)


def frame_grid(particles, camera, width, height, settings):
    """Fitted camera and perspective grid for one view of one dataset, unmerged (pure CPU):
    the grid ``render`` uses when the frame needs no level of detail."""
    grid_res_y = max(1, int(round(height * settings.grid_scale)))
    # (the slices are chosen before any merging: no LOD selection is needed for them)
    unmerged = replace(settings, lod_threshold=0.0)
    detail, _ = frame_detail([Dataset(particles, unmerged)], camera, grid_res_y)
    support = get_kernel(settings.kernel).support
    return fit_grid(particles.positions, support * particles.smoothing_length, camera, width,
                    height, settings, detail.depth_scale)


def fit_grid(positions, support_radii, camera, width, height, settings, depth_scale):
    """Fitted camera, perspective grid (``depth_scale`` slices, the frame's Detail) and the
    mask of the spheres (centres, support radii) in view: of every dataset of a frame."""
    cam, visible = fit_near_far(camera, positions, support_radii)
    gx = max(1, int(round(width * settings.grid_scale)))
    gy = max(1, int(round(height * settings.grid_scale)))
    if not visible.any():   # nothing to see: one slice, no resampling work
        return cam, PerspectiveGrid.from_camera(cam, gx, gy, max_slices=1), visible
    grid = PerspectiveGrid.from_camera(cam, gx, gy, depth_scale, settings.max_slices)
    return cam, grid, visible


def render(particles, camera, width, height, settings=None, keep_grid=False, hierarchy=None,
           stop_depth=None, column_density=False, grid=None):
    """One frame of one dataset: ``render_datasets`` with a single layer.

    keep_grid: also read back every slab's core slices into ``RenderResult.grid_values``
    (tests and benchmarks; costs a read-back per slice)."""
    return render_datasets([Dataset(particles, settings, hierarchy)], camera, width, height,
                         stop_depth, column_density, keep_grid, grid)


@dataclass
class _Prepared:
    """One dataset ready to plan: LOD selection in the common space and its settings."""

    name: str
    settings: object
    transfer: object
    resampled: object
    lod: dict
    kernel: object = None
    plan: object = None


def _prepare(layer, camera, selections, detail):
    """LOD selection in the dataset's own space (its cached hierarchy fits there), at the
    frame's threshold (never above the dataset's own lod_threshold), then the selection
    moved to the common space."""
    settings = layer.settings or RenderSettings()
    particles = layer.particles
    tf = settings.transfer or auto_transfer(particles.scalar(settings.field),
                                            extent=data_extent(particles))
    own = camera_in_dataset(camera, layer.to_world)
    threshold = min(settings.lod_threshold, detail.lod_threshold)
    resampled, lod = selections.at(threshold)
    resampled = with_min_footprint(resampled, own, selections.res_y,
                                   settings.min_footprint_voxels, detail.depth_scale)
    resampled = moved(resampled, settings.field, layer.to_world)
    settings, tf = moved_settings(settings, tf, layer.to_world)
    return _Prepared(layer.name, settings, tf, resampled, lod, get_kernel(settings.kernel))


def _shared_grid(prepared, camera, width, height, frame, depth_scale):
    """One grid for all datasets: near and far fit the union of their supports."""
    positions = np.concatenate([p.resampled.positions for p in prepared])
    radii = np.concatenate([p.kernel.support * p.resampled.smoothing_length for p in prepared])
    return fit_grid(positions, radii, camera, width, height, frame, depth_scale)[:2]


def render_datasets(datasets, camera, width, height, stop_depth=None, column_density=False,
                  keep_grid=False, grid=None):
    """Several datasets (``Dataset``s, up to datasets.MAX_DATASETS) in one frame, resampled into
    grids that share the slices of one PerspectiveGrid and mixed slice by slice
    (emission-absorption: optical depths add, emission weighted by each one's).

    The first layer's settings rule what is shared: grid_scale, depth_scale, max_slices,
    memory_budget_mb (the slab budget of all datasets together), occlusion and termination.
    ``stop_depth``: (height, width) top-down view depths (Blender's Z pass) where rays end;
    >= 1e9 or inf for no surface. ``column_density``: also each dataset's field integrated
    along the pixel-centre ray up to the stop or the far end (RenderResult.column_density);
    occlusion culling is then off and termination stops only the colour. ``grid``: a
    PerspectiveGrid to resample into as it is, its near and far not fitted to the data
    (a bake's world-aligned box: gpu_shaders/bake.py); it must match the camera."""
    check_datasets(datasets)
    stop = stop_depths(stop_depth, width, height)
    # the image decides the aspect; the camera's vertical field of view is kept
    camera = replace(camera, aspect=float(width) / float(height))
    ensure_gpu_context()
    frame = datasets[0].settings or RenderSettings()
    t0 = time.perf_counter()
    grid_res_y = max(1, int(round(height * frame.grid_scale)))
    detail, selections = frame_detail(datasets, camera, grid_res_y)
    prepared = [_prepare(layer, camera, chosen, detail)
                for layer, chosen in zip(datasets, selections)]
    t_select = time.perf_counter()
    if grid is None:
        cam, grid = _shared_grid(prepared, camera, width, height, frame, detail.depth_scale)
    else:
        cam = camera.with_clip(grid.near, grid.far)
    for p in prepared:
        p.plan = plan_splats(p.resampled, p.settings.field, cam, grid, p.kernel,
                             p.settings.footprint, drop_uncovered=SPEED.drop_uncovered)
    iso = frame.iso_table()
    n = len(prepared)
    preintegrate = frame.preintegrate and _preintegration_pays(prepared, frame.mode)
    moments = preintegrate and _depth_moments(prepared)
    # iso normals reach two slices across a slab border, pre-integration from the
    # neighbours the next slice: keep them resident as ghosts
    layout = SlabLayout.from_budget(grid.res_x, grid.res_y, grid.res_z,
                                    frame.memory_budget_mb * 2 ** 20 / n,
                                    GRID_FORMATS[moments].bytes_per_voxel,
                                    overlap=2 if iso[0] else int(preintegrate and not moments),
                                    max_depth=MAX_ARRAY_LAYERS // n)
    t1 = time.perf_counter()
    shadings = [Shading(p.transfer, p.plan.field_scale,
                  p.plan.volume_scale if p.settings.normalise else None) for p in prepared]
    culling = frame.occlusion_transmittance > 0 and layout.n_slabs > 1 and not column_density
    # zeros add nothing (no colour, no iso crossing) unless a table is opaque at 0; column
    # density sums every slice a particle reaches, so it keeps the full loop
    empty_clear = not column_density and (frame.mode == "iso" or all(
        zero_adds_nothing(p.transfer) for p in prepared))
    circles = circles_of(prepared, grid, width, height) \
        if culling or (empty_clear and SPEED.column_ranges) else None
    ranges = ray_ranges(prepared, circles, grid, width, height, bool(iso[0])) \
        if empty_clear and SPEED.column_ranges else None
    caster = SlabRayCaster(grid, shadings, width, height, frame.terminate_transmittance,
                           frame.mode != "iso", iso, stop, column_density, ranges,
                           preintegrate, moments)
    slabs = _Slabs(prepared, grid, layout, caster, width, height, keep_grid, stop, moments)
    slabs.run(frame, culling, circles, empty_clear)
    image = caster.image()
    columns = caster.column_density()
    t3 = time.perf_counter()
    timings = {"select": t_select - t0, "plan": t1 - t_select, "resample": slabs.t_resample,
               "raycast": slabs.t_raycast + (t3 - slabs.t_end), "cull": slabs.t_cull}
    stats = {"slabs": layout.n_slabs, "slabs_rendered": slabs.done,
             "slab_slices": layout.slab_slices,
             "pairs": sum(p.plan.n_pairs for p in prepared),
             "pairs_drawn": sum(r.pairs_drawn for r in slabs.resamplers),
             "particles_culled": int(sum(c.sum() for c in slabs.culled)),
             "slabs_resampled": slabs.resampled, "slabs_cast": slabs.cast,
             "cull_steps": slabs.cull_steps,
             "pairs_dropped": sum(p.plan.n_dropped for p in prepared),
             "ray_ranges": ranges is not None,
             "preintegrated": preintegrate, "depth_moments": moments,
             "depth_scale": detail.depth_scale, "lod_threshold": detail.lod_threshold,
             "estimated_pairs": detail.estimated_pairs, "over_budget": detail.over_budget}
    results = [DatasetResult(p.name, p.settings, p.plan, p.transfer, p.resampled, p.lod, g)
               for p, g in zip(prepared, slabs.grid_values)]
    first = results[0]
    return RenderResult(image, cam, grid, first.plan, first.transfer, timings,
                        first.grid_values, first.resampled, first.lod, stats, results, columns)


def _preintegration_pays(prepared, mode):
    """Whether pre-integrating the tables changes the frame. Not for iso-surfaces alone;
    not where a footprint is point samples (they are the midpoint rule already, and
    pre-integration reconstructs voxel averages)."""
    return mode != "iso" and all(p.settings.footprint != "point" for p in prepared)


def _depth_moments(prepared):
    """Whether the grid carries each slice's depth moment for pre-integration
    (reference.MOMENT_CHANNEL). Where every footprint is Centre Rays: only the ray rules
    write it (the pixel-mass rule of "average" and "area" does not); and no Shepard
    normalisation, whose ratio's profile is not the field sum's."""
    return DEPTH_MOMENTS and all(p.settings.footprint == "ray" and not p.settings.normalise
                                 for p in prepared)


class _Slabs:
    """The front-to-back slab loop of a frame: every dataset resampled into its layers of
    the shared slab texture, then one ray-casting pass over all of them."""

    #: Benchmarks set this: wait for the GPU (1-pixel reads) at every stage boundary, so
    #: each stage's time is its own (a GPU like llvmpipe runs queued draws only when
    #: something waits, and the wait would book earlier stages' work to a later one).
    sync_stages = False

    def __init__(self, prepared, grid, layout, caster, width, height, keep_grid, stop=None,
                 depth_moments=False):
        self.prepared, self.grid, self.layout, self.caster = prepared, grid, layout, caster
        self.stop = None if stop is None else stop[::-1]   # bottom-up, as the GPU's rows
        self.width, self.height = int(width), int(height)
        depth = layout.texture_depth
        self.texture = slab_texture(grid.res_x, grid.res_y, depth * len(prepared),
                                    depth_moments)
        t0 = time.perf_counter()
        self.resamplers = [SlabResampler(p.plan, grid, p.kernel, depth, texture=self.texture,
                                         layer_offset=d * depth, tight_quads=SPEED.tight_quads,
                                         depth_texture=caster.depth_tex,
                                         depth_moments=depth_moments)
                           for d, p in enumerate(prepared)]
        self.pairs = [SlabPairs(p.plan.pairs) for p in prepared]
        self.culled = [np.zeros(p.plan.n_visible, bool) for p in prepared]
        channels = GRID_FORMATS[depth_moments].channels
        self.grid_values = [np.zeros(grid.shape + (channels,), np.float32) if keep_grid else None
                            for _ in prepared]
        self._wait()   # the particles' upload and pixel-mass tiles: resampling's too
        self.t_resample = time.perf_counter() - t0
        self.t_raycast = self.t_cull = 0.0
        self.done = self.resampled = self.cast = self.cull_steps = self.opaque_tiles = 0
        self.tiles = None
        self.t_end = time.perf_counter()

    def run(self, frame, culling, circles, empty_clear):
        """Slabs front to back. ``empty_clear``: a slab with no pairs resident (ghosts
        included) adds nothing, so it is neither resampled nor cast."""
        layout = self.layout
        # in pure DVR with transfer functions that start transparent, slices no particle
        # reaches add nothing: the ray caster skips them (iso crossings need every slice)
        skip_empty = frame.mode == "dvr" and all(zero_adds_nothing(p.transfer)
                                                 for p in self.prepared)
        fresh = False   # the image changed since the last cull step
        for i in range(layout.n_slabs):
            self._wait()
            ta = time.perf_counter()
            chunks = self._chunks(i)
            self.done += 1
            if empty_clear and SPEED.skip_empty_slabs and not any(len(c) for c in chunks):
                continue   # nothing resident: the texture would be zeros
            occupied = self._resample(i, chunks)
            self.resampled += 1
            self._wait()
            tb = time.perf_counter()
            k0, k1 = layout.core(i)
            if skip_empty:   # (pre-integration: an empty slice stays flat at 0)
                k0, k1 = (max(k0, int(occupied.min())), min(k1, int(occupied.max()) + 1)) \
                    if len(occupied) else (k0, k0)
            if k1 > k0:
                self.caster.composite(self.texture, k0, k1, layout.layer_base(i),
                                      layout.texture_depth)
                self.cast += 1
                fresh = True
            self._wait()
            tc = time.perf_counter()
            self.t_resample, self.t_raycast = self.t_resample + tb - ta, self.t_raycast + tc - tb
            self._keep(i)
            self.t_end = time.perf_counter()
            last = i == layout.n_slabs - 1
            if culling and fresh and not last and (i + 1) % frame.cull_every == 0:
                fresh = False
                done, culling = self._cull(i, frame.occlusion_transmittance, circles)
                self.t_cull += time.perf_counter() - tc
                if done:
                    break
        self.t_end = time.perf_counter()

    def _wait(self):
        if self.sync_stages:
            self.caster.wait()
            self.resamplers[0].wait()

    def _chunks(self, i):
        """Every dataset's pairs resident in slab i (culled particles left out)."""
        return [pairs.for_slab(self.layout, i, culled)
                for pairs, culled in zip(self.pairs, self.culled)]

    def _resample(self, i, chunks):
        """Every dataset's pairs of slab i into its layers; the slices any of them reach."""
        clear(self.texture)
        base = self.layout.layer_base(i)
        for resampler, chunk in zip(self.resamplers, chunks):
            resampler.draw(chunk, base)
        return np.concatenate([chunk[:, 1] for chunk in chunks])

    def _keep(self, i):
        k0, k1 = self.layout.core(i)
        base = self.layout.layer_base(i)
        for values, resampler in zip(self.grid_values, self.resamplers):
            if values is not None:
                values[k0:k1] = resampler.read_layers(k0 - base, k1 - base)

    def _cull(self, i, t_opaque, circles):
        """Mark particles hidden behind opaque pixels: (every pixel opaque, culling still
        worth it). While no tile is opaque a step only reduces the map (the particles are
        not tested); once some are, a step that culls nothing new and finds no new opaque
        tile ends culling for the frame: the opacity stopped growing in front of them."""
        self.cull_steps += 1
        # a pixel whose scene surface is in front of the next slab is opaque from there on
        front = float(self.grid.depth(float(self.layout.core(i + 1)[0])))
        if SPEED.gpu_mipmap:   # only the tile level comes back, never the full-size T
            if self.tiles is None:
                self.tiles = OpacityTiles(self.width, self.height,
                                          stop_texture=self.caster.stop_tex)
            levels = self.tiles.levels(self.caster.aux_texture(), t_opaque, front)
            first = FIRST_LEVEL
        else:
            trans = self.caster.transmittance()
            if self.stop is not None:
                trans = np.where(self.stop <= front, 0.0, trans)
            levels, first = opacity_mipmap(trans, t_opaque), 0
        if levels[-1][0, 0]:      # every pixel opaque: nothing behind can show
            start = self.layout.core(i + 1)[0]
            for culled, pairs in zip(self.culled, self.pairs):
                culled[pairs.particles_from(start)] = True
            return True, False
        opaque, self.opaque_tiles = self.opaque_tiles, int(levels[0].sum())
        if self.opaque_tiles == 0:
            return False, True
        new = 0
        for culled, (cx, cy, r) in zip(self.culled, circles):
            todo = np.flatnonzero(~culled)   # (the culled stay culled)
            hit = todo[occluded(levels, cx[todo], cy[todo], r[todo], first)]
            culled[hit] = True
            new += len(hit)
        return False, not SPEED.cull_auto_off or new > 0 or self.opaque_tiles > opaque
