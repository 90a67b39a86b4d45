"""Files written by the codes' own tools, and files laid out byte by byte from the
formats' documentation, so that our writers and readers cannot agree on a wrong layout.

* GADGET-2 written by pynbody (format 2; its own smoothing lengths and SPH densities),
  read by us; and our format 1 / 2 files read by pynbody's GADGET reader.
* A Phantom native binary dump assembled with ``struct`` from the layout Phantom's
  ``write_fulldump`` documents (utils_dumpfiles.f90, write_header / write_array), not
  with our writer.
"""
from __future__ import annotations

import struct

import numpy as np
import pytest

from sph_volume.io import read, write_gadget

N = 500


@pytest.fixture(scope="module")
def pynbody():
    return pytest.importorskip("pynbody")


def raw(a):
    """pynbody's array as written to the file (float32 blocks)."""
    return np.asarray(a.view(np.ndarray)).astype(np.float32)


@pytest.fixture(scope="module")
def pynbody_gadget(pynbody, tmp_path_factory):
    """A gas snapshot whose smoothing lengths and densities pynbody computed itself."""
    rng = np.random.default_rng(5)
    s = pynbody.new(gas=N)
    s.properties.update({"a": 1.0, "z": 0.0, "boxsize": pynbody.units.Unit("1 Mpc"),
                         "omegaM0": 0.3, "omegaL0": 0.7, "h": 0.7})
    s["pos"] = (0.4 + 0.2 * rng.random((N, 3))).astype(np.float32)  # far from the periodic edges
    s["pos"].units = "Mpc"
    s["vel"] = rng.normal(size=(N, 3)).astype(np.float32)
    s["vel"].units = "km s^-1"
    s["mass"] = rng.uniform(0.5, 1.5, N).astype(np.float32) / N
    s["mass"].units = "1e10 Msol"
    s.gas["u"] = rng.random(N).astype(np.float32)
    s.gas["smooth"] = s.gas["smooth"]   # pynbody's k-NN h (support 2h), then its SPH rho
    s.gas["rho"] = s.gas["rho"]
    path = tmp_path_factory.mktemp("pyn") / "snap_000"
    s.write(fmt=pynbody.snapshot.gadget.GadgetSnap, filename=str(path))
    return path, s


def test_pynbody_gadget2_file(pynbody_gadget):
    path, s = pynbody_gadget
    q = read(path)
    g = s.gas
    assert q.attributes["format"] == "gadget2" and len(q) == N
    np.testing.assert_array_equal(q.positions, raw(g["pos"]))
    np.testing.assert_array_equal(q.mass, raw(g["mass"]))
    np.testing.assert_array_equal(q.fields["vx"], raw(g["vel"])[:, 0])
    np.testing.assert_array_equal(q.fields["u"], raw(g["u"]))
    np.testing.assert_array_equal(q.density, raw(g["rho"]))
    # pynbody's HSML is the support-2h h: the density check must find that (issue 12)
    assert q.attributes["hsml_convention_in_file"] == "support_2h", q.attributes
    np.testing.assert_array_equal(q.smoothing_length, raw(g["smooth"]))
    forced = read(path, hsml_convention="support_h")
    np.testing.assert_array_equal(forced.smoothing_length, raw(g["smooth"]) / 2)


def test_density_check_numbers_on_pynbody_file(pynbody_gadget):
    """pynbody's rho is its own M4 gather sum: under support 2h our sum gives it back to
    float32 rounding (measured median |ln ratio| 2.3e-8; bound 1e-6, float32 eps is 6e-8
    per value), under support h it is off by a factor e^0.99."""
    from sph_volume.io.hcheck import check_h_convention
    path, s = pynbody_gadget
    q = read(path)
    best, scores = check_h_convention(q.positions, q.mass, q.density,
                                      {"h": q.smoothing_length / 2,
                                       "2h": q.smoothing_length})
    assert best == "2h" and scores["2h"] < 1e-6 and scores["h"] > 0.5, scores


@pytest.mark.parametrize("fmt", [1, 2])
@pytest.mark.parametrize("endian", ["<", ">"])
def test_our_gadget_files_read_by_pynbody(pynbody, tmp_path, fmt, endian):
    rng = np.random.default_rng(6)
    x, v = rng.random((N, 3)), rng.normal(size=(N, 3))
    m, u, rho, hsml = (rng.uniform(1, 2, N) for _ in range(4))
    p = tmp_path / "ours"
    write_gadget(p, x, v, np.arange(N), masses=m, u=u, rho=rho, hsml=hsml, fmt=fmt,
                 endian=endian)
    s = pynbody.load(str(p))
    assert len(s.gas) == N
    blocks = [(x, "pos"), (v, "vel"), (m, "mass"), (u, "u")]
    if fmt == 2:  # labelled blocks; pynbody's format-1 block order after U is not GADGET-2's
        blocks += [(rho, "rho"), (hsml, "smooth")]  # (it names the RHO and HSML blocks nh, nhe)
    for ours, theirs in blocks:
        np.testing.assert_array_equal(raw(s.gas[theirs]), ours.astype(np.float32), theirs)
    np.testing.assert_array_equal(raw(s.gas["iord"]), np.arange(N))


# -- Phantom binary, byte by byte -----------------------------------------------------------

def fortran_record(*parts, e="<"):
    body = b"".join(parts)
    return struct.pack(e + "i", len(body)) + body + struct.pack(e + "i", len(body))


def tag(t):
    return t.encode().ljust(16)


def phantom_dump_bytes(xyz, h, vx, massoftype, hfact, e="<"):
    """A one-block, double-precision Phantom full dump, laid out as Phantom writes it:
    magic record (int1 60769, r1 60878.0, int2 60878, iversion 1, int3 690706), fileid
    ('FT' full tagged), header of the 8 types (int, int*1, int*2, int*4, int*8, real,
    real*4, real*8: count record, then tags and values where the count is > 0),
    nblockarrays, then per array length: <int*8 n> <8 counts>, and tag + values records."""
    n = len(xyz)
    out = [fortran_record(struct.pack(e + "idiii", 60769, 60878.0, 60878, 1, 690706), e=e),
           fortran_record(b"FT:Phantom:byte-level test".ljust(100), e=e)]
    ints = {"nparttot": n, "ntypes": 8, "nblocks": 1}
    npartoftype = [n, 0, 0, 0, 0, 0, 0, 0]
    # default integer: nparttot, ntypes, npartoftype x 8, nblocks (tags repeat for arrays)
    itags = [tag("nparttot"), tag("ntypes")] + [tag("npartoftype")] * 8 + [tag("nblocks")]
    ivals = [ints["nparttot"], ints["ntypes"], *npartoftype, ints["nblocks"]]
    out += [fortran_record(struct.pack(e + "i", len(itags)), e=e),
            fortran_record(*itags, e=e),
            fortran_record(struct.pack(e + f"{len(ivals)}i", *ivals), e=e)]
    for _ in range(4):   # int*1, int*2, int*4, int*8: none
        out.append(fortran_record(struct.pack(e + "i", 0), e=e))
    rtags = [tag("time"), tag("hfact")] + [tag("massoftype")] * 8
    rvals = [0.0, hfact, *massoftype]
    out += [fortran_record(struct.pack(e + "i", len(rtags)), e=e),
            fortran_record(*rtags, e=e),
            fortran_record(struct.pack(e + f"{len(rvals)}d", *rvals), e=e)]
    for _ in range(2):   # real*4, real*8: none
        out.append(fortran_record(struct.pack(e + "i", 0), e=e))
    out.append(fortran_record(struct.pack(e + "i", 2), e=e))      # nblockarrays: 2 lengths
    # array length 1: 4 default reals (x y z vx) and 1 real*4 (h); length 2: no sinks
    out.append(fortran_record(struct.pack(e + "q8i", n, 0, 0, 0, 0, 0, 4, 1, 0), e=e))
    out.append(fortran_record(struct.pack(e + "q8i", 0, 0, 0, 0, 0, 0, 0, 0, 0), e=e))
    for name, arr in (("x", xyz[:, 0]), ("y", xyz[:, 1]), ("z", xyz[:, 2]), ("vx", vx)):
        out += [fortran_record(tag(name), e=e),
                fortran_record(np.asarray(arr, e + "f8").tobytes(), e=e)]
    out += [fortran_record(tag("h"), e=e), fortran_record(np.asarray(h, e + "f4").tobytes(),
                                                           e=e)]
    return b"".join(out)


@pytest.mark.parametrize("e", ["<", ">"])
def test_phantom_binary_from_documented_bytes(tmp_path, e):
    rng = np.random.default_rng(8)
    xyz, h, vx = rng.normal(size=(40, 3)), rng.uniform(0.1, 0.2, 40).astype(np.float32), \
        rng.normal(size=40)
    mt = [1e-3] + [0.0] * 7
    p = tmp_path / "bytes_00000"
    p.write_bytes(phantom_dump_bytes(xyz, h, vx, mt, 1.2, e=e))
    q = read(p)
    assert q.attributes["format"] == "phantom_binary" and len(q) == 40
    np.testing.assert_array_equal(q.positions, xyz)
    np.testing.assert_array_equal(q.smoothing_length, h.astype(np.float64))
    np.testing.assert_array_equal(q.fields["vx"], vx)
    np.testing.assert_array_equal(q.mass, 1e-3)
    np.testing.assert_allclose(q.density, 1e-3 * (1.2 / h.astype(np.float64)) ** 3,
                               rtol=1e-15)


def test_density_check_finds_gadget2_full_support(pynbody_gadget, tmp_path):
    """The same particles with HSML = full support (GADGET-2's own convention): the check
    picks support_h; without RHO the documented GADGET-2 convention is used and said."""
    _, s = pynbody_gadget
    g = s.gas
    p = tmp_path / "g2"
    args = (raw(g["pos"]), raw(g["vel"]), np.arange(N))
    write_gadget(p, *args, masses=raw(g["mass"]), u=raw(g["u"]), rho=raw(g["rho"]),
                 hsml=2 * raw(g["smooth"]))
    q = read(p)
    assert q.attributes["hsml_convention_in_file"] == "support_h", q.attributes
    np.testing.assert_array_equal(q.smoothing_length, raw(g["smooth"]))
    write_gadget(p, *args, masses=raw(g["mass"]), u=raw(g["u"]), hsml=2 * raw(g["smooth"]))
    q = read(p)
    assert q.attributes["hsml_convention_in_file"] == "support_h"
    assert "no densities" in q.attributes["h_convention_check"]
