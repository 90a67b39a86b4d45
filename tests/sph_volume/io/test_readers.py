"""Readers: Phantom HDF5 against the facts of ../shared/data/README.md, the .npz layout,
format dispatch, and one ReaderError (naming file and field) for every kind of bad input."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume import Particles, ReaderError
from sph_volume import io as sio
from sph_volume.io import read, read_npz, read_phantom_hdf5, write_npz

h5py = pytest.importorskip("h5py")

PHANTOM = "phantom/adiabatic_00000.h5"
MASS = 2.6973983e-06


@pytest.fixture(scope="module")
def phantom_path():
    return shared_data(PHANTOM)


@pytest.fixture(scope="module")
def phantom_all(phantom_path):
    return read_phantom_hdf5(phantom_path, types="all")


# -- Phantom HDF5: the README's facts -------------------------------------------------------

def test_phantom_counts(phantom_path, phantom_all):
    gas = read_phantom_hdf5(phantom_path)
    assert len(phantom_all) == 20736
    assert len(gas) == 16416
    assert len(read_phantom_hdf5(phantom_path, types=3)) == 4320
    assert len(read_phantom_hdf5(phantom_path, types=["gas", "boundary"])) == 20736
    assert gas.attributes["npartoftype"][:3] == [16416, 0, 4320]
    assert phantom_all.attributes["npart_by_type"] == {1: 16416, 3: 4320}
    assert gas.attributes["n_accreted"] == 0 and gas.attributes["n_dead"] == 0


def test_phantom_positions_h_u(phantom_all):
    p = phantom_all
    assert p.positions.dtype == np.float64 and p.positions.shape == (20736, 3)
    assert p.positions.mean() == pytest.approx(-0.0648464781342126, rel=1e-12)
    assert p.positions.std() == pytest.approx(0.17061091469222273, rel=1e-12)
    # h is float32 in the file; plonk's numbers are float32 reductions
    assert p.smoothing_length.mean() == pytest.approx(0.015515282, rel=1e-6)
    assert p.smoothing_length.std() == pytest.approx(0.004334426, rel=1e-6)
    assert p.fields["u"].mean() == pytest.approx(1.466666659333334, rel=1e-12)
    assert set(p.fields["itype"]) == {1.0, 3.0}


def test_phantom_header_attributes(phantom_all):
    a = phantom_all.attributes
    assert a["time"] == 0.0
    assert a["gamma"] == pytest.approx(1.66666667, rel=1e-12)
    assert a["hfact"] == 1.0
    assert a["code"] == "Phantom"
    assert a["massoftype"][0] == pytest.approx(MASS, rel=1e-7)
    assert a["massoftype"][2] == pytest.approx(MASS, rel=1e-7)
    assert set(a["units"]) >= {"udist", "umass", "utime"}
    assert a["h_convention"] == "support_2h"


def test_phantom_mass_and_density(phantom_all):
    p = phantom_all
    np.testing.assert_allclose(p.mass, MASS, rtol=1e-7)
    np.testing.assert_allclose(p.density, p.mass * (1.0 / p.smoothing_length) ** 3,
                               rtol=1e-14)


def test_phantom_vector_fields(phantom_path):
    p = read_phantom_hdf5(phantom_path)
    with h5py.File(phantom_path) as f:
        v = f["particles/vxyz"][()][f["particles/itype"][()] == 1]
    for i, c in enumerate("xyz"):
        np.testing.assert_array_equal(p.fields["v" + c], v[:, i])
    np.testing.assert_allclose(p.fields["speed"], np.linalg.norm(v, axis=1), rtol=1e-14)
    assert {"alpha", "divv", "u"} <= set(p.fields)
    assert "itype" not in p.fields  # one type only
    q = read_phantom_hdf5(phantom_path, fields=["u"])
    assert set(q.fields) == {"u"}


def test_dispatch_by_magic(phantom_path, tmp_path):
    assert sio.sniff(phantom_path) == "phantom_hdf5"
    p = read(phantom_path)
    assert len(p) == 16416
    odd = tmp_path / "dump_00000"  # no extension: the magic decides
    shutil.copy(phantom_path, odd)
    assert len(read(odd)) == 16416
    assert len(read(odd, format="phantom_hdf5", types="all")) == 20736


def test_formats_table():
    names = [f.name for f in sio.FORMATS]
    assert len(names) == len(set(names))
    assert {"phantom_hdf5", "npz"} <= set(names)
    assert {"phantom_binary", "pysph"} <= set(names)
    for f in sio.FORMATS:
        # name suffixes: extensions, or a glob for extension-less names (Phantom's dumps)
        assert f.extensions and all(e.startswith((".", "_")) for e in f.extensions)
        assert callable(f.reader) and f.description
        assert f.filter_glob.startswith(("*.", "*_"))


# -- Phantom: dead / accreted particles, synthetic files -----------------------------------

def write_phantom(path, n=10, itype=None, h=None, massoftype=1e-3, hfact=1.2, drop=(),
                  xyz=None, extra=None, sinks=None):
    """A Phantom HDF5 dump in the layout of Phantom's utils_dumpfiles_hdf5.f90; ``sinks``
    {dataset: array} fills the sinks/ group (float32, as Phantom writes it)."""
    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as f:
        hd = f.create_group("header")
        mt = np.zeros(8)
        mt[0] = mt[2] = mt[6] = massoftype
        hd["massoftype"] = mt
        it = np.ones(n, np.int8) if itype is None else np.asarray(itype, np.int8)
        hd["npartoftype"] = np.bincount(it, minlength=9)[1:].astype(np.int32)
        for k, v in (("hfact", hfact), ("time", 2.5), ("gamma", 1.4), ("udist", 1.5e13),
                     ("umass", 2e33), ("utime", 5e6)):
            hd[k] = v
        hd["fileident"] = np.bytes_("FT:Phantom:test")
        pt = f.create_group("particles")
        data = {"xyz": rng.normal(size=(n, 3)) if xyz is None else xyz,
                "h": (np.full(n, 0.1, np.float32) if h is None else np.asarray(h, np.float32)),
                "itype": it, "vxyz": rng.normal(size=(n, 3)), "u": rng.random(n)}
        data.update(extra or {})
        for k, v in data.items():
            if k not in drop:
                pt[k] = v
        sk = f.create_group("sinks")
        for k, v in (sinks or {}).items():
            sk[k] = np.asarray(v, np.float32)
        hd["nptmass"] = np.int32(len((sinks or {}).get("m", ())))


def test_phantom_dead_and_accreted_dropped(tmp_path):
    h = np.full(10, 0.1)
    h[2], h[5], h[7] = -0.1, 0.0, -0.2
    write_phantom(tmp_path / "d.h5", h=h)
    p = read_phantom_hdf5(tmp_path / "d.h5")
    assert len(p) == 7
    assert p.attributes["n_accreted"] == 2 and p.attributes["n_dead"] == 1
    assert p.attributes["time"] == 2.5 and p.attributes["units"]["udist"] == 1.5e13
    np.testing.assert_allclose(p.density, 1e-3 * (1.2 / 0.1) ** 3, rtol=1e-6)
    with pytest.raises(ReaderError) as e:
        read_phantom_hdf5(tmp_path / "d.h5", drop_dead=False)
    assert e.value.field == "particles/h" and "d.h5" in str(e.value)


def test_phantom_per_particle_mass(tmp_path):
    write_phantom(tmp_path / "m.h5", extra={"m": np.linspace(1, 2, 10)})
    p = read_phantom_hdf5(tmp_path / "m.h5")
    np.testing.assert_array_equal(p.mass, np.linspace(1, 2, 10))
    assert "m" not in p.fields


def test_phantom_dust_mixture_and_dust_particles(tmp_path):
    """Issue 12 item 1: a multigrain dump's per-species arrays, as Phantom's HDF5 writer
    lays them out (Fortran deltav(3, ndust, N) reads as (N, ndust, 3)), one field per
    species and component; and two-fluid dust particles read with types="dust"."""
    n, nd = 40, 6
    rng = np.random.default_rng(4)
    frac, dv = rng.random((n, nd)), rng.normal(size=(n, nd, 3))
    it = np.where(np.arange(n) < 30, 1, 7)
    write_phantom(tmp_path / "dust.h5", n=n, itype=it,
                  extra={"dustfrac": frac, "deltavxyz": dv, "tstop": rng.random((n, nd))})
    gas = read(tmp_path / "dust.h5")
    assert len(gas) == 30
    for j in range(nd):
        np.testing.assert_array_equal(gas.fields[f"dustfrac_{j}"], frac[:30, j])
        for i, c in enumerate("xyz"):
            np.testing.assert_array_equal(gas.fields[f"deltav{c}_{j}"], dv[:30, j, i])
        np.testing.assert_allclose(gas.fields[f"deltav_magnitude_{j}"],
                                   np.linalg.norm(dv[:30, j], axis=1), rtol=1e-15)
    dust = read(tmp_path / "dust.h5", types="dust")
    assert len(dust) == 10 and dust.attributes["types"] == [7]
    assert len(read(tmp_path / "dust.h5", types="all")) == n
    write_phantom(tmp_path / "bad.h5", n=n, extra={"deltavxyz": rng.normal(size=(n, 2, 4))})
    with pytest.raises(ReaderError) as e:
        read(tmp_path / "bad.h5")
    assert e.value.field == "particles/deltavxyz" and "(N, ndust, 3)" in str(e.value)


# -- .npz layout ------------------------------------------------------------------------------

def make_particles(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return Particles(rng.normal(size=(n, 3)), rng.uniform(0.1, 0.3, n), rng.uniform(1, 2, n),
                     rng.uniform(0.5, 5, n), {"temperature": rng.random(n) * 1e4,
                                              "density": rng.random(n),  # reserved name
                                              "a/b": rng.random(n)},
                     attributes={"time": 1.25, "code": "test", "units": {"udist": 3.0}})


@pytest.mark.parametrize("compressed", [True, False])
def test_npz_round_trip_exact(tmp_path, compressed):
    p = make_particles()
    path = tmp_path / "snap.npz"
    write_npz(path, p, compressed=compressed)
    q = read_npz(path)
    for k in ("positions", "smoothing_length", "mass", "density"):
        np.testing.assert_array_equal(getattr(q, k), getattr(p, k))
    assert q.fields.keys() == p.fields.keys()
    for k in p.fields:
        np.testing.assert_array_equal(q.fields[k], p.fields[k])
    assert q.attributes["time"] == 1.25 and q.attributes["units"] == {"udist": 3.0}
    assert read(path).fields.keys() == p.fields.keys()


def test_npz_round_trip_phantom(tmp_path, phantom_all):
    write_npz(tmp_path / "ph.npz", phantom_all)
    q = read(tmp_path / "ph.npz")
    for k in ("positions", "smoothing_length", "mass", "density"):
        np.testing.assert_array_equal(getattr(q, k), getattr(phantom_all, k))
    for k in phantom_all.fields:
        np.testing.assert_array_equal(q.fields[k], phantom_all.fields[k])
    assert q.attributes["gamma"] == phantom_all.attributes["gamma"]


def test_npz_minimal_layout(tmp_path):
    rng = np.random.default_rng(3)
    n = 20
    xyz, h = rng.random((n, 3)), rng.uniform(0.1, 0.2, n)
    path = tmp_path / "min.npz"
    np.savez(path, positions=xyz.astype(np.float32), smoothing_length=h, mass=2.0,
             temperature=rng.random(n), velocity=rng.random((n, 3)), grid=np.zeros((4, 4)))
    p = read_npz(path)
    np.testing.assert_array_equal(p.mass, 2.0)
    np.testing.assert_allclose(p.density, 2.0 * (1.2 / h) ** 3, rtol=1e-14)
    assert set(p.fields) == {"temperature", "velocity_x", "velocity_y", "velocity_z"}
    assert p.attributes["npz_ignored"] == ["grid"]
    assert read_npz(path, hfact=1.0).density[0] == pytest.approx(2.0 / h[0] ** 3)


def test_npz_support_h_convention(tmp_path):
    n = 5
    path = tmp_path / "sh.npz"
    np.savez(path, positions=np.zeros((n, 3)), smoothing_length=np.full(n, 0.4),
             mass=np.ones(n), hfact=1.0, h_convention="support_h")
    p = read_npz(path)
    np.testing.assert_array_equal(p.smoothing_length, 0.2)
    np.testing.assert_allclose(p.density, 1.0 / 0.2 ** 3)
    assert p.attributes["h_convention_in_file"] == "support_h"


# -- bad input: one ReaderError naming the file and the field ------------------------------

def expect_error(path, field, **kw):
    with pytest.raises(ReaderError) as e:
        read(path, **kw)
    err = e.value
    assert str(path) in str(err), str(err)
    assert err.field == field, (err.field, str(err))
    return err


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.h5", "file")
    expect_error(tmp_path / "nope.npz", "file", format="npz")


def test_unknown_format(tmp_path):
    p = tmp_path / "data.xyz123"
    p.write_bytes(b"hello world, not SPH")
    expect_error(p, "format")
    expect_error(p, "format", format="no_such_format")


def test_bad_option(tmp_path, phantom_path):
    err = expect_error(phantom_path, "options", colour="red")
    assert "types" in str(err)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.h5"
    p.write_bytes(b"")
    expect_error(p, "file")


def test_wrong_magic(tmp_path):
    for name in ("fake.h5", "fake.npz"):
        p = tmp_path / name
        p.write_bytes(b"GARBAGE!" * 100)
        fmt = "phantom_hdf5" if name.endswith("h5") else "npz"
        expect_error(p, "magic", format=fmt)
        expect_error(p, "magic")  # sniffing falls back to the extension


@pytest.mark.parametrize("cut", [0.1, 0.5, 0.9, 0.999])
def test_truncated_phantom(tmp_path, phantom_path, cut):
    data = phantom_path.read_bytes()
    p = tmp_path / "trunc.h5"
    p.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(ReaderError) as e:
        read(p)
    assert str(p) in str(e.value) and e.value.field


@pytest.mark.parametrize("cut", [0.3, 0.9])
def test_truncated_npz(tmp_path, cut):
    write_npz(tmp_path / "a.npz", make_particles())
    data = (tmp_path / "a.npz").read_bytes()
    p = tmp_path / "t.npz"
    p.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(ReaderError) as e:
        read(p)
    assert str(p) in str(e.value) and e.value.field


@pytest.mark.parametrize("missing,field", [("xyz", "particles/xyz"), ("h", "particles/h")])
def test_phantom_missing_dataset(tmp_path, missing, field):
    write_phantom(tmp_path / "x.h5", drop=(missing,))
    expect_error(tmp_path / "x.h5", field)


def test_phantom_missing_group(tmp_path):
    with h5py.File(tmp_path / "g.h5", "w") as f:
        f.create_group("header")["hfact"] = 1.0
        f.create_group("particles")
    expect_error(tmp_path / "g.h5", "particles/xyz")
    with h5py.File(tmp_path / "g2.h5", "w") as f:
        f.create_group("stuff")
    expect_error(tmp_path / "g2.h5", "format")
    expect_error(tmp_path / "g2.h5", "header", format="phantom_hdf5")


def test_phantom_nan_inf(tmp_path):
    xyz = np.zeros((10, 3))
    xyz[4, 1] = np.nan
    write_phantom(tmp_path / "n.h5", xyz=xyz)
    err = expect_error(tmp_path / "n.h5", "particles/xyz")
    assert "index 4" in str(err)
    h = np.full(10, 0.1)
    h[3] = np.inf
    write_phantom(tmp_path / "i.h5", h=h)
    expect_error(tmp_path / "i.h5", "particles/h")
    write_phantom(tmp_path / "u.h5", extra={"u": np.r_[np.ones(9), np.nan]})
    expect_error(tmp_path / "u.h5", "particles/u")


def test_phantom_bad_shapes_and_types(tmp_path):
    write_phantom(tmp_path / "s.h5", extra={"u": np.ones(7)})
    expect_error(tmp_path / "s.h5", "particles/u")
    write_phantom(tmp_path / "e.h5")
    err = expect_error(tmp_path / "e.h5", "itype", types="boundary")
    assert "empty" in str(err)
    expect_error(tmp_path / "e.h5", "itype", types="no_such_type")
    write_phantom(tmp_path / "z.h5", massoftype=0.0)
    expect_error(tmp_path / "z.h5", "header/massoftype")
    write_phantom(tmp_path / "a.h5", h=np.full(10, -1.0))
    expect_error(tmp_path / "a.h5", "particles/h")


def test_npz_bad_inputs(tmp_path):
    n = 6
    ok = dict(positions=np.zeros((n, 3)), smoothing_length=np.ones(n), mass=np.ones(n))
    cases = [
        ({k: v for k, v in ok.items() if k != "positions"}, "positions"),
        ({k: v for k, v in ok.items() if k != "smoothing_length"}, "smoothing_length"),
        ({k: v for k, v in ok.items() if k != "mass"}, "mass"),
        ({**ok, "positions": np.zeros((n, 2))}, "positions"),
        ({**ok, "smoothing_length": np.r_[np.ones(n - 1), 0.0]}, "smoothing_length"),
        ({**ok, "smoothing_length": np.r_[np.ones(n - 1), -2.0]}, "smoothing_length"),
        ({**ok, "smoothing_length": np.r_[np.ones(n - 1), np.nan]}, "smoothing_length"),
        ({**ok, "smoothing_length": np.ones(n + 1)}, "smoothing_length"),
        ({**ok, "positions": np.full((n, 3), np.inf)}, "positions"),
        ({**ok, "mass": np.r_[np.ones(n - 1), -1.0]}, "mass"),
        ({**ok, "density": np.zeros(n)}, "density"),
        ({**ok, "temperature": np.r_[np.ones(n - 1), np.nan]}, "temperature"),
        ({**ok, "h_convention": "support_3h"}, "h_convention"),
        ({**ok, "hfact": -1.0}, "hfact"),
        ({**ok, "positions": np.array(["a", "b"])}, "positions"),
    ]
    for i, (arrays, field) in enumerate(cases):
        path = tmp_path / f"bad{i}.npz"
        np.savez(path, **arrays)
        expect_error(path, field)


def test_npz_pickle_refused(tmp_path):
    path = tmp_path / "obj.npz"
    np.savez(path, positions=np.zeros((2, 3)), smoothing_length=np.ones(2), mass=np.ones(2),
             junk=np.array([{"a": 1}, None], dtype=object))
    expect_error(path, "junk")


def test_reader_error_is_value_error():
    assert issubclass(ReaderError, ValueError)
