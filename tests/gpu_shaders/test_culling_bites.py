"""Occlusion culling on a scene where it does most of the work (issue 30): the bound of
gpu_shaders/culling/occlusion.py must hold where most pairs are culled, and a particle
straddling the edge of the opaque region must keep its visible part.

The scene: an opaque wall of dense particles over the left three quarters of the view,
3000 particles behind it (most of them hidden), and one large bright particle behind the
wall whose screen circle straddles the wall's edge: its centre 8.5 pixels inside the
opaque region, its support showing in the 3 columns beyond it. A small slab budget (2
slices per slab, 54 slabs) gives the cull steps between slabs room to act: measured,
about 70% of the particles and 78-80% of the pairs are culled.

Two bounds, both from occlusion.py's argument:
- a culled particle's circle lies only over pixels whose T was already below the threshold
  when it was culled; behind them it can add at most T x its own emission (<= the table's
  largest RGB, 1 for "fire") to the colour and at most T to the alpha: the whole image
  changes by at most threshold x that peak (plus float32 rounding);
- a pixel whose final T is at or above the threshold never was opaque at a cull step (T
  only falls), so no culled particle's circle reaches it: those pixels composite the same
  pairs through the same shaders, equal to float32 rounding (measured bit-identical on
  llvmpipe). The straddling particle's visible part lies there.
"""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)
from tests.gpu_helpers import assert_same_in_float32, image_roundings

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction
from sph_volume_render.sph_volume.frustum.camera import Camera

W, H = 64, 48
#: 2 slices per slab (the rest of the budget is the pre-integration ghosts)
BUDGET_MB = 4 * W * H * 8 / 2 ** 20
#: float32 rounding of one pixel's composite, for the whole-image bound's slack
ROUNDING = 2e-5

CAMERA = Camera.look_at((0.0, -4.0, 0.0), (0.0, 0.0, 0.0), fov_y=np.radians(45), near=1e-3,
                        far=1e3)
TAN_Y = np.tan(np.radians(22.5))
TAN_X = TAN_Y * W / H
#: the bright particle: view depth, smoothing length, its centre's pixel column
BRIGHT_DEPTH, BRIGHT_H, BRIGHT_COLUMN = 4.5, 0.46, 39.5
#: the first pixel column the wall (and the cloud) leave open: T >= 1e-2 from there on
EDGE = 48
N_BEHIND = 3000
PIXELS_PER_UNIT = 0.5 * H / TAN_Y     # image-plane units to pixels


@pytest.fixture(scope="module")
def scene():
    """(particles with the bright one last, particles without it, the transfer function)."""
    spacing = 0.1
    x, z = np.meshgrid(np.arange(-3.0, 0.5 + 1e-9, spacing) + 0.03,
                       np.arange(-2.0, 2.0 + 1e-9, spacing))
    wall = np.column_stack([x.ravel(), np.full(x.size, -1.5), z.ravel()])   # depth 2.5
    n_wall = len(wall)
    rng = np.random.default_rng(3)
    behind = np.column_stack([rng.uniform(-2.0, 1.4, N_BEHIND), rng.uniform(0.0, 1.5, N_BEHIND),
                              rng.uniform(-1.2, 1.2, N_BEHIND)])           # depths 4 to 5.5
    h_behind = rng.uniform(0.08, 0.16, N_BEHIND)
    x_bright = (2.0 * BRIGHT_COLUMN / W - 1.0) * TAN_X * BRIGHT_DEPTH
    bright = np.array([[x_bright, BRIGHT_DEPTH - 4.0, 0.0]])
    rho = 10.0
    pos = np.vstack([wall, behind, bright])
    h = np.concatenate([np.full(n_wall, 0.1), h_behind, [BRIGHT_H]])
    dens = np.concatenate([np.full(n_wall, 100 * rho), np.full(N_BEHIND, rho), [rho]])
    # the wall's column ~ 100 rho (far over the table's top: opaque); the cloud's field
    # about 0.06 rho per particle overlapping; the bright one's 300 at its centre (cubic
    # spline: W(0) = 1 / (pi h^3)), 42 at 0.6 of its support (the table's top is 30)
    m = np.concatenate([np.full(n_wall, 100 * rho * spacing ** 2), 0.2 * rho * h_behind ** 3,
                        [300 * np.pi * BRIGHT_H ** 3]])
    with_bright = Particles(pos, h, m, dens)
    without = Particles(pos[:-1], h[:-1], m[:-1], dens[:-1])
    tf = TransferFunction.preset("fire", 0.3, 30.0, "log", unit_length=0.05)
    return with_bright, without, tf


def settings(tf, threshold):
    return RenderSettings(**dict(EXACT, transfer=tf, memory_budget_mb=BUDGET_MB,
                                 occlusion_transmittance=threshold))


@pytest.fixture(scope="module")
def unculled(scene):
    particles, without, tf = scene
    return render(particles, CAMERA, W, H, settings(tf, 0.0)), \
        render(without, CAMERA, W, H, settings(tf, 0.0))


def bright_visible_part(exact, without, threshold):
    """Pixels within the bright particle's projected support, not opaque in the unculled
    render (T >= threshold), where it adds at least 0.05 to some channel."""
    rows, cols = np.mgrid[0:H, 0:W] + 0.5
    radius = 2.0 * BRIGHT_H / BRIGHT_DEPTH * PIXELS_PER_UNIT     # projected support
    inside = (cols - BRIGHT_COLUMN) ** 2 + (rows - 0.5 * H) ** 2 <= radius ** 2
    adds = np.abs(exact.image.rgba - without.image.rgba).max(axis=-1) >= 0.05
    return inside & adds & (exact.image.transmittance >= threshold)


def test_the_scene_is_what_the_tests_need(scene, unculled):
    """The wall is opaque over columns 0 to EDGE - 1 on every row; the bright particle's
    centre is behind it, 8.5 pixels from the edge, and its support reaches past the edge,
    where it shows.

    Where it sits against the occlusion test (occluded(): the 2 x 2 texels nearest the
    centre at the mip level whose texel is at least the circle's diameter): its
    conservative screen radius (screen_circles' R d / (z (z - R)), computed here) is
    between 8 and 16 pixels, so it is tested at 32-pixel texels, whose 2 x 2 block
    around column 39.5 spans the whole width: never culled. With the radius halved it
    would be tested at 16-pixel texels, columns 16 to 47, all opaque; with no radius at
    the 4-pixel tiles, columns 36 to 43: culled either way, its visible part lost."""
    particles, _, _ = scene
    exact, without = unculled
    T = without.image.transmittance         # the wall and the cloud
    # measured: 75% of the pixels opaque at 1e-3 and at 1e-2, columns 0 to 47 on every row
    for threshold in (1e-3, 1e-2):
        assert np.all((T < threshold).sum(axis=1) == EDGE)
        assert np.all(T[:, :EDGE] < threshold) and np.all(T[:, EDGE] >= threshold)
    view = CAMERA.to_view(particles.positions[-1:])[0]
    z, d, R = view[2], np.linalg.norm(view), 2.0 * BRIGHT_H
    radius = R * d / (z * (z - R)) * PIXELS_PER_UNIT
    # measured: 15.0 pixels
    assert 8.0 < radius <= 16.0 and abs(z - BRIGHT_DEPTH) < 1e-9
    assert exact.stats["slabs"] > 20 and exact.stats["slab_slices"] <= 4
    visible = bright_visible_part(exact, without, 1e-3)
    cols = np.flatnonzero(visible.any(axis=0))
    # measured: 27 pixels (columns 48 to 50), the bright particle adds up to 0.66 there
    assert visible.sum() >= 20 and cols.min() >= EDGE
    assert np.abs(exact.image.rgba - without.image.rgba)[visible].max() > 0.5


@pytest.mark.parametrize("threshold", [1e-3, 1e-2])
def test_culling_most_pairs_keeps_the_image_within_its_threshold(scene, unculled, threshold):
    particles, _, tf = scene
    exact, exact_without = unculled
    culled = render(particles, CAMERA, W, H, settings(tf, threshold))
    s, s0 = culled.stats, exact.stats
    # measured: 3114 of the 4476 particles culled at both thresholds (those behind the
    # wall, and wall particles whose circles turned opaque before their last slices),
    # 21764 (1e-3) and 19764 (1e-2) of 96874 pairs drawn: 78% and 80% culled
    assert s0["particles_culled"] == 0 and s0["cull_steps"] == 0
    assert s["particles_culled"] > 0.6 * len(particles)
    assert s["pairs_drawn"] < 0.3 * s0["pairs_drawn"]
    assert s["slabs_rendered"] == s["slabs"]    # (the right quarter is never opaque)

    # pixels never opaque (the unculled T at or above the threshold): nothing culled
    # reaches them, equal to float32 rounding (measured bit-identical) ...
    never = exact.image.transmittance >= threshold
    assert never.mean() > 0.2
    assert_same_in_float32(culled.image.rgba[never], exact.image.rgba[never],
                           image_roundings(exact.grid), what="pixels never opaque")
    # ... the bright particle's visible part among them (culled, it would lose up to 0.66)
    visible = bright_visible_part(exact, exact_without, threshold)
    assert visible.sum() >= 20
    assert_same_in_float32(culled.image.rgba[visible], exact.image.rgba[visible],
                           image_roundings(exact.grid), what="the straddling particle")

    # the whole image: threshold x the table's largest emission, + rounding; measured
    # 2.8e-4 (1e-3) and 2.0e-3 (1e-2), 3.6x and 4.9x under it
    peak = float(tf.lut[:, :3].max())
    assert np.abs(culled.image.rgba - exact.image.rgba).max() <= threshold * peak + ROUNDING
    assert np.abs(culled.image.transmittance - exact.image.transmittance).max() <= \
        threshold + ROUNDING
