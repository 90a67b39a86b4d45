"""Fluid files without h and mass: the particle radius estimate, outliers, speed.

Known answers: the splashsurf dam-break frame is SPlisHSPlasH's DamBreakModel at particle
radius 0.025 (19^3 = 6859 particles; splashsurf reconstructs it with r = 0.025), written
by a SPlisHSPlasH whose masses are 0.8 rho0 (2r)^3 (FluidModel::initMasses); lattices
whose densities the test sums itself, by brute force, the way SPlisHSPlasH does."""
from __future__ import annotations

import time

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume.io import read
from sph_volume.io.fluid import estimate_radius
from tests.sph_volume.io.test_readers_formats import write_bgeo

BGEO = "splishsplash/dam_break_frame_9_6859_particles.bgeo"
R_DAM = 0.025


def splishsplash_density(x, r, rho0=1000.0, c=1.0, at=None):
    """Brute-force SPlisHSPlasH density at the particles ``at`` (default all): m sum_j
    W(|x_i - x_j|, support 4r), W its cubic spline 8/(pi H^3) (6q^3 - 6q^2 + 1 |
    2 (1-q)^3), m = c rho0 (2r)^3."""
    H = 4.0 * r
    xi = x if at is None else x[at]
    q = np.sqrt(((xi[:, None] - x[None]) ** 2).sum(-1)) / H
    w = np.where(q <= 0.5, 6 * q ** 3 - 6 * q ** 2 + 1, np.where(q <= 1, 2 * (1 - q) ** 3, 0))
    return c * rho0 * (2 * r) ** 3 * (8 / (np.pi * H ** 3) * w).sum(1)


def test_radius_and_mass_of_a_real_splishsplash_frame():
    q = read(shared_data(BGEO))
    r = q.attributes["particle_radius_estimate"]
    # measured 0.0249787 (-0.09%); 0.5% leaves room for the 2000-particle sample
    assert r == pytest.approx(R_DAM, rel=5e-3), q.attributes["h_from"]
    assert "m = 0.8 rho0" in q.attributes["h_from"]
    np.testing.assert_array_equal(q.smoothing_length, 2 * r)  # support 4r = our 2h
    # mass 0.8 x 1000 x 0.05^3 = 0.1; error 3 x that of r
    np.testing.assert_allclose(q.mass, 0.1, rtol=1.5e-2)


def test_default_read_of_real_frames_within_two_percent_of_the_simulator():
    """Issue 12 item 3, with nothing given but the path: h (our support-2h h = 2r) and
    mass within 2% of the simulator's. splashsurf's own tests and benchmarks reconstruct
    both frames with r = 0.025 and rest density 1000. The VTK frame is the initial
    lattice (every nearest neighbour at 2r = 0.05, checked here) and stores no density,
    so its mass factor c cannot be told from it: only h is checked there."""
    from sph_volume.neighbours import _kdtree_query
    bgeo = read(shared_data(BGEO))
    # measured -0.09% (h) and -0.26% (m = 0.8 rho0 (2r)^3 = 0.1)
    assert np.median(bgeo.smoothing_length) == pytest.approx(2 * R_DAM, rel=2e-2)
    np.testing.assert_allclose(bgeo.mass, 0.8 * 1000.0 * (2 * R_DAM) ** 3, rtol=2e-2)
    vtk = read(shared_data("splishsplash/double_dam_break_frame_01_4732_particles.vtk"))
    nn = _kdtree_query(vtk.positions, vtk.positions, 2)[:, 1]
    assert np.median(nn) == pytest.approx(2 * R_DAM, rel=1e-6)   # the lattice itself
    # measured -0.42% (the 12-neighbour spacing of a lattice block with free faces)
    np.testing.assert_allclose(vtk.smoothing_length, 2 * R_DAM, rtol=2e-2)
    assert "spacing" in vtk.attributes["h_from"]


@pytest.mark.parametrize("c", [1.0, 0.8])
def test_radius_from_density_on_a_jittered_lattice(c):
    """A block at spacing 2r = 0.04 with densities from the brute-force sum: the estimate
    gives r back and finds the volume factor c."""
    g = np.stack(np.meshgrid(*[np.arange(12) * 0.04] * 3), -1).reshape(-1, 3)
    g = g + np.random.default_rng(3).normal(0, 2e-3, g.shape)
    rho = splishsplash_density(g, 0.02, c=c)
    r, c_found, how = estimate_radius("lattice", g, rho, 1000.0)
    assert c_found == c, how
    # measured 4.8e-8; the bisection resolves 2e-6 (24 halvings of a bracket of e^3.5)
    assert r == pytest.approx(0.02, rel=2e-6), how


def test_radius_without_density_from_the_spacing(tmp_path):
    """No stored density: the bulk spacing. On the real frame it gives 0.976 r (the
    frame is compressed by the 0.8 mass factor: 0.8^(1/3) = 0.93 at rest)."""
    q = read(shared_data(BGEO), particle_radius=R_DAM)
    p = tmp_path / "nodensity.bgeo"
    write_bgeo(p, q.positions, np.ones(len(q)), np.zeros((len(q), 3)))
    s = read(p)
    assert "spacing" in s.attributes["h_from"]
    assert s.attributes["particle_radius_estimate"] == pytest.approx(R_DAM, rel=3e-2)


def test_an_outlier_costs_nothing_and_changes_no_other_h(tmp_path):
    q = read(shared_data(BGEO), particle_radius=R_DAM)
    x = np.vstack([q.positions, [[1e6, 0.0, 0.0]]])   # the case
    rho = np.append(q.density, 1000.0)
    p = tmp_path / "outlier.bgeo"
    write_bgeo(p, x, rho, np.zeros((len(x), 3)))
    t = time.perf_counter()
    o = read(p)
    assert time.perf_counter() - t < 5.0   # was 35-50 s and a MemoryError; now ~0.3 s
    assert o.attributes["particle_radius_estimate"] == pytest.approx(R_DAM, rel=5e-3)
    # per-particle k-NN: the outlier's own h is huge, everyone else's is bit-identical
    ref = read(shared_data(BGEO), knn=32).smoothing_length
    np.testing.assert_array_equal(read(p, knn=32).smoothing_length[:-1], ref)


def test_a_million_particles_read_with_their_estimate_in_about_a_second(tmp_path):
    n = 100
    g = np.stack(np.meshgrid(*[np.arange(n) * 0.02] * 3), -1).reshape(-1, 3)
    g = g + np.random.default_rng(0).normal(0, 1e-3, g.shape)
    p = tmp_path / "big.bgeo"
    write_bgeo(p, g, np.full(len(g), 1000.0), np.zeros_like(g), compress=False)
    t = time.perf_counter()
    q = read(p)
    dt = time.perf_counter() - t
    # target 1 s per million (measured 0.23-0.26 s, raw; 0.33-0.40 s before the bgeo
    # speed-up); this machine's 2 cores are shared by several jobs, hence 4x
    assert dt < 4.0, dt
    assert q.attributes["particle_radius_estimate"] == pytest.approx(0.01, rel=3e-2)


def test_absurd_values_are_errors_or_warnings(tmp_path):
    """Issue 12 item 8: h = 4.9e37 and mass = 1.3e-157 are errors naming the field; a
    particle 1e9 away (beyond 1e6 x the extent) is a warning in the attributes."""
    from sph_volume import ReaderError
    rng = np.random.default_rng(1)
    x, h, m = rng.random((50, 3)), np.full(50, 0.1), np.ones(50)
    p = tmp_path / "a.npz"
    for key, arr, field in (("smoothing_length", h.copy(), "smoothing_length"),
                            ("mass", m.copy(), "mass")):
        arr[7] = 4.9e37 if key == "smoothing_length" else 1.3e-157
        np.savez(p, **{"positions": x, "smoothing_length": h, "mass": m, key: arr})
        with pytest.raises(ReaderError) as e:
            read(p)
        assert e.value.field == field and str(p) in str(e.value), str(e.value)
    x[3] = [1e9, 0, 0]
    np.savez(p, positions=x, smoothing_length=h, mass=m)
    w = read(p).attributes["warnings"]
    assert len(w) == 1 and "index 3" in w[0], w


@pytest.mark.parametrize("stored", ["support_2h", "support_h"])
def test_stored_h_convention_told_by_the_stored_density(tmp_path, stored):
    """A CSV with x y z h mass density: the densities are the M4 gather sum under support
    2h (computed here by brute force), h is written as h or as the full support 2h; the
    reader finds which, unless told."""
    from sph_volume.kernels import CubicSplineM4
    rng = np.random.default_rng(9)
    x = rng.random((300, 3))
    h = np.full(300, 0.12)
    m = rng.uniform(1, 2, 300)
    d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))
    rho = (m[None] * CubicSplineM4()(d, h[:, None])).sum(1)
    written = h if stored == "support_2h" else 2 * h
    p = tmp_path / "p.csv"
    p.write_text("x,y,z,h,mass,density\n" + "\n".join(
        ",".join(f"{v:.17g}" for v in (*x[i], written[i], m[i], rho[i])) for i in range(300)))
    q = read(p)
    assert q.attributes["h_from"] == f"file field 'smoothing_length' ({stored})", q.attributes
    np.testing.assert_allclose(q.smoothing_length, h, rtol=1e-15)
    forced = read(p, h_convention="support_2h")
    np.testing.assert_array_equal(forced.smoothing_length, written)


def test_numpy_fallback_gives_the_same_estimate(monkeypatch):
    """Without pykdtree (a platform without its wheel) the NumPy search is used: the same
    neighbour distances, so the same radius to the last bit."""
    from sph_volume import neighbours
    with_tree = read(shared_data(BGEO)).attributes["particle_radius_estimate"]
    monkeypatch.setattr(neighbours, "_kdtree_query",
                        lambda data, queries, k: neighbours._knn_numpy(
                            np.ascontiguousarray(data, dtype=np.float64),
                            np.ascontiguousarray(queries, dtype=np.float64), k))
    assert read(shared_data(BGEO)).attributes["particle_radius_estimate"] == with_tree


def test_mass_copied_from_density_is_dropped_before_the_h_convention_check(tmp_path):
    """Review finding: SPlisHSPlasH's VTK exporter writes density as "mass"; that copy
    must not feed the density check's sums (it did: the check ran, then the mass was
    dropped)."""
    rng = np.random.default_rng(4)
    x = rng.random((200, 3))
    rho = rng.uniform(990, 1010, 200)
    p = tmp_path / "copy.csv"
    p.write_text("x,y,z,h,mass,density\n" + "\n".join(
        ",".join(f"{v:.17g}" for v in (*x[i], 0.1, rho[i], rho[i])) for i in range(200)))
    q = read(p)
    assert "mass_ignored" in q.attributes
    assert "density check" not in q.attributes["h_convention_check"], q.attributes
    np.testing.assert_array_equal(q.smoothing_length, 0.1)


def test_gzip_bgeo_streamed_in_small_chunks_reads_as_the_raw_file(tmp_path, monkeypatch):
    """The gzip'ed file is inflated in chunks into one growing buffer: with chunks far
    smaller than the file, over two gzip members and partio-like zero padding, the
    particles are the raw file's bit for bit; a cut inside the stream is an error."""
    import gzip
    from sph_volume import ReaderError
    from sph_volume.io import bgeo
    monkeypatch.setattr(bgeo, "_IN_CHUNK", 997)      # odd sizes: chunk ends fall anywhere
    monkeypatch.setattr(bgeo, "_OUT_CHUNK", 1531)
    data = gzip.decompress(shared_data(BGEO).read_bytes())
    raw, two = tmp_path / "raw.bgeo", tmp_path / "two.bgeo"
    raw.write_bytes(data)
    cut = len(data) // 3
    two.write_bytes(gzip.compress(data[:cut]) + gzip.compress(data[cut:]) + b"\0" * 5000)
    a, b = read(raw), read(two)
    np.testing.assert_array_equal(a.positions, b.positions)
    for k in ("density", "vx", "speed"):
        np.testing.assert_array_equal(a.scalar(k), b.scalar(k))
    assert a.attributes["particle_radius_estimate"] == b.attributes["particle_radius_estimate"]
    whole = gzip.compress(data)
    for end in (len(whole) // 2, len(whole) - 4):   # inside the data; inside the trailer
        (tmp_path / "cut.bgeo").write_bytes(whole[:end])
        with pytest.raises(ReaderError, match="truncated") as e:
            read(tmp_path / "cut.bgeo")
        assert e.value.field == "file", str(e.value)
