"""The device profile (gpu_shaders/device/profile.py): which pixel-mass and column paths a
device gets, and that both profiles resample the same grid.

The software profile draws the pixel-mass rule as point sprites, a block of six slices per
particle into a scratch, with the depth shares from a pass of their own, and the column
rule and the Gauss rules in the same blocks (each fragment averages its ray over every
slice of the block); the
hardware profile draws a quad per (particle, slice) pair straight into the slab. They share
the pixel masses (the atlas or pixel_mass.glsl), the depth-share function (mass_lines.glsl)
and the partial column (partial_column.glsl), not the way a pair reaches its voxels:
comparing their grids checks the quads and sprites, their boxes, their layers, the
per-pair share and the blocks' faces and masks. The sums are taken in another order (a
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
from sph_volume_render.gpu_shaders.resample import pixel_tiles_plan, resampler
from sph_volume_render.sph_volume.plan import footprint as footprint_rules
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings

W, H = 40, 30


def test_the_profile_follows_the_self_test_unless_told(monkeypatch):
    monkeypatch.delenv(profile.ENVIRONMENT, raising=False)
    assert profile.profile_for(software=True).pixel_mass_blocks
    assert profile.profile_for(software=True).ray_block_rules == set(
        footprint_rules.SEGMENT_RULES)
    assert not profile.profile_for(software=False).pixel_mass_blocks
    assert not profile.profile_for(software=False).ray_block_rules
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


def grid_with(name, camera, footprint, particles, depth_scale=0.0, size=(W, H)):
    with profile.use_profile(name):
        settings = RenderSettings(**dict(EXACT_MODE, footprint=footprint,
                                         depth_scale=depth_scale))
        res = render(particles, camera, *size, settings, keep_grid=True)
    return res, res.read_grid()


def rule_pairs(res, rule=footprint_rules.COLUMN):
    """How many of a render's pairs ``rule`` draws."""
    plan, grid = res.plan, res.grid
    drawn = footprint_rules.pairs_by_variant(
        *_pair_inputs(plan, grid), plan.mass_share[plan.pairs[:, 0].astype(np.int64)],
        plan.centre_ray_share[plan.pairs[:, 0].astype(np.int64)], plan.footprint)
    return int(drawn[rule].sum())


def _pair_inputs(plan, grid):
    particle = plan.pairs[:, 0].astype(np.int64)
    thickness = np.diff(grid.slice_edges())[plan.pairs[:, 1].astype(np.int64)]
    return plan.view[particle, 3].astype(np.float64), thickness, \
        plan.weights[particle, 3].astype(np.float64)


# (depth scale 0: exact mode's thin slices, pixel masses and with "average" the Gauss rules
# for the larger particles; 2: slices twice as deep as wide, where the 0.4-1.5 px
# particles are a slice or two deep: the column rule's)
@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("footprint, depth_scale", [("area", 0.0), ("average", 0.0),
                                                    ("average", 2.0)])
def test_both_profiles_resample_the_same_grid(camera, footprint, depth_scale):
    """Measured 5.5e-8 (OpenGL) and 1.1e-7 (Vulkan) of the peak on a 48x36 cloud frame;
    the bound is counted per voxel from its slice's pairs."""
    particles = cloud()
    blocks, software = grid_with("software", CAMERAS[camera], footprint, particles,
                                 depth_scale)
    quads, hardware = grid_with("hardware", CAMERAS[camera], footprint, particles,
                                depth_scale)
    plan = blocks.plan
    pixel_mass = plan.mass_share[plan.pairs[:, 0].astype(np.int64)] > 0
    if depth_scale:   # the column rule is tested
        assert rule_pairs(blocks) > 700, rule_pairs(blocks)
    else:             # the pixel-mass rule is tested (and with "average" the Gauss rules)
        assert pixel_mass.sum() > 500, pixel_mass.sum()
    if footprint == "average" and not depth_scale:
        for rule in (footprint_rules.GAUSS2, footprint_rules.GAUSS3):
            assert rule_pairs(blocks, rule) > 1000, footprint_rules.RULE_NAMES[rule]
    assert np.array_equal(plan.pairs, quads.plan.pairs)
    assert software[..., 1].max() > 0
    assert_same_grids_in_float32(software, hardware, plan.pairs,
                                 what=f"{footprint}, {camera}: blocks against quads")


@pytest.mark.parametrize("case", ["off the left edge", "off the top edge",
                                  "wider than the largest point"])
def test_column_sprites_at_the_device_limits(monkeypatch, case):
    """The column blocks' sprites respect a hardware GPU's rules (resampler.POINT_RULES):
    a particle centred off the image's edge, its sprite (and box) clipped to the image, and
    one whose box is wider than a 2-pixel point limit, covered by several sprites. Either
    way the grid is the hardware profile's quads' to float32 rounding; a sprite at the
    box's centre, or one sprite per box, loses pixels there."""
    camera = Camera.look_at((0, -8.0, 0), (0, 0, 0), fov_y=np.radians(30.0), near=1.0,
                            far=20.0)
    pixel = 2.0 * 8.0 * np.tan(np.radians(15.0)) / H
    half_w, half_h = W / 2 * pixel, H / 2 * pixel
    centre = {"off the left edge": (-half_w - 0.6 * pixel, 0.21 * pixel),
              "off the top edge": (0.37 * pixel, half_h + 0.8 * pixel),
              "wider than the largest point": (0.37 * pixel, -0.11 * pixel)}[case]
    particles = Particles(np.array([[centre[0], 0.0, centre[1]]]), np.array([1.3 * pixel]),
                          np.array([1.0]), np.array([2.0]), {})
    monkeypatch.setattr(resampler, "POINT_RULES",
                        resampler.PointRules(max_point_size=2, clip_by_centre=True))
    blocks, software = grid_with("software", camera, "average", particles, 2.0)
    quads, hardware = grid_with("hardware", camera, "average", particles, 2.0)
    assert rule_pairs(blocks) == len(blocks.plan.pairs) >= 2   # all by column blocks
    assert hardware[..., 1].sum() > 0
    assert_same_grids_in_float32(software, hardware, blocks.plan.pairs, what=case)


def test_ray_rules_split_between_blocks_and_quads_by_box(monkeypatch):
    """The software profile draws a ray rule's pairs in blocks only where the particle's
    box is at most RAY_BLOCK_MAX_BOX pixels, the others as quads, both in one slab: with
    the limit at 4 pixels the cloud's Gauss and column pairs go both ways, and the grid
    is still the hardware profile's to float32 rounding."""
    monkeypatch.setattr(resampler, "RAY_BLOCK_MAX_BOX", 4)
    particles = cloud()
    blocks, software = grid_with("software", PINHOLE, "average", particles)
    _, hardware = grid_with("hardware", PINHOLE, "average", particles)
    plan, grid = blocks.plan, blocks.grid
    first, last = pixel_tiles_plan.support_boxes(plan.view, grid, 2.0,
                                                 resampler.QUAD_MARGIN[footprint_rules.COLUMN])
    small = (last - first + 1).max(axis=1) <= 4
    drawn = footprint_rules.pairs_by_variant(
        *_pair_inputs(plan, grid), plan.mass_share[plan.pairs[:, 0].astype(np.int64)],
        plan.centre_ray_share[plan.pairs[:, 0].astype(np.int64)], plan.footprint)
    of_pair = small[plan.pairs[:, 0].astype(np.int64)]
    for rule in (footprint_rules.GAUSS2, footprint_rules.GAUSS3):
        assert (drawn[rule] & of_pair).sum() > 100 and (drawn[rule] & ~of_pair).sum() > 100
    assert_same_grids_in_float32(software, hardware, plan.pairs, what="blocks and quads")
