"""Iso-surfaces on the GPU against the analytic field of one particle.

One particle with m = rho = 1 has the field W(r, h); its iso-surface W = W(r_iso) is the
sphere |x| = r_iso, with outward normal x / |x|. A white opaque surface is shaded
AMBIENT + (1 - AMBIENT) |n . d| (d the ray), so the image tells the normal's angle."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.camera import Camera
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH
from sph_volume_render.sph_volume.settings import RenderSettings

AMBIENT = 0.3
W, H = 48, 48


def one_particle_render(q_iso, h_voxels, **kw):
    cam = Camera.look_at((0.0, -10.0, 0.0), (0, 0, 0), fov_y=np.radians(20), near=1e-3, far=1e3)
    voxel = 2 * 10 * np.tan(np.radians(10)) / H
    h = h_voxels * voxel
    p = Particles(np.zeros((1, 3)), [h], [1.0], [1.0])
    iso = get_kernel("cubic_spline")(q_iso * h, h)
    settings = RenderSettings(mode="iso", iso_values=[iso], iso_colours=[(1, 1, 1, 1)],
                              lod_threshold=0.0, terminate_transmittance=0.0, **kw)
    res = render(p, cam, W, H, settings)
    return res, h, voxel


def hit_points(res):
    """View-space points where each pixel's ray met the surface (NaN where it did not)."""
    z = res.image.depth[::-1]                      # bottom-up like the grid
    g = res.grid
    sx, sy = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    pts = np.stack([g.x(sx, z), g.y(sy, z), z], -1)
    pts[z >= BACKGROUND_DEPTH] = np.nan
    return pts, sx, sy


@pytest.mark.parametrize("q_iso,h_voxels", [(1.2, 6.0), (0.6, 10.0)])
def test_iso_surface_of_one_particle_is_the_analytic_sphere(q_iso, h_voxels):
    res, h, voxel = one_particle_render(q_iso, h_voxels)
    pts, sx, sy = hit_points(res)
    centre = np.array([0.0, 0.0, 10.0])
    dist = np.linalg.norm(pts - centre, axis=-1)
    hit = np.isfinite(dist)
    r_iso = q_iso * h
    assert hit.sum() > 50
    # linear refinement between samples one voxel apart on a smooth kernel: well inside
    # a quarter voxel (voxel width at depth ~10 is `voxel`)
    assert np.nanmax(np.abs(dist - r_iso)) < 0.25 * voxel, np.nanmax(np.abs(dist - r_iso)) / voxel
    # every ray that passes inside the sphere by a voxel hits it; none passing outside does
    d = np.stack([res.grid.x(sx, 1.0), res.grid.y(sy, 1.0), np.ones_like(sx)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = np.linalg.norm(np.cross(d, centre), axis=-1)
    assert hit[b < r_iso - voxel].all() and not hit[b > r_iso + voxel].any()


def test_iso_normals_follow_the_analytic_gradient():
    res, h, voxel = one_particle_render(1.0, 8.0)
    pts, sx, sy = hit_points(res)
    centre = np.array([0.0, 0.0, 10.0])
    normal = (pts - centre) / np.linalg.norm(pts - centre, axis=-1, keepdims=True)
    ray = pts / np.linalg.norm(pts, axis=-1, keepdims=True)
    true_cos = np.abs(np.sum(normal * ray, -1))
    shade = res.image.rgba[::-1, :, 0]
    measured_cos = np.clip((shade - AMBIENT) / (1 - AMBIENT), 0, 1)
    ok = np.isfinite(true_cos) & (true_cos > 0.2)
    angle_err = np.degrees(np.abs(np.arccos(measured_cos[ok]) - np.arccos(true_cos[ok])))
    # central differences over +-1 voxel on a kernel 8 voxels wide: truncation ~ (1/8)^2/6
    # of the slope; with the position error of the hit it stays within a few degrees
    assert angle_err.max() < 4.0, angle_err.max()


def test_slabbed_iso_equals_single_slab_iso():
    one, _, _ = one_particle_render(1.0, 6.0)
    many, _, _ = one_particle_render(1.0, 6.0, memory_budget_mb=5 * W * H * 8 / 2**20)
    assert many.stats["slabs"] > 3
    assert np.abs(one.image.rgba - many.image.rgba).max() < 2e-5
    assert np.array_equal(one.image.depth, many.image.depth)


def test_hybrid_puts_a_surface_inside_the_glowing_volume():
    from sph_volume_render.sph_volume.transfer import TransferFunction
    res_iso, h, _ = one_particle_render(1.0, 6.0)
    w_iso = get_kernel("cubic_spline")(h, h)
    tf = TransferFunction.preset("fire", w_iso * 0.01, w_iso * 2, "log", unit_length=h * 20)
    cam = Camera.look_at((0.0, -10.0, 0.0), (0, 0, 0), fov_y=np.radians(20), near=1e-3, far=1e3)
    p = Particles(np.zeros((1, 3)), [h], [1.0], [1.0])
    common = dict(lod_threshold=0.0, terminate_transmittance=0.0, transfer=tf)
    dvr = render(p, cam, W, H, RenderSettings(**common)).image
    hybrid = render(p, cam, W, H, RenderSettings(mode="hybrid", iso_values=[w_iso],
                                                 iso_colours=[(0, 0, 1, 1)], **common)).image
    centre = hybrid.rgba[H // 2, W // 2]
    # in front of the surface the volume glows (red/yellow); the opaque blue surface ends the ray
    assert centre[2] > 0.05 and centre[3] > 0.999
    assert dvr.rgba[H // 2, W // 2, 2] < centre[2]
    assert np.all(hybrid.rgba[..., 3] >= dvr.rgba[..., 3] - 1e-6)
