"""The renderer at the numerical extremes: every case gives finite output, and the GPU grid
stays within the float32 bound of the exact reference for the particles it resampled
(GRID_TOL of the peak, derived in test_gpu_render.py); where the values span many decades,
per voxel (tests.cpu_expect.voxel_error_bound)."""
import numpy as np
import pytest

from tests.cpu_expect import POINT_SAMPLING, voxel_error_bound
from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import raycast_grid, reference_grid
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

GRID_TOL = 3e-5


def check(particles, camera, field="density", w=24, h=18, tol=GRID_TOL, **kw):
    settings = RenderSettings(field=field, lod_threshold=0.0, terminate_transmittance=0.0,
                              **{**POINT_SAMPLING, **kw})
    res = render(particles, camera, w, h, settings, keep_grid=True)
    img = res.image
    assert np.isfinite(img.rgba).all() and np.isfinite(img.transmittance).all()
    assert np.isfinite(img.depth).all()
    if len(res.resampled):
        grid = res.read_grid()
        ref = reference_grid(res.resampled, field, res.camera, res.grid)
        peak = np.abs(ref[..., 0]).max()
        if peak > 0:
            assert np.abs(grid[..., 0] - ref[..., 0]).max() <= tol * peak
        cpu = raycast_grid(res.grid, grid[..., 0], res.transfer, w, h,
                           preintegrate=res.stats["preintegrated"])
        assert np.abs(cpu.rgba - img.rgba).max() < 2e-5
    return res


def cam(eye=(0, -5, 0), target=(0, 0, 0), near=1e-3, far=1e3):
    return Camera.look_at(eye, target, fov_y=np.radians(40), near=near, far=far)


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=800, seed=8)


def test_a_field_spanning_30_decades_with_log_scaling(cloud):
    """Judged voxel by voxel where the exact field is non-zero: relative to the peak, 86% of
    these voxels lie below 3e-5 of it and would never be looked at."""
    rng = np.random.default_rng(0)
    f = 10.0 ** rng.uniform(-15, 15, len(cloud))
    p = Particles(cloud.positions, cloud.smoothing_length, cloud.mass, cloud.density, {"f": f})
    tf = TransferFunction.preset("fire", 1e-15, 1e15, "log", unit_length=0.2)
    res = check(p, cam(), field="f", transfer=tf)
    assert res.image.rgba[..., 3].max() > 0.01
    grid = res.read_grid()[..., 0]
    ref = reference_grid(res.resampled, "f", res.camera, res.grid)[..., 0]
    nonzero = ref != 0
    assert nonzero.sum() > 0.9 * ref.size
    assert (ref[nonzero] < 3e-5 * ref.max()).mean() > 0.8     # the values the peak hides
    bound = voxel_error_bound(res.resampled, "f", res.camera, res.grid)
    err = np.abs(grid - ref)
    # measured: the worst voxel reaches 0.71 of its bound, the median 0.024
    assert np.all(err[nonzero] <= bound[nonzero]), (err / np.where(nonzero, bound, 1)).max()
    # and the typical voxel: median relative error <= 1e-5 (measured 1.9e-6)
    assert np.median(err[nonzero] / ref[nonzero]) <= 1e-5


def test_near_far_ratio_of_1e6(cloud):
    # the eye almost touching the cloud: near = 1e-6 x far, slices capped at max_slices
    p = Particles(cloud.positions * 0.001 + (0, 1.0, 0), cloud.smoothing_length * 0.001,
                  cloud.mass, cloud.density * 1e9)
    far_particle = Particles(np.vstack([p.positions, [[0, 1e6, 0]]]),
                             np.append(p.smoothing_length, 1.0), np.append(p.mass, 1e-9),
                             np.append(p.density, 1.0))
    res = check(far_particle, cam(eye=(0, 0.99, 0), target=(0, 2, 0), near=1e-9, far=1e7))
    assert res.camera.far / res.camera.near >= 1e6 * 0.99


def test_camera_inside_the_data_and_a_particle_cut_by_the_near_plane(cloud):
    res = check(cloud, cam(eye=(0.05, 0.0, 0.02), target=(0, 1, 0), near=0.01))
    assert res.image.rgba[..., 3].max() > 0.01


@pytest.mark.parametrize("case", ["one", "coincident", "outside", "none"])
def test_degenerate_particle_sets(case):
    if case == "one":
        p = Particles([[0, 0, 0]], [0.3], [1.0], [1.0])
    elif case == "coincident":
        p = Particles(np.zeros((50, 3)), np.full(50, 0.3), np.ones(50), np.ones(50))
    elif case == "outside":
        p = Particles([[0, -50, 0], [100, 0, 0]], [0.3, 0.3], [1.0, 1.0], [1.0, 1.0])
    else:
        p = Particles(np.zeros((0, 3)), [], [], [])
    tf = TransferFunction.preset("grey", 1e-3, 10.0, "log", unit_length=0.1)
    res = check(p, cam(), transfer=tf)
    if case in ("outside", "none"):
        assert res.image.rgba.max() == 0 and res.stats["pairs"] == 0
    else:
        assert res.image.rgba[..., 3].max() > 0


def test_no_particles_with_every_default_setting():
    p = Particles(np.zeros((0, 3)), [], [], [])
    tf = TransferFunction.preset("grey", 1e-3, 10.0, "log", unit_length=0.1)
    res = render(p, cam(), 16, 12, RenderSettings(transfer=tf))
    assert res.image.rgba.max() == 0 and np.all(res.image.transmittance == 1)


def test_features_1e_3_wide_centred_1e7_from_the_origin(cloud):
    """float32 world coordinates would round 1e7 to a step of 1: everything is recentred on
    the camera in float64 first, so the 1e-3-wide clumps keep their shape. The same
    shaders render both; what differs is the float64 rounding of the positions at 1e7
    (its ulp, 1.9e-9, is about 4 float32 ulps of the camera-relative positions, ~5e-3).
    Measured 5.2e-7 in RGBA (bpy 4.5 and 5.3 on llvmpipe and lavapipe alike; the grids
    1.2e-5 of the peak apart); bound 5e-6. (Positions kept to a 46-bit mantissa before the
    recentring, in steps of 2.4e-7 at 1e7, fail it at 2.2e-5, which the 1e-4 before let
    pass.)"""
    offset = np.array([1e7, -1e7, 3e6])
    s = 1e-3
    p = Particles(cloud.positions * s + offset, cloud.smoothing_length * s, cloud.mass * s ** 3,
                  cloud.density)
    res = check(p, cam(eye=offset + (0, -5 * s, 0), target=offset, near=1e-9, far=1.0))
    near = check(Particles(cloud.positions * s, cloud.smoothing_length * s, cloud.mass * s ** 3,
                           cloud.density), cam(eye=(0, -5 * s, 0), target=(0, 0, 0), near=1e-9,
                                               far=1.0))
    assert res.image.rgba[..., 3].max() > 0.01
    err = np.abs(res.image.rgba - near.image.rgba).max()
    assert err <= 5e-6, err


def test_a_particle_a_thousand_voxels_wide():
    # the camera sits deep inside one huge kernel: the grid is a tiny part of its support
    voxel = 2 * 5 * np.tan(np.radians(20)) / 18
    p = Particles([[0.0, 0.0, 0.0], [0.1, 0.2, 0.0]], [1e3 * voxel, 0.05], [1.0, 1e-6],
                  [1.0, 1.0])
    tf = TransferFunction.preset("grey", 1e-12, 1e-2, "log", unit_length=0.5)
    res = check(p, cam(), transfer=tf)
    assert res.plan.n_visible == 2
