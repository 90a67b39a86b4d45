"""The device profile (gpu_shaders/device/profile.py): which pixel-mass path a device gets,
and that both paths resample the same grid.

The software profile draws the pixel-mass rule as point sprites, a block of six slices per
particle into a scratch, with the depth shares from a pass of their own; the hardware
profile draws a quad per (particle, slice) pair straight into the slab. They share the
pixel masses (the atlas or pixel_mass.glsl) and the depth-share function (mass_lines.glsl),
not the way a pair reaches its voxels: comparing their grids checks the quads, their
boxes, their layers and the per-pair share. The sums are taken in another order (a
block's scratch is added into the slab in one go), so the grids agree to float32
rounding, not bit for bit: tests.gpu_helpers.assert_same_grids_in_float32 counts
PAIR_ROUNDINGS per pair of a voxel's slice."""
import dataclasses

import numpy as np
import pytest

from tests.gpu_helpers import assert_same_grids_in_float32, bpy  # noqa: F401  (GPU context)

from sph_volume_render.gpu_shaders.device import profile
from sph_volume_render.gpu_shaders.device.capabilities import capabilities
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings

W, H = 40, 30


def test_the_profile_follows_the_self_test_unless_told(monkeypatch):
    monkeypatch.delenv(profile.ENVIRONMENT, raising=False)
    assert profile.profile_for(software=True).pixel_mass_blocks
    assert not profile.profile_for(software=False).pixel_mass_blocks
    # this device's self-test decides by default
    assert profile.device_profile().name == ("software" if capabilities().software
                                             else "hardware")
    monkeypatch.setenv(profile.ENVIRONMENT, "Hardware")
    assert profile.profile_for(software=True).name == "hardware"
    with profile.use_profile("software"):   # the code's choice over the environment's
        assert profile.profile_for(software=False).name == "software"
    assert profile.profile_for(software=True).name == "hardware"
    monkeypatch.setenv(profile.ENVIRONMENT, "gpu")
    with pytest.raises(ValueError, match=f"{profile.ENVIRONMENT}='gpu'"):
        profile.profile_for(software=True)
    with pytest.raises(ValueError, match="unknown device profile 'fast'"):
        with profile.use_profile("fast"):
            pass


def cloud(n=1000, seed=4):
    """Particles of 0.05-1.5 px across the whole view (a few half outside its edges): many
    of their pairs are pixel masses (most with footprint "area")."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(4.0, 12.0, n)
    half = np.tan(np.radians(15.0)) * depth
    x = rng.uniform(-1.05, 1.05, n) * half * W / H
    z = rng.uniform(-1.05, 1.05, n) * half
    h = rng.uniform(0.05, 1.5, n) * 2.0 * half / H
    return Particles(np.column_stack([x, depth, z]), h, rng.uniform(0.5, 2.0, n),
                     np.full(n, 2.0), {})


PINHOLE = Camera.look_at((0, 0, 0), (0, 1, 0), fov_y=np.radians(30.0), near=1.0, far=20.0)
CAMERAS = {"pinhole": PINHOLE,
           "orthographic": dataclasses.replace(PINHOLE, ortho_height=6.0)}


def grid_with(name, camera, footprint, particles):
    with profile.use_profile(name):
        settings = RenderSettings(**dict(EXACT_MODE, footprint=footprint))
        res = render(particles, camera, W, H, settings, keep_grid=True)
    return res, res.read_grid()


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("footprint", ["area", "average"])
def test_both_profiles_resample_the_same_grid(camera, footprint):
    """Measured 5.5e-8 (OpenGL) and 1.1e-7 (Vulkan) of the peak on a 48x36 cloud frame;
    the bound is counted per voxel from its slice's pairs."""
    particles = cloud()
    blocks, software = grid_with("software", CAMERAS[camera], footprint, particles)
    quads, hardware = grid_with("hardware", CAMERAS[camera], footprint, particles)
    plan = blocks.plan
    pixel_mass = plan.mass_share[plan.pairs[:, 0].astype(np.int64)] > 0
    assert pixel_mass.sum() > 500, pixel_mass.sum()   # the pixel-mass rule is tested
    assert np.array_equal(plan.pairs, quads.plan.pairs)
    assert software[..., 1].max() > 0
    assert_same_grids_in_float32(software, hardware, plan.pairs,
                                 what=f"{footprint}, {camera}: blocks against quads")
