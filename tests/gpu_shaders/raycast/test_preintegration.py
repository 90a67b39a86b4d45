"""Pre-integrated transfer functions (TransferFunction.segment_means, the GPU's PREINTEGRATE,
the CPU counterpart raycast_grid(preintegrate=True)): the table's integral against brute-force
quadrature, the GPU against its float64 counterpart, and on a real SPlisHSPlasH frame the image
against the continuous reference (its own ray steps through the exact field), with and
without pre-integration."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy, reference_errors  # noqa: F401  (sets up the GPU context)
from tests.shared_data import shared_data

from sph_volume_render.gpu_shaders import render as render_module
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume import reference as reference_module
from sph_volume_render.sph_volume.reference import MOMENT_CHANNEL, FrontToBack, raycast_grid
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings, data_extent
from sph_volume_render.sph_volume.transfer import (MAX_LOG_RISE, TransferFunction, moment_profile,
                                                   slice_profile)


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


def _check_log_profile(front, back, here):
    """Assert that the exponentials from ``front`` to ``back`` have the mean ``here`` (the
    trapezoid rule on 20 001 points, bound 3e-8) and rises within MAX_LOG_RISE, the cap
    reached by some; return the rises."""
    u = np.linspace(0.0, 1.0, 20_001)[:, None]
    profile = front * (back / front) ** u
    mean = 0.5 * (profile[1:] + profile[:-1]).mean(axis=0)
    assert np.abs(mean / here - 1).max() <= 3e-8
    rise = np.log(back / front)
    assert np.abs(rise).max() <= MAX_LOG_RISE * (1 + 1e-12)
    assert (np.abs(rise) > 0.99 * MAX_LOG_RISE).any()   # (the cap was reached)
    return rise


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
    rise = _check_log_profile(front, back, here)
    one_sided = (before == 0) & (after > 0)   # the rise from here to the slice after
    with np.errstate(divide="ignore"):   # (log 0 where after is 0: not looked at)
        one_sided_rise = np.log(after / here)[one_sided]
    assert np.allclose(rise[one_sided], np.clip(one_sided_rise, -MAX_LOG_RISE, MAX_LOG_RISE))
    f0, b0 = slice_profile(np.array([5.0, 0.0]), np.array([0.0, -1.0]),
                           np.array([2.0, 3.0]), "log")
    assert np.array_equal(f0, [0.0, -1.0]) and np.array_equal(b0, [0.0, -1.0])


def _slice_mean_and_moment(f):
    """(mean of f(u), mean of f(u) u) over u in [-1/2, 1/2], 40-point Gauss-Legendre."""
    x, w = np.polynomial.legendre.leggauss(40)
    u = 0.5 * x
    values = f(u[:, None])
    return 0.5 * (w @ values), 0.5 * (w @ (values * u[:, None]))


def test_the_moment_profile_rebuilds_exponential_and_linear_fields():
    """From a slice's own mean and depth moment (no neighbours): v = e^(g u) gets its own
    edge values under log scaling, to the inverse's accuracy (Pade and one Newton step:
    measured 2.3e-4 relative at the steepest, g = 5.5, a factor 245 across the slice;
    bound 1e-3), and v = c + b u exactly under linear scaling (measured 1.8e-14: the
    quadrature's sums; bound 1e-12). Without the moment (0) the same slices come out
    flat, far off."""
    g = np.array([-5.5, -3.0, -0.7, 1e-5, 0.7, 3.0, 5.5])
    mean, moment = _slice_mean_and_moment(lambda u: np.exp(g * u))
    front, back = moment_profile(mean, moment, "log")
    assert np.abs(front / np.exp(-0.5 * g) - 1).max() <= 1e-3
    assert np.abs(back / np.exp(0.5 * g) - 1).max() <= 1e-3
    flat, _ = moment_profile(mean, 0.0 * moment, "log")
    assert np.abs(flat / np.exp(-0.5 * g) - 1).max() > 0.5
    c, b = np.array([1.0, 2.0, 5.0, 1.0]), np.array([-2.0, 0.5, 3.0, 0.0])
    mean, moment = _slice_mean_and_moment(lambda u: c + b * u)
    front, back = moment_profile(mean, moment, "linear")
    assert np.abs(front - (c - 0.5 * b)).max() <= 1e-12
    assert np.abs(back - (c + 0.5 * b)).max() <= 1e-12


def test_the_moment_profile_keeps_each_slice_mean():
    """Whatever the moment a slice's voxels sum to (any in (-1/2, 1/2) of the mean, the
    float32 sums' rounding past the ends included), the log profile's mean is the slice's
    own (the trapezoid rule's 6.4e-9, as the neighbours' profile's: bound 3e-8), its rise
    at most MAX_LOG_RISE, and a slice at or below 0 stays flat; the linear one's edges
    stay at or above 0."""
    rng = np.random.default_rng(5)
    here = 10.0 ** rng.uniform(-3, 3, 200)
    moment = here * rng.uniform(-0.55, 0.55, 200)
    front, back = moment_profile(here, moment, "log")
    _check_log_profile(front, back, here)
    f0, b0 = moment_profile(np.array([0.0, -1.0]), np.array([0.3, 0.2]), "log")
    assert np.array_equal(f0, [0.0, -1.0]) and np.array_equal(b0, [0.0, -1.0])
    front, back = moment_profile(here, moment, "linear")
    assert front.min() >= 0.0 and back.min() >= 0.0


def test_thick_segments_are_composited_in_order(monkeypatch):
    """One segment whose t rises from 0.15 to 0.95 (dark and thin in front, bright and
    thick at the back), at optical depths from 0.014 to 4.1: add_linear against the
    segment cut into 20 000 flat pieces (add, in order). A mean medium forgets that the
    back's light is seen through the front; pieces of MAX_PIECE_TAU (at most MAX_PIECES)
    keep it. Measured 2.7e-3 of the brightest light (the floor, 7e-4 with pieces of 0.05,
    is add's table rule against the extinction table's); bound 5e-3. Whole (one piece):
    up to 0.28. A flat segment stays whole (test_a_flat_segment_is_the_table_rule)."""
    tf = fire(0.0, 1.0, unit=1.0)
    lengths = np.array([0.1, 1.0, 3.0, 10.0, 30.0]) / tf.extinction_table()[-1, 3]
    n = 20_000
    fine = FrontToBack(lengths.shape, tf)
    for j in range(n):
        fine.add(np.full(lengths.shape, 0.15 + 0.8 * (j + 0.5) / n), lengths / n, 1.0)
    assert -np.log(fine.trans.min()) > 4.0

    def linear():
        rays = FrontToBack(lengths.shape, tf)
        rays.add_linear(np.full(lengths.shape, 0.15), np.full(lengths.shape, 0.95), lengths,
                        1.0)
        return rays

    pieces = linear()
    assert np.abs(pieces.colour - fine.colour).max() <= 5e-3 * fine.colour.max()
    assert np.abs(pieces.trans - fine.trans).max() <= 1e-6   # (the optical depth is exact)
    monkeypatch.setattr(reference_module, "MAX_PIECES", 1)
    assert np.abs(linear().colour - fine.colour).max() > 0.1 * fine.colour.max()


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=2000, seed=4)


@pytest.mark.parametrize("slab_mb", [256.0, 0.05])
@pytest.mark.parametrize("scaling", ["linear", "log"])
@pytest.mark.parametrize("footprint", ["average", "ray"])
def test_gpu_matches_its_float64_counterpart(cloud, slab_mb, scaling, footprint):
    """A linear table (linear slices) and a log one (exponential slices), one slab and
    slabs of a few slices (the neighbours come from ghost slices), the slopes from the
    neighbours (Voxel Average) or from each slice's depth moment (Centre Rays), thick
    slices in pieces (with the GPU's in one, every case fails): the GPU image against
    raycast_grid(preintegrate=True) on the GPU's own grid. Measured 7.7e-7 of RGBA
    (linear) and 2.0e-6 (log: the GPU's float32 logs, exponentials and table sums against
    float64), the same with one slab and with 342; with the moments 8.5e-7 and 2.3e-6 (the
    neighbours' twin is 2.5e-2 and 5.6e-3 off those images); bounds 3e-6 and 3e-5."""
    top = float(np.quantile(cloud.density, 0.9))
    tf = fire(0.0, top, unit=0.05) if scaling == "linear" else \
        fire(top * 1e-3, top, "log", unit=0.05)
    settings = RenderSettings(transfer=tf, memory_budget_mb=slab_mb,
                              **dict(EXACT, depth_scale=0.25, footprint=footprint))
    res = render(cloud, Camera.look_at((0.3, -4.0, 0.8), (0, 0, 0), fov_y=np.radians(45),
                                       near=1e-3, far=1e3), 40, 30, settings, keep_grid=True)
    grid = res.read_grid()
    assert res.stats["depth_moments"] == (footprint == "ray")
    moments = grid[..., MOMENT_CHANNEL] if footprint == "ray" else None
    counterpart = raycast_grid(res.grid, grid[..., 0], res.transfer, 40, 30, moments=moments)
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


def test_depth_moments_beat_the_neighbours_slopes_at_cubic_slices(monkeypatch):
    """A clumpy cloud (5000 particles at 48x36, clumps a fraction of a slice deep) through
    a log table at cubic slices, exact with Centre Rays, against the continuous
    reference: each slice's profile from its own depth moment, 5.1e-4 RMS / 2.7e-2 max of
    the peak; from its neighbours' means, 1.6e-3 / 5.5e-2 (measured, llvmpipe; before
    thick slices went in pieces 1.6e-3 / 8.4e-2 and 1.9e-3 / 6.7e-2). Bounds 2x the
    moments' and the neighbours at least 2x worse in RMS."""
    cloud = clustered_cloud(n=5000, seed=7)
    top = float(np.quantile(cloud.density, 0.9))
    settings = RenderSettings(transfer=fire(top * 1e-3, top, "log", unit=0.05),
                              **dict(EXACT, depth_scale=1.0, footprint="ray"))
    camera = Camera.look_at((0.3, -4.0, 0.8), (0, 0, 0), fov_y=np.radians(45), near=1e-3,
                            far=1e3)
    rms, mx, res, _ = reference_errors(cloud, camera, settings, 48, 36)
    assert res.stats["depth_moments"]
    monkeypatch.setattr(render_module, "DEPTH_MOMENTS", False)
    rms_nb, mx_nb, res_nb, _ = reference_errors(cloud, camera, settings, 48, 36)
    assert not res_nb.stats["depth_moments"]
    assert rms <= 1e-3 and mx <= 5.5e-2
    assert rms_nb > 2 * rms
