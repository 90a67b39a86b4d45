"""The GPU path against the exact CPU reference (headless bpy, llvmpipe).

Tolerances. The GPU works in float32: view-space positions are rounded to 2^-24 relative
(about 3e-7 of the depth), the kernel weights to 2^-24, and each voxel sums up to a few
hundred contributions in float32 blending. Kernel slopes |dw/dq| / w_max < 2 turn a position
error dx into a relative weight error 2 dx / h, so with depth/h <= 40 here the grid may differ
from the float64 reference by 40 * 2 * 3e-7 = 2.4e-5 of its peak; we allow 3e-5 of the peak.
The ray caster's compositing in float32 over <= 200 slices gives <= 200 * 6e-8 = 1.2e-5 of
full scale; we allow 2e-5 absolute in RGBA (values are in [0, 1]).
"""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)
from tests.gpu_helpers import EPS32, assert_same_in_float32

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import column_integral, raycast_grid, reference_grid
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

GRID_TOL = 3e-5
IMAGE_TOL = 2e-5


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=3000, seed=4)


def view_camera(offset=np.zeros(3), distance=4.0):
    return Camera.look_at(offset + (0.3, -distance, 0.8), offset, fov_y=np.radians(45),
                          near=1e-3, far=1e3)


def shifted(p, offset):
    return Particles(p.positions + offset, p.smoothing_length, p.mass, p.density, p.fields)


def composited_slices(grid, values, tf):
    """(H, W) top-down: the slices each pixel's ray composites, those whose sample the table
    does not leave transparent (a transparent one adds exactly 0 and rounds nothing), for a
    grid with one column per pixel."""
    if tf.lut[0, 3] != 0.0:
        return np.full((grid.res_y, grid.res_x), grid.res_z)
    return (tf.normalise(values) > 0.0).sum(axis=0)[::-1]


#: float32 roundings per composited slice, of the image's full scale (1), by which a GPU
#: image may differ from a float64 ray cast of the same samples: one for the running
#: colour's sum, which rounds relative to itself (<= 1), and one more for the slice's own
#: increment (its opacity 1 - e^-dtau, the table look-up, T = exp(-tau)), whose roundings
#: are relative to the increment or to T. (Measured, bpy 4.5 and 5.3 on llvmpipe and
#: lavapipe alike: at most 0.31 per slice in the Shepard test, 0.11 in the same-planes one.)
COMPOSITE_ROUNDINGS = 2


#: Slice depths come from float64 on the CPU (no float32 exp on the GPU, which put voxel
#: centres 1-4 ulp of depth off, 4.3e-5 of the peak): measured 1.4e-6 of the peak here.
VOXEL_CENTRE_TOL = 1e-5


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
def test_gpu_grid_equals_reference_at_voxel_centres(cloud, kernel):
    settings = RenderSettings(field="temperature", kernel=kernel, footprint="point")
    res = render(cloud, view_camera(), 40, 32, settings, keep_grid=True)
    gpu_grid = res.read_grid()
    ref = reference_grid(res.resampled, "temperature", res.camera, res.grid, kernel)
    for c in range(2):
        err = np.abs(gpu_grid[..., c] - ref[..., c]).max() / ref[..., c].max()
        assert err < VOXEL_CENTRE_TOL, (c, err)
    assert (res.plan.n_visible == len(res.resampled)
            or res.plan.n_visible > 0.95 * len(res.resampled))


def test_far_from_origin_data_resamples_like_data_at_the_origin(cloud):
    """1e7 units away a float32 world position keeps ~1 unit; we recentre in float64 first.
    The same shaders resample both clouds, and the camera-relative positions differ only by
    float64 rounding at 3e7 (a few 3.7e-9): their float32 roundings are the same but for the
    few that lie that close to a rounding boundary and move by one ulp. Measured 6.5e-8 of
    the peak (bpy 4.5 and 5.3 on llvmpipe; 5.9e-8 on lavapipe), about one float32 ulp of the
    peak value: bound 8 x 2^-24 of the peak. (Positions kept to a 46-bit mantissa before the
    recentring, in steps of 4.8e-7 at 3e7, fail it at 1.2e-6 of the peak; the 3e-5 of
    GRID_TOL before let a 42-bit one, steps of 7.6e-6, through at 1.5e-5.)"""
    offset = np.array([1e7, -3e7, 2e7])
    exact = RenderSettings(lod_threshold=0.0)
    near = render(cloud, view_camera(), 32, 24, exact, keep_grid=True)
    far = render(shifted(cloud, offset), view_camera(offset), 32, 24, exact, keep_grid=True)
    a, b = near.read_grid()[..., 0], far.read_grid()[..., 0]
    err = np.abs(a - b).max() / a.max()
    assert err <= 8 * EPS32, err


@pytest.mark.parametrize("scaling", ["log", "linear"])
@pytest.mark.parametrize("grid_scale", [1.0, 0.5])
def test_gpu_image_equals_cpu_raycast_of_the_gpu_grid(cloud, scaling, grid_scale):
    rho = cloud.density
    lo, hi = ((np.quantile(rho, 0.05), rho.max()) if scaling == "log"
              else (0.0, np.quantile(rho, 0.7)))
    tf = TransferFunction.preset("fire", lo, hi, scaling, unit_length=0.1)
    settings = RenderSettings(transfer=tf, grid_scale=grid_scale)
    res = render(cloud, view_camera(), 40, 30, settings, keep_grid=True)
    cpu = raycast_grid(res.grid, res.read_grid()[..., 0], tf, 40, 30,
                       settings.terminate_transmittance)
    gpu = res.image
    assert gpu.rgba[..., 3].max() > 0.3, "the test scene must be visibly opaque somewhere"
    assert np.abs(gpu.rgba - cpu.rgba).max() < IMAGE_TOL
    assert np.abs(gpu.transmittance - cpu.transmittance).max() < IMAGE_TOL
    # depth: equal wherever the T = 1/2 crossing is not within float rounding of a slice
    same = np.isclose(gpu.depth, cpu.depth, rtol=1e-5)
    assert same.mean() > 0.99


#: column of one particle vs the analytic column, relative to the central column (derivation
#: in the docstring of test_column_of_one_particle_matches_the_analytic_column_density)
COLUMN_TOL = 5e-5


@pytest.mark.parametrize("h_voxels", [4.0, 12.0])
@pytest.mark.parametrize("place", ["on_axis", "off_axis"])
def test_column_of_one_particle_matches_the_analytic_column_density(h_voxels, place):
    """The midpoint rule over the log-spaced slices (point sampling) against the analytic
    column (voxel averaging: tests/gpu_shaders/resample/test_gpu_footprint.py).

    Error budget, relative to the central column C0 = 1.5 w(0) h of the cubic spline:
    - quadrature: slices are Delta = z * log_step deep and sampled at their geometric centre
      z_k = sqrt(z_front z_back), which sits Delta^2 / (8 z) before the arithmetic midpoint.
      The plain midpoint error -sum Delta^3 f'' / 24 ~ -(log_step^2 / 12) int f dz and the
      offset term sum f' (z_k - z_mid) Delta ~ +(log_step^2 / 8) int f dz (both by parts;
      the cubic spline is C2 so the end terms vanish) leave log_step^2 / 24 of the column:
      log_step = 2 tan(15 deg) / 64 = 8.4e-3 gives 2.9e-6. The kernel's third derivative
      jumps at r = 0, h, 2h, which adds an O((voxel / h)^4) term: the same midpoint sum in
      float64 at these samples is off by 1.4e-5 at h = 4 voxels and 2.9e-6 at h = 12;
    - float32 grid: each voxel within 2 * 2^-24 * depth/h of the peak (module docstring),
      <= 3.6e-6 at h = 4 voxels; summed over the 4h of the column and divided by C0, at
      most 4 / 1.5 * 3.6e-6 = 1e-5 if every voxel erred the same way.
    Sum 2.4e-5; we allow 5e-5 (measured 1.5e-5 at h = 4, 2.6e-6 at h = 12). Dropping the
    oblique length factor |(x/z, y/z, 1)| costs 1.3e-3 near the axis and 1.5% to 3.6% at the
    off-axis pixels (|a| = 0.17 to 0.27)."""
    kernel = get_kernel("cubic_spline")
    cam = Camera.look_at((0, -10, 0), (0, 0, 0), fov_y=np.radians(30), near=1e-3, far=1e3)
    w = hgt = 64
    tan = np.tan(np.radians(15))
    voxel = 2 * 10 * tan / hgt
    h = h_voxels * voxel
    # view x = world x, view y = world z, depth = world y + 10; off axis: ray slope (0.2, 0.18)
    a = np.array([0.0, 0.0]) if place == "on_axis" else np.array([0.2, 0.18])
    p = Particles([[10 * a[0], 0.0, 10 * a[1]]], [h], [1.0], [1.0])
    res = render(p, cam, w, hgt, RenderSettings(lod_threshold=0.0, footprint="point"),
                 keep_grid=True)
    grid = res.read_grid()[..., 1]   # volume channel: m/rho W = W
    g = res.grid
    centre = np.array([10 * a[0], 10 * a[1], 10.0])              # view space
    ci, cj = (a / tan + 1) * 32                                   # its pixel coordinates
    # pixels out to 0.9 h from the particle's centre, in several directions
    for fi, fj in [(0, 0), (0.5, 0.2), (-0.5, -0.4), (0.2, -0.6), (-0.9, 0.3)]:
        i, j = int(ci + fi * h_voxels), int(cj + fj * h_voxels)
        s_x, s_y = i + 0.5, j + 0.5
        d = np.array([g.x(s_x, 1.0), g.y(s_y, 1.0), 1.0])
        b = np.linalg.norm(np.cross(d / np.linalg.norm(d), centre))  # impact parameter
        expect = kernel.column(b, h)[0]
        got = column_integral(g, grid, s_x, s_y)
        assert expect > 0.1 * kernel.column(0.0, h)[0]
        if place == "off_axis":
            assert g.ray_length_factor(s_x, s_y) > 1.015
        err = abs(got - expect) / kernel.column(0.0, h)[0]
        assert err <= COLUMN_TOL, (i, j, got, expect, err)


def test_nothing_in_view_renders_empty_and_finite(cloud):
    cam = Camera.look_at((0, -40, 0), (0, -80, 0), fov_y=np.radians(45), near=1e-3, far=1e3)
    res = render(cloud, cam, 16, 16)
    assert res.plan.n_visible == 0
    assert np.all(res.image.rgba == 0) and np.all(res.image.transmittance == 1)


def test_early_ray_termination_costs_at_most_its_threshold(cloud):
    """Rays stop once T < T_stop: what they leave out is at most T_stop in RGBA, and they
    really stop, with the transmittance of the CPU ray cast that stops at the same slice
    (a termination that does nothing leaves T far below T_stop on the same pixels)."""
    stop = 1e-2
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.05), cloud.density.max(),
                                 "log", unit_length=0.005)
    exact = render(cloud, view_camera(), 32, 24, RenderSettings(transfer=tf,
                                                                terminate_transmittance=0.0))
    fast = render(cloud, view_camera(), 32, 24, RenderSettings(transfer=tf,
                                                               terminate_transmittance=stop),
                  keep_grid=True)
    values = fast.read_grid()[..., 0]
    cpu_stop = raycast_grid(fast.grid, values, tf, 32, 24, stop)
    cpu_full = raycast_grid(fast.grid, values, tf, 32, 24, 0.0)
    stopped = fast.image.transmittance < stop
    assert stopped.mean() > 0.1, "scene must have opaque pixels"
    # the GPU's stopped rays keep the transmittance of the slice where they stopped
    assert np.abs(fast.image.transmittance - cpu_stop.transmittance).max() < IMAGE_TOL
    assert np.abs(fast.image.rgba - cpu_stop.rgba).max() < IMAGE_TOL
    # ... which going on would have lowered a lot: measured, on 67% of the 137 stopped pixels
    # the ray that goes on ends below a tenth of where the stopped one stopped (median ratio
    # 1.1e-2); so a termination that does nothing fails the comparison above on them
    far_below = cpu_full.transmittance < 0.1 * fast.image.transmittance
    assert (far_below & stopped).sum() > 0.5 * stopped.sum()
    assert np.all(fast.image.transmittance[stopped] >= exact.image.transmittance[stopped])
    # what is dropped is at most T_stop x (the brightest emission, 1): bound 1e-2 + float eps
    assert np.abs(exact.image.rgba - fast.image.rgba).max() <= stop + IMAGE_TOL


#: |grid mass / particles' mass - 1| per h (voxels), about 5x the measured: 1.04e-4,
#: 7.4e-5, 2.1e-5 (the three widened to one voxel, each at its own random offsets),
#: 5.0e-6 and 1.5e-5 (bpy 4.5 and 5.3 on llvmpipe and lavapipe alike, to 2e-8)
MASS_BOUNDS = {1e-4: 5e-4, 1e-2: 4e-4, 0.3: 1e-4, 1.0: 3e-5, 4.0: 8e-5}


@pytest.mark.parametrize("h_voxels", [1e-4, 1e-2, 0.3, 1.0, 4.0])
def test_no_particle_mass_vanishes_from_the_grid(h_voxels):
    """Point sampling with the min footprint: sum over voxels of (grid density x voxel
    volume) = the particle's mass, for h from 1e-4 to 4 voxels. Sub-voxel particles are
    widened to one voxel. The error is the point samples' lattice sum (a quadrature of the
    kernel on this grid, the same on every backend): for a particle one voxel wide, its
    ripple with the particle's offset from the voxel centres; for wider ones, the midpoint
    rule's over the log-spaced slices. The float32 grid adds at most 7e-7 (against the
    float64 lattice sum). (MASS_BOUNDS: measured and bounds.) Widening to 0.9 voxel instead
    of one fails it (9.1e-4 at h = 1e-2 voxels, 2.7e-4 at 0.3), which the 0.5% bound before
    let pass. (Voxel averaging keeps the mass without widening:
    tests/gpu_shaders/resample/test_gpu_footprint.py.)"""
    cam = Camera.look_at((0.0, -10.0, 0.0), (0, 0, 0), fov_y=np.radians(30), near=1e-3, far=1e3)
    voxel = 2 * 10 * np.tan(np.radians(15)) / 32
    rng = np.random.default_rng(int(h_voxels * 1e4) + 1)
    pos = rng.uniform(-3, 3, (5, 3)) * voxel
    p = Particles(pos, np.full(5, h_voxels * voxel), [1.0, 2.0, 3.0, 4.0, 5.0], np.ones(5))
    settings = RenderSettings(lod_threshold=0.0, footprint="point", min_footprint_voxels=1.0)
    res = render(p, cam, 32, 32, settings, keep_grid=True)
    g = res.grid
    edges = g.slice_edges()
    z = g.slice_centres()
    cell = (2 * z * g.tan_x / g.res_x) * (2 * z * g.tan_y / g.res_y) * np.diff(edges)
    mass = (res.read_grid()[..., 0] * cell[:, None, None]).sum()
    assert abs(mass / 15.0 - 1) <= MASS_BOUNDS[h_voxels], mass / 15.0 - 1


def test_gpu_image_equals_the_exact_reference_image_on_a_window(cloud):
    """A diagnostic, not the true error: ray casting through the exact field at the render
    grid's own voxel centres (point sampling) shares the slices and cannot see their error
    (that is sph_volume.reference.continuous). The GPU image differs by its float32 field
    and its float32 compositing. Measured 6.7e-7 (bpy 4.5 and 5.3 on llvmpipe; 6.6e-7 on
    lavapipe): the compositing's (7.0e-7 from a float64 cast of the GPU's own grid; the
    field's float32 error moves the image by 1.2e-7), over 71 to 108 composited slices a
    ray. Bound: COMPOSITE_ROUNDINGS per composited slice, pixel by pixel (up to 1.3e-5;
    the value mapping's offset 1e-5 off, of the table's range, fails it at 2.6e-5, which
    the 1e-4 before let pass)."""
    from sph_volume_render.sph_volume.reference.same_planes import reference_image
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.05), cloud.density.max(),
                                 "log", unit_length=0.1)
    settings = RenderSettings(transfer=tf, lod_threshold=0.0, footprint="point",
                              terminate_transmittance=0.0)
    res = render(cloud, view_camera(), 40, 30, settings, keep_grid=True)
    window = (12, 8, 20, 14)
    ref = reference_image(cloud, "density", res.camera, res.grid, tf, 40, 30, window)
    gpu = res.image.rgba[8:14, 12:20]
    assert ref.rgba[..., 3].max() > 0.2
    n = composited_slices(res.grid, res.read_grid()[..., 0], tf)[8:14, 12:20]
    assert_same_in_float32(gpu, ref.rgba, COMPOSITE_ROUNDINGS * (n[..., None] + 1), scale=1.0,
                           what="GPU image against the same-planes reference")


def test_shepard_normalised_image_equals_cpu_raycast_of_the_normalised_grid(cloud):
    """The ray caster's Shepard division (float32, per sample) against the CPU's cast of the
    normalised grid (float64): the same samples, so the images differ by the GPU's float32
    compositing and one division a sample. Measured 1.27e-6 (bpy 4.5 and 5.3, llvmpipe
    and lavapipe alike) over up to 107 composited slices a ray; bound COMPOSITE_ROUNDINGS
    per composited slice, pixel by pixel (up to 1.3e-5; the weight sum's scale off by
    1e-4 fails it at 3.2e-5, which the 1e-4 before let pass)."""
    from sph_volume_render.sph_volume.reference import shepard
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.05), cloud.density.max(),
                                 "log", unit_length=0.1)
    settings = RenderSettings(transfer=tf, normalise=True, terminate_transmittance=0.0)
    res = render(cloud, view_camera(), 40, 30, settings, keep_grid=True)
    values = shepard(res.read_grid())
    cpu = raycast_grid(res.grid, values, tf, 40, 30)
    n = composited_slices(res.grid, values, tf)
    assert_same_in_float32(res.image.rgba, cpu.rgba, COMPOSITE_ROUNDINGS * (n[..., None] + 1),
                           scale=1.0, what="Shepard: GPU against the CPU cast")
    plain = render(cloud, view_camera(), 40, 30, RenderSettings(transfer=tf,
                                                                terminate_transmittance=0.0))
    assert np.abs(res.image.rgba - plain.image.rgba).max() > 0.01   # it does change the image
