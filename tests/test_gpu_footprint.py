"""Voxel-averaged resampling (footprint="area", and "average": the same without sub-rays
across the pixel) on the GPU, one particle at a time,
against float64 integrals that share nothing with the GPU's tables (tests/footprint_expect).

h runs from 1e-4 to 1e3 voxels, at two depths and random sub-voxel offsets:
- the mass the image shows (columns x pixel cross-sections; particles under 0.2 pixel) or
  the grid's integral (sum of value x frustum voxel volume; a third of a pixel or more) is
  m / rho;
- the column each pixel sees through the grid (sum of value x path length) is the kernel's
  analytic column averaged over the pixel's area (particles under 2 px, blended into the
  centre's from 1.5 px) or along the pixel-centre ray (larger ones), relative to the
  particle's central column.
Tolerances are the measured errors of each rule (sph_volume/footprint.py) times 2-4 (each
test says its own), or the issue's 1e-3 where that is tighter: mass shares (under 0.2 px)
are exact in total, their shape a product of one-axis marginals; Gauss-Legendre sub-rays
(0.4 to 2 px) and one ray per pixel (from 2 px) are exact along each ray; between
are blended.
"""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume import footprint
from sph_volume_render.sph_volume.camera import Camera
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import RenderSettings
from tests.footprint_expect import (grid_columns, grid_integral, image_mass, pixel_rays,
                                    ray_columns)

W, H = 24, 18
FOV = np.radians(30.0)
VOLUME = 0.5          # m / rho of the test particle


def one_particle(h_voxels, depth, kernel, seed, rule="area"):
    """Render one particle h_voxels wide (at its depth) near the view axis; return the
    render, the particle's view-space centre and h."""
    camera = Camera.look_at((0, -depth, 0), (0, 0, 0), fov_y=FOV, near=1e-6, far=1e9)
    voxel = 2.0 * depth * np.tan(FOV / 2) / H
    offset = np.random.default_rng(seed).uniform(-0.5, 0.5, 3) * voxel
    h = h_voxels * voxel
    p = Particles(offset[None, :], np.array([h]), np.array([1.0]), np.array([1.0 / VOLUME]), {})
    settings = RenderSettings(footprint=rule, kernel=kernel, lod_threshold=0.0,
                              occlusion_transmittance=0.0,
                              terminate_transmittance=0.0)
    res = render(p, camera, W, H, settings, keep_grid=True)
    return res, res.camera.to_view(offset[None, :])[0], h


def columns(res, centre, h, kernel, sub):
    """(GPU column image, float64 expectation, central column) in units of m / rho."""
    grid, k = res.grid, get_kernel(kernel)
    gpu = grid_columns(grid, res.read_grid()[..., 1])
    expected = ray_columns(k, centre, h, pixel_rays(grid, sub), grid.near, grid.far).mean(-1)
    central = ray_columns(k, centre, h, (centre[:2] / centre[2])[None], grid.near, grid.far)[0]
    return gpu, VOLUME * expected, VOLUME * central


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [1e-4, 1e-2, 0.15])
def test_the_image_holds_the_mass_of_particles_narrower_than_a_pixel(kernel, depth, h_voxels):
    """Mass shares (under 0.2 px): the columns times the pixels' cross-sections give m / rho.
    Exact up to
    float32 sums (measured 2.4e-6): bound 1e-5. (The grid's voxel-volume integral is off
    by up to the slice's depth over its distance, 3% here: each value is scaled to give
    the right column, the thing the image shows.)"""
    res, centre, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth))
    image = image_mass(res.grid, grid_columns(res.grid, res.read_grid()[..., 1]), centre[2])
    assert abs(image / VOLUME - 1.0) <= 1e-5


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [0.3, 0.5, 0.7, 1.0, 1.5, 1.75, 3.0])
def test_the_grid_holds_the_mass_of_particles_a_third_of_a_pixel_wide_or_more(kernel, depth,
                                                                            h_voxels):
    """The grid's integral (value x frustum voxel volume) is m / rho to the issue's 1e-3 at
    every size: Gauss-Legendre sub-rays across the pixel below 2 px (one pixel-centre ray
    alone holds only the kernel's lattice sum, 30% off at 0.5 px, 1e-2 (Wendland) at
    1 px), one ray from there. Measured up to 4.7e-4, from 1.5 px on the same for
    either kernel and depth: each value is a ray average, the frustum voxel weights its
    far side more (the expectation's own volume convention, not a loss of mass)."""
    res, _, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth))
    assert abs(grid_integral(res.grid, res.read_grid()[..., 1]) / VOLUME - 1.0) <= 1e-3


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,tol", [(1.0, 2e-2), (1.5, 3e-3), (3.0, 1e-3)])
def test_one_ray_per_pixel_holds_the_mass_to_the_lattice_sum(kernel, depth, h_voxels, tol):
    """footprint="average" (no sub-rays): the grid's integral is m / rho to the kernel's
    lattice sum across the image plane. Measured up to 1.0e-2 at 1 px (Wendland; 4e-4
    cubic), 1.3e-3 at 1.5 px, 4.6e-4 at 3 px. (Between 0.4 and 1 px the lattice sum of one
    isolated particle is off by up to 30%: what "area" is for.)"""
    res, _, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth),
                             rule="average")
    assert abs(grid_integral(res.grid, res.read_grid()[..., 1]) / VOLUME - 1.0) <= tol


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,tol", [(0.5, 2e-5), (2.6, 2e-5), (3.0, 2e-4), (30.0, 2e-5),
                                          (100.0, 2e-5), (1e3, 2e-5)])
def test_columns_through_the_grid_are_the_analytic_columns(kernel, depth, h_voxels, tol):
    """footprint="average" (one ray per pixel), from half a voxel up to particles 30 to 1000 voxels wide whose
    supports hold the eye: every pixel's column, also off-axis, equals its ray's analytic
    one. Measured, relative to the central column: 2.8e-6 with the table (2.6 voxels),
    2.1e-5 / 6.2e-5 (cubic / Wendland) with Simpson's rule on segments a third of h long
    (3 voxels, just below SIMPSON_BELOW), 1e-6 to 7e-6 on thinner segments."""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=7, rule="average")
    assert np.all(res.plan.weights[:, 3] == 1.0)   # one ray per pixel
    gpu, expected, central = columns(res, centre, h, kernel, sub=1)
    assert np.abs(gpu - expected).max() <= tol * central


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels", [0.3, 0.5, 1.0, 1.5, 1.75])
def test_columns_of_particles_under_two_pixels_are_pixel_averaged(kernel, h_voxels):
    """Between 0.4 and 1.5 px every pixel shows the analytic column averaged over its area
    (16 x 16 rays per pixel here), from 1.5 to 2 px blended into the pixel-centre column
    with the centre node's weight footprint.area_codes gives. Measured up to 4.2e-4 of the
    central column (the nodes of footprint.AREA_NODES); bound 1e-3, the issue's goal."""
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=11)
    code = float(footprint.area_codes(res.plan.view, res.grid)[0])
    centre_weight = code - int(code)
    assert int(code) in (3, 5, 7) and (centre_weight > 0) == (h_voxels > 1.5)
    gpu, averaged, central = columns(res, centre, h, kernel, sub=16)
    _, at_centre, _ = columns(res, centre, h, kernel, sub=1)
    expected = (1.0 - centre_weight) * averaged + centre_weight * at_centre
    assert np.abs(gpu - expected).max() <= 1e-3 * central


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels,tol", [(1e-4, 1e-5), (0.1, 1e-3)])
def test_particles_narrower_than_a_pixel_show_their_pixel_averaged_column(kernel, h_voxels,
                                                                          tol):
    """A particle narrower than a pixel fills the pixels it overlaps with its mass: the
    column image is the analytic column averaged over each pixel (32 x 32 rays per pixel;
    at 1e-4 voxels no ray meets the particle, so the pixel's mass share is the answer).
    Mass shares are a product of one-axis marginals, not the kernel: measured 3.8e-4 of the
    central column at 0.1 px, bound 1e-3 (at 1e-4 px, float32: 1e-5)."""
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=3)
    gpu, expected, central = columns(res, centre, h, kernel, sub=32)
    if h_voxels < 1e-2:   # all mass in the one pixel (and slice) that holds the centre
        i, j = (res.grid.to_grid(centre[None])[0, :2]).astype(int)
        L = res.grid.ray_length_factor(i + 0.5, j + 0.5)   # cross-section across the ray
        area = (2 * res.grid.tan_x / W) * (2 * res.grid.tan_y / H) * centre[2] ** 2 / L
        expected = np.zeros_like(gpu)
        expected[j, i] = VOLUME / area
        central = VOLUME / area
    assert np.abs(gpu - expected).max() <= tol * central
    assert gpu.sum() == pytest.approx(expected.sum(), rel=max(tol, 1e-4))


def test_rules_follow_the_particles_size():
    """The rule table: mass shares below 0.2 px, blended up to 0.4 px; along the ray the
    midpoint, Simpson or the table by the segment a pair's slice cuts, in units of h."""
    from sph_volume_render.sph_volume.perspective_grid import PerspectiveGrid
    grid = PerspectiveGrid(100, 100, 400, 0.5, 0.5, 1.0, float(np.exp(4.0)))
    pixel = 2 * 0.5 / 100   # at depth 1
    sizes = np.array([0.1, 0.24, 0.28, 0.32, 0.36, 0.45, 3.0])
    view = np.array([[0, 0, 1.0, h * pixel] for h in sizes], np.float32)
    shares = footprint.mass_shares(view, grid)
    assert shares[0] == 1.0 and np.all(shares[-2:] == 0.0)
    assert np.all(np.diff(shares[:-1]) < 0)
    assert np.all((shares[1:5] > 0) & (shares[1:5] < 1))
    # thickness / h: 0.5 (table), 0.05 (Simpson), 0.005 x corner 1.22 (midpoint)
    rules = footprint.ray_rules(np.array([0.02, 0.2, 2.0]), np.full(3, 0.01), grid)
    assert [footprint.RULE_NAMES[r] for r in rules] == ["table", "simpson", "point"]
    assert not footprint.mass_shares(view, grid, "point").any()
    # across the pixel: 7 Gauss nodes per axis below 0.5 px, fewer as h grows, the centre
    # ray's share rising from 1.5 to 2 px, one ray from there
    view = np.array([[0, 0, 1.0, h * pixel] for h in (0.45, 0.6, 1.0, 1.4, 1.75, 1.9, 2.0)],
                    np.float32)
    codes = footprint.area_codes(view, grid)
    assert list(codes.astype(int)) == [7, 5, 5, 3, 3, 3, 1]
    centre = codes - codes.astype(int)
    assert np.all(centre[:4] == 0) and 0 < centre[4] < centre[5] < 1 and codes[6] == 1.0
    assert np.all(footprint.area_codes(view, grid, "point") == 1.0)
    assert np.all(footprint.area_codes(view, grid, "average") == 1.0)
    assert set(footprint.ray_rules(np.ones(3), np.ones(3), grid, "point")) == {footprint.POINT}
