"""Our slices and projections against sarracen's (ttricco/sarracen, the SPH analysis
package), on a real Phantom snapshot (the shared adiabatic shock tube, 16 416 particles).

Same particles (x, y, z, h, m, rho from this project's reader; sarracen's cubic spline,
whose h is Phantom's, support 2h, as ours), same grid: sarracen puts pixel i's centre at
xmin + (i + 0.5) (xmax - xmin) / x_pixels and returns [y, x], which is our origin =
(xmin, ymin, z), axis_u = (xmax - xmin) x, axis_v = (ymax - ymin) y, shape (y_pixels,
x_pixels). The issue asks for agreement to 1e-3 of the peak; measured (max |ours -
sarracen| / max |sarracen|, the same with sarracen 1.4.1 on bpy 5.3's numpy 2 and 1.3.1 on
bpy 4.5's numpy 1.26):

* cross-section of density (z = 0.013, 128 x 280 pixels): 1.8e-15; of u,
  Shepard-normalised: 1.0e-15 (the same float64 sum);
* column density (sarracen's default: its column kernel tabulated from a 1000-point
  trapezoid rule and read linearly, so its own error): 1.5e-6 at 128 x 280 and 1.3e-6 at
  18 x 40;
* u, density-weighted along the line: 2.6e-7;
* exact pixel averages (sarracen's exact=True, the surface integrals of Petkova et al.
  2018): 3.1e-6 at 64 x 140 (h ~ 2.8 pixels) and 8.8e-8 at 18 x 40 (h ~ 0.8 pixel). One
  particle alone at 64 x 140: sarracen's pixels hold 1 - 1.1e-6 of its mass, ours
  1 - 1e-15, which is where the 3.1e-6 comes from.
"""
import numpy as np
import pytest

from sph_volume.io import read
from sph_volume.views import cross_section, projection
from tests.shared_data import missing, shared_data

XLIM, YLIM = (-0.4, 0.3), (-0.16, 0.16)
Z_SLICE = 0.013
TOLERANCE = 1e-3    # of the peak: the requirement


def sarracen_module():
    try:
        import sarracen
    except ImportError as err:
        missing(f"sarracen is not installed ({err}); it is pinned in "
                "tools/requirements-py311.txt and tools/requirements-py313.txt")
    return sarracen


@pytest.fixture(scope="module")
def data():
    return load()


def load():
    """(our Particles, sarracen's SarracenDataFrame of the same arrays)."""
    sarracen = sarracen_module()
    import pandas as pd
    from sarracen.kernels import CubicSplineKernel
    p = read(shared_data("phantom/adiabatic_00000.h5"))
    x, y, z = p.positions.T
    sdf = sarracen.SarracenDataFrame(
        pd.DataFrame({"x": x, "y": y, "z": z, "h": p.smoothing_length, "m": p.mass,
                      "rho": p.density, "u": p.scalar("u")}),
        params={"hfact": float(p.attributes["hfact"])})
    sdf.kernel = CubicSplineKernel()
    sdf.backend = "cpu"
    return p, sdf


def ours_plane(shape, z=0.0):
    rows, cols = shape
    return ([XLIM[0], YLIM[0], z], [XLIM[1] - XLIM[0], 0, 0], [0, YLIM[1] - YLIM[0], 0],
            (rows, cols))


def theirs(shape):
    return dict(x_pixels=shape[1], y_pixels=shape[0], xlim=XLIM, ylim=YLIM)


def agreement(ours, reference):
    assert ours.shape == reference.shape
    return np.abs(ours - reference).max() / np.abs(reference).max()


def test_sdf_is_ours(data):
    p, sdf = data
    assert sdf.mcol == "m" and sdf.rhocol == "rho" and sdf.hcol == "h"
    assert np.array_equal(sdf["rho"].to_numpy(), p.density)


def test_cross_section_agrees_with_sarracen(data):
    from sarracen.interpolate import interpolate_3d_cross
    p, sdf = data
    shape = (128, 280)
    ref = interpolate_3d_cross(sdf, "rho", z_slice=Z_SLICE, normalize=False, **theirs(shape))
    ours = cross_section(p, *ours_plane(shape, Z_SLICE))
    assert np.count_nonzero(ref) > 0.5 * ref.size
    assert agreement(ours, ref) <= 1e-12      # the same float64 sum: far inside 1e-3
    ref = interpolate_3d_cross(sdf, "u", z_slice=Z_SLICE, normalize=True, **theirs(shape))
    ours = cross_section(p, *ours_plane(shape, Z_SLICE), field="u", normalise=True)
    assert agreement(ours, ref) <= 1e-12


@pytest.mark.parametrize("shape", [(128, 280), (18, 40)])
def test_projection_agrees_with_sarracen(data, shape):
    from sarracen.interpolate import interpolate_3d_proj
    p, sdf = data
    ref = interpolate_3d_proj(sdf, "rho", normalize=False, dens_weight=False, **theirs(shape))
    ours = projection(p, *ours_plane(shape))
    assert agreement(ours, ref) <= TOLERANCE
    assert agreement(ours, ref) <= 1e-5       # sarracen's tabulated column: 1.5e-6


def test_weighted_projection_agrees_with_sarracen(data):
    from sarracen.interpolate import interpolate_3d_proj
    p, sdf = data
    shape = (128, 280)
    ref = interpolate_3d_proj(sdf, "u", normalize=True, dens_weight=True, **theirs(shape))
    ours = projection(p, *ours_plane(shape), field="u", weighted=True)
    assert agreement(ours, ref) <= TOLERANCE
    assert agreement(ours, ref) <= 1e-5       # measured 2.6e-7


@pytest.mark.parametrize("shape", [(64, 140), (18, 40)])
def test_exact_projection_agrees_with_sarracen_exact(data, shape):
    from sarracen.interpolate import interpolate_3d_proj
    p, sdf = data
    ref = interpolate_3d_proj(sdf, "rho", normalize=False, dens_weight=False, exact=True,
                              **theirs(shape))
    ours = projection(p, *ours_plane(shape), exact=True)
    assert agreement(ours, ref) <= TOLERANCE
    # sarracen's exact mode drops part of a particle's outer pixels at h ~ 3 pixels (one
    # particle: 1.1e-6 of its mass; ours keeps it to 1e-15), hence not 1e-9
    assert agreement(ours, ref) <= 1e-5
