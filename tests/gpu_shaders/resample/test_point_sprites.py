"""The pixel-mass rule's point sprites at the device's limits (pixel_mass_vert.glsl).

A hardware GPU may drop a point sprite whose centre leaves the clip volume, and draws no
point wider than its limit; llvmpipe does neither, so these tests make the renderer
respect both rules as a hardware GPU would (resampler.POINT_RULES: points clipped by their
centre, a small point-size limit) and check the mass in the image against the kernel's
own integral, on the software profile's sprites and the hardware profile's quads
(gpu_shaders/device/profile.py):
- a particle centred just off the image's edge keeps the part of its mass inside;
- a particle whose box is wider than the largest point keeps all of it.
The reference is the kernel's mass beyond a plane (the image's side plane), integrated
here in float64 from the kernel alone; the image's mass is its columns times the pixels'
cross-sections (tests/footprint_expect.py)."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.device import profile
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.gpu_shaders.resample import resampler
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings
from sph_volume_render.sph_volume.frustum.camera import Camera
from tests.footprint_expect import grid_columns, image_mass

W, H = 24, 18
FOV = np.radians(30.0)
DEPTH = 5.0
VOLUME = 0.5          # m / rho of the test particle


@pytest.fixture(params=["hardware rules", "this device's", "hardware profile"])
def hardware_points(request, monkeypatch):
    """The software profile's point sprites clipped by their centre, as a hardware GPU may
    ("this device's": as drawn here, also run), or the hardware profile's quads (no
    sprites: the guard of the border on that profile); ``limit`` sets the widest point."""
    def rules(limit=None):
        monkeypatch.setattr(resampler, "POINT_RULES", resampler.PointRules(
            max_point_size=limit, clip_by_centre=request.param == "hardware rules"))
    with profile.use_profile("hardware" if request.param == "hardware profile"
                             else "software"):
        yield rules


def render_at(pixel_x, h_pixels, kernel="cubic_spline"):
    """One particle h_pixels wide whose centre projects to pixel column ``pixel_x`` (0: the
    image's left edge) on the middle row, footprint "area" (pixel masses alone up to 1.5
    px); returns the render and the particle's view-space centre."""
    camera = Camera.look_at((0, -DEPTH, 0), (0, 0, 0), fov_y=FOV, near=1e-6, far=1e9)
    tan_y = np.tan(FOV / 2)
    tan_x = tan_y * W / H
    x = (2.0 * pixel_x / W - 1.0) * tan_x * DEPTH
    pixel = 2.0 * DEPTH * tan_y / H
    position = np.array([[x, 0.0, 0.013 * pixel]])
    p = Particles(position, np.array([h_pixels * pixel]), np.array([1.0]),
                  np.array([1.0 / VOLUME]), {})
    settings = RenderSettings(**dict(EXACT_MODE, footprint="area", kernel=kernel))
    res = render(p, camera, W, H, settings, keep_grid=True)
    return res, res.camera.to_view(position)[0]


def mass_in_image(res, centre):
    return image_mass(res.grid, grid_columns(res.grid, res.read_grid()[..., 1]), centre[2])


def mass_beyond_plane(kernel, distance):
    """The kernel's mass (of 1) on the far side of a plane ``distance`` (units of h) from
    its centre towards it (negative: the centre beyond the plane): the 1D marginal
    m(u) = 2 pi int_|u|^2 w(r) r dr, integrated over u > distance (float64 quadrature)."""
    k = get_kernel(kernel)
    r = np.linspace(0.0, k.support, 20001)
    ring = 2.0 * np.pi * k.w(r) * r
    tail = np.concatenate([[0.0], np.cumsum(0.5 * (ring[1:] + ring[:-1]) * np.diff(r))])
    outer = tail[-1] - tail                      # int_|u|^2 of ring, at |u| = r
    u = np.linspace(distance, k.support, 20001) if distance < k.support else np.array([0.0])
    m = np.interp(np.abs(u), r, outer)
    return float(np.sum(0.5 * (m[1:] + m[:-1]) * np.diff(u)))


@pytest.mark.parametrize("pixel_x, h_pixels", [(-0.6, 0.5), (-1.2, 1.2), (-1.6, 1.4),
                                               (0.2, 0.5)])
def test_a_particle_centred_off_the_edge_keeps_its_mass_inside(hardware_points, pixel_x,
                                                               h_pixels):
    """Its box of pixels reaches inside, its centre (and but for the last case the box's)
    lies outside: the sprite covers only the box's part inside the image, so even a device
    that drops points by their centre draws it. Measured to 4.3e-6 of the particle's mass
    against the plane's integral (the pixel masses' own accuracy); bound 3e-5. A sprite
    at the box's centre is dropped in the first three cases and their mass lost (seen)."""
    hardware_points()
    res, centre = render_at(pixel_x, h_pixels)
    tan_x = res.grid.tan_x
    # the image's left side plane x = -tan_x z through the eye, its inward normal
    normal = np.array([1.0, 0.0, tan_x]) / np.hypot(1.0, tan_x)
    h = float(res.plan.view[0, 3])
    inside = mass_beyond_plane("cubic_spline", -float(normal @ centre) / h)
    assert 0.01 < inside < 0.99                  # the edge cuts the support
    assert res.plan.mass_share[0] == 1.0         # drawn by pixel masses alone
    got = mass_in_image(res, centre) / VOLUME
    assert abs(got - inside) <= 3e-5, (got, inside)


@pytest.mark.parametrize("limit", [2, 4])
def test_a_box_wider_than_the_largest_point_is_drawn_whole(hardware_points, limit):
    """A 1.4 px particle's box is 7 px wide: with points of at most ``limit`` px it is
    covered by several sprites, each pixel by one, so the image holds the whole mass (the
    pixel masses' float32 sums, 4e-6 as in test_gpu_footprint.py) and equals the image of
    one sprite per box to float32 rounding of the few sums per pixel."""
    res_whole, centre = render_at(W / 2 + 0.37, h_pixels=1.4)
    hardware_points(limit)
    res, _ = render_at(W / 2 + 0.37, h_pixels=1.4)
    assert res.plan.mass_share[0] == 1.0
    assert abs(mass_in_image(res, centre) / VOLUME - 1.0) <= 4e-6
    whole, parts = res_whole.read_grid(), res.read_grid()
    assert np.max(np.abs(whole - parts)) <= 8 * 2.0 ** -24 * np.abs(whole).max()
