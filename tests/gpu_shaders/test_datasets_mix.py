"""Datasets mix by their own optical depths (issue 30): two overlapping datasets with
different unit lengths, kernels, fields and transfer functions, rendered together
(gpu_shaders.render.render_datasets) against the continuous reference of the two
(reference.continuous.continuous_datasets: its own ray steps, each dataset's own kernel,
table and unit length, mixed per step: tau = sum tau_d, colour weighted by tau_d).

test_gpu_datasets.py gives its two datasets the same unit length, so a colour weight
that used one dataset's (or a common) 1 / unit_length for both would pass there. Here
the lengths are 10x apart (0.3 and 3.0): such a weight scales each dataset's colour by
the ratio of the lengths (the colour is sum(w_d c_d) / sum(dtau_d) per slice) and tilts
the mix where both are, and the test sees it on both shader paths (pre-integrated and
midpoint). Gas (opaque core) and dust (semi-transparent) overlap on screen and in depth;
h is 1 to 2 pixels, 800 particles, 32 x 24 pixels.
"""
from dataclasses import replace

import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.render import Dataset, render, render_datasets
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference.continuous import continuous_datasets
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction
from sph_volume_render.sph_volume.frustum.camera import Camera

W, H = 32, 24
REF_TOL = 5e-5
DUST_TOP = 100.0
CAMERA = Camera.look_at((0.3, -4.0, 0.6), (0.0, 0.0, 0.0), fov_y=np.radians(40), near=1e-3,
                        far=1e3)
GAS_CENTRE, DUST_CENTRE = np.array([-0.2, 0.1, 0.0]), np.array([0.2, -0.1, 0.05])


def blob(seed, n, centre, sigma, h_range):
    """n positions, Gaussian about centre, and h uniform in h_range."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * sigma + centre, rng.uniform(*h_range, n)


@pytest.fixture(scope="module")
def layers():
    """Gas: density (the SPH sum peaks near 2), cubic spline, log fire table over
    [0.02, 2], unit length 0.3. Dust: temperature (its SPH sum peaks near 400), Wendland
    C2, linear ocean table over [0, DUST_TOP], unit length 3.0."""
    pos, h = blob(1, 400, GAS_CENTRE, 0.3, (0.12, 0.2))
    gas = Particles(pos, h, np.full(len(h), 2e-3), np.full(len(h), 1.0))
    pos, h = blob(2, 400, DUST_CENTRE, 0.4, (0.15, 0.25))
    temperature = 1000.0 * np.exp(-np.sum((pos - DUST_CENTRE) ** 2, axis=1) / 0.5)
    dust = Particles(pos, h, np.full(len(h), 1e-3), np.full(len(h), 1.0),
                     {"temperature": temperature})
    fire = TransferFunction.preset("fire", 0.02, 2.0, "log", unit_length=0.3)
    ocean = TransferFunction.preset("ocean", 0.0, DUST_TOP, "linear", unit_length=3.0)
    return [Dataset(gas, RenderSettings(**dict(EXACT, transfer=fire)), name="gas"),
            Dataset(dust, RenderSettings(**dict(EXACT, transfer=ocean, field="temperature",
                                                kernel="wendland_c2")), name="dust")]


def rgb_errors(rgba, ref):
    """(RMS, max) of the RGB difference over the reference's RGB peak."""
    d = rgba[..., :3] - ref.rgba[..., :3]
    peak = np.abs(ref.rgba[..., :3]).max()
    assert peak > 0.1
    return float(np.sqrt(np.mean(d ** 2)) / peak), float(np.abs(d).max() / peak)


@pytest.fixture(scope="module")
def reference(layers):
    """The continuous image of the two (the camera's near/far fitted by a render)."""
    fitted = render_datasets(layers, CAMERA, W, H).camera
    ref, _, conv = continuous_datasets(layers, fitted, W, H, tol=REF_TOL)
    assert conv.converged, conv.summary()
    return ref, fitted


def with_preintegration(layers, on):
    return [replace(l, settings=replace(l.settings, preintegrate=on)) for l in layers]


def test_the_scene_mixes_two_visible_datasets(layers, reference):
    """Each dataset alone is visible (measured: gas alpha up to 0.98, dust up to 0.56),
    65 pixels see both (alpha > 0.05 alone each), and the unit lengths decide the
    picture: the reference with the dust's unit length set to the gas's (0.3) is 0.12
    RMS (0.69 max) of the peak away from this one, 150x to 370x the GPU's RMS errors."""
    ref, fitted = reference
    alone = [render(l.particles, CAMERA, W, H, l.settings).image.rgba[..., 3] for l in layers]
    assert alone[0].max() > 0.9 and alone[1].max() > 0.4
    assert ((alone[0] > 0.05) & (alone[1] > 0.05)).sum() >= 40
    dust = layers[1].settings
    same_length = [layers[0], replace(layers[1], settings=replace(
        dust, transfer=replace(dust.transfer, unit_length=0.3)))]
    other, _, conv = continuous_datasets(same_length, fitted, W, H, tol=REF_TOL)
    assert conv.converged, conv.summary()
    assert rgb_errors(other.rgba, ref)[0] > 0.05


#: (RMS, max) bounds of the RGB error over the reference's RGB peak, and of alpha's
#: largest error, 3x the measured (llvmpipe): pre-integrated 3.3e-4, 2.7e-3 and 1.5e-3;
#: midpoint rule (the table at each slice's value) 8.5e-4, 9.1e-3 and 5.6e-3. The error
#: is the slices' discretisation in depth (the reference is converged to REF_TOL, an
#: order below); a colour weight with the first dataset's unit length for both, or none,
#: is measured 0.18 to 0.91 RMS (1.1 to 4.8 max).
BOUNDS = {True: (1e-3, 8e-3, 4.5e-3), False: (2.5e-3, 3e-2, 1.7e-2)}


@pytest.mark.parametrize("preintegrate", [True, False], ids=["preintegrated", "midpoint"])
def test_two_datasets_with_their_own_unit_lengths_match_the_reference(layers, reference,
                                                                      preintegrate):
    """Both shader paths mix the datasets: add_linear_segment (pre-integrated) and the
    per-slice loop (midpoint), each with every dataset's own 1 / unit_length."""
    ref, _ = reference
    res = render_datasets(with_preintegration(layers, preintegrate), CAMERA, W, H)
    assert [d.transfer.unit_length for d in res.datasets] == [0.3, 3.0]
    assert [d.settings.kernel for d in res.datasets] == ["cubic_spline", "wendland_c2"]
    rms, worst = rgb_errors(res.image.rgba, ref)
    alpha = float(np.abs(res.image.rgba[..., 3] - ref.rgba[..., 3]).max())
    rms_bound, max_bound, alpha_bound = BOUNDS[preintegrate]
    assert rms <= rms_bound and worst <= max_bound, (rms, worst)
    assert alpha <= alpha_bound    # (the optical depths alone: each 1 / unit_length there)
