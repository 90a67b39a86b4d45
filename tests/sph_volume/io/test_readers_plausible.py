"""Absurd finite values (sph_volume/io/plausible.py): cases measured over mutated real files
that used to read silently -- positions near the float32 maximum in a fluid frame a few
units wide, one smoothing length of 1e-20 among values of 0.15 (an implied density of
1e57), one mass 4e9 x every other -- each give one warning line that names the file, the
field as the file calls it, the count and the first index; the real files give none."""
from __future__ import annotations

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume import Particles
from sph_volume.io import read, write_npz
from tests.sph_volume.io.test_readers import write_phantom
from tests.sph_volume.io.test_readers_formats import write_bgeo

PHANTOM = "phantom/adiabatic_00000.h5"
BGEO = "splishsplash/dam_break_frame_9_6859_particles.bgeo"
VTK = "splishsplash/double_dam_break_frame_01_4732_particles.vtk"
VTU = "splishsplash/fluid_250_particles.vtu"


def the_warning(path, field, count, first, **options):
    """The read's only warning: one printable line naming the file, the field, the count
    and the first index."""
    w = read(path, **options).attributes.get("warnings", [])
    assert len(w) == 1, w
    w = w[0]
    assert "\n" not in w and w.isprintable() and len(w) <= 300, w
    assert w.startswith(f"{path} [{field}]: {count} "), w
    assert f"first at index {first}:" in w, w
    return w


@pytest.mark.parametrize("value", [1e37, 3e38])
def test_positions_near_the_float32_maximum_in_a_fluid_frame(tmp_path, value):
    """The dam-break frame (1.6 x 0.65 x 1.4 units) with three particles' y set near the
    float32 maximum, written as the bgeo float32 it came from."""
    q = read(shared_data(BGEO))
    x = q.positions.astype(np.float32)
    x[[100, 2000, 5000], 1] = value
    p = tmp_path / "far.bgeo"
    write_bgeo(p, x, q.density, np.zeros_like(x))
    w = the_warning(p, "P", 3, 100)
    assert "particle(s) lie more than 1e+06 x the data's extent" in w


def test_one_tiny_smoothing_length(tmp_path):
    """h = 1e-20 at two particles among values of 0.15 in a Phantom dump: one warning for
    particles/h, none more for the density it implies (1e57 beside 300)."""
    h = np.full(200, 0.15)
    h[[7, 150]] = 1e-20
    xyz = np.random.default_rng(3).uniform(-2.0, 2.0, (200, 3))
    p = tmp_path / "tiny_h.h5"
    write_phantom(p, n=200, h=h, xyz=xyz)
    assert read(p).density.max() > 1e56                  # the implied density, unchanged
    w = the_warning(p, "particles/h", 2, 7)
    assert "1e-20" in w and "median 0.15" in w


def test_one_mass_4e9_times_every_other(tmp_path):
    """The real Phantom gas with two masses multiplied by 2^32 (a flipped bit of a float32's
    exponent: 4.3e9), written with write_npz."""
    q = read(shared_data(PHANTOM))
    m = q.mass.copy()
    m[[10, 12345]] *= 2.0 ** 32
    p = tmp_path / "heavy.npz"
    write_npz(p, Particles(q.positions, q.smoothing_length, m, q.density, {}))
    w = the_warning(p, "mass", 2, 10)
    assert "median 2.7e-06" in w


def test_a_stored_density_off_by_1e30(tmp_path):
    """A stored density 1e30 x the others (h and mass fine) is a warning on its own."""
    q = read(shared_data(PHANTOM))
    rho = q.density.copy()
    rho[99] *= 1e30
    p = tmp_path / "dense.npz"
    write_npz(p, Particles(q.positions, q.smoothing_length, q.mass, rho, {}))
    the_warning(p, "density", 1, 99)


def test_multi_mass_data_inside_the_spread_reads_without_a_warning(tmp_path):
    """Real spreads stay quiet: masses of five zoom levels (factors of 8, 4096 end to end)
    and h spread 1e4 either way of its median (densities about 1e12 either way of theirs),
    well inside plausible.SPREAD (1e6; 1e18 for the density)."""
    rng = np.random.default_rng(4)
    n = 1000
    x = rng.uniform(0.0, 1.0, (n, 3))
    m = 8.0 ** rng.integers(0, 5, n)
    h = 0.01 * 10.0 ** rng.uniform(-4.0, 4.0, n)
    h[:2] = 0.01 * 1e-4, 0.01 * 1e4
    p = tmp_path / "zoom.npz"
    write_npz(p, Particles(x, h, m, m / h ** 3, {}))
    assert "warnings" not in read(p).attributes


@pytest.mark.parametrize("relative, options", [
    (PHANTOM, {}), (PHANTOM, {"types": "all"}),
    (BGEO, {}), (BGEO, {"knn": 32}),
    (VTK, {"particle_radius": 0.025}), (VTK, {"knn": 32}),
    (VTU, {}), (VTU, {"knn": 32})])
def test_real_files_read_without_a_warning(relative, options):
    """The real files (h spans 1 to 3.2, masses 1, densities 1 to 12.5 end to end) are far
    from every bound."""
    q = read(shared_data(relative), **options)
    assert "warnings" not in q.attributes, q.attributes["warnings"]
