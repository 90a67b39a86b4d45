"""The other readers: GADGET binary, GADGET-style HDF5 (GADGET-4, GIZMO, EAGLE, SWIFT,
AREPO layouts), SPlisHSPlasH .bgeo / VTK / VTU (real files), CSV, .npy, and time series."""
from __future__ import annotations

import gzip
import struct

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume import ReaderError
from sph_volume import io as sio
from sph_volume.io import read
from sph_volume.io.gadget import write_gadget
from sph_volume.io.series import Series

h5py = pytest.importorskip("h5py")
RNG = np.random.default_rng(7)
N = 64
X = RNG.random((N, 3))
V = RNG.normal(size=(N, 3))
HS = RNG.uniform(0.1, 0.2, N)
M = RNG.uniform(1, 2, N)
U = RNG.random(N)
RHO = RNG.uniform(1, 2, N)


def err(path, field, **kw):
    with pytest.raises(ReaderError) as e:
        read(path, **kw)
    assert str(path) in str(e.value), str(e.value)
    assert e.value.field == field, (e.value.field, str(e.value))
    return e.value


# -- GADGET binary -----------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", [1, 2])
@pytest.mark.parametrize("endian", ["<", ">"])
@pytest.mark.parametrize("double", [False, True])
def test_gadget_round_trip(tmp_path, fmt, endian, double):
    p = tmp_path / "snap_000"
    write_gadget(p, X, V, np.arange(N), masses=M, u=U, rho=RHO, hsml=HS, fmt=fmt,
                 endian=endian, double=double, time=0.5, redshift=1.0)
    q = read(p)
    tol = 1e-15 if double else 1e-7
    np.testing.assert_allclose(q.positions, X, rtol=tol)
    np.testing.assert_allclose(q.smoothing_length, HS / 2, rtol=tol)  # HSML = full support
    np.testing.assert_allclose(q.mass, M, rtol=tol)
    np.testing.assert_allclose(q.density, RHO, rtol=tol)
    np.testing.assert_allclose(q.fields["u"], U, rtol=tol)
    np.testing.assert_allclose(q.fields["vx"], V[:, 0], rtol=tol)
    a = q.attributes
    assert a["format"] == f"gadget{fmt}" and a["time"] == 0.5 and a["redshift"] == 1.0
    assert a["byte_order"] == ("little" if endian == "<" else "big")
    q2 = read(p, hsml_convention="support_2h")
    np.testing.assert_allclose(q2.smoothing_length, HS, rtol=tol)


def test_gadget_mass_table_and_other_types(tmp_path):
    # 64 gas + 10 dark matter, mass table for gas, per-particle masses for dm
    nd = 10
    xa = np.vstack([X, RNG.random((nd, 3))])
    va = np.vstack([V, RNG.random((nd, 3))])
    p = tmp_path / "mix.g2"
    write_gadget(p, xa, va, np.arange(N + nd), masses=RNG.uniform(5, 6, nd),
                 mass_table=[3.0, 0, 0, 0, 0, 0], u=U, rho=RHO, hsml=HS, fmt=1,
                 npart=[N, nd, 0, 0, 0, 0])
    q = read(p)
    assert len(q) == N
    np.testing.assert_array_equal(q.mass, 3.0)
    np.testing.assert_allclose(q.positions, X, rtol=1e-7)
    np.testing.assert_allclose(q.fields["vx"], V[:, 0], rtol=1e-7)


def test_gadget_density_from_hsml(tmp_path):
    p = tmp_path / "nohsml.g2"
    write_gadget(p, X, V, np.arange(N), mass_table=[2.0, 0, 0, 0, 0, 0], u=U, hsml=HS,
                 fmt=2)
    q = read(p, format="gadget", hfact=1.0)
    np.testing.assert_allclose(q.density, 2.0 * (2 / HS) ** 3, rtol=1e-6)


def test_gadget_bad_inputs(tmp_path):
    p = tmp_path / "g.g2"
    write_gadget(p, X, V, np.arange(N), masses=M, u=U, rho=RHO, hsml=HS, fmt=2)
    data = bytearray(p.read_bytes())
    # truncated
    t = tmp_path / "t.g2"
    t.write_bytes(bytes(data[:-100]))
    err(t, "HSML")
    # mismatched end marker of the POS block
    bad = bytearray(data)
    pos_end = 16 + 264 + 16 + 4 + 12 * N
    bad[pos_end:pos_end + 4] = struct.pack("<i", 12 * N + 4)
    b = tmp_path / "b.g2"
    b.write_bytes(bytes(bad))
    e = err(b, "POS")
    assert "markers differ" in str(e)
    # wrong magic
    w = tmp_path / "w.g2"
    w.write_bytes(b"\x00" * 400)
    err(w, "magic", format="gadget")
    # NaN in HSML
    hs = HS.copy()
    hs[5] = np.nan
    write_gadget(tmp_path / "n.g2", X, V, np.arange(N), masses=M, u=U, rho=RHO, hsml=hs)
    err(tmp_path / "n.g2", "HSML")
    # empty gas
    write_gadget(tmp_path / "e.g2", X, V, np.arange(N), masses=M, npart=[0, N, 0, 0, 0, 0])
    err(tmp_path / "e.g2", "HEAD/npart[0]")
    # no HSML, no RHO (initial conditions)
    write_gadget(tmp_path / "ic.g2", X, V, np.arange(N), masses=M, u=U)
    err(tmp_path / "ic.g2", "HSML")


# -- GADGET-style HDF5 ------------------------------------------------------------------------

def write_gadget_hdf5(path, code, with_mass=True, with_rho=True, with_h=True, n=N,
                      kernel="Cubic spline (M4)"):
    with h5py.File(path, "w") as f:
        hd = f.create_group("Header")
        hd.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0], np.int32)
        hd.attrs["MassTable"] = np.array([2.5, 0, 0, 0, 0, 0])
        hd.attrs["Time"] = 0.5
        hd.attrs["Redshift"] = 1.0
        hd.attrs["BoxSize"] = 10.0
        hd.attrs["HubbleParam"] = 0.7
        g = f.create_group("PartType0")
        hname, dname, uname = "SmoothingLength", "Density", "InternalEnergy"
        if code == "swift":
            hname, dname, uname = "SmoothingLengths", "Densities", "InternalEnergies"
            f.create_group("Code").attrs["Code"] = np.bytes_("SWIFT")
            f.create_group("HydroScheme").attrs["Kernel function"] = np.bytes_(kernel)
            un = f.create_group("Units")
            un.attrs["Unit length in cgs (U_L)"] = np.array([3.086e24])
        if code == "eagle":
            f.create_group("Constants")
            f.create_group("RuntimePars")
        if code == "gizmo":
            hd.attrs["GIZMO_version"] = 2022
        if code == "gadget4":
            f.create_group("Parameters").attrs["UnitLength_in_cm"] = 3.085678e21
            f.create_group("Config")
        c = g.create_dataset("Coordinates", data=X[:n])
        c.attrs["aexp-scale-exponent"] = 1.0
        c.attrs["h-scale-exponent"] = -1.0
        g["Velocities"] = V[:n]
        g["ParticleIDs"] = np.arange(n)
        if with_mass:
            g["Masses"] = M[:n]
        if with_h:
            g[hname] = HS[:n]
        if with_rho:
            g[dname] = RHO[:n]
        g[uname] = U[:n]
        g["ElementAbundance"] = RNG.random((n, 4))


@pytest.mark.parametrize("code,factor", [("gadget", 0.5), ("gadget4", 0.5), ("gizmo", 0.5),
                                         ("eagle", 0.5), ("swift", 1.825742 / 2)])
def test_gadget_hdf5_codes(tmp_path, code, factor):
    p = tmp_path / f"snap_{code}.hdf5"
    write_gadget_hdf5(p, code)
    assert sio.sniff(p) == "gadget_hdf5"
    q = read(p)
    expect = "gadget" if code == "gadget4" else code
    assert q.attributes["code"] == expect
    np.testing.assert_array_equal(q.positions, X)
    np.testing.assert_allclose(q.smoothing_length, HS * factor, rtol=1e-15)
    np.testing.assert_array_equal(q.mass, M)
    np.testing.assert_array_equal(q.density, RHO)
    np.testing.assert_array_equal(q.fields["u"], U)
    np.testing.assert_array_equal(q.fields["vz"], V[:, 2])
    assert "ElementAbundance_3" in q.fields and "ParticleIDs" not in q.fields
    assert q.attributes["scale_factor"] == pytest.approx(0.5)
    assert q.attributes["field_units"]["Coordinates"] == {"a_exp": 1.0, "h_exp": -1.0}
    phys = read(p, physical=True)
    np.testing.assert_allclose(phys.positions, X * 0.5 / 0.7, rtol=1e-15)


def test_swift_wendland_gamma(tmp_path):
    p = tmp_path / "w.hdf5"
    write_gadget_hdf5(p, "swift", kernel="Wendland C2")
    np.testing.assert_allclose(read(p).smoothing_length, HS * 1.936492 / 2, rtol=1e-15)


def test_gadget_hdf5_mass_table_and_arepo(tmp_path):
    p = tmp_path / "mt.hdf5"
    write_gadget_hdf5(p, "gadget", with_mass=False, with_rho=False)
    q = read(p, hfact=1.0)
    np.testing.assert_array_equal(q.mass, 2.5)
    np.testing.assert_allclose(q.density, 2.5 * (1 / (HS / 2)) ** 3, rtol=1e-14)
    a = tmp_path / "arepo.hdf5"
    write_gadget_hdf5(a, "arepo", with_h=False)
    q = read(a)
    assert q.attributes["code"] == "arepo"
    np.testing.assert_allclose(q.smoothing_length, 1.2 * (M / RHO) ** (1 / 3), rtol=1e-14)


def test_gadget_hdf5_bad(tmp_path):
    p = tmp_path / "e.hdf5"
    write_gadget_hdf5(p, "gadget")
    with h5py.File(p, "a") as f:
        f["Header"].attrs["NumPart_ThisFile"] = np.zeros(6, np.int32)
    err(p, "PartType0")
    p = tmp_path / "noh.hdf5"
    write_gadget_hdf5(p, "gadget", with_h=False, with_rho=False)
    err(p, "PartType0/SmoothingLength")
    p = tmp_path / "nan.hdf5"
    write_gadget_hdf5(p, "gadget")
    with h5py.File(p, "a") as f:
        d = f["PartType0/Density"][()]
        d[3] = np.inf
        del f["PartType0/Density"]
        f["PartType0/Density"] = d
    err(p, "PartType0/Density")
    p = tmp_path / "zero.hdf5"
    write_gadget_hdf5(p, "swift")
    with h5py.File(p, "a") as f:
        f["PartType0/SmoothingLengths"][0] = 0.0
    err(p, "PartType0/SmoothingLengths")
    p = tmp_path / "nomass.hdf5"
    write_gadget_hdf5(p, "gadget", with_mass=False)
    with h5py.File(p, "a") as f:
        f["Header"].attrs["MassTable"] = np.zeros(6)
    err(p, "PartType0/Masses")


# -- fluids: real SPlisHSPlasH files ------------------------------------------------------------

def decode_bgeo(path):
    """The test's own decode of a partio .bgeo (big-endian: "BgeoV", version, 8 counts,
    attribute definitions, then per point x y z w and the attributes), independent of
    sph_volume.io.bgeo: {name: array} with "P" the positions."""
    d = gzip.decompress(path.read_bytes())
    npts, nattr = struct.unpack_from(">i", d, 9)[0], struct.unpack_from(">i", d, 25)[0]
    off, rec = 41, [("P", ">f4", 3), ("w", ">f4")]
    for _ in range(nattr):
        ln = struct.unpack_from(">h", d, off)[0]
        name = d[off + 2:off + 2 + ln].decode()
        size, typ = struct.unpack_from(">hi", d, off + 2 + ln)
        off += 2 + ln + 6 + 4 * size              # partio writes defaults, 4 bytes each
        rec.append((name, ">i4" if typ == 1 else ">f4", (size,)))
    return np.frombuffer(d, dtype=np.dtype(rec), count=npts, offset=off)


def test_bgeo_real():
    p = shared_data("splishsplash/dam_break_frame_9_6859_particles.bgeo")
    q = read(p)
    mine = decode_bgeo(p)
    assert len(q) == len(mine) == 6859 and sio.sniff(p) == "bgeo"
    np.testing.assert_array_equal(q.positions, mine["P"])
    np.testing.assert_array_equal(q.density, mine["density"][:, 0])
    for i, c in enumerate(("vx", "vy", "vz")):
        np.testing.assert_array_equal(q.fields[c], mine["velocity"][:, i])
    assert q.attributes["density_from"] == "file field 'density'"
    # the simulator's own relation between these positions and densities: SPlisHSPlasH's
    # sum at r = 0.025, m = 0.8 rho0 (2r)^3 gives the stored density to 1% for 78% of
    # the particles (the rest sit by walls not in the file); m = rho0 (2r)^3 gives 2%,
    # and wrongly decoded positions nothing
    from tests.sph_volume.io.test_readers_fluid import splishsplash_density
    idx = np.random.default_rng(0).choice(len(q), 400, replace=False)
    rho = splishsplash_density(q.positions, 0.025, c=0.8, at=idx)
    assert np.mean(np.abs(rho / q.density[idx] - 1) < 1e-2) > 0.6
    r = read(p, particle_radius=0.015, rest_density=1000.0)
    np.testing.assert_array_equal(r.smoothing_length, 0.03)
    np.testing.assert_allclose(r.mass, 0.027 * 0.001 * 1000, rtol=1e-12)  # 1000 (2r)^3


def write_bgeo(path, pos, density, vel, compress=True):
    out = [b"BgeoV", struct.pack(">i", 5),
           struct.pack(">8i", len(pos), 0, 0, 0, 2, 0, 0, 0)]
    for name, size, typ in ((b"density", 1, 0), (b"velocity", 3, 5)):
        out += [struct.pack(">h", len(name)), name, struct.pack(">hi", size, typ),
                b"\0" * 4 * size]
    rec = np.zeros(len(pos), dtype=[("P", ">f4", 4), ("d", ">f4"), ("v", ">f4", 3)])
    rec["P"][:, :3], rec["P"][:, 3], rec["d"], rec["v"] = pos, 1.0, density, vel
    out += [rec.tobytes(), b"\x00\xff"]
    data = b"".join(out)
    path.write_bytes(gzip.compress(data) if compress else data)


@pytest.mark.parametrize("compress", [True, False])
def test_bgeo_round_trip(tmp_path, compress):
    p = tmp_path / "f.bgeo"
    write_bgeo(p, X, RHO * 1000, V, compress)
    q = read(p, particle_radius=0.01)
    np.testing.assert_allclose(q.positions, X, rtol=1e-7)
    np.testing.assert_allclose(q.density, RHO * 1000, rtol=1e-7)
    np.testing.assert_allclose(q.fields["vy"], V[:, 1], rtol=1e-6)
    t = tmp_path / "t.bgeo"
    t.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    with pytest.raises(ReaderError) as e:
        read(t)
    assert e.value.field in ("file", "points")
    w = tmp_path / "w.bgeo"
    w.write_bytes(b"NotBgeo" * 20)
    err(w, "magic")


def legacy_vtk_block(data, header, count):
    """``count`` big-endian float32 values after a legacy binary VTK header line (the
    test's own decode; VTK's legacy binary format is big-endian)."""
    at = data.index(header) + len(header)
    return np.frombuffer(data, ">f4", count, at)


def test_vtk_real():
    meshio = pytest.importorskip("meshio")
    p = shared_data("splishsplash/double_dam_break_frame_01_4732_particles.vtk")
    q = read(p, particle_radius=0.025, fields=["id", "velocity"])
    assert len(q) == 4732 and sio.sniff(p) == "vtk"
    data = p.read_bytes()
    np.testing.assert_array_equal(q.positions.ravel(),
                                  legacy_vtk_block(data, b"POINTS 4732 float\n", 3 * 4732))
    vel = legacy_vtk_block(data, b"velocity 3 4732 float\n", 3 * 4732).reshape(-1, 3)
    np.testing.assert_array_equal(np.column_stack([q.fields[c] for c in ("vx", "vy", "vz")]),
                                  vel)
    m = meshio.vtk.read(str(p))
    np.testing.assert_array_equal(q.positions, m.points)
    # SPlisHSPlasH numbers its particles: the ids are a permutation of 0..N-1
    np.testing.assert_array_equal(np.sort(q.fields["id"]), np.arange(4732))
    assert "id" not in read(p, particle_radius=0.025).fields
    np.testing.assert_array_equal(q.smoothing_length, 0.05)
    np.testing.assert_array_equal(q.density, 1000.0)  # no density in this file


def decode_vtu_appended(path):
    """The test's own decode of a VTU with raw appended, zlib-compressed arrays (UInt64
    block headers: nblocks, block size, last size, compressed sizes): {Name: array}."""
    import re
    import zlib
    text = path.read_bytes()
    start = text.index(b"<AppendedData encoding=\"raw\">")
    base = text.index(b"_", start) + 1
    out = {}
    for m in re.finditer(rb'<DataArray type="(\w+)" Name="(\w+)" NumberOfComponents='
                         rb'"(\d+)" format="appended" offset="(\d+)"', text):
        typ, name, ncomp, off = m.group(1).decode(), m.group(2).decode(), int(m.group(3)), \
            int(m.group(4))
        nb = struct.unpack_from("<Q", text, base + off)[0]
        sizes = struct.unpack_from(f"<{nb}Q", text, base + off + 24)
        at = base + off + 24 + 8 * nb
        raw = b"".join(zlib.decompress(text[at + sum(sizes[:i]):at + sum(sizes[:i + 1])])
                       for i in range(nb))
        dt = {"Float64": "<f8", "Int64": "<i8", "UInt8": "u1", "Float32": "<f4"}[typ]
        out[name] = np.frombuffer(raw, dt).reshape(-1, ncomp)
    return out


def test_vtu_real():
    meshio = pytest.importorskip("meshio")
    p = shared_data("splishsplash/fluid_250_particles.vtu")
    q = read(p)
    mine = decode_vtu_appended(p)
    m = meshio.vtu.read(str(p))
    assert len(q) == 250 and sio.sniff(p) == "vtu"
    for ref in (mine["Points"], m.points):
        np.testing.assert_array_equal(q.positions, ref)
    np.testing.assert_array_equal(q.density, mine["density"][:, 0])
    np.testing.assert_array_equal(q.fields["pressure"], mine["pressure"][:, 0])
    np.testing.assert_array_equal(q.fields["vy"], mine["velocity"][:, 1])
    np.testing.assert_array_equal(q.density, m.point_data["density"][:, 0])
    assert q.attributes["density_from"] == "file field 'density'"


def test_vtk_bgeo_agree_on_positions(tmp_path):
    """The .bgeo and a VTK written by meshio from it hold the same points (writer check)."""
    meshio = pytest.importorskip("meshio")
    p = shared_data("splishsplash/dam_break_frame_9_6859_particles.bgeo")
    q = read(p, particle_radius=0.025)
    out = tmp_path / "from_bgeo.vtk"
    meshio.write(out, meshio.Mesh(q.positions.astype(np.float32),
                                  [("vertex", np.arange(len(q))[:, None])],
                                  point_data={"density": q.density.astype(np.float32),
                                              "velocity": np.column_stack(
                                                  [q.fields[c] for c in ("vx", "vy", "vz")])}),
                 binary=True)
    r = read(out, particle_radius=0.025)
    np.testing.assert_array_equal(r.positions, q.positions)
    np.testing.assert_array_equal(r.density, q.density)
    np.testing.assert_array_equal(r.fields["speed"], q.fields["speed"])


@pytest.mark.parametrize("ext", ["vtk", "vtu"])
def test_meshio_written_round_trip(tmp_path, ext):
    meshio = pytest.importorskip("meshio")
    mesh = meshio.Mesh(X, [("vertex", np.arange(N)[:, None])],
                       point_data={"density": RHO, "velocity": V, "mass": M,
                                   "temperature": U})
    p = tmp_path / f"m.{ext}"
    meshio.write(p, mesh, binary=True)
    q = read(p, particle_radius=0.05)
    np.testing.assert_allclose(q.positions, X, rtol=1e-15)
    np.testing.assert_array_equal(q.mass, M)
    np.testing.assert_array_equal(q.density, RHO)
    np.testing.assert_array_equal(q.fields["temperature"], U)


def test_vtk_mass_copy_of_density_ignored(tmp_path):
    meshio = pytest.importorskip("meshio")
    mesh = meshio.Mesh(X, [("vertex", np.arange(N)[:, None])],
                       point_data={"density": RHO, "mass": RHO.copy()})
    p = tmp_path / "trap.vtk"
    meshio.write(p, mesh, binary=True)
    q = read(p, particle_radius=0.05, rest_density=1000.0)
    assert "mass_ignored" in q.attributes
    np.testing.assert_allclose(q.mass, 1000.0 * 0.1 ** 3)


@pytest.mark.parametrize("path", ["kdtree", "numpy"])
def test_knn_estimate_on_lattice(path):
    """Known answers of a cubic lattice of spacing 0.1: an interior point's 6 nearest
    neighbours are at 0.1, the next 12 at 0.1 sqrt(2); and a brute-force np.partition."""
    from sph_volume.neighbours import knn_distances, knn_distances_numpy
    g = np.stack(np.meshgrid(*[np.arange(8) * 0.1] * 3), -1).reshape(-1, 3)
    g = g + np.random.default_rng(0).normal(0, 1e-3, g.shape)
    knn = knn_distances if path == "kdtree" else knn_distances_numpy
    d = knn(g, 18)
    inner = np.all((g > 0.05) & (g < 0.65), axis=1)
    # jitter sigma 1e-3 per coordinate moves a distance by up to ~2 x 4.5 sigma (measured
    # 5.2e-3 at most)
    np.testing.assert_allclose(d[inner, :6], 0.1, atol=1e-2)
    np.testing.assert_allclose(d[inner, 6:18], 0.1 * np.sqrt(2), atol=1e-2)
    full = np.sqrt(((g[:, None] - g[None]) ** 2).sum(-1))
    brute = np.sort(np.partition(full, 18, axis=1)[:, :19], axis=1)[:, 1:]
    np.testing.assert_allclose(d, brute, rtol=1e-12)


# -- CSV and .npy -------------------------------------------------------------------------------

def test_csv_dualsphysics_style(tmp_path):
    p = tmp_path / "part.csv"
    lines = ["Pos.x [m];Pos.y [m];Pos.z [m];Idp;Vel.x [m/s];Vel.y [m/s];Vel.z [m/s];"
             "Rhop [kg/m^3];Type"]
    for i in range(N):
        lines.append(";".join(f"{v:.17g}" for v in (*X[i], i, *V[i], RHO[i] * 1000))
                     + ";fluid")
    p.write_text("\n".join(lines) + "\n")
    q = read(p, particle_radius=0.02)
    np.testing.assert_array_equal(q.positions, X)
    np.testing.assert_array_equal(q.density, RHO * 1000)
    np.testing.assert_array_equal(q.fields["vx"], V[:, 0])
    assert "Idp" in q.fields


def test_csv_plain_and_bad(tmp_path):
    p = tmp_path / "p.csv"
    rows = ["x,y,z,h,mass,temperature"] + [
        ",".join(f"{v:.17g}" for v in (*X[i], HS[i], M[i], U[i])) for i in range(N)]
    p.write_text("\n".join(rows))
    q = read(p)
    np.testing.assert_array_equal(q.smoothing_length, HS)
    np.testing.assert_array_equal(q.mass, M)
    np.testing.assert_array_equal(q.fields["temperature"], U)
    p.write_text("\n".join(rows[:-1] + ["1,2"]))
    err(p, "row")
    p.write_text("a,b,c\n1,2,3\n")
    err(p, "x")
    p.write_text("x,y,z,h\n1,2,3,-1\n4,5,6,1\n")
    err(p, "h")


def test_npy_plain_and_structured(tmp_path):
    p = tmp_path / "a.npy"
    np.save(p, np.column_stack([X, HS, M, RHO]))
    q = read(p)
    np.testing.assert_array_equal(q.positions, X)
    np.testing.assert_array_equal(q.smoothing_length, HS)
    np.testing.assert_array_equal(q.density, RHO)
    s = np.zeros(N, dtype=[("pos", "f8", 3), ("h", "f8"), ("T", "f4")])
    s["pos"], s["h"], s["T"] = X, HS, U
    np.save(p, s)
    q = read(p)
    np.testing.assert_array_equal(q.positions, X)
    np.testing.assert_allclose(q.fields["T"], U.astype(np.float32))
    np.save(p, np.zeros((N, 2)))
    err(p, "array")


# -- time series ------------------------------------------------------------------------------

def write_steps(folder, numbers):
    folder.mkdir(exist_ok=True)
    for i in numbers:
        np.savez(folder / f"snap_{i:04d}.npz", positions=X + i, smoothing_length=HS, mass=M)


def test_series_pattern_and_frames(tmp_path):
    write_steps(tmp_path / "run", [0, 1, 2, 3])
    s = Series(str(tmp_path / "run" / "snap_####.npz"), start_frame=10, frames_per_step=2)
    assert len(s) == 4 and s.end_frame == 16
    assert [s.step_for_frame(f) for f in (1, 10, 11, 12, 13, 16, 99)] == [0, 0, 0, 1, 1, 3, 3]
    np.testing.assert_array_equal(s.read_frame(13).positions, X + 1)
    assert s.read_frame(12) is s.read_frame(13)  # current step cached
    n = Series(str(tmp_path / "run" / "snap_%04d.npz"), start_frame=10, frames_per_step=2,
               mode="nearest")
    assert [n.step_for_frame(f) for f in (10, 11, 12, 14, 15)] == [0, 1, 1, 2, 3]
    assert len(Series(str(tmp_path / "run" / "snap_*.npz"))) == 4
    f = Series(tmp_path / "run", fields=[])
    assert len(f) == 4 and f.read_step(2).fields == {}


def test_series_missing_step(tmp_path):
    write_steps(tmp_path / "gap", [0, 2, 4, 8])  # stride 2: number 6 is missing
    s = Series(str(tmp_path / "gap" / "snap_{:04d}.npz"))
    assert len(s) == 5 and s.missing_steps() == [3]
    assert len(s.warnings) == 1 and "numbers 6" in s.warnings[0], s.warnings
    np.testing.assert_array_equal(s.read_step(3).positions, X + 4)  # holds number 4
    lst = Series([tmp_path / "gap" / "snap_0000.npz", tmp_path / "gap" / "nope.npz"])
    np.testing.assert_array_equal(lst.read_frame(2).positions, X)
    assert lst.missing_steps() == [1] and lst.warnings


def test_series_detects_its_format_once(tmp_path, monkeypatch):
    """Review finding: every step sniffed its file again; the first read's format serves
    all the steps."""
    import sph_volume.io as sio
    write_steps(tmp_path / "run", [0, 1, 2])
    calls, real = [], sio.sniff
    monkeypatch.setattr(sio, "sniff", lambda p: calls.append(p) or real(p))
    s = Series(str(tmp_path / "run" / "snap_####.npz"))
    for i in range(3):
        np.testing.assert_array_equal(s.read_step(i).positions, X + i)
    assert len(calls) == 1 and s.format == "npz", calls


def test_series_every_tenth_frame_kept(tmp_path):
    """Issue 12 item 5: ParticleData_Fluid_1, _10, _20, _30, _41 as a pattern play, each
    file at its own number's frame, the frames between holding the last file."""
    folder = tmp_path / "kept"
    folder.mkdir()
    numbers = [1, 10, 20, 30, 41]
    for i in numbers:
        np.savez(folder / f"ParticleData_Fluid_{i}.npz", positions=X + i,
                 smoothing_length=HS, mass=M)
    s = Series(str(folder / "ParticleData_Fluid_*.npz"), start_frame=1)
    assert len(s) == 41 and len(s.missing_steps()) == 36 and "36 of 41" in s.warnings[0]
    shown = [s.read_frame(f).positions[0, 0] - X[0, 0] for f in (1, 2, 9, 10, 29, 30, 41, 99)]
    np.testing.assert_allclose(shown, [1, 1, 1, 10, 20, 30, 41, 41], atol=1e-12)
    f = Series(str(folder / "ParticleData_Fluid_*.npz"), start_frame=1, timing="files")
    assert len(f) == 5 and f.warnings == []
    np.testing.assert_allclose([f.read_frame(k).positions[0, 0] - X[0, 0] for k in (1, 2, 5)],
                               [1, 10, 41], atol=1e-12)


def test_series_prefetch(tmp_path):
    write_steps(tmp_path / "pf", range(5))
    s = Series(tmp_path / "pf", prefetch=True, start_frame=0)
    try:
        for fr in range(5):
            np.testing.assert_array_equal(s.read_frame(fr).positions, X + fr)
    finally:
        s.close()


def test_background_reads_wait_while_paused(tmp_path):
    """A prefetch asked for inside background_reads_paused() does not read until the pause
    ends (Blender 4.5's throw-away render for a GPU context crashed with one reading
    beside it: gpu_shaders/device/context.py), and then reads the right step."""
    import time
    from sph_volume.io.series import background_reads_paused
    write_steps(tmp_path / "pause", range(3))
    s = Series(tmp_path / "pause", prefetch=True, start_frame=0)
    try:
        with background_reads_paused():
            s.read_step(0)   # submits step 1's read
            (future,) = s._pending.values()
            time.sleep(0.3)   # far longer than a 10-particle read
            assert not future.done()
        np.testing.assert_array_equal(future.result(timeout=30).positions, X + 1)
        np.testing.assert_array_equal(s.read_step(1).positions, X + 1)
    finally:
        s.close()
