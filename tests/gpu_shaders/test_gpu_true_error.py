"""The true error on real files: GPU images against the continuous reference
(sph_volume.reference.continuous: emission and absorption along each pixel-centre ray through
the exact float64 SPH field, its own steps, converged), never against the render grid.

RGB error over the reference's RGB peak, RMS and max. Bounds are the measured errors
(llvmpipe and lavapipe, 96x72) times about 2-4; the measured values are in each test.
"""
import numpy as np
import pytest

from tests.gpu_helpers import (bpy, linear_extinction_table,  # noqa: F401  (bpy: GPU context)
                               reference_errors)
from tests.shared_data import shared_data

from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings, data_extent
from sph_volume_render.sph_volume.transfer import TransferFunction

W, H = 96, 72


def view_camera(p, direction, up, margin):
    c = p.positions.mean(axis=0)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    dist = margin * 0.5 * data_extent(p) / np.sin(np.radians(20.0))
    return Camera.look_at(c + dist * d, c, up=up, fov_y=np.radians(40.0), near=dist * 0.01,
                          far=dist * 10)


@pytest.fixture(scope="module")
def dam():
    """The SPlisHSPlasH frame, seen from far enough that h is half a voxel (the fluid
    case of the issue), and its transfer function (linear in density, fire colours)."""
    import sph_volume_render.sph_volume.io as io
    p = io.read(shared_data("splishsplash/dam_break_frame_9_6859_particles.bgeo"))
    tf = TransferFunction.preset("fire", 100.0, 1100.0, "linear", data_extent(p) / 3)
    return p, view_camera(p, (0.9, 0.9, 2.2), (0, 1, 0), margin=3.0), tf


@pytest.fixture(scope="module")
def phantom():
    """The Phantom snapshot (h about one voxel at 96x72), log density."""
    import sph_volume_render.sph_volume.io as io
    p = io.read(shared_data("phantom/adiabatic_00000.h5"))
    tf = TransferFunction.preset("fire", float(np.quantile(p.density, 0.01)),
                                 float(p.density.max()), "log", data_extent(p) / 10)
    return p, view_camera(p, (0.6, -1.0, 0.5), (0, 0, 1), margin=0.8), tf


def errors(particles, camera, settings, window=None):
    """(RMS, max) of the GPU image against the continuous reference, over its RGB peak."""
    return reference_errors(particles, camera, settings, W, H, window)[:2]


def cubic_slices(res):
    """The slice count of cubic voxels (depth_scale 1) for the render's fitted camera."""
    return PerspectiveGrid.from_camera(res.camera, W, H, 1.0, None).res_z


#: RMS and max bounds per footprint: "average" (the default) and point sampling.
FLUID_BOUNDS = {"average": (5e-4, 1e-2), "point": (1.5e-4, 5e-3)}
SNAPSHOT_BOUNDS = {"average": (2e-3, 1e-2), "point": (1e-3, 5e-3)}


def footprint_settings(footprint, mode):
    """The defaults (with ``footprint``) or exact mode."""
    return dict({} if mode == "defaults" else EXACT, footprint=footprint)


@pytest.mark.parametrize("footprint", FLUID_BOUNDS)
@pytest.mark.parametrize("mode", ["defaults", "exact"])
def test_a_fluid_frame_with_half_voxel_particles(dam, mode, footprint):
    """The issue's goals, 1e-2 RMS / 5e-2 max (defaults) and 2e-3 / 1e-2 (exact), met by
    the automatic depth scale: 4 slices across the support radius (frame_budget.
    needed_depth_scale), 3.9x the cubic grid's slices here. Measured the same in both modes
    (nothing here is culled, merged or terminated): point sampling 3.7e-5 RMS, 1.4e-3
    max, bounds 1.5e-4 and 5e-3; voxel averages (the default) 2.3e-4 / 5.2e-3, bounds
    5e-4 and the issue's 1e-2 (averaging the field over a slice before the transfer
    function's colour ramp is further from these pixel-centre rays than sampling it).
    With point sampling, cubic voxels give 2.4e-3 / 7.6e-2 (their slice centres sample a
    kernel of half a voxel twice along the ray), which the last check keeps visible."""
    p, camera, tf = dam
    kw = footprint_settings(footprint, mode)
    rms, worst, res, _ = reference_errors(p, camera, RenderSettings(transfer=tf, **kw), W, H)
    assert rms <= FLUID_BOUNDS[footprint][0] and worst <= FLUID_BOUNDS[footprint][1]
    assert res.grid.res_z >= 3 * cubic_slices(res)
    if footprint == "point":
        cubic = RenderSettings(transfer=tf, **dict(kw, depth_scale=1.0))
        _, cubic_worst = errors(p, camera, cubic)
        assert cubic_worst > 5 * worst


@pytest.mark.parametrize("footprint", SNAPSHOT_BOUNDS)
@pytest.mark.parametrize("mode", ["defaults", "exact"])
def test_an_astrophysics_snapshot(phantom, mode, footprint):
    """Central 32x24 window, log density, the automatic depth scale (slices 0.46 of a
    voxel deep, 2.2x the cubic grid's). Measured the same in both modes: point sampling
    2.8e-4 RMS, 1.9e-3 max (cubic voxels gave 1.7e-3 / 7.6e-3), bounds 1e-3 and 5e-3;
    voxel averages (the default) 8.0e-4 / 5.2e-3, bounds the issue's 2e-3 / 1e-2 for
    exact mode."""
    p, camera, tf = phantom
    kw = footprint_settings(footprint, mode)
    rms, worst = errors(p, camera, RenderSettings(transfer=tf, **kw), window=(32, 24, 64, 48))
    assert rms <= SNAPSHOT_BOUNDS[footprint][0] and worst <= SNAPSHOT_BOUNDS[footprint][1]


def test_voxel_averaging_is_exact_under_a_linear_transfer_function(phantom):
    """With extinction and colour linear in the field (no clamp: the range starts at 0) a
    slice's optical depth is linear in the field, so averaging it over the slice along
    each pixel's ray is exact up to the ray rule's quadrature (3-node Gauss on these
    slices, 0.5 h deep): measured 2.6e-6 RMS, 5.6e-6 max on the Phantom window (1.5e-6 /
    4.9e-6 with the float64 table it replaced), where point sampling (on the automatic
    slices) is 5.7e-6 / 2.8e-5 ("area" would show the box-filtered picture under 2 px,
    which the pixel-centre reference does not). Under the log table above, averaging
    before the table costs instead: 8.0e-4 RMS vs 2.7e-4 (why point is the default; docs
    in sph_volume/settings.py)."""
    p, camera, tf = phantom
    linear = TransferFunction(linear_extinction_table(), 0.0, 3.0 * float(p.density.max()),
                              "linear", tf.unit_length / 20)
    window = (32, 24, 64, 48)
    avg = errors(p, camera, RenderSettings(transfer=linear, footprint="average", **EXACT), window)
    point = errors(p, camera, RenderSettings(transfer=linear, footprint="point", **EXACT), window)
    assert avg[0] <= 5e-6 and avg[1] <= 1.5e-5
    assert avg[0] < point[0] / 1.8 and avg[1] < point[1] / 3.0
