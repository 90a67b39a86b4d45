"""The speed paths of issue 14 (gpu_shaders.render.SPEED) give the images they replace.

Skipping work that adds exactly nothing through the same shaders must give bit-identical
images, depths, transmittances, column densities and grids: empty slabs left out (their
pass would return its input), pairs whose quad covers no pixel centre dropped and quads
without the margin (their fragments are discarded or add 0.0). Rays looping only over their
tile's occupied slices (column_ranges) run another ray-casting shader variant (RANGES): the
same slices add the same values, but a GPU's compiler may round that variant apart, so its
images agree to float32 rounding (tests.gpu_helpers: image_roundings, depths within it) and
its grid, resampled by the same shaders, bit for bit. Culling changes the image by less than
its threshold (occlusion.py); the GPU-reduced opacity map equals the CPU one at its levels
exactly (maxima of the same float32 values round nothing). Each test also counts that the
skipped work was skipped."""
import contextlib
from dataclasses import fields, replace

import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)
from tests.gpu_helpers import (EPS32, assert_same_depths, assert_same_in_float32,
                               image_roundings)

from sph_volume_render.gpu_shaders import render as render_mod
from sph_volume_render.gpu_shaders.culling.opacity import FIRST_LEVEL, TILE, OpacityTiles
from sph_volume_render.gpu_shaders.render import Dataset, render, render_datasets
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.gpu_shaders.culling.occlusion import opacity_mipmap
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings
from sph_volume_render.gpu_shaders.slabs import SlabLayout, SlabPairs
from sph_volume_render.sph_volume.plan.splatting import plan_splats
from sph_volume_render.sph_volume.transfer import TransferFunction

W, H = 40, 30
PER_SLICE_MB = W * H * 8 / 2 ** 20
SKIPS = ("skip_empty_slabs", "column_ranges", "drop_uncovered", "tight_quads")


@contextlib.contextmanager
def paths(**on):
    """SPEED with the named switches set and every other one off (restored after)."""
    saved = replace(render_mod.SPEED)
    for f in fields(render_mod.SPEED):
        setattr(render_mod.SPEED, f.name, on.get(f.name, False))
    try:
        yield
    finally:
        for f in fields(saved):
            setattr(render_mod.SPEED, f.name, getattr(saved, f.name))


def camera():
    return Camera.look_at((0.6, -3.5, 0.9), (0, 0, 0), fov_y=np.radians(45), near=1e-3, far=1e3)


@pytest.fixture(scope="module")
def two_clumps():
    """Two clouds far apart in depth (empty slabs between them) with small particles
    (many pairs cover no pixel centre), and a log fire table."""
    rng = np.random.default_rng(5)
    blob = rng.normal(size=(1500, 3)) * 0.15
    pos = np.vstack([blob - (0, 1.2, 0), blob * 1.5 + (0, 3.0, 0)])
    rho = 100.0 * np.exp(-0.5 * np.sum(np.vstack([blob, blob]) ** 2, axis=1) / 0.15 ** 2)
    h = rng.uniform(0.01, 0.06, len(pos))    # from a fifth of a pixel to a few pixels
    cloud = Particles(pos, h, np.full(len(pos), 1e-3), rho)
    tf = TransferFunction.preset("fire", float(np.quantile(cloud.density, 0.2)),
                                 float(cloud.density.max()), "log", 0.05)
    return cloud, tf


def settings(tf, **kw):
    return RenderSettings(**dict(EXACT, transfer=tf, memory_budget_mb=10 * PER_SLICE_MB, **kw))


def same(a, b, variants=False):
    """The same image, bit for bit where both renders ran the same shaders (``variants``
    False: the skipped work added exactly 0.0); where one ran the RANGES variant, to
    float32 rounding: every ray composites at most res_z slices (image_roundings), and a
    depth is a slice centre or an iso crossing interpolated from the same grid values (a
    few roundings of the depth), but where T passes within that bound of 1/2."""
    for name in ("rgba", "depth", "transmittance"):
        # (finite: a zero-gradient iso crossing once gave a NaN normal in the hybrid scene)
        assert np.isfinite(getattr(a.image, name)).all(), name
        if not variants:
            assert np.array_equal(getattr(a.image, name), getattr(b.image, name)), name
    if variants:
        roundings = image_roundings(a.grid)
        assert_same_in_float32(a.image.rgba, b.image.rgba, roundings, what="rgba")
        assert_same_in_float32(a.image.transmittance, b.image.transmittance, roundings,
                               what="transmittance")
        peak = max(a.image.transmittance.max(), b.image.transmittance.max())
        assert_same_depths(a.image.depth, b.image.depth, a.image.transmittance,
                           b.image.transmittance, roundings * EPS32 * peak)
    if a.column_density is not None:
        # (column density keeps every slice: never the RANGES variant)
        assert np.array_equal(a.column_density, b.column_density)


HYBRID = dict(mode="hybrid", iso_values=(30.0,), iso_colours=((0.3, 0.6, 0.9, 0.5),))


@pytest.mark.parametrize("mode", [{}, HYBRID, dict(HYBRID, mode="iso")],
                         ids=["dvr", "hybrid", "iso"])
@pytest.mark.parametrize("switch", SKIPS)
def test_each_skip_gives_the_same_image(two_clumps, mode, switch):
    cloud, tf = two_clumps
    if switch == "drop_uncovered":   # (a point-footprint skip: the other rules cover pixels)
        mode = dict(mode, footprint="point")
    with paths():
        off = render(cloud, camera(), W, H, settings(tf, **mode), keep_grid=True)
    with paths(**{switch: True}):
        on = render(cloud, camera(), W, H, settings(tf, **mode), keep_grid=True)
    same(on, off, variants=switch == "column_ranges")
    # every switch resamples the same pairs through the same shaders (ranges only change
    # the ray caster; the dropped pairs and the margin's fragments add 0.0): bit for bit
    assert np.array_equal(on.grid_values, off.grid_values)
    s, s0 = on.stats, off.stats
    if switch == "skip_empty_slabs":   # the gap between the clumps is neither drawn nor cast
        pairs = SlabPairs(on.plan.pairs)
        layout = SlabLayout(on.grid.res_z, s["slab_slices"], 2 if mode else 0)
        busy = sum(len(pairs.for_slab(layout, i)) > 0 for i in range(layout.n_slabs))
        assert s0["slabs_resampled"] == s0["slabs"] == layout.n_slabs
        assert s["slabs_resampled"] == busy < s["slabs"] and s["slabs_cast"] <= busy
    if switch == "column_ranges":
        assert s["ray_ranges"] and not s0["ray_ranges"]
    if switch == "drop_uncovered":
        assert s["pairs_dropped"] > 0.05 * s0["pairs"]
        assert s["pairs"] == s0["pairs"] - s["pairs_dropped"] and s0["pairs_dropped"] == 0


def test_all_skips_with_stop_depth_column_density_and_two_datasets(two_clumps):
    cloud, tf = two_clumps
    other = Particles(cloud.positions[::3] + (0.2, 0, 0.1), cloud.smoothing_length[::3] * 2,
                      cloud.mass[::3], cloud.density[::3])
    layers = [Dataset(cloud, settings(tf), name="a"), Dataset(other, settings(tf), name="b")]
    stop = np.full((H, W), np.inf)
    stop[:, : W // 2] = 3.5     # a wall cutting the back clump on the left half
    for columns in (False, True):
        with paths():
            off = render_datasets(layers, camera(), W, H, stop, columns)
        with paths(**{k: True for k in SKIPS}):
            on = render_datasets(layers, camera(), W, H, stop, columns)
        # without column density the ranges (another shader variant) are on
        same(on, off, variants=not columns)
        # column density keeps every slice of every ray (the ranges are off for it)
        assert on.stats["ray_ranges"] is (not columns)
        assert on.stats["slabs_resampled"] < off.stats["slabs_resampled"] or columns


def test_ranges_also_hold_when_the_grid_is_coarser_than_the_image(two_clumps):
    cloud, tf = two_clumps   # bilinear reads reach neighbouring columns: the margin holds
    s = settings(tf, grid_scale=0.5, **HYBRID)
    with paths():
        off = render(cloud, camera(), W, H, s)
    with paths(column_ranges=True):
        on = render(cloud, camera(), W, H, s)
    same(on, off, variants=True)


def test_the_gpu_opacity_tiles_equal_the_cpu_mipmap():
    rng = np.random.default_rng(3)
    h, w = 23, 37                      # not multiples of the tile: padding at both edges
    T = np.where(rng.random((h, w)) < 0.8, rng.random((h, w)) * 1e-3, rng.random((h, w)))
    T[:8, :12] = 1e-4                  # a fully opaque corner: some tiles are opaque
    aux = np.zeros((h, w, 4), np.float32)
    aux[..., 1] = T
    import gpu
    tex = gpu.types.GPUTexture((w, h), format="RGBA32F",
                               data=gpu.types.Buffer("FLOAT", aux.size, aux.ravel()))
    tiles = OpacityTiles(w, h)
    mx = tiles.max_transmittance(tex)
    pad = np.zeros((-(-h // TILE) * TILE, -(-w // TILE) * TILE), np.float32)
    pad[:h, :w] = T
    expect = pad.reshape(pad.shape[0] // TILE, TILE, -1, TILE).max(axis=(1, 3))
    assert np.array_equal(mx, expect)
    got, full = tiles.levels(tex, 1e-3), opacity_mipmap(T.astype(np.float32), 1e-3)
    assert len(got) == len(full) - FIRST_LEVEL and got[0].any()
    assert all(np.array_equal(a, b) for a, b in zip(got, full[FIRST_LEVEL:]))


@pytest.fixture(scope="module")
def wall_and_cloud():
    """An opaque wall in front of the left part of a cloud (the culling scene of
    test_gpu_slabs.py)."""
    cloud = clustered_cloud(n=3000, seed=5)
    x, z = np.meshgrid(np.linspace(-3, 0.0, 31), np.linspace(-3, 3, 61))
    wall = np.column_stack([x.ravel(), np.full(x.size, -1.5), z.ravel()])
    pos = np.vstack([wall, cloud.positions * 0.5 + (0, 1.0, 0)])
    n = len(wall)
    h = np.concatenate([np.full(n, 0.1), cloud.smoothing_length * 0.5])
    rho = np.concatenate([np.full(n, cloud.density.max()), cloud.density])
    m = np.concatenate([np.full(n, 0.01 * cloud.density.max()), cloud.mass])
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.2), cloud.density.max(),
                                 "log", unit_length=0.01)
    return Particles(pos, h, m, rho), tf


def cull_settings(tf, threshold):
    return RenderSettings(**dict(EXACT, transfer=tf, occlusion_transmittance=threshold,
                                 memory_budget_mb=12 * PER_SLICE_MB))


@pytest.mark.parametrize("auto_off", [False, True])
def test_gpu_culling_changes_the_image_by_less_than_its_threshold(wall_and_cloud, auto_off):
    scene, tf = wall_and_cloud
    with paths():
        exact = render(scene, camera(), W, H, cull_settings(tf, 0.0))
    with paths(gpu_mipmap=True, cull_auto_off=auto_off):
        culled = render(scene, camera(), W, H, cull_settings(tf, 1e-2))
    assert culled.stats["particles_culled"] > 100
    assert culled.stats["pairs_drawn"] < exact.stats["pairs_drawn"]
    # the bound of occlusion.py: skipped light is below the threshold (+ float rounding)
    assert np.abs(exact.image.rgba - culled.image.rgba).max() <= 1e-2 + 2e-5


def test_culling_ends_after_a_step_that_culls_nothing_new(wall_and_cloud):
    scene, tf = wall_and_cloud
    with paths(gpu_mipmap=True):
        every = render(scene, camera(), W, H, cull_settings(tf, 1e-3))
    with paths(gpu_mipmap=True, cull_auto_off=True):
        ends = render(scene, camera(), W, H, cull_settings(tf, 1e-3))
    assert every.stats["cull_steps"] == every.stats["slabs_cast"] - 1
    assert ends.stats["cull_steps"] < every.stats["cull_steps"]
    # here the steps left out would have culled nothing that still had pairs to draw: the
    # same pairs through the same shaders (a cull step only reads), so bit for bit
    assert ends.stats["pairs_drawn"] == every.stats["pairs_drawn"]
    assert np.array_equal(ends.image.rgba, every.image.rgba)


def test_nothing_opaque_costs_only_the_reduction(two_clumps):
    cloud, tf = two_clumps   # a faint table: no pixel ever turns opaque, nothing is culled
    faint = replace(tf, unit_length=1e3)
    s = replace(settings(faint), occlusion_transmittance=1e-3)
    with paths(gpu_mipmap=True, cull_auto_off=True):
        res = render(cloud, camera(), W, H, s)
    with paths():
        ref = render(cloud, camera(), W, H, replace(s, occlusion_transmittance=0.0))
    assert res.stats["particles_culled"] == 0 and res.stats["cull_steps"] > 0
    same(res, ref)   # (the same pairs and shaders: culling steps only read the image)


def test_dropped_pairs_cover_no_pixel_centre(two_clumps):
    """Brute force: no pixel centre on a dropped pair's slice centre plane lies within the
    particle's support (float64), so the point rule gives it W = 0 everywhere."""
    cloud, tf = two_clumps
    res = render(cloud, camera(), W, H, settings(tf))
    cam, grid = res.camera, res.grid
    kernel = get_kernel("cubic_spline")
    full = plan_splats(cloud, "density", cam, grid, kernel, "point")
    kept = plan_splats(cloud, "density", cam, grid, kernel, "point", drop_uncovered=True)
    keys = lambda pl: pl.pairs[:, 0].astype(np.int64) * grid.res_z + pl.pairs[:, 1].astype(np.int64)  # noqa
    dropped = np.setdiff1d(keys(full), keys(kept))
    assert len(dropped) == kept.n_dropped > 0.05 * full.n_pairs
    pid, k = dropped // grid.res_z, dropped % grid.res_z
    p = full.view[pid].astype(np.float64)
    zc = grid.slice_centres()[k]
    sx, sy = np.arange(grid.res_x) + 0.5, np.arange(grid.res_y) + 0.5
    px = grid.plane_x(sx)[None, :] * grid.plane_scale(zc)[:, None]       # (pairs, res_x)
    py = grid.plane_y(sy)[None, :] * grid.plane_scale(zc)[:, None]
    dx2 = ((px - p[:, :1]) ** 2).min(axis=1)
    dy2 = ((py - p[:, 1:2]) ** 2).min(axis=1)
    q2 = (dx2 + dy2 + (zc - p[:, 2]) ** 2) / p[:, 3] ** 2
    assert q2.min() > kernel.support ** 2
    # the average footprint keeps every pair (its rules integrate over the pixel)
    avg = plan_splats(cloud, "density", cam, grid, kernel, "average", drop_uncovered=True)
    assert avg.n_dropped == 0


@pytest.mark.parametrize("grid_scale", [1.0, 0.5])
def test_ranges_reach_every_slice_a_ray_reads(monkeypatch, grid_scale):
    """One-pixel tiles and a faint iso value make the ranges as tight as they can be: a
    surface then shows wherever the bilinear field is above 0, up to the last slice a
    particle reaches and the one after (where the ray leaves the surface)."""
    from sph_volume_render.gpu_shaders.raycast import skipping
    monkeypatch.setattr(skipping, "RANGE_TILE", 1)
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(12, 3)) * 0.3
    few = Particles(pos, np.full(12, 0.25), np.full(12, 1.0), np.full(12, 10.0))
    tf = TransferFunction.preset("fire", 1.0, 10.0, "log", 0.5)
    s = RenderSettings(**dict(EXACT, transfer=tf, mode="hybrid", iso_values=(1e-6,),
                              grid_scale=grid_scale))
    with paths():
        off = render(few, camera(), W, H, s)
    with paths(column_ranges=True):
        on = render(few, camera(), W, H, s)
    assert on.stats["ray_ranges"]
    assert (off.image.rgba[..., 3] > 0).mean() > 0.1     # the surface covers part of the view
    same(on, off, variants=True)
