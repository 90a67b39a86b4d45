"""Pixel masses computed once per particle into the frame's atlas
(gpu_shaders/resample/pixel_tiles_plan.py) give the grid that computing them in every pair's
fragments gives.

The two paths share the pixel-mass GLSL and the boxes (from the CPU in float64), not the
way a texel finds its particle and pixel: comparing the grids checks the atlas's slots and
tiles. That the boxes hold every pixel with mass, and the accuracy of the pixel masses
themselves, is tests/gpu_shaders/resample/test_gpu_footprint.py's (the image holds the mass
to 4e-6)."""
import dataclasses

import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.resample import resampler as resample
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.gpu_shaders.resample import pixel_tiles_plan as pixel_tiles
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume_render.sph_volume.settings import RenderSettings

W, H = 40, 30
#: Relative to the grid's peak. The paths compute the same float32 values in different
#: passes: measured 0 on llvmpipe and lavapipe; a GPU may fuse multiply-adds differently
#: in the two (a few ulp).
AGREE = 1e-5


def cloud(n=400, seed=3):
    """Particles of 0.05-1.8 px across the whole view, some half outside its edges."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(4.0, 12.0, n)
    half = np.tan(np.radians(15.0)) * depth
    x = rng.uniform(-1.05, 1.05, n) * half * W / H
    z = rng.uniform(-1.05, 1.05, n) * half
    pixel = 2.0 * half / H
    h = rng.uniform(0.05, 1.8, n) * pixel
    positions = np.column_stack([x, depth, z])
    return Particles(positions, h, np.ones(n), np.full(n, 2.0), {})


def grid_of(particles, camera, footprint, atlas, monkeypatch):
    monkeypatch.setattr(resample, "ATLAS_PIXEL_MASSES", atlas)
    settings = RenderSettings(footprint=footprint, lod_threshold=0.0,
                              occlusion_transmittance=0.0, terminate_transmittance=0.0)
    return render(particles, camera, W, H, settings, keep_grid=True).read_grid()


CAMERAS = {"pinhole": Camera.look_at((0, 0, 0), (0, 1, 0), fov_y=np.radians(30.0),
                                     near=1.0, far=20.0),
           "orthographic": dataclasses.replace(
               Camera.look_at((0, 0, 0), (0, 1, 0), fov_y=np.radians(30.0), near=1.0,
                              far=20.0), ortho_height=6.0)}


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("footprint", ["area", "average"])
def test_the_atlas_gives_the_grid_of_per_fragment_pixel_masses(camera, footprint, monkeypatch):
    particles = cloud()
    tiled = grid_of(particles, CAMERAS[camera], footprint, True, monkeypatch)
    inline = grid_of(particles, CAMERAS[camera], footprint, False, monkeypatch)
    peak = np.abs(inline).max()
    assert peak > 0
    assert np.abs(tiled - inline).max() <= AGREE * peak


def test_too_many_texels_fall_back_to_per_fragment_pixel_masses(monkeypatch):
    """Above MAX_TEXELS there is no atlas, and the frame is the same."""
    particles, camera = cloud(), CAMERAS["pinhole"]
    tiled = grid_of(particles, camera, "area", True, monkeypatch)
    monkeypatch.setattr(pixel_tiles, "MAX_TEXELS", 16)
    fallback = grid_of(particles, camera, "area", True, monkeypatch)
    assert np.abs(tiled - fallback).max() <= AGREE * np.abs(tiled).max()


def test_the_layout_gives_every_particle_its_own_tile():
    view = np.array([[0.0, 0.0, 5.0, 0.01], [0.3, -0.2, 6.0, 0.02], [1.0, 1.0, 5.0, 0.5]])
    share = np.array([1.0, 0.5, 0.0], np.float32)   # the third draws no pixel masses

    grid = PerspectiveGrid(100, 100, 10, 1.0, 1.0, 1.0, 10.0)   # a pixel: 0.02 x depth wide
    boxes = pixel_tiles.pixel_boxes(view, share, grid, 2.0, 0.51)
    assert list(boxes.particles) == [0, 1]
    # particle 0: support radius 0.02 = 0.2 px about x = 50 -> pixels 49..50 with margin
    assert list(boxes.first[0]) == [49, 49] and list(boxes.extent[0]) == [2, 2]
    layout = pixel_tiles.tile_layout(boxes)
    assert len({tuple(t) for t in layout.atlas}) == 2
    rows = boxes.rows(3)
    assert np.all(rows[2] == 0) and list(rows[0]) == [49, 49, 2, 2]
    assert np.all(layout.rows(3)[2] == 0)


def test_tiles_of_mixed_sizes_share_the_atlas_without_overlap():
    """Boxes of 1-7 px, 5 000 of them: each tile is its box's longer side square, inside
    the atlas and its band, no texel in two tiles, and the atlas holds little more than
    the tiles themselves (measured 1.056x their texels; the widest box's square for all
    would be 4x as many)."""
    rng = np.random.default_rng(8)
    extent = rng.choice([1, 2, 3, 7], size=(5000, 2), p=[0.3, 0.5, 0.15, 0.05])
    boxes = pixel_tiles.PixelBoxes(np.arange(5000) * 2, np.zeros((5000, 2), np.int64),
                                   extent)
    layout = pixel_tiles.tile_layout(boxes)
    width, height = layout.atlas_res
    owner = np.full((height, width), -1)
    side = extent.max(axis=1)
    for i, ((x, y), k) in enumerate(zip(layout.atlas, side)):
        assert 0 <= x and x + k <= width and 0 <= y and y + k <= height
        assert np.all(owner[y:y + k, x:x + k] == -1), f"tile {i} overlaps another"
        owner[y:y + k, x:x + k] = i
    for band in layout.bands:   # its slots' tiles lie in its rows and have its size
        mine = layout.slots[band.first_slot:band.first_slot + band.count]
        assert np.all(side[mine] == band.size) and band.height % 4 == 0
        assert np.all(layout.atlas[mine, 1] >= band.first_row)
        assert np.all(layout.atlas[mine, 1] + band.size <= band.first_row + band.height)
    assert sum(b.count for b in layout.bands) == 5000
    tiles = int(np.sum(side ** 2))
    assert width * height <= 1.1 * tiles < 0.3 * 5000 * 7 ** 2
