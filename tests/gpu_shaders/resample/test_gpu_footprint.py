"""Voxel-averaged resampling (footprint="area", and "average": pixel masses only below
0.4 px, one ray per pixel above) on the GPU, one particle at a time,
against float64 integrals that share nothing with the GPU's tables (tests/footprint_expect).

h runs from 1e-4 to 1e3 voxels, at two depths and random sub-voxel offsets:
- the mass the image shows (columns x pixel cross-sections; particles under 0.2 pixel) or
  the grid's integral (sum of value x frustum voxel volume; a third of a pixel or more) is
  m / rho;
- the column each pixel sees through the grid (sum of value x path length) is the kernel's
  analytic column averaged over the pixel's area (particles under 2 px, blended into the
  centre's from 1.5 px; also off the view axis, where rays are oblique) or along the
  pixel-centre ray (larger ones), relative to the particle's central column.
Tolerances are the measured errors of each rule (sph_volume/plan/footprint.py) times 2-4 (each
test says its own), or the issue's 1e-3 where that is tighter: pixel masses (under 2 px)
are exact in total and per pixel up to table interpolation and the oblique-ray
correction; one ray per pixel (from 2 px) is exact along each ray; between are blended.
"""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.plan import footprint
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import MOMENT_CHANNEL
from sph_volume_render.sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings
from tests.footprint_expect import (depth_shares, gauss_average, grid_columns, grid_integral,
                                    image_mass, pixel_rays, ray_columns, ray_points)

W, H = 24, 18
FOV = np.radians(30.0)
VOLUME = 0.5          # m / rho of the test particle


def one_particle(h_voxels, depth, kernel, seed, rule="area", slope=(0.0, 0.0), size=(W, H),
                 depth_scale=0.0, at=None):
    """Render one particle h_voxels wide (at its depth) near the ray of ``slope`` (x / depth,
    y / depth; the view axis by default), up to half a voxel off it at random (``at``:
    that many voxels off, x, depth, y); return the render, the particle's view-space
    centre and h."""
    camera = Camera.look_at((0, -depth, 0), (0, 0, 0), fov_y=FOV, near=1e-6, far=1e9)
    voxel = 2.0 * depth * np.tan(FOV / 2) / size[1]
    offset = (np.random.default_rng(seed).uniform(-0.5, 0.5, 3) if at is None
              else np.asarray(at, float)) * voxel
    offset += depth * np.array([slope[0], 0.0, slope[1]])   # world x right, z up
    h = h_voxels * voxel
    p = Particles(offset[None, :], np.array([h]), np.array([1.0]), np.array([1.0 / VOLUME]), {})
    settings = RenderSettings(**dict(EXACT_MODE, footprint=rule, kernel=kernel,
                                     depth_scale=depth_scale))
    res = render(p, camera, *size, settings, keep_grid=True)
    return res, res.camera.to_view(offset[None, :])[0], h


def columns(res, centre, h, kernel, sub, window=(slice(None), slice(None))):
    """(GPU column image, float64 expectation, central column) in units of m / rho, over
    ``window`` (rows, columns) of the image."""
    grid, k = res.grid, get_kernel(kernel)
    gpu = grid_columns(grid, res.read_grid()[..., 1])[window]
    rays = pixel_rays(grid, sub)[window]
    expected = ray_columns(k, centre, h, rays, grid.near, grid.far).mean(-1)
    central = ray_columns(k, centre, h, (centre[:2] / centre[2])[None], grid.near, grid.far)[0]
    return gpu, VOLUME * expected, VOLUME * central


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [1e-4, 1e-2, 0.15, 0.3, 0.7, 1.0, 1.5])
def test_the_image_holds_the_mass_of_particles_narrower_than_a_pixel(kernel, depth, h_voxels):
    """Pixel masses (footprint "area" up to 1.5 px): the columns times the pixels'
    cross-sections give m / rho, exact up to float32 sums: measured up to 4e-7, bound
    4e-6. (The grid's voxel-volume integral differs by the slices' spread in depth
    around the particle's, (h / depth)^2: each value is scaled to give the right column,
    the thing the image shows.)"""
    res, centre, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth))
    image = image_mass(res.grid, grid_columns(res.grid, res.read_grid()[..., 1]), centre[2])
    assert abs(image / VOLUME - 1.0) <= 4e-6


@pytest.mark.parametrize("h_voxels", [1e-3, 0.15])
def test_one_ray_per_pixel_loses_no_particle_between_pixel_centres(h_voxels):
    """footprint="average" draws pixel masses below 0.2 px too (a pixel-centre ray would
    mostly miss such a particle): the image holds m / rho, bound 4e-6 as above."""
    res, centre, _ = one_particle(h_voxels, 300.0, "cubic_spline", seed=17, rule="average")
    assert res.plan.mass_share[0] == 1.0
    image = image_mass(res.grid, grid_columns(res.grid, res.read_grid()[..., 1]), centre[2])
    assert abs(image / VOLUME - 1.0) <= 4e-6


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [0.3, 0.5, 0.7, 1.0, 1.5, 1.75, 3.0])
def test_the_grid_holds_the_mass_of_particles_a_third_of_a_pixel_wide_or_more(kernel, depth,
                                                                            h_voxels):
    """The grid's integral (value x frustum voxel volume) is m / rho to the issue's 1e-3 at
    every size: pixel masses below 2 px (one pixel-centre ray alone holds only the
    kernel's lattice sum, 30% off at 0.5 px, 1e-2 (Wendland) at 1 px), one ray from
    there. Measured up to 9.1e-4 (1.75 px), the same for either kernel and depth: not
    lost mass (the image holds it to 4e-7, the test above) but the expectation's volume
    convention, frustum voxels that grow with depth around a value scaled for the
    column at the particle's depth, a (h / depth)^2 effect, 1.7-degree pixels here."""
    res, _, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth))
    assert abs(grid_integral(res.grid, res.read_grid()[..., 1]) / VOLUME - 1.0) <= 1e-3


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,tol", [(1.0, 2e-2), (1.5, 3e-3), (3.0, 1e-3)])
def test_one_ray_per_pixel_holds_the_mass_to_the_lattice_sum(kernel, depth, h_voxels, tol):
    """footprint="average" (one ray per pixel above 0.4 px): the grid's integral is m / rho
    to the kernel's lattice sum across the image plane. Measured up to 1.0e-2 at 1 px
    (Wendland; 4e-4 cubic), 1.3e-3 at 1.5 px, 4.6e-4 at 3 px. (Between 0.4 and 1 px the
    lattice sum of one isolated particle is off by up to 30%: what "area" is for.)"""
    res, _, _ = one_particle(h_voxels, depth, kernel, seed=int(h_voxels * 1e4) + int(depth),
                             rule="average")
    assert abs(grid_integral(res.grid, res.read_grid()[..., 1]) / VOLUME - 1.0) <= tol


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [0.5, 2.6, 3.0, 30.0, 100.0, 1e3])
def test_columns_through_the_grid_are_the_analytic_columns(kernel, depth, h_voxels):
    """footprint="average" (one ray per pixel), from half a voxel up to particles 30 to 1000
    voxels wide whose supports hold the eye: every pixel's column, also off-axis, equals its
    ray's analytic one. With the automatic slice depth the segments are 0.3-0.6 h long
    (Gauss, 3 nodes) or far shorter (2 nodes, midpoint). Measured, relative to the central
    column, up to 5.9e-6 (0.5-3 voxels; 1.5e-5 at 1 and 2 voxels) and 7.2e-6 (30-1000 voxels); bound
    2e-5."""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=7, rule="average")
    assert not res.plan.mass_share.any()   # one ray per pixel
    gpu, expected, central = columns(res, centre, h, kernel, sub=1)
    assert np.abs(gpu - expected).max() <= 2e-5 * central


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels", [0.05, 0.15, 0.3])
def test_centre_rays_are_the_analytic_columns_at_every_size(kernel, h_voxels):
    """footprint="ray": no pixel masses even far under a pixel, so every pixel's column is
    its centre ray's analytic one, as for "average" above 0.4 px (bound 2e-5 of the
    central column, as there), also where that ray misses the particle (zero); the
    particle sits 0.036 voxel from a pixel centre (the axis is a pixel corner) so that a
    ray meets it. "average" draws the same particle as pixel masses (or blended): its
    columns differ from the centre rays' by far more."""
    at = (0.53, 0.0, 0.48)
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=3, rule="ray", at=at)
    assert not res.plan.mass_share.any()
    gpu, expected, central = columns(res, centre, h, kernel, sub=1)
    assert expected.max() > 0.05 * central     # a centre ray meets the particle
    assert np.abs(gpu - expected).max() <= 2e-5 * central
    average, _, _ = one_particle(h_voxels, 300.0, kernel, seed=3, rule="average", at=at)
    assert np.abs(columns(average, centre, h, kernel, sub=1)[0] - expected).max() \
        > 0.05 * central


#: Per voxel, the documented bound of each ray rule against the exact average (footprint.py:
#: the larger, Wendland C2's; 2 nodes up to 0.3 h, 3 nodes up to 0.7 h).
VOXEL_BOUND = {footprint.GAUSS2: 3.9e-4, footprint.GAUSS3: 7.7e-4, footprint.COLUMN: 2e-6}


def _voxel_errors(res, centre, h, kernel):
    """Largest |GPU voxel - expected| over W(0), against the float64 counterpart of each slice's
    rule (its Gauss nodes in depth, the exact average for the closed form, the centre
    plane for the midpoint) and per rule against the exact average over the slice."""
    grid, k = res.grid, get_kernel(kernel)
    values = res.read_grid()[..., 1] / VOLUME
    edges, a = grid.slice_edges(), pixel_rays(grid, 1)[:, :, 0]
    length = np.sqrt(1.0 + np.sum(a * a, axis=-1))
    expected_error, exact_error = 0.0, {}
    for s in np.unique(res.plan.pairs[:, 1].astype(np.int64)):
        z0, z1 = edges[s], edges[s + 1]
        exact = ray_columns(k, centre, h, a, z0, z1) / (length * (z1 - z0))
        rule = int(footprint.ray_rules(np.array([h]), np.array([z1 - z0]),
                                       res.plan.weights[0, 3])[0])
        if rule == footprint.POINT:
            point = ray_points(a, [grid.slice_centres()[s]])[..., 0, :]
            counterpart = k(np.linalg.norm(point - centre, axis=-1), h)
        elif rule == footprint.COLUMN:
            counterpart = exact
        else:
            counterpart = gauss_average(k, centre, h, a, z0, z1,
                                        2 if rule == footprint.GAUSS2 else 3)
        expected_error = max(expected_error, np.abs(values[s] - counterpart).max())
        exact_error[rule] = max(exact_error.get(rule, 0.0), np.abs(values[s] - exact).max())
    w0 = k(0.0, h)
    return expected_error / w0, {rule: e / w0 for rule, e in exact_error.items()}


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels", [1.5, 4.0, 12.0])
@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.15, 0.1)])
def test_voxels_hold_the_kernel_averaged_over_their_depth_interval(kernel, depth, h_voxels,
                                                                   slope):
    """Every voxel, not only every column: the 2- and 3-node rules sample w on their nodes'
    depth planes, drawn over the rays that meet the support there. Against the float64
    counterpart of each slice's rule, measured up to 9e-7 of W(0) (float32), bound 2e-6; quads
    over half the nodes' depth range lose up to 1.2e-5. Against the exact average, each
    rule within its documented bound (measured up to 9.6e-5: 3 nodes, Wendland, off axis)."""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=17, rule="average",
                                  slope=slope)
    expected_error, exact_error = _voxel_errors(res, centre, h, kernel)
    assert expected_error <= 2e-6
    assert {footprint.GAUSS2, footprint.GAUSS3} & set(exact_error)
    for rule, error in exact_error.items():
        assert error <= VOXEL_BOUND[rule], footprint.RULE_NAMES[rule]


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,depth_scale", [(0.5, 1.0), (1.2, 1.0), (1.5, 2.0),
                                                  (3.0, 4.0)])
def test_columns_through_thick_slices_are_the_analytic_columns(kernel, depth, h_voxels,
                                                               depth_scale):
    """Slices 1 to 2.7 h deep (a set depth_scale; segments over GAUSS_BELOW): the
    closed-form partial column, whose differences telescope along each ray. Measured up to
    6.9e-6 of the central column (float32); bound 2e-5."""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=7, rule="average",
                                  depth_scale=depth_scale)
    slices = res.plan.pairs[:, 1].astype(np.int64)
    rules = footprint.ray_rules(np.full(len(slices), h), np.diff(res.grid.slice_edges())[slices],
                                res.plan.weights[0, 3])   # (the resampler's length factor)
    assert np.mean(rules == footprint.COLUMN) > 0.6
    gpu, expected, central = columns(res, centre, h, kernel, sub=1)
    assert np.abs(gpu - expected).max() <= 2e-5 * central


def _pixel_averaged_error(res, centre, h, kernel, window=(slice(None), slice(None))):
    """Largest |GPU - expected| over the central column: expected the pixel-averaged
    column (16 x 16 rays per pixel) blended into the pixel-centre one by the particle's
    pixel-mass share."""
    share = float(res.plan.mass_share[0])
    gpu, averaged, central = columns(res, centre, h, kernel, 16, window)
    _, at_centre, _ = columns(res, centre, h, kernel, 1, window)
    expected = share * averaged + (1.0 - share) * at_centre
    return np.abs(gpu - expected).max() / central, share


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels", [0.3, 0.5, 1.0, 1.5, 1.75])
def test_columns_of_particles_under_two_pixels_are_pixel_averaged(kernel, h_voxels):
    """Up to 1.5 px every pixel shows the analytic column averaged over its area (16 x 16
    rays per pixel here), from 1.5 to 2 px blended into the pixel-centre column with the
    share footprint.mass_shares gives. Measured up to 6.5e-4 of the central column (the
    16 x 16 expectation itself is 2e-4 from 32 x 32); bound 1e-3, the issue's goal."""
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=11)
    error, share = _pixel_averaged_error(res, centre, h, kernel)
    assert (share < 1.0) == (h_voxels > 1.5)
    assert error <= 1e-3


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("rule,h_voxels", [("area", 1.75), ("average", 0.3)])
@pytest.mark.parametrize("depth_scale", [0.1, 1.0, 3.0])
def test_blend_band_columns_hold_at_every_slice_depth(kernel, rule, h_voxels, depth_scale):
    """In "area"'s blend band the ray rules draw the rest of the weight (2 or 3 nodes,
    closed form: slices 0.06 to 10 h deep here), in "average"'s the pixel-mass rule adds
    it as the pixel-centre ray's whole column. Measured up to 7.2e-4 of the central column
    at 1.75 px (as above: most of it the 16 x 16 expectation's) and 1.3e-4 at 0.3 px, as
    with the ray part by a ray rule in every slice; bound 1e-3 as above."""
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=13, rule=rule,
                                  depth_scale=depth_scale)
    error, share = _pixel_averaged_error(res, centre, h, kernel)
    assert 0.0 < share < 1.0
    assert error <= 1e-3


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,depth_scale,slope", [(0.3, 1.0, (0.0, 0.0)),
                                                        (0.25, 0.3, (0.0, 0.0)),
                                                        (0.35, 0.6, (0.2, -0.15))])
def test_blend_band_voxels_split_each_column_by_the_depth_marginal(kernel, depth, h_voxels,
                                                                   depth_scale, slope):
    """In "average"'s blend band the pixel-mass rule draws the whole particle, its centre
    ray's column too: every slice holds the share of each pixel's column (value x path
    length over the column) that the slice holds of the particle's mass in depth, the
    kernel's marginal between the slice's depth planes (tests/footprint_expect, float64,
    no table). Measured up to 4.8e-6 (the float32 depths and the GPU's table); bound 2e-5.
    (Slices 0.3 to 1 voxel deep, also off the axis.)"""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=17, rule="average",
                                  depth_scale=depth_scale, slope=slope)
    assert 0.0 < res.plan.mass_share[0] < 1.0 and res.plan.centre_ray_share[0] > 0.0
    grid = res.grid
    s = np.arange(grid.res_x) + 0.5, np.arange(grid.res_y) + 0.5
    path = (np.diff(grid.slice_edges())[:, None, None]
            * grid.ray_length_factor(s[0][None, :], s[1][:, None])[None])
    per_slice = res.read_grid()[..., 1] * path
    column = per_slice.sum(axis=0)
    seen = column > 1e-3 * column.max()
    expected = depth_shares(get_kernel(kernel), centre[2], h, grid.slice_edges())
    assert np.sum(expected > 1e-3) >= 2   # the particle spans slices
    assert np.abs(per_slice[:, seen] / column[seen] - expected[:, None]).max() <= 2e-5


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels", [0.3, 1.0, 1.5])
def test_pixel_masses_hold_on_oblique_rays(kernel, h_voxels):
    """Off the view axis (ray slope 0.29) a pixel's rays cross the particle obliquely and
    its cross-section is a parallelogram: the edge correction. What is left grows with
    the pixel's angle x h in pixels x the slope (the edge planes' tilt across the
    particle, second order): 4.7e-3 of the central column at 1.5 px with 24 x 18 pixels
    of 1.7 degrees; at 192 x 144 (0.21 degrees, still coarser than most renders) measured
    up to 7.2e-4, bound 1e-3, the issue's goal."""
    size = (192, 144)
    res, centre, h = one_particle(h_voxels, 300.0, kernel, seed=5, slope=(0.25, 0.15),
                                  size=size)
    i, j = res.grid.to_grid(centre[None])[0, :2].astype(int)
    window = (slice(j - 6, j + 7), slice(i - 6, i + 7))   # the support and a margin
    error, _ = _pixel_averaged_error(res, centre, h, kernel, window)
    assert error <= 1e-3


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("h_voxels,tol,sum_tol", [(1e-4, 1e-5, 1e-5), (0.1, 1e-5, 5e-4)])
def test_particles_narrower_than_a_pixel_show_their_pixel_averaged_column(kernel, h_voxels,
                                                                          tol, sum_tol):
    """A particle narrower than a pixel fills the pixels it overlaps with its mass: the
    column image is the analytic column averaged over each pixel (32 x 32 rays per pixel;
    at 1e-4 voxels no ray meets the particle, so the pixel's mass share is the answer).
    Measured 2.1e-6 of the central column at 0.1 px (the product of one-axis shares
    that came before gave 3.8e-4), bound 1e-5, as at 1e-4 px (float32). The central
    column of a 0.1 px particle dwarfs its pixels' averages, hence the sum too."""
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
    # the image's sum: at 0.1 px the 32 x 32 rays resolve the support to 1e-4 (measured)
    assert gpu.sum() == pytest.approx(expected.sum(), rel=sum_tol)


def test_rules_follow_the_particles_size():
    """The rule table: pixel masses below 0.2 px, blended up to 0.4 px (1.5 and 2 px for
    "area"); along the ray the midpoint, 2- or 3-node Gauss or the closed-form column by the
    longest segment a pair's slice cuts (thickness / h x the corner rays' length factor)."""
    grid = PerspectiveGrid(100, 100, 400, 0.5, 0.5, 1.0, float(np.exp(4.0)))
    pixel = 2 * 0.5 / 100   # at depth 1
    sizes = np.array([0.1, 0.24, 0.28, 0.32, 0.36, 0.45, 3.0])
    view = np.array([[0, 0, 1.0, h * pixel] for h in sizes], np.float32)
    shares = footprint.mass_shares(view, grid)
    assert shares[0] == 1.0 and np.all(shares[-2:] == 0.0)
    assert np.all(np.diff(shares[:-1]) < 0)
    assert np.all((shares[1:5] > 0) & (shares[1:5] < 1))
    # thickness / h x corner 1.22: 1.22 (column), 0.61 (3 nodes), 0.24 (2), 0.006 (midpoint)
    rules = footprint.ray_rules(np.array([0.01, 0.02, 0.05, 2.0]), np.full(4, 0.01),
                                grid.max_length_factor())
    assert [footprint.RULE_NAMES[r] for r in rules] == ["column", "gauss 3", "gauss 2", "point"]
    # each band holds its lower bound: a segment exactly at a bound takes the next rule
    bounds = [footprint.MIDPOINT_BELOW, footprint.GAUSS2_BELOW, footprint.GAUSS3_BELOW]
    rules = footprint.ray_rules(np.ones(4), np.array([0.0, *bounds]), 1.0)
    assert list(rules) == [footprint.POINT, footprint.GAUSS2, footprint.GAUSS3, footprint.COLUMN]
    assert not footprint.mass_shares(view, grid, "point").any()
    # "area": pixel masses alone up to 1.5 px, blended into one ray up to 2 px
    view = np.array([[0, 0, 1.0, h * pixel] for h in (0.45, 1.4, 1.6, 1.8, 2.01, 3.0)],
                    np.float32)
    area = footprint.mass_shares(view, grid, "area")
    assert np.all(area[:2] == 1.0) and 1.0 > area[2] > area[3] > 0.0
    assert np.all(area[4:] == 0.0)
    assert set(footprint.ray_rules(np.ones(3), np.ones(3), 1.0, "point")) == {footprint.POINT}


@pytest.mark.parametrize("fp,sizes", [("average", (0.1, 0.3, 0.45)), ("area", (1.0, 1.75, 2.5))])
def test_every_share_of_a_particle_is_drawn_once(fp, sizes):
    """Pixel masses alone, the blend band, one ray per pixel: in "average"'s band the
    pixel-mass rule draws the whole weight (the rest as the centre ray's column), in
    "area"'s the ray rules draw the rest; every pair with a share of either goes to its
    rule, none twice by one rule, and the shares add up to 1."""
    grid = PerspectiveGrid(100, 100, 400, 0.5, 0.5, 1.0, float(np.exp(4.0)))
    pixel = 2 * 0.5 / 100   # at depth 1
    view = np.array([[0, 0, 1.0, h * pixel] for h in sizes], np.float32)
    mass = footprint.mass_shares(view, grid, fp)
    centre = footprint.centre_ray_shares(mass, fp)
    ray = footprint.ray_rule_shares(mass, centre)
    assert mass[0] == 1.0 and 0.0 < mass[1] < 1.0 and mass[2] == 0.0
    assert np.allclose(mass.astype(np.float64) + centre + ray, 1.0, rtol=0, atol=1e-7)
    band_in_tile = fp == "average"
    assert (centre[1] > 0.0) == band_in_tile and (ray[1] > 0.0) != band_in_tile
    drawn = footprint.pairs_by_variant(view[:, 3], np.full(3, pixel), np.ones(3), mass,
                                       centre, fp)
    assert list(drawn) == [*footprint.RAY_RULES, footprint.MASS]
    by_rays = np.sum([drawn[rule] for rule in footprint.RAY_RULES], axis=0)
    assert list(drawn[footprint.MASS]) == [True, True, False]
    assert list(by_rays) == [0, 0 if band_in_tile else 1, 1]


def test_ray_length_factors_bound_the_rays_that_meet_each_support():
    """The rule's segment length uses, per particle, a bound on the length factor of the
    pixel rays that meet its support: never below the longest such ray's (brute force over
    every pixel centre), never above the window's corner, and close to 1 for a small
    particle on the axis (the corner's 1.22 would give it more nodes than it needs)."""
    grid = PerspectiveGrid(64, 48, 100, 0.6, 0.45, 1.0, 60.0, shift_x=0.1)
    rng = np.random.default_rng(3)
    n = 400
    depth = np.exp(rng.uniform(np.log(0.3), np.log(50.0), n))
    slope = rng.uniform(-1.0, 1.0, (n, 2)) * [0.7, 0.5] + [0.1, 0.0]
    h = depth * np.exp(rng.uniform(np.log(1e-3), np.log(3.0), n))
    view = np.column_stack([slope * depth[:, None], depth, h])
    bound = footprint.ray_length_factors(view, grid, 2.0)
    a = np.stack(np.meshgrid(grid.plane_x(np.arange(64) + 0.5),
                             grid.plane_y(np.arange(48) + 0.5)), -1).reshape(-1, 2)
    rays = np.column_stack([a, np.ones(len(a))])
    length = np.linalg.norm(rays, axis=1)
    along = view[:, :3] @ (rays / length[:, None]).T          # closest approach, per ray
    miss2 = np.sum(view[:, :3] ** 2, 1)[:, None] - along ** 2
    meets = (miss2 < (2.0 * h[:, None]) ** 2) & ((along > 0) | (depth < 2.0 * h)[:, None])
    longest = np.where(meets, length, 0.0).max(axis=1)
    assert meets.any(axis=1).mean() > 0.5
    assert np.all(bound >= longest * (1 - 1e-12))
    assert np.all(bound <= grid.max_length_factor() * (1 + 1e-12))
    on_axis = footprint.ray_length_factors(np.array([[0.1 * 10, 0.0, 10.0, 0.01]]), grid, 2.0)
    assert on_axis[0] < np.hypot(1.0, 0.1) * 1.002


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
def test_pixel_mass_table_agrees_with_the_marginal_tails(kernel):
    """The 2D cumulative P (from projected columns) and the one-axis tails T (from spherical
    shells) share no code: P(X, support) = 1 - T(X) for X >= 0 and T(-X) below, to
    float64 quadrature (measured 9e-8); P is symmetric and the column holds the mass."""
    k = get_kernel(kernel)
    table, lines = footprint.pixel_cdf_table(k), footprint.line_tables(k)
    x = np.linspace(-k.support, k.support, footprint.PIXEL_NODES)
    u = np.linspace(0.0, k.support, footprint.CDF_NODES)
    tail = np.interp(np.abs(x), u, lines[0])
    assert np.abs(table[-1] - np.where(x >= 0, 1.0 - tail, tail)).max() <= 5e-7
    assert np.abs(table - table.T).max() <= 1e-12 and table[-1, -1] == 1.0
    b = np.linspace(0.0, k.support, 20001)
    column = footprint.projected_column(k, b)
    ring = 2 * np.pi * b * column
    mass = np.sum(0.5 * (ring[1:] + ring[:-1]) * np.diff(b))   # trapezoid: 1e-8 here
    assert mass == pytest.approx(1.0, abs=1e-7)


def _moment_errors(res, centre, h, kernel):
    """Per ray rule, the largest |GPU depth moment - exact| over W(0) among the voxels of
    every drawn slice, and the largest exact moment over W(0). The exact moment is the
    average of W u along each pixel-centre ray over the slice (u from -1/2 at its front to
    1/2 at its back), by Gauss-Legendre on the kernel's pieces (tests/footprint_expect)."""
    grid, k = res.grid, get_kernel(kernel)
    moments = res.read_grid()[..., MOMENT_CHANNEL]   # A m / rho <W u>, A m / rho = 1 here
    edges, a = grid.slice_edges(), pixel_rays(grid, 1)[:, :, 0]
    length = np.sqrt(1.0 + np.sum(a * a, axis=-1))
    errors, largest = {}, 0.0
    w0 = k(0.0, h)
    for s in np.unique(res.plan.pairs[:, 1].astype(np.int64)):
        z0, z1 = edges[s], edges[s + 1]
        exact = ray_columns(k, centre, h, a, z0, z1, moment=True) / (length * (z1 - z0))
        rule = int(footprint.ray_rules(np.array([h]), np.array([z1 - z0]),
                                       res.plan.weights[0, 3])[0])
        errors[rule] = max(errors.get(rule, 0.0), np.abs(moments[s] - exact).max() / w0)
        largest = max(largest, np.abs(exact).max() / w0)
    return errors, largest


#: Per voxel over W(0), the depth moment's bound against the exact one, per ray rule: the
#: measured maxima over the cases below (2 nodes 1.6e-4 and 3 nodes 7.4e-5, both Wendland
#: C2 at h 4 and 1.5 voxels: the kernel's kinks, as their averages'; the closed form
#: 1.2e-5, float32 cancellation of its three terms) x 2-3. The largest moments are 0.06.
MOMENT_BOUND = {footprint.GAUSS2: 3e-4, footprint.GAUSS3: 1.5e-4, footprint.COLUMN: 3e-5}


@pytest.mark.parametrize("kernel", ["cubic_spline", "wendland_c2"])
@pytest.mark.parametrize("depth", [5.0, 300.0])
@pytest.mark.parametrize("h_voxels,depth_scale", [(0.5, 1.0), (1.0, 1.0), (1.5, 1.0),
                                                  (4.0, 1.0), (12.0, 1.0), (6.0, 6.0)])
@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.15, 0.1)])
def test_centre_rays_hold_each_voxels_depth_moment(kernel, depth, h_voxels, depth_scale,
                                                   slope):
    """footprint="ray" grids carry a third channel, the field's first moment in depth
    across each slice (what pre-integration reads to place the field inside the slice):
    every voxel's against the exact moment along its pixel-centre ray, the column rule
    (h under 1.4 voxels: in closed form) and the 2- and 3-node rules (from their nodes),
    the ray blocks (boxes up to 16 px) and the quads (wider: 12 voxels, and 6 voxels in
    slices 6 deep for the column rule's), on and off the view axis."""
    res, centre, h = one_particle(h_voxels, depth, kernel, seed=23, rule="ray", slope=slope,
                                  depth_scale=depth_scale)
    assert res.stats["depth_moments"] and res.grid_values.shape[-1] == 4
    errors, largest = _moment_errors(res, centre, h, kernel)
    assert largest > 5e-3   # the moments are not all near 0
    for rule, error in errors.items():
        assert error <= MOMENT_BOUND.get(rule, 0.0), (footprint.RULE_NAMES[rule], error)
