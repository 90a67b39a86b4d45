"""Pre-integrated transfer functions (TransferFunction.segment_means, the GPU's PREINTEGRATE,
the CPU counterpart raycast_grid(preintegrate=True)): the table's integral against brute-force
quadrature, the GPU against its float64 counterpart, and on a real SPlisHSPlasH frame the image
against the continuous reference (its own ray steps through the exact field), with and
without pre-integration."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy, reference_errors  # noqa: F401  (sets up the GPU context)
from tests.shared_data import shared_data

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.reference import FrontToBack, raycast_grid
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings, data_extent
from sph_volume_render.sph_volume.transfer import MAX_LOG_RISE, TransferFunction, slice_profile


def fire(vmin, vmax, scaling="linear", unit=1.0):
    return TransferFunction.preset("fire", vmin, vmax, scaling, unit)


def brute_mean(tf, t_a, t_b, n=400_001):
    """Mean of the piecewise-linear extinction table along t from t_a to t_b, by the
    trapezoid rule on n points (the table clamped beyond [0, 1])."""
    f = tf.extinction_table()
    t = np.linspace(t_a, t_b, n)
    x = np.clip(t, 0.0, 1.0) * (len(f) - 1)
    i = np.clip(np.floor(x).astype(int), 0, len(f) - 2)
    u = (x - i)[:, None]
    values = f[i] * (1.0 - u) + f[i + 1] * u
    return 0.5 * (values[1:] + values[:-1]).mean(axis=0)


@pytest.mark.parametrize("t_a, t_b", [(0.1, 0.7), (0.5, 0.2), (-0.5, 0.4), (0.9, 1.6),
                                      (-0.3, -0.1), (0.3, 0.3000001), (0.0, 1.0)])
def test_segment_means_integrate_the_table(t_a, t_b):
    """Closed-form means against quadrature (exact for the piecewise-linear table but for
    float64 rounding over 400 000 points): measured within 1.8e-11; bound 2e-10."""
    tf = fire(1.0, 10.0)
    got = tf.segment_means(np.array(t_a), np.array(t_b))
    want = brute_mean(tf, t_a, t_b)
    assert np.abs(got - want).max() <= 2e-10 * max(1.0, np.abs(want).max())


def test_a_flat_segment_is_the_table_rule():
    """Where the field does not change along a segment the pre-integrated rule is the
    table's own (``add``), to the bit: images of flat fields do not move. (Exact: one CPU
    code path, NumPy in float64; the flat branch evaluates add's very expressions.)"""
    tf = fire(0.0, 2.0, unit=0.3)
    values = np.linspace(0.0, 2.5, 64)
    a, b = FrontToBack(values.shape, tf), FrontToBack(values.shape, tf)
    a.add(values, 0.1, 1.0)
    b.add_linear(values, values, 0.1, 1.0)
    assert np.array_equal(a.colour, b.colour) and np.array_equal(a.trans, b.trans)


def test_an_exponential_field_is_rebuilt_exactly_under_log_scaling():
    """Slice means of v = e^(g s) (exact: e^(g k) (e^g - 1) / g): the log profile of every
    inner slice has the field's own edge values, so the pre-integrated slice is exact for
    it. Measured 4.4e-16 relative; bound 1e-12 (float64 logs and sinh). The linear rule's
    edges are off by far more (8e-3 of the values at g = 0.7)."""
    for g in (-3.0, -0.7, 1e-5, 0.7, 3.0):
        k = np.arange(12.0)
        means = np.exp(g * k) * (np.expm1(g) / g)
        front, back = slice_profile(means[:-2], means[1:-1], means[2:], "log")
        assert np.abs(front / np.exp(g * k[1:-1]) - 1).max() <= 1e-12
        assert np.abs(back / np.exp(g * k[2:]) - 1).max() <= 1e-12
        lin_front, _ = slice_profile(means[:-2], means[1:-1], means[2:], "linear")
        assert abs(g) < 0.1 or np.abs(lin_front / np.exp(g * k[1:-1]) - 1).max() > 5e-3


def test_the_log_profile_keeps_each_slice_mean():
    """Whatever the neighbours (0 on either side, both, decades apart: the cap), the
    exponential profile's mean over the slice, by the trapezoid rule on 20 001 points, is
    the slice's own mean, and its log rise is at most MAX_LOG_RISE. Measured 6.4e-9
    relative, the trapezoid rule's own error at the cap (rise^2 / 12 n^2); bound 3e-8. A
    slice at or below 0 stays flat."""
    rng = np.random.default_rng(3)
    here = 10.0 ** rng.uniform(-3, 3, 200)
    before = np.where(rng.random(200) < 0.2, 0.0, 10.0 ** rng.uniform(-6, 6, 200))
    after = np.where(rng.random(200) < 0.2, 0.0, 10.0 ** rng.uniform(-6, 6, 200))
    front, back = slice_profile(before, here, after, "log")
    u = np.linspace(0.0, 1.0, 20_001)[:, None]
    profile = front * (back / front) ** u
    mean = 0.5 * (profile[1:] + profile[:-1]).mean(axis=0)
    assert np.abs(mean / here - 1).max() <= 3e-8
    rise = np.log(back / front)
    assert np.abs(rise).max() <= MAX_LOG_RISE * (1 + 1e-12)
    assert (np.abs(rise) > 0.99 * MAX_LOG_RISE).any()   # (the cap was reached)
    one_sided = (before == 0) & (after > 0)   # the rise from here to the slice after
    with np.errstate(divide="ignore"):   # (log 0 where after is 0: not looked at)
        one_sided_rise = np.log(after / here)[one_sided]
    assert np.allclose(rise[one_sided], np.clip(one_sided_rise, -MAX_LOG_RISE, MAX_LOG_RISE))
    f0, b0 = slice_profile(np.array([5.0, 0.0]), np.array([0.0, -1.0]),
                           np.array([2.0, 3.0]), "log")
    assert np.array_equal(f0, [0.0, -1.0]) and np.array_equal(b0, [0.0, -1.0])


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=2000, seed=4)


@pytest.mark.parametrize("slab_mb", [256.0, 0.05])
@pytest.mark.parametrize("scaling", ["linear", "log"])
def test_gpu_matches_its_float64_counterpart(cloud, slab_mb, scaling):
    """A linear table (linear slices) and a log one (exponential slices), one slab and
    slabs of a few slices (the neighbours come from ghost slices): the GPU image against
    raycast_grid(preintegrate=True) on the GPU's own grid. Measured 3.1e-7 of RGBA
    (linear) and 4.0e-6 (log: 8 of 1200 pixels above 1e-6, the GPU's float32 logs,
    exponentials and table sums against float64), the same with one slab and with 342;
    bounds 3e-6 and 3e-5."""
    top = float(np.quantile(cloud.density, 0.9))
    tf = fire(0.0, top, unit=0.05) if scaling == "linear" else \
        fire(top * 1e-3, top, "log", unit=0.05)
    settings = RenderSettings(transfer=tf, memory_budget_mb=slab_mb,
                              **dict(EXACT, depth_scale=0.25))
    res = render(cloud, Camera.look_at((0.3, -4.0, 0.8), (0, 0, 0), fov_y=np.radians(45),
                                       near=1e-3, far=1e3), 40, 30, settings, keep_grid=True)
    counterpart = raycast_grid(res.grid, res.read_grid()[..., 0], res.transfer, 40, 30)
    assert res.image.rgba[..., 3].max() > 0.5   # opaque enough for the slopes to matter
    assert (res.stats["slabs"] > 100) == (slab_mb < 1)
    bound = 3e-6 if scaling == "linear" else 3e-5
    assert np.abs(res.image.rgba - counterpart.rgba).max() <= bound


@pytest.fixture(scope="module")
def dam():
    """The SPlisHSPlasH frame at 128x96 (h about 2 voxels), an ocean table linear in
    density from 0.3 to 1.05 of the rest density (the water's surface layer is where the
    field crosses it)."""
    import sph_volume_render.sph_volume.io as io
    p = io.read(shared_data("splishsplash/dam_break_frame_9_6859_particles.bgeo"))
    tf = TransferFunction.preset("ocean", 300.0, 1050.0, "linear", 0.4, max_opacity=0.6)
    c = p.positions.mean(axis=0)
    d = np.array([0.35, 0.55, 0.75]) / np.linalg.norm([0.35, 0.55, 0.75])
    dist = 0.5 * data_extent(p) / np.sin(np.radians(20.0))
    return p, Camera.look_at(c + dist * d, c, up=(0, 1, 0), fov_y=np.radians(40.0),
                             near=dist * 0.01, far=dist * 10), tf


def test_cubic_voxels_with_pre_integration_beat_thinner_slices_without(dam):
    """Cubic voxels (70 slices): pre-integrated 2.1e-4 RMS / 4.4e-3 max of the peak, the
    table at each slice's value 1.24e-3 / 1.73e-2, half-voxel slices without it 3.2e-4 /
    3.6e-3 (measured, llvmpipe). Bounds: 2x the pre-integrated error, and at least 4x
    (RMS) better than the sampled rule on the same grid."""
    p, camera, tf = dam
    cubic = dict(EXACT, depth_scale=1.0)
    pre = reference_errors(p, camera, RenderSettings(transfer=tf, **cubic), 128, 96)
    flat = reference_errors(p, camera, RenderSettings(transfer=tf, preintegrate=False,
                                                      **cubic), 128, 96)
    assert pre[2].grid.res_z == flat[2].grid.res_z < 100
    assert pre[0] <= 4.5e-4 and pre[1] <= 9e-3
    assert flat[0] > 4 * pre[0] and flat[1] > 2 * pre[1]
