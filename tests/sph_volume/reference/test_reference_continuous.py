"""The continuous reference image (sph_volume.reference.continuous) against analytic answers.

It shares nothing with the render grid, so it is checked here against closed forms: a
constant-opacity support (a uniform slab along every ray), the analytic kernel column
density through a linear-extinction transfer function, the midpoint rule's order, the CPU
grid caster as its slices get thin, and its own chunking.
"""
import numpy as np
import pytest

from tests.cpu_expect import brute_force_ray_pairs

from sph_volume.frustum.camera import Camera, fit_near_far
from sph_volume.kernels import get_kernel
from sph_volume.particles import Particles
from sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume.reference import FrontToBack, raycast_grid, reference_grid
from sph_volume.reference import continuous as cont
from sph_volume.reference.continuous import continuous_image, render_level
from sph_volume.reference.rays import pixel_bounds, pixel_rays, ray_pairs
from sph_volume.reference.samples import Samples
from sph_volume.transfer import TransferFunction

KERNEL = get_kernel("cubic_spline")


def particles(pos, h, mass=None):
    pos = np.atleast_2d(np.asarray(pos, float))
    n = len(pos)
    return Particles(positions=pos, smoothing_length=np.broadcast_to(h, (n,)).astype(float),
                     mass=np.ones(n) if mass is None else np.asarray(mass, float),
                     density=np.ones(n))


def camera(fov=20.0, near=1.0, far=10.0, aspect=1.0):
    return Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_y=np.radians(fov),
                          aspect=aspect, near=near, far=far)


def unit_rays(cam, w, h):
    """Unit directions (in world = view here up to the axis flip) of every pixel centre."""
    rays = pixel_rays(cam, w, h, (0, 0, w, h))
    return (rays.dirs / rays.length[:, None]).reshape(h, w, 3), rays.length.reshape(h, w)


def impact(cam, w, h, centre):
    """Closest approach t and squared impact parameter of each pixel ray to a world point."""
    e, _ = unit_rays(cam, w, h)
    c = cam.to_view(np.asarray(centre, float)[None])[0]
    t = e @ c
    return t, np.sum(c * c) - t * t


def constant_table(rgb, a):
    """Transparent at exactly zero field, (rgb, a) wherever the field is positive: with
    vmax = 1e-300 every positive kernel value clamps to the last entries."""
    lut = np.zeros((4, 4))
    lut[1:] = [*rgb, a]
    return TransferFunction(lut, 0.0, 1e-300, "linear", unit_length=0.5)


def test_a_constant_opacity_support_is_a_uniform_slab_exactly():
    # two overlapping balls, the second cut by the near plane: along every ray the medium
    # is uniform over the union of the chords, so T = (1 - A)^(length / L) in closed form
    cam = camera(near=4.1)
    pos = np.array([[0.0, 0.0, 0.0], [0.25, 0.1, 0.6]])
    h = np.array([0.3, 0.25])
    tf = constant_table((0.2, 0.5, 1.0), 0.3)
    img, conv = continuous_image(particles(pos, h), "density", cam, tf, 24, 24)
    chords = []
    L = unit_rays(cam, 24, 24)[1]
    for c, hj in zip(pos, h):
        t, b2 = impact(cam, 24, 24, c)
        half = np.sqrt(np.maximum((2 * hj) ** 2 - b2, 0.0))
        chords.append((np.maximum(t - half, cam.near * L), np.minimum(t + half, cam.far * L)))
    (a0, a1), (b0, b1) = chords
    la, lb = np.maximum(a1 - a0, 0), np.maximum(b1 - b0, 0)
    overlap = np.maximum(np.minimum(a1, b1) - np.maximum(a0, b0), 0) * (la > 0) * (lb > 0)
    A = float(np.float32(0.3))        # the table is float32, like the GPU's
    T = (1 - A) ** ((la + lb - overlap) / 0.5)
    assert (overlap > 0).any() and (b0 == cam.near * L).any()   # both cases are exercised
    # every step lies inside one constant stretch: exact up to rounding (~1e-15 per step)
    assert np.abs(img.transmittance - T).max() < 1e-12
    rgb = np.float32([0.2, 0.5, 1.0]).astype(float)
    assert np.abs(img.rgba[..., :3] - rgb * (1 - T)[..., None]).max() < 1e-12
    assert conv.converged and conv.error_estimate < 1e-12


def test_depth_is_where_transmittance_crosses_one_half():
    cam = camera()
    tf = constant_table((1.0, 1.0, 1.0), 0.9)
    img, _ = continuous_image(particles([0, 0, 0], 0.3), "density", cam, tf, 8, 8)
    t, b2 = impact(cam, 8, 8, (0, 0, 0))
    L = unit_rays(cam, 8, 8)[1]
    kappa = -np.log1p(-float(np.float32(0.9))) / 0.5
    chord = 2 * np.sqrt(np.maximum(0.36 - b2, 0))
    hit = chord * kappa > np.log(2)
    expect = (t - chord / 2 + np.log(2) / kappa) / L
    assert hit.any() and (~hit).any()
    assert np.abs(img.depth[hit] - expect[hit]).max() < 1e-12
    assert np.all(img.depth[~hit] == 1e10)


def linear_extinction(k, vmax, unit_length, n=4097):
    """kappa = k v / (vmax L), as closely as an n-entry float32 table allows: entries
    A_i = 1 - exp(-k t_i), grey constant colour."""
    t = np.linspace(0, 1, n)
    lut = np.column_stack([np.full((n, 3), 0.75), 1 - np.exp(-k * t)])
    return TransferFunction(lut, 0.0, vmax, "linear", unit_length)


def column_case(h, offset, w=16):
    """One particle at a sub-pixel offset; its analytic transmittance per pixel and the
    bound on what the float32, linearly interpolated table can change of it."""
    cam = camera()
    px = 2 * 5 * cam.tan_y / w                      # pixel width at the particle
    centre = np.array([offset[0] * px, offset[1] * px, 0.0])
    p = particles(centre, h, mass=[2.0])
    vmax = 2.0 * KERNEL(0.0, h)                     # the field never clamps
    k, L = 2.0, 2.0 * KERNEL.column(0.0, h)[0] / vmax   # tau = 1 at the central column
    tf = linear_extinction(k, vmax, L)
    _, b2 = impact(cam, w, w, centre)
    col = np.zeros(b2.shape)
    inside = b2 < (2 * h) ** 2
    col[inside] = KERNEL.column(np.sqrt(b2[inside]), h)
    tau = k * 2.0 * col / (vmax * L)
    # table error: interpolation <= dt^2 k^2 / 8 and float32 storage <= 2^-25, times
    # d(-ln(1 - A))/dA <= e^k, over at most the central column's path (tau_c / k = 1/2 of L)
    dA = (1 / 4096) ** 2 * k * k / 8 + 2.0 ** -25
    table_bound = dA * np.exp(k) * 0.5
    return p, cam, tf, np.exp(-tau), table_bound, inside


@pytest.mark.parametrize("h,offset", [(0.05, (0.3, -0.2)), (0.4, (0.0, 0.0)),
                                      (0.4, (0.5, 0.5)), (2.0, (-0.37, 0.11))])
def test_one_particle_column_density_through_a_linear_extinction(h, offset):
    p, cam, tf, T, table_bound, inside = column_case(h, offset)
    img, conv = continuous_image(p, "density", cam, tf, 16, 16, tol=1e-7)
    assert inside.sum() >= 1 and conv.converged
    err = np.abs(img.transmittance - T).max()
    assert err <= table_bound + 10 * conv.error_estimate, (err, table_bound, conv.summary())
    # constant colour: emission integrates to c (1 - T) whatever kappa's profile
    assert np.abs(img.rgba[..., 1] - 0.75 * (1 - img.transmittance)).max() < 1e-12


def test_midpoint_steps_converge_at_least_at_second_order_and_the_estimate_is_honest():
    # the midpoint rule is second order; here the integrand (the kernel along the ray) is
    # C2 and vanishes with two derivatives at the support's ends, where the steps start, so
    # Euler-Maclaurin's step^2 term cancels and about 4th order shows (measured 3.2, 3.8)
    p, cam, tf, T, table_bound, _ = column_case(0.4, (0.2, 0.1))
    sc = cont._scene(p, "density", cam, "cubic_spline", False)
    errs = [np.abs(render_level(sc, tf, 16, 16, (0, 0, 16, 16), s).transmittance - T).max()
            for s in (1, 2, 4)]
    order = np.log2(np.array(errs[:-1]) / errs[1:])
    assert errs[-1] > 10 * table_bound                   # still above the table's floor
    assert np.all(order > 1.8), (errs, order)
    img, conv = continuous_image(p, "density", cam, tf, 16, 16, tol=1e-5)
    actual = np.abs(img.rgba[..., 3] - (1 - T)).max()
    # the estimate must not undersell the error, nor oversell it by more than 10x
    assert actual <= conv.error_estimate <= 10 * actual, (actual, conv.summary())


def cluster(n=40, seed=3):
    rng = np.random.default_rng(seed)
    return particles(rng.normal(scale=0.25, size=(n, 3)), rng.uniform(0.08, 0.2, n),
                     mass=rng.uniform(0.5, 1.5, n))


def test_the_grid_caster_converges_to_it_as_slices_get_thin():
    # two independent codes: the render model's CPU counterpart (point samples at slice centres of
    # the perspective grid) must approach the continuous integral at second order in depth
    p, w = cluster(), 12
    cam, _ = fit_near_far(camera(fov=30.0), p.positions, 2 * p.smoothing_length)
    tf = TransferFunction.preset("fire", 0.5, 60.0, "log", unit_length=0.3)
    ref, conv = continuous_image(p, "density", cam, tf, w, w, tol=1e-6)
    errs = []
    for ds in (0.5, 0.25, 0.125):
        grid = PerspectiveGrid.from_camera(cam, w, w, depth_scale=ds, max_slices=None)
        img = raycast_grid(grid, reference_grid(p, "density", cam, grid)[..., 0], tf,
                           preintegrate=False)
        errs.append(np.abs(img.rgba - ref.rgba).max())
    assert errs[-1] > 100 * conv.error_estimate
    assert np.all(np.array(errs[:-1]) / errs[1:] > 3.0), errs     # order >= 1.6


def test_composite_is_the_gpu_rule_on_piecewise_constant_samples():
    rng = np.random.default_rng(5)
    counts = np.array([1, 7, 30, 4])
    ray = np.repeat(np.arange(4), counts)
    ds = rng.uniform(0.01, 0.2, len(ray))
    t = np.concatenate([np.cumsum(ds[ray == r]) - ds[ray == r] / 2 for r in range(4)])
    values = rng.uniform(0, 80, len(ray))
    tf = TransferFunction.preset("fire", 1.0, 60.0, "log", unit_length=0.1)
    smp = Samples(ray, t, ds, np.zeros(0, int), np.zeros(0, int))
    for term in (0.0, 0.2):
        colour, trans, _ = cont.composite(values, smp, 4, tf, term)
        for r in range(4):
            ftb = FrontToBack((1,), tf, term)
            for v, d in zip(values[ray == r], ds[ray == r]):
                ftb.add(np.array([v]), d, 0.0)
            assert np.allclose(colour[r], ftb.colour[0], rtol=1e-12, atol=1e-15)
            assert np.isclose(trans[r], ftb.trans[0], rtol=1e-12, atol=1e-15)
    assert trans[2] < 0.2    # termination did happen on the long ray


def test_pixel_bounds_never_miss_a_crossing():
    rng = np.random.default_rng(9)
    cam = camera(fov=70.0, near=0.05, aspect=1.5)
    view = np.column_stack([rng.uniform(-6, 6, 400), rng.uniform(-4, 4, 400),
                            rng.uniform(-0.5, 8, 400)])
    radius = rng.uniform(0.05, 1.5, 400)
    w, h = 30, 20
    rays = pixel_rays(cam, w, h, (0, 0, w, h))
    bounds = pixel_bounds(cam, view, radius, w, h, (0, 0, w, h))
    got = ray_pairs(rays, view, radius, bounds, cam.near, cam.far)
    expect = brute_force_ray_pairs(rays, view, radius, cam.near, cam.far)
    assert len(expect) > 500
    assert set(zip(got.particle, got.ray)) == set(map(tuple, expect))


def test_windows_bands_and_chunks_do_not_change_the_image(monkeypatch):
    p, cam = cluster(), camera(fov=30.0)
    tf = TransferFunction.preset("fire", 0.5, 60.0, "log", unit_length=0.3)
    sc = cont._scene(p, "density", cam, "cubic_spline", False)
    full = render_level(sc, tf, 20, 16, (0, 0, 20, 16), 4)
    part = render_level(sc, tf, 20, 16, (5, 3, 17, 11), 4)
    # equal up to the rounding of the running optical-depth sum, which spans a chunk's rays:
    # 2^-52 of the chunk's total optical depth (a few hundred here), ~1e-13
    assert np.allclose(part.rgba, full.rgba[3:11, 5:17], rtol=0, atol=1e-13)
    monkeypatch.setattr(cont, "WORK_BUDGET", 500)        # many bands and ray chunks
    small = render_level(sc, tf, 20, 16, (0, 0, 20, 16), 4)
    assert np.allclose(small.rgba, full.rgba, rtol=0, atol=1e-13)
    assert np.allclose(small.depth, full.depth, rtol=1e-12, atol=0)
    assert full.rgba[..., 3].max() > 0.3


def test_field_on_the_samples_is_the_neighbour_search_sum():
    # the pairs and samples machinery against sph_volume.neighbours at the same 3D points
    from sph_volume.neighbours import sph_sum
    from sph_volume.reference.samples import field_at_samples, place_samples
    p, cam = cluster(n=60), camera(fov=30.0)
    sc = cont._scene(p, "density", cam, "cubic_spline", False)
    window = (0, 0, 14, 10)
    rays = pixel_rays(cam, 14, 10, window)
    bounds = pixel_bounds(cam, sc.view, sc.radius, 14, 10, window)
    pairs = ray_pairs(rays, sc.view, sc.radius, bounds, cam.near, cam.far)
    n = len(rays.length)
    smp = place_samples(pairs, sc.h, n, cam.near * rays.length, cam.far * rays.length, 3.0)
    got = field_at_samples(pairs, smp, sc.h, sc.weights, KERNEL)
    points = smp.t[:, None] * (rays.dirs / rays.length[:, None])[smp.ray]
    expect = sph_sum(sc.view, sc.h, sc.weights, points, KERNEL)
    assert (expect[:, 0] > 0).sum() > 1000
    assert np.abs(got - expect).max() <= 1e-12 * np.abs(expect).max()


def test_continuous_like_follows_the_render_settings():
    from sph_volume.reference.continuous import continuous_like
    from sph_volume.settings import RenderSettings
    p, cam = cluster(), camera(fov=30.0)
    tf = TransferFunction.preset("fire", 0.5, 60.0, "log", unit_length=0.3)
    st = RenderSettings(transfer=tf, normalise=True, terminate_transmittance=0.3,
                        kernel="wendland_c2")
    got, _ = continuous_like(p, st, cam, 12, 10, tol=1e-3)
    expect, _ = continuous_image(p, "density", cam, tf, 12, 10, kernel="wendland_c2",
                                 normalise=True, terminate_transmittance=0.3, tol=1e-3)
    plain, _ = continuous_image(p, "density", cam, tf, 12, 10, tol=1e-3)
    assert np.array_equal(got.rgba, expect.rgba) and not np.allclose(got.rgba, plain.rgba)
    with pytest.raises(ValueError, match="transfer"):
        continuous_like(p, RenderSettings(), cam, 12, 10)


def test_shepard_normalised_field_of_one_particle_is_its_value_throughout_its_support():
    # sum A m/rho W / sum m/rho W = A_j wherever the kernel is positive: a uniform slab
    cam = camera()
    p = Particles(positions=np.zeros((1, 3)), smoothing_length=np.array([0.3]),
                  mass=np.array([5.0]), density=np.array([3.0]))
    lut = np.column_stack([np.full((3, 3), 1.0), [0.0, 0.2, 0.6]])
    tf = TransferFunction(lut, 0.0, 6.0, "linear", unit_length=0.5)    # t(3) = 1/2: A = 0.2
    img, _ = continuous_image(p, "density", cam, tf, 10, 10, normalise=True)
    _, b2 = impact(cam, 10, 10, (0, 0, 0))
    chord = 2 * np.sqrt(np.maximum(0.36 - b2, 0))
    T = (1 - float(np.float32(0.2))) ** (chord / 0.5)
    assert (chord > 0).sum() > 10
    assert np.abs(img.transmittance - T).max() < 1e-12


def test_supersampling_averages_the_sub_pixel_rays():
    # 2 x 2 sub-rays of a 10 x 8 image are the pixel centres of the 20 x 16 image
    p, cam = cluster(), camera(fov=30.0)
    tf = TransferFunction.preset("fire", 0.5, 60.0, "log", unit_length=0.3)
    fixed = dict(tol=0.0, max_levels=3)           # the same three step levels for both
    box, _ = continuous_image(p, "density", cam, tf, 10, 8, (2, 1, 9, 7), supersample=2, **fixed)
    fine, _ = continuous_image(p, "density", cam, tf, 20, 16, (4, 2, 18, 14), **fixed)
    expect = fine.rgba.reshape(6, 2, 7, 2, 4).mean(axis=(1, 3))
    # same rays at the same steps: equal up to the rounding of the running optical-depth sum
    assert np.allclose(box.rgba, expect, rtol=0, atol=1e-13)
    centre, _ = continuous_image(p, "density", cam, tf, 10, 8, (2, 1, 9, 7), **fixed)
    assert np.abs(box.rgba - centre.rgba).max() > 1e-2      # the two definitions differ
