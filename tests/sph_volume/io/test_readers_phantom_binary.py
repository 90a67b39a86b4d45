"""Phantom native binary dumps: files in Phantom's tagged layout (write_phantom_binary follows
write_fulldump in Phantom's readwrite_dumps.f90 record by record), the real Phantom HDF5 file
rewritten in the binary layout, and broken files."""
from __future__ import annotations

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume import ReaderError
from sph_volume import io as sio
from sph_volume.io import read, read_phantom_binary, write_phantom_binary
from sph_volume.io._common import matches_extension

RNG = np.random.default_rng(7)
N = 300
X = RNG.normal(size=(N, 3))
H = (RNG.random(N) * 0.1 + 0.02).astype(np.float32).astype(np.float64)  # h is real*4
V = RNG.normal(size=(N, 3))
U = RNG.random(N) + 0.5
ITYPE = np.where(np.arange(N) % 4 == 0, 7, 1).astype(np.int8)  # gas and dust
MT = [1e-3, 0, 0, 0, 0, 0, 4e-3, 0]


def write(path, xyz=X, h=H, **kw):
    args = dict(massoftype=MT, hfact=1.2, itype=ITYPE, vxyz=V, u=U)
    args.update(kw)
    write_phantom_binary(path, xyz, h, **args)
    return path


def err(path, field, match=None, **kw):
    with pytest.raises(ReaderError) as e:
        read(path, **kw)
    assert e.value.field == field, (e.value.field, str(e.value))
    assert str(path) in str(e.value)
    if match:
        assert match in str(e.value), str(e.value)
    return e.value


@pytest.mark.parametrize("double", [True, False])
@pytest.mark.parametrize("endian", ["<", ">"])
@pytest.mark.parametrize("nblocks", [1, 3])
def test_round_trip(tmp_path, double, endian, nblocks):
    p = write(tmp_path / "disc_00012", double=double, endian=endian, nblocks=nblocks,
              bxyz=2 * V, sinks=np.ones((2, 4)))
    assert sio.sniff(p) == "phantom_binary"
    q = read(p)  # gas only by default
    gas = ITYPE == 1
    rtol = 0 if double else 1e-7
    np.testing.assert_allclose(q.positions, X[gas], rtol=rtol, atol=0 if double else 1e-7)
    np.testing.assert_array_equal(q.smoothing_length, H[gas])  # real*4 either way
    np.testing.assert_allclose(q.mass, 1e-3, rtol=rtol or 1e-7)
    np.testing.assert_allclose(q.density, q.mass * (q.attributes["hfact"] / H[gas]) ** 3,
                               rtol=1e-15)
    np.testing.assert_allclose(q.fields["u"], U[gas], rtol=rtol or 1e-7)
    np.testing.assert_allclose(q.fields["speed"], np.linalg.norm(V[gas], axis=1),
                               rtol=rtol or 1e-6)
    np.testing.assert_allclose(q.fields["Bz"], 2 * V[gas, 2], rtol=1e-6)  # MHD block real*4
    assert "B_magnitude" in q.fields and "iorig" not in q.fields
    a = q.attributes
    assert a["format"] == "phantom_binary" and a["code"] == "Phantom"
    assert a["n_sinks"] == 2 and a["nblocks"] == nblocks
    assert a["real_bytes"] == (8 if double else 4) and a["endian"] == endian
    assert a["npartoftype"][0] == gas.sum() and a["npartoftype"][6] == N - gas.sum()
    assert a["fileident"].startswith("FT:Phantom")
    allp = read(p, types="all")
    assert len(allp) == N and a["types"] == [1]
    np.testing.assert_array_equal(allp.fields["itype"], ITYPE)
    np.testing.assert_allclose(allp.mass, np.where(ITYPE == 1, 1e-3, 4e-3), rtol=rtol or 1e-7)
    dust = read(p, types="dust")
    assert len(dust) == N - gas.sum()
    ids = read(p, fields=["iorig"])
    assert set(ids.fields) == {"iorig"}
    np.testing.assert_array_equal(ids.fields["iorig"], np.flatnonzero(gas) + 1)


def test_same_particles_as_the_real_hdf5_dump(tmp_path):
    """The real Phantom HDF5 dump, rewritten in the binary layout, reads to the same Particles."""
    ph = shared_data("phantom/adiabatic_00000.h5")
    ref = sio.read_phantom_hdf5(ph, types="all")
    extra = {k: v for k, v in ref.fields.items() if k not in ("itype", "speed", "vx", "vy",
                                                             "vz", "u")}
    p = tmp_path / "adiabatic_00000"
    write_phantom_binary(p, ref.positions, ref.smoothing_length,
                         massoftype=ref.attributes["massoftype"], hfact=ref.attributes["hfact"],
                         itype=ref.fields["itype"], u=ref.fields["u"],
                         vxyz=np.column_stack([ref.fields[c] for c in ("vx", "vy", "vz")]),
                         fields=extra, time=ref.attributes.get("time", 0.0),
                         gamma=ref.attributes["gamma"])
    for types, n in (("all", 20736), (1, 16416)):
        a = sio.read_phantom_hdf5(ph, types=types)
        b = read(p, types=types)
        assert len(b) == n
        np.testing.assert_array_equal(b.positions, a.positions)
        np.testing.assert_array_equal(b.smoothing_length, a.smoothing_length)
        np.testing.assert_allclose(b.mass, a.mass, rtol=1e-15)
        np.testing.assert_allclose(b.density, a.density, rtol=1e-15)
        assert set(b.fields) == set(a.fields)
        for k in a.fields:
            np.testing.assert_allclose(b.fields[k], a.fields[k], rtol=1e-15, err_msg=k)
    b = read(p)
    assert b.positions.mean() == pytest.approx(
        sio.read_phantom_hdf5(ph).positions.mean(), rel=1e-15)
    assert b.attributes["npart_by_type"] == {1: 16416}


def test_dead_accreted_and_apr(tmp_path):
    h = H.copy()
    h[3], h[5], h[9] = 0.0, -h[5], -h[9]  # one dead, two accreted
    p = write(tmp_path / "d_00000", h=h, itype=None)
    q = read(p)
    assert len(q) == N - 3 and q.attributes["n_dead"] == 1 and q.attributes["n_accreted"] == 2
    err(p, "h", drop_dead=False)
    lev = (np.arange(N) % 3 + 1).astype(np.int8)
    p = write(tmp_path / "apr_00000", itype=None, int1_fields={"apr_level": lev})
    q = read(p)
    np.testing.assert_allclose(q.mass, 1e-3 / 2.0 ** (lev - 1), rtol=1e-15)
    assert "apr_level" in q.fields


def test_sniff_and_formats(tmp_path):
    assert "phantom_binary" in {f.name for f in sio.FORMATS}
    fmt = sio.get_format("phantom_binary")
    assert matches_extension("disc_00042", fmt.extensions)
    assert matches_extension("DISC_12345", fmt.extensions)
    assert not matches_extension("disc_0042", fmt.extensions)
    odd = write(tmp_path / "whatever.dat")
    assert sio.sniff(odd) == "phantom_binary"
    assert len(read(odd, format="phantom_binary")) == (ITYPE == 1).sum()
    assert len(read_phantom_binary(odd, types=[1, "dust"])) == N


def _patch(path, old, new, count=1):
    raw = path.read_bytes()
    assert old in raw
    path.write_bytes(raw.replace(old, new, count))


def tag(t):
    return t.encode().ljust(16)


def test_missing_arrays_and_header_values(tmp_path):
    for t in ("x", "y", "z", "h"):
        p = write(tmp_path / f"no{t}_00000")
        _patch(p, tag(t), tag(t + "q"))  # first occurrence: the hydro block
        err(p, t, "required array missing")
    p = write(tmp_path / "nomt_00000")
    _patch(p, tag("massoftype"), tag("massoftypq"), count=-1)
    err(p, "massoftype")
    p = write(tmp_path / "nohf_00000")
    _patch(p, tag("hfact"), tag("hfacq"))
    err(p, "hfact", "required header value missing")
    p = write(tmp_path / "untag_00000")
    _patch(p, b"FT:Phantom", b"F :Phantom")
    err(p, "fileid", "untagged")
    p = write(tmp_path / "star_00000")
    err(p, "itype", "empty", types="star")
    p = write(tmp_path / "nan_00000")
    raw = bytearray(p.read_bytes())
    at = raw.index(tag("u")) + 16 + 4 + 4 + 8 * 5  # 6th value of u (record markers skipped)
    raw[at:at + 8] = np.array([np.nan], "<f8").tobytes()
    p.write_bytes(bytes(raw))
    err(p, "u", "non-finite")


def test_wrong_magic_truncation_and_bad_markers(tmp_path):
    p = tmp_path / "junk_00000"
    p.write_bytes(b"\x00" * 64)
    err(p, "magic", "wrong magic", format="phantom_binary")
    good = write(tmp_path / "good_00000").read_bytes()
    fields_seen = set()
    for frac in (0.002, 0.01, 0.05, 0.3, 0.6, 0.999):
        p = tmp_path / "cut_00000"
        p.write_bytes(good[:int(len(good) * frac)])
        with pytest.raises(ReaderError) as e:
            read(p, format="phantom_binary")
        assert e.value.field and str(p) in str(e.value)
        assert "truncated" in str(e.value) or "does not fit" in str(e.value), str(e.value)
        fields_seen.add(e.value.field)
    assert len(fields_seen) >= 3  # header, block header and array records named apart
    # a trailing record marker that disagrees with the leading one
    raw = bytearray(good)
    at = raw.index(tag("vx")) + 16 + 4  # after the tag's trailing marker: vx's leading one
    n = int(np.frombuffer(bytes(raw[at:at + 4]), "<i4")[0])
    raw[at + 4 + n:at + 8 + n] = np.array([n + 8], "<i4").tobytes()
    p.write_bytes(bytes(raw))
    err(p, "vx", "bad record marker")
    # a block header whose length disagrees with its arrays
    raw = bytearray(good)
    nb = raw.index(np.array([4, 2, 4, 40], "<i4").tobytes())  # nblockarrays, block header
    start = nb + 12 + 4
    raw[start:start + 8] = np.array([N + 1], "<i8").tobytes()
    p.write_bytes(bytes(raw))
    e = err(p, "block 1 array 'itype'", "expected")
    assert "bytes" in str(e)
