"""Iso-surfaces on the GPU against the analytic field of one particle, and against the CPU
counterpart of the ray caster (tests.cpu_expect.raycast_expected) run on the exact float64 grid.

One particle with m = rho = 1 has the field W(r, h); its iso-surface W = W(r_iso) is the
sphere |x - c| = r_iso, with outward normal (x - c) / |x - c|. A surface is shaded
AMBIENT + (1 - AMBIENT) |n . d| (d the ray): two-sided, so the image cannot tell a normal
from its negative; it does tell a swapped or mirrored gradient component once the particle
is off the view axis (the counterpart with gx and gy swapped differs by 0.17 in RGBA here).

EXPECTED_TOL: the GPU works on float32 grid values (GRID_TOL of the peak, test_gpu_render.py),
which move a crossing by GRID_TOL w(0) / |w'(q)| ~ 1e-4 h and a normal by as little; the
measured difference from the counterpart on the exact grid is 1.1e-6 in RGBA (iso) and 2.7e-5
voxel in depth; we allow 1e-5 and 2e-4 voxel.
"""
import numpy as np
import pytest

from tests.cpu_expect import POINT_SAMPLING, raycast_expected
from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)
from tests.gpu_helpers import assert_same_hits

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH, reference_grid
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

AMBIENT = 0.3
W, H = 48, 48
EXPECTED_TOL = 1e-5
TWIN_DEPTH_TOL = 2e-4     # voxels
KERNEL = get_kernel("cubic_spline")
#: view-space centre (x, y, depth) of the off-axis particle: 11 and 5 voxels off the axis
OFF_AXIS = np.array([0.8, -0.4, 10.0])


def camera():
    return Camera.look_at((0.0, -10.0, 0.0), (0, 0, 0), fov_y=np.radians(20), near=1e-3,
                          far=1e3)


def voxel_at_10():
    return 2 * 10 * np.tan(np.radians(10)) / H


def particle(h, centre=(0.0, 0.0, 10.0)):
    """One particle at view-space ``centre`` (view x = world x, view y = world z, depth =
    world y + 10 for this camera)."""
    x, y, z = centre
    return Particles([[x, z - 10.0, y]], [h], [1.0], [1.0])


def one_particle_render(q_iso, h_voxels, centre=(0.0, 0.0, 10.0), colours=None,
                        keep_grid=False, **kw):
    """Iso-surfaces at W(q h) for each q in ``q_iso`` (a number or a list)."""
    h = h_voxels * voxel_at_10()
    qs = np.atleast_1d(q_iso)
    iso = [float(KERNEL(q * h, h)) for q in qs]
    colours = colours or [(1, 1, 1, 1)] * len(iso)
    settings = RenderSettings(**{"mode": "iso", "iso_values": iso, "iso_colours": colours,
                                 "lod_threshold": 0.0, "terminate_transmittance": 0.0,
                                 **POINT_SAMPLING, **kw})
    res = render(particle(h, centre), camera(), W, H, settings, keep_grid=keep_grid)
    return res, h, iso


def exact_grid(res):
    return reference_grid(res.resampled, "density", res.camera, res.grid)[..., 0]


def hit_points(res):
    """View-space points where each pixel's ray met the surface (NaN where it did not)."""
    z = res.image.depth[::-1]                      # bottom-up like the grid
    g = res.grid
    sx, sy = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    pts = np.stack([g.x(sx, z), g.y(sy, z), z], -1)
    pts[z >= BACKGROUND_DEPTH] = np.nan
    return pts, sx, sy


def assert_matches_expected(image, expected_rgba, expected_depth):
    voxel = voxel_at_10()
    err = np.abs(image.rgba - expected_rgba).max()
    assert err < EXPECTED_TOL, err
    # exact: T after the surfaces here is a product of (1 - alpha) (0; 0.7, 0.42, ...), never
    # near 1/2, and a crossing that decides a hit, found on one side only, moves alpha by
    # >= 0.28 >> EXPECTED_TOL
    assert np.array_equal(image.depth >= BACKGROUND_DEPTH, expected_depth >= BACKGROUND_DEPTH)
    hit = expected_depth < BACKGROUND_DEPTH
    assert np.abs(image.depth[hit] - expected_depth[hit]).max() < TWIN_DEPTH_TOL * voxel


def sphere_error_bound(q_iso, h, grid, r_iso, depth):
    """Largest distance of a linearly refined crossing from the sphere r = r_iso.

    Along a ray at angle theta to the normal, f(l) = w(r(l) / h) with dr/dl = cos(theta)
    and d2r/dl2 = sin^2(theta) / r. Linear interpolation between samples Delta apart misses
    the root by at most Delta^2 |f''| / (8 |f'|), i.e. radially by
        Delta^2 / 8 |(w'' / w') cos^2(theta) / h + sin^2(theta) / r|
     <= Delta^2 / 8 max(|w'' / w'| / h, 1 / r_iso),
    finite even at grazing rays. Delta = z log_step |(x/z, y/z, 1)| at the far side of the
    sphere. The float32 grid adds GRID_TOL w(0) / |w'| h (3e-5 of the peak, 1e-4 h)."""
    d = 1e-5
    w1 = (KERNEL.w(q_iso + d) - KERNEL.w(q_iso - d)) / (2 * d)
    w2 = (KERNEL.w(q_iso + d) - 2 * KERNEL.w(q_iso) + KERNEL.w(q_iso - d)) / d ** 2
    delta = (depth + r_iso) * grid.log_step * np.sqrt(1 + grid.tan_x ** 2 + grid.tan_y ** 2)
    return delta ** 2 / 8 * max(abs(w2 / w1) / h, 1 / r_iso) + 3e-5 * KERNEL.w(0.0) / abs(w1) * h


@pytest.mark.parametrize("q_iso,h_voxels", [(1.2, 6.0), (0.6, 10.0)])
def test_iso_surface_of_one_particle_is_the_analytic_sphere(q_iso, h_voxels):
    """Bound from sphere_error_bound: 0.062 voxel at (1.2, 6), where the kernel bends
    (|w''/w'| / h = 0.42 per voxel), measured 0.042; 0.024 voxel at (0.6, 10), where the
    sphere's own curvature (1 / r) dominates, measured 0.017."""
    res, h, _ = one_particle_render(q_iso, h_voxels)
    voxel = voxel_at_10()
    pts, sx, sy = hit_points(res)
    centre = np.array([0.0, 0.0, 10.0])
    dist = np.linalg.norm(pts - centre, axis=-1)
    hit = np.isfinite(dist)
    r_iso = q_iso * h
    assert hit.sum() > 50
    bound = sphere_error_bound(q_iso, h, res.grid, r_iso, 10.0)
    assert np.nanmax(np.abs(dist - r_iso)) <= bound, (np.nanmax(np.abs(dist - r_iso)) / voxel,
                                                       bound / voxel)
    # every ray that passes inside the sphere by a voxel hits it; none passing outside does
    d = np.stack([res.grid.x(sx, 1.0), res.grid.y(sy, 1.0), np.ones_like(sx)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = np.linalg.norm(np.cross(d, centre), axis=-1)
    assert hit[b < r_iso - voxel].all() and not hit[b > r_iso + voxel].any()


def test_iso_normals_follow_the_analytic_gradient():
    """Off the view axis, where the ray and the normal differ in x and y: the GPU image is
    the counterpart's (same discrete gradient, exact grid) to EXPECTED_TOL, so a swapped,
    mirrored or dropped gradient component shows (0.09 to 0.19 in RGBA); and the
    counterpart's normals are within 4 degrees of the analytic ones (measured 3.0, median
    1.0: central differences over +-1 voxel on a kernel 8 voxels wide, at the hit point's
    own error). The shading then is within 0.7 x 2 sin(2 deg) = 0.049 of the analytic
    normal's (measured 0.035)."""
    res, h, iso = one_particle_render(1.0, 8.0, centre=OFF_AXIS)
    exact = exact_grid(res)
    expected_rgba, expected_depth, expected_normals = raycast_expected(exact, res.grid, iso,
                                                                       [(1, 1, 1, 1)])
    assert_matches_expected(res.image, expected_rgba, expected_depth)
    pts, sx, sy = hit_points(res)
    hit = np.isfinite(pts[..., 0])
    assert hit.sum() > 150
    normal = (pts - OFF_AXIS) / np.linalg.norm(pts - OFF_AXIS, axis=-1, keepdims=True)
    cos = np.clip(np.sum(expected_normals * normal, -1), -1, 1)
    assert np.degrees(np.arccos(cos[hit])).max() < 4.0
    ray = pts / np.linalg.norm(pts, axis=-1, keepdims=True)
    expected = AMBIENT + (1 - AMBIENT) * np.abs(np.sum(normal * ray, -1))
    shade = res.image.rgba[::-1, :, 0]
    assert np.abs(shade - expected)[hit].max() < 0.049
    # the off-axis view does tell the components apart: x/y slopes of the rays over the disc
    assert np.ptp(ray[hit][:, 0]) > 0.02 and np.ptp(ray[hit][:, 1]) > 0.02


def test_translucent_nested_surfaces_composite_in_the_order_the_ray_meets_them():
    """Three nested translucent spheres (q = 0.5, 1.0, 1.05) of different colours: each ray
    crosses up to six surfaces, rising then falling. The outer two lie closer together than
    one slice's change of the field (|w'| voxel / h = 0.11 > w(1) - w(1.05) = 0.036), so many
    rays cross both between the same two samples, and their order then matters (always
    ascending would draw the back ones inside out). The GPU image against the counterpart on the
    exact grid (EXPECTED_TOL)."""
    colours = [(1.0, 0.2, 0.1, 0.5), (0.1, 1.0, 0.2, 0.4), (0.2, 0.3, 1.0, 0.3)]
    res, h, iso = one_particle_render([0.5, 1.0, 1.05], 7.0, centre=OFF_AXIS, colours=colours)
    exact = exact_grid(res)
    expected_rgba, expected_depth, _ = raycast_expected(exact, res.grid, iso, colours)
    assert_matches_expected(res.image, expected_rgba, expected_depth)
    # the ray nearest the centre meets all six crossings: alpha = 1 - (0.5 0.6 0.7)^2
    g = res.grid
    i = int(g.s_x(OFF_AXIS[0], OFF_AXIS[2]))
    j = int((OFF_AXIS[1] / (OFF_AXIS[2] * g.tan_y) + 1) * g.res_y / 2)
    assert abs(res.image.rgba[::-1][j, i, 3] - (1 - (0.5 * 0.6 * 0.7) ** 2)) < 1e-5


def test_slabbed_iso_equals_single_slab_iso():
    """One slab or several: the same shaders (no define depends on the slab: the slab's
    slices and layers are integer push constants), the same pairs of each slice drawn in
    the same order (blending follows primitive order), the rays' state handed from slab to
    slab through RGBA32F textures (exact): the same float32 operations on the same values,
    so the same bits on any GPU that runs a shader deterministically. Measured equal grid,
    RGBA, transmittance and depth (bpy 4.5 and 5.3 on llvmpipe, lavapipe)."""
    one, _, _ = one_particle_render(1.0, 6.0, keep_grid=True)
    many, _, _ = one_particle_render(1.0, 6.0, memory_budget_mb=5 * W * H * 8 / 2**20,
                                     keep_grid=True)
    assert many.stats["slabs"] > 3
    assert np.array_equal(one.grid_values, many.grid_values)
    for name in ("rgba", "transmittance", "depth"):
        assert np.array_equal(getattr(one.image, name), getattr(many.image, name)), name


def hybrid_tf(h):
    w_iso = KERNEL(h, h)
    return TransferFunction.preset("fire", w_iso * 0.01, w_iso * 2, "log", unit_length=h * 5)


@pytest.mark.parametrize("case", ["opaque", "translucent"])
def test_hybrid_composites_the_volume_and_surfaces_in_depth_order(case):
    """The expected pixel on the CPU: the volume's emission and absorption up to each
    crossing, then T times the surface, then the volume behind it (counterpart on the exact grid).
    The DVR's float32 compositing (IMAGE_TOL = 2e-5 of test_gpu_render.py) dominates
    EXPECTED_TOL: we allow 2e-5 (measured 2.2e-6). The surfaces pasted over the whole volume
    miss by 0.10 (opaque) and 0.13 (translucent), drawn behind it by 0.57 and 0.26."""
    h = 6.0 * voxel_at_10()
    tf = hybrid_tf(h)
    if case == "opaque":
        qs, colours = [1.0], [(0, 0, 1, 1)]
    else:
        qs, colours = [0.6, 1.0, 1.4], [(0, 0, 1, 0.5), (0, 1, 1, 0.4), (1, 1, 1, 0.3)]
    iso = [float(KERNEL(q * h, h)) for q in qs]
    common = dict(lod_threshold=0.0, terminate_transmittance=0.0, transfer=tf, **POINT_SAMPLING)
    p = particle(h, OFF_AXIS)
    res = render(p, camera(), W, H, RenderSettings(mode="hybrid", iso_values=iso,
                                                   iso_colours=colours, **common))
    exact = exact_grid(res)
    expected_rgba, expected_depth, _ = raycast_expected(exact, res.grid, iso, colours, tf=tf)
    err = np.abs(res.image.rgba - expected_rgba).max()
    assert err < 2e-5, err
    hit = expected_depth < BACKGROUND_DEPTH
    # the volume's absorption makes T continuous: a pixel may hit on one side only where
    # both T lie within the RGBA bound (2e-5) of 1/2
    assert_same_hits(res.image.depth, expected_depth, res.image.transmittance,
                     1.0 - expected_rgba[..., 3], 2e-5)
    assert hit.sum() > 50
    # the volume really glows in front of the surfaces, and the surfaces really show
    dvr_only, _, _ = raycast_expected(exact, res.grid, tf=tf)
    surfaces_only, _, _ = raycast_expected(exact, res.grid, iso, colours)
    assert np.abs(expected_rgba - dvr_only).max() > 0.05
    assert np.abs(expected_rgba - surfaces_only).max() > 0.05
    # pasting the surfaces over the whole volume (front) is wrong by more than the tolerance
    pasted = surfaces_only + (1 - surfaces_only[..., 3:]) * dvr_only
    behind = dvr_only + (1 - dvr_only[..., 3:]) * surfaces_only
    assert np.abs(pasted - expected_rgba).max() > 0.05
    assert np.abs(behind - expected_rgba).max() > 0.05
