"""sph_volume.views.projection (float64 on the CPU, the kernel's closed-form column) and the
renderer's Column Density pass (the GPU grid summed along each pixel-centre ray) give the
same numbers where they draw the same lines: every pixel of an orthographic camera looking
along the plane's normal, and the central pixel of a pinhole camera (its ray is the
normal through the plane's central pixel). They share no code: the pass integrates the
resampled perspective grid slice by slice (the ray rules' exact partial columns, or pixel
masses), the projection sums each particle's column F(b/h)/h^2 at the pixel centres."""
import dataclasses

import numpy as np

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings
from sph_volume_render.sph_volume.views import projection

W, H = 41, 33                 # odd: the central pixel's centre is on the optical axis
HEIGHT = 4.0                  # the orthographic window's height (world units)
PIXEL = HEIGHT / H
DISTANCE = 10.0


def blob(n=300, seed=8):
    """Particles 2-5 pixels wide in a slab of the view (|x| < 1.5, |z| < 1.2, |y| < 1)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform((-1.5, -1.0, -1.2), (1.5, 1.0, 1.2), (n, 3))
    h = rng.uniform(2.0, 5.0, n) * PIXEL
    return Particles(pos, h, rng.uniform(0.5, 1.5, n), rng.uniform(1.0, 3.0, n), {})


def plane():
    """The window seen by the cameras, as projection's (origin, axis_u, axis_v): row 0 at the
    top (the pass is top-down), normal +y (the view direction)."""
    width = HEIGHT * W / H
    return (np.array([-width / 2, 0.0, HEIGHT / 2]), np.array([width, 0.0, 0.0]),
            np.array([0.0, 0.0, -HEIGHT]))


def column_pass(particles, camera):
    settings = RenderSettings(**EXACT_MODE)
    return render(particles, camera, W, H, settings, column_density=True).column_density[0]


PINHOLE = Camera.look_at((0, -DISTANCE, 0), (0, 0, 0), up=(0, 0, 1),
                         fov_y=2 * np.arctan(HEIGHT / 2 / DISTANCE), near=1e-3, far=1e3)


def test_the_orthographic_pass_is_the_projection_at_every_pixel():
    """Measured 3.2e-6 of the peak column (the grid's sum over log-spaced slices and float32,
    as in test_gpu_render's one-particle column: 1.5e-5 of the central column there);
    bound 3e-5."""
    particles = blob()
    got = column_pass(particles, dataclasses.replace(PINHOLE, ortho_height=HEIGHT))
    want = projection(particles, *plane(), (H, W))
    peak = want.max()
    assert peak > 0 and (want > 0.1 * peak).mean() > 0.3   # most of the image is covered
    assert np.abs(got - want).max() <= 3e-5 * peak, np.abs(got - want).max() / peak


def test_the_pinhole_pass_is_the_projection_on_the_optical_axis():
    """The central pixel's ray is the plane's normal through its central pixel; the rays
    beside it diverge, so only there must they agree: measured 4.4e-7 of the peak column;
    bound 5e-6 (elsewhere they differ by up to 9% of it)."""
    particles = blob()
    got = column_pass(particles, PINHOLE)
    want = projection(particles, *plane(), (H, W))
    centre = (H // 2, W // 2)
    assert want[centre] > 0.2 * want.max()
    assert abs(got[centre] - want[centre]) <= 5e-6 * want.max()
    # elsewhere the lines differ: the test above would not pass on a pinhole frame
    assert np.abs(got - want).max() > 1e-3 * want.max()


def test_the_pass_and_the_projection_use_the_same_units():
    """A single particle's column at its centre is m F(0)/h^2 in both (1.5 w(0) m/h^2 for
    the cubic spline's column at b = 0, w(0) = 1/pi in the support-2h convention): measured
    4e-16 (projection, float64) and 6.2e-7 (the pass); bounds 1e-12 and 5e-6."""
    h = 4 * PIXEL
    p = Particles([[0.0, 0.0, 0.0]], [h], [2.0], [1.0], {})
    got = column_pass(p, dataclasses.replace(PINHOLE, ortho_height=HEIGHT))
    want = projection(p, *plane(), (H, W), field="density")
    centre = (H // 2, W // 2)
    analytic = 2.0 * 1.5 / np.pi / h ** 2
    assert abs(want[centre] / analytic - 1.0) < 1e-12
    assert abs(got[centre] / analytic - 1.0) < 5e-6
