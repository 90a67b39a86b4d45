"""Compositing in optical depth: the GPU's image of its own grid against the float64 ray cast
of that grid (sph_volume.reference.raycast_grid), from a few hundred to several thousand
slices.

The old per-slice form alpha = 1 - pow(1 - A, ds / L) rounds 1 - A to float32: for the small
A of thin slices that is a relative error of up to 2^-24 / A in the optical depth, always
the same way, so the bias grew with the slice count (+1.8e-4 at 688 slices). In optical
depth (dtau from a series where A is small, tau summed with a compensation term, T =
exp(-tau)) what is left is float32 rounding of each term, which does not add up: the bound
below is the one of a few hundred slices, 2e-5 (IMAGE_TOL of test_gpu_render.py), kept at
every slice count."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.reference import raycast_grid
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

IMAGE_TOL = 2e-5


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=1500, seed=8)


def render_with_cpu_expected(cloud, tf, depth_scale, width, height):
    """The GPU render (exact settings, any slice count) and the float64 ray cast of its grid."""
    camera = Camera.look_at((0.3, -4.0, 0.8), (0, 0, 0), fov_y=np.radians(45), near=1e-3,
                            far=1e3)
    settings = RenderSettings(transfer=tf, lod_threshold=0.0, terminate_transmittance=0.0,
                              occlusion_transmittance=0.0, depth_scale=depth_scale,
                              max_slices=None)
    res = render(cloud, camera, width, height, settings, keep_grid=True)
    return res, raycast_grid(res.grid, res.read_grid()[..., 0], tf)


@pytest.mark.parametrize("depth_scale", [1.0, 0.1])
def test_image_matches_float64_compositing_at_any_slice_count(cloud, depth_scale):
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.05), cloud.density.max(),
                                 "log", unit_length=2.0)   # thin slices: small A per slice
    res, cpu = render_with_cpu_expected(cloud, tf, depth_scale, 32, 24)
    assert res.grid.res_z > (2000 if depth_scale < 1 else 100)
    assert 0.05 < cpu.rgba[..., 3].max() < 0.9     # partly transparent: every slice counts
    assert np.abs(res.image.rgba - cpu.rgba).max() < IMAGE_TOL
    assert np.abs(res.image.transmittance - cpu.transmittance).max() < IMAGE_TOL


@pytest.mark.parametrize("depth_scale", [1.0, 0.1])
def test_a_faint_medium_over_thousands_of_slices_keeps_its_optical_depth(cloud, depth_scale):
    """Every voxel absorbs a little (a table that is 2e-6 opaque everywhere, empty space
    included): thousands of per-slice opacities near 1e-6, where 1 - A in float32 keeps one
    or two digits. The transmittance must be exp(-tau) of the float64 sum: 1e-5 of tau
    (measured with the old pow form: 6% of tau, at 350 slices and at 3500)."""
    lut = np.zeros((64, 4), np.float32)
    lut[:, 0] = 1.0
    lut[:, 3] = 2e-6
    tf = TransferFunction(lut, 1.0, 10.0, "log", unit_length=1e-5)
    res, cpu = render_with_cpu_expected(cloud, tf, depth_scale, 16, 12)
    tau_cpu = -np.log(cpu.transmittance)
    assert 0.2 < tau_cpu.min() and tau_cpu.max() < 5.0
    tau_gpu = -np.log(res.image.transmittance.astype(np.float64))
    assert np.abs(tau_gpu / tau_cpu - 1.0).max() < 1e-5
    assert np.abs(res.image.rgba - cpu.rgba).max() < IMAGE_TOL
