"""PySPH output files (written in the layouts of pysph/solver/output.py: NumpyOutput version 2,
dump_v1, HDFOutput), SWIFT snapshots written by swiftsimio's own Writer, and physical=True
(a^x h^y from the datasets' attributes) on GADGET-4 / EAGLE / SWIFT layouts."""
from __future__ import annotations

import builtins

import numpy as np
import pytest

from sph_volume import ReaderError
from sph_volume import io as sio
from sph_volume.io import read

h5py = pytest.importorskip("h5py")

RNG = np.random.default_rng(11)
NF, NB = 120, 40


def pysph_arrays(n, with_z=True, seed=0):
    r = np.random.default_rng(seed)
    props = {"x": r.random(n), "y": r.random(n), "u": r.normal(size=n),
             "v": r.normal(size=n), "w": r.normal(size=n), "m": r.random(n) + 0.5,
             "h": r.random(n) * 0.1 + 0.05, "rho": r.random(n) + 1000.0,
             "p": r.random(n), "gid": np.arange(n, dtype=np.uint32),
             "pid": np.zeros(n, np.int32), "tag": np.zeros(n, np.int32),
             "acc": r.random(3 * n)}  # a strided property (stride 3)
    if with_z:
        props["z"] = r.random(n)
    return props


def prop_info(props):
    return {k: {"name": k, "type": "double", "default": 0.0,
                "stride": 3 if k == "acc" else 1, "data": None} for k in props}


SOLVER = {"t": 0.25, "dt": 1e-3, "count": 250}


def write_pysph_npz(path, arrays, version=2):
    """As NumpyOutput._dump (version 2) / dump_v1 (version 1) do: np.savez of dicts."""
    if version == 2:
        particles = {name: {"properties": prop_info(p), "constants": {"c0": np.array([1.5])},
                            "output_property_arrays": list(p), "lb_props": [],
                            "arrays": p} for name, p in arrays.items()}
        np.savez(path, version=2, particles=particles, solver_data=SOLVER)
    else:
        np.savez(path, version=1, arrays=arrays, solver_data=SOLVER)
    return path


def write_pysph_hdf5(path, arrays, unstored=("au",)):
    """As HDFOutput._dump does."""
    with h5py.File(path, "w") as f:
        sg = f.create_group("solver_data")
        pg = f.create_group("particles")
        for name, props in arrays.items():
            g = pg.create_group(name)
            g.create_group("constants").create_dataset("c0", data=np.array([1.5]))
            ag = g.create_group("arrays")
            info = prop_info(props)
            for prop in list(props) + list(unstored):
                if prop in props:
                    ds = ag.create_dataset(prop, data=props[prop])
                    ds.attrs["stored"] = True
                    attrs = info[prop]
                else:
                    ds = ag.create_dataset(prop, (0,), dtype="f4")
                    ds.attrs["stored"] = False
                    attrs = {"name": prop, "type": "double", "default": 0.0, "stride": 1,
                             "data": None}
                for k, v in attrs.items():
                    ds.attrs[k] = "None" if v is None else v
        for k, v in SOLVER.items():
            sg.attrs[k] = v
    return path


@pytest.mark.parametrize("kind", ["npz2", "npz1", "hdf5"])
def test_pysph_layouts(tmp_path, kind):
    arrays = {"fluid": pysph_arrays(NF), "boundary": pysph_arrays(NB, seed=1)}
    if kind == "hdf5":
        p = write_pysph_hdf5(tmp_path / "dam_break_100.hdf5", arrays)
    else:
        p = write_pysph_npz(tmp_path / "dam_break_100.npz", arrays,
                            version=int(kind[-1]))
    assert sio.sniff(p) == "pysph"
    q = read(p)
    f = arrays["fluid"]
    np.testing.assert_array_equal(q.positions, np.column_stack([f["x"], f["y"], f["z"]]))
    np.testing.assert_array_equal(q.smoothing_length, f["h"])  # CubicSpline: support 2h
    np.testing.assert_array_equal(q.mass, f["m"])
    np.testing.assert_array_equal(q.density, f["rho"])
    np.testing.assert_array_equal(q.fields["vx"], f["u"])  # PySPH's u is the x velocity
    np.testing.assert_array_equal(q.fields["p"], f["p"])
    np.testing.assert_allclose(q.fields["speed"],
                               np.sqrt(f["u"] ** 2 + f["v"] ** 2 + f["w"] ** 2), rtol=1e-15)
    np.testing.assert_array_equal(q.fields["acc_2"], f["acc"].reshape(NF, 3)[:, 2])
    assert not {"gid", "pid", "tag", "u"} & set(q.fields)
    a = q.attributes
    assert a["code"] == "PySPH" and a["arrays"] == ["fluid"] and a["time"] == 0.25
    assert a["count"] == 250
    if kind != "npz1":
        assert a["constants"]["fluid"]["c0"] == [1.5]
    both = read(p, arrays="all")
    assert len(both) == NF + NB
    order = both.attributes["arrays"]  # file order (HDF5: alphabetical)
    assert sorted(order) == ["boundary", "fluid"]
    sizes = {"fluid": NF, "boundary": NB}
    np.testing.assert_array_equal(both.fields["array_index"],
                                  np.repeat([0, 1], [sizes[k] for k in order]))
    assert set(read(p, fields=["gid"]).fields) == {"gid"}
    wide = read(p, radius_scale=3.0)  # QuinticSpline / Gaussian: support 3h
    np.testing.assert_allclose(wide.smoothing_length, 1.5 * f["h"], rtol=1e-15)
    with pytest.raises(ReaderError) as e:
        read(p, arrays="solid")
    assert e.value.field == "arrays" and "fluid" in str(e.value)


def test_pysph_2d_without_z_and_rho(tmp_path):
    props = pysph_arrays(NF, with_z=False)
    del props["rho"]
    p = write_pysph_hdf5(tmp_path / "two_d_0.hdf5", {"water": props})
    q = read(p)  # the only array
    assert q.attributes["arrays"] == ["water"] and q.attributes["z_missing"]
    np.testing.assert_array_equal(q.positions[:, 2], 0.0)
    np.testing.assert_allclose(q.density, props["m"] * (1.2 / props["h"]) ** 3, rtol=1e-15)


def test_pysph_bad_files(tmp_path):
    props = pysph_arrays(NF)
    del props["h"]
    p = write_pysph_npz(tmp_path / "noh.npz", {"fluid": props})
    with pytest.raises(ReaderError) as e:
        read(p)
    assert e.value.field == "fluid/h"
    props = pysph_arrays(NF)
    props["m"] = props["m"][:-1]
    p = write_pysph_hdf5(tmp_path / "short.hdf5", {"fluid": props})
    with pytest.raises(ReaderError) as e:
        read(p)
    assert e.value.field == "fluid/m"
    p = tmp_path / "v3.npz"
    np.savez(p, version=3, particles={}, solver_data={})
    with pytest.raises(ReaderError) as e:
        read(p)
    assert e.value.field == "version"
    two = {"a": pysph_arrays(5), "b": pysph_arrays(5)}
    p = write_pysph_hdf5(tmp_path / "two.hdf5", two)
    with pytest.raises(ReaderError) as e:
        read(p)
    assert e.value.field == "arrays"


class _Evil:
    def __reduce__(self):
        return (builtins.eval, ("__import__('tests_marker_never_imported')",))


def test_pysph_pickle_is_restricted(tmp_path):
    """The dicts in PySPH's .npz are pickles: only arrays/dicts/numbers are built."""
    particles = {"fluid": {"properties": {}, "constants": {}, "arrays": pysph_arrays(4),
                           "evil": _Evil()}}
    p = tmp_path / "evil.npz"
    np.savez(p, version=2, particles=particles, solver_data=SOLVER)
    with pytest.raises(ReaderError) as e:
        read(p)
    assert e.value.field == "particles.npy" and "refusing" in str(e.value)
    # our own .npz layout is still ours
    ours = tmp_path / "ours.npz"
    np.savez(ours, positions=np.zeros((3, 3)), smoothing_length=np.ones(3), mass=np.ones(3))
    assert sio.sniff(ours) == "npz"


# -- SWIFT written by swiftsimio's own Writer ----------------------------------------------------

def write_swiftsimio(path, n=150, a=0.5):
    """A gas snapshot written by swiftsimio.Writer (API of swiftsimio 9 and of >= 10).
    Returns the arrays, the a-exponents asked for, and the scale factor in the file."""
    swiftsimio = pytest.importorskip("swiftsimio")
    unyt = pytest.importorskip("unyt")
    r = np.random.default_rng(5)
    box = 10.0
    vals = {"pos": r.random((n, 3)) * box, "vel": r.normal(size=(n, 3)),
            "m": r.random(n) + 0.5, "u": r.random(n) + 1.0, "hs": r.random(n) * 0.5 + 0.2}
    major = int(swiftsimio.__version__.split(".")[0])
    if major >= 10:
        from swiftsimio import cosmo_array
        from swiftsimio.metadata.writer.unit_systems import cosmo_units

        def ca(v, unit, aexp):
            return cosmo_array(v, unit, comoving=True, scale_factor=a, scale_exponent=aexp)
        w = swiftsimio.Writer(unit_system=cosmo_units, boxsize=ca([box] * 3, unyt.Mpc, 1),
                              scale_factor=a)
        w.gas.coordinates = ca(vals["pos"], unyt.Mpc, 1)
        w.gas.velocities = ca(vals["vel"], unyt.km / unyt.s, 0)
        w.gas.masses = ca(vals["m"], 1e10 * unyt.Msun, 0)
        w.gas.internal_energy = ca(vals["u"], (unyt.km / unyt.s) ** 2, -2)
        w.gas.smoothing_lengths = ca(vals["hs"], unyt.Mpc, 1)
        exps, a_file = {"pos": 1, "vel": 0, "m": 0, "u": -2, "hs": 1}, a
    else:  # swiftsimio 9: plain unyt arrays, fixed exponents, no scale factor in the file
        from swiftsimio.units import cosmo_units
        w = swiftsimio.Writer(cosmo_units, [box] * 3 * unyt.Mpc)
        w.gas.coordinates = vals["pos"] * unyt.Mpc
        w.gas.velocities = vals["vel"] * unyt.km / unyt.s
        w.gas.masses = vals["m"] * 1e10 * unyt.Msun
        w.gas.internal_energy = vals["u"] * (unyt.km / unyt.s) ** 2
        w.gas.smoothing_length = vals["hs"] * unyt.Mpc
        exps, a_file = {"pos": 1, "vel": 0, "m": 0, "u": 0, "hs": 0}, 1.0
    w.write(str(path))
    return vals, exps, a_file


def test_swiftsimio_writer_snapshot(tmp_path):
    p = tmp_path / "swift_0000.hdf5"
    vals, exps, a = write_swiftsimio(p)
    import swiftsimio
    assert sio.sniff(p) == "gadget_hdf5"
    q = read(p)
    assert q.attributes["code"] == "swift"
    assert q.attributes["scale_factor"] == pytest.approx(a)
    np.testing.assert_allclose(q.positions, vals["pos"], rtol=1e-15)
    np.testing.assert_allclose(q.mass, vals["m"], rtol=1e-15)
    np.testing.assert_allclose(q.smoothing_length, 1.825742 * vals["hs"] / 2, rtol=1e-15)
    np.testing.assert_allclose(q.fields["u"], vals["u"], rtol=1e-15)
    np.testing.assert_allclose(q.fields["vy"], vals["vel"][:, 1], rtol=1e-15)
    # swiftsimio's own reader sees the same raw values
    d = swiftsimio.load(str(p)).gas
    np.testing.assert_allclose(q.positions, np.asarray(d.coordinates), rtol=1e-15)
    np.testing.assert_allclose(q.mass, np.asarray(d.masses), rtol=1e-15)
    hs = getattr(d, "smoothing_lengths", None)
    hs = d.smoothing_length if hs is None else hs
    np.testing.assert_allclose(q.smoothing_length * 2 / 1.825742, np.asarray(hs), rtol=1e-15)
    # physical: the a-exponents the snapshot was written with
    ph = read(p, physical=True)
    np.testing.assert_allclose(ph.positions, vals["pos"] * a ** exps["pos"], rtol=1e-12)
    np.testing.assert_allclose(ph.mass, vals["m"] * a ** exps["m"], rtol=1e-12)
    np.testing.assert_allclose(ph.smoothing_length,
                               1.825742 * vals["hs"] / 2 * a ** exps["hs"], rtol=1e-12)
    np.testing.assert_allclose(ph.fields["u"], vals["u"] * a ** exps["u"], rtol=1e-12)
    np.testing.assert_allclose(ph.fields["vx"], vals["vel"][:, 0] * a ** exps["vel"],
                               rtol=1e-12)
    np.testing.assert_allclose(ph.density, ph.mass * (1.2 / ph.smoothing_length) ** 3,
                               rtol=1e-12)
    assert ph.attributes["physical_unscaled"] == []


# -- physical=True on h5py-written GADGET-4 and EAGLE layouts -----------------------------------

def write_cosmo(path, scheme, mass_table=False, a=0.25, hub=0.7, n=60):
    r = np.random.default_rng(3)
    v = {"Coordinates": r.random((n, 3)), "Velocities": r.normal(size=(n, 3)),
         "Masses": r.random(n) + 0.1, "SmoothingLength": r.random(n) * 0.1 + 0.01,
         "Density": r.random(n) + 0.5, "InternalEnergy": r.random(n),
         "Temperature": r.random(n)}
    exps = {"Coordinates": (1, -1), "Velocities": (0.5, 0), "Masses": (0, -1),
            "SmoothingLength": (1, -1), "Density": (-3, 2), "InternalEnergy": (0, 0)}
    names = {"gadget4": ("a_scaling", "h_scaling"),
             "eagle": ("aexp-scale-exponent", "h-scale-exponent")}[scheme]
    with h5py.File(path, "w") as f:
        hd = f.create_group("Header")
        hd.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0], np.int32)
        hd.attrs["MassTable"] = np.array([0.3 if mass_table else 0.0, 0, 0, 0, 0, 0])
        hd.attrs["Redshift"] = 1 / a - 1
        hd.attrs["HubbleParam"] = hub
        if scheme == "eagle":
            hd.attrs["ExpansionFactor"] = a
            f.create_group("Constants")
            f.create_group("RuntimePars")
        else:
            hd.attrs["Time"] = a
        g = f.create_group("PartType0")
        for k, arr in v.items():
            if k == "Masses" and mass_table:
                continue
            ds = g.create_dataset(k, data=arr)
            if k in exps:  # Temperature declares none
                ds.attrs[names[0]] = exps[k][0]
                ds.attrs[names[1]] = exps[k][1]
    return v, exps


@pytest.mark.parametrize("scheme", ["gadget4", "eagle"])
@pytest.mark.parametrize("mass_table", [False, True])
def test_physical_scale_factors(tmp_path, scheme, mass_table):
    a, hub = 0.25, 0.7
    p = tmp_path / f"{scheme}.hdf5"
    v, exps = write_cosmo(p, scheme, mass_table, a, hub)

    def f(k):
        return a ** exps[k][0] * hub ** exps[k][1]
    como = read(p)
    ph = read(p, physical=True)
    np.testing.assert_array_equal(como.positions, v["Coordinates"])
    np.testing.assert_allclose(ph.positions, v["Coordinates"] * f("Coordinates"), rtol=1e-14)
    np.testing.assert_allclose(ph.smoothing_length,
                               v["SmoothingLength"] / 2 * f("SmoothingLength"), rtol=1e-14)
    np.testing.assert_allclose(ph.density, v["Density"] * f("Density"), rtol=1e-14)
    np.testing.assert_allclose(ph.fields["vz"], v["Velocities"][:, 2] * f("Velocities"),
                               rtol=1e-14)
    m = np.full(len(v["Masses"]), 0.3) if mass_table else v["Masses"]
    np.testing.assert_allclose(ph.mass, m / hub, rtol=1e-14)  # h^-1, also for the MassTable
    np.testing.assert_array_equal(ph.fields["Temperature"], v["Temperature"])
    assert ph.attributes["physical_unscaled"] == ["Temperature"]
    assert ph.attributes["scale_factor"] == pytest.approx(a)
    assert como.attributes["field_units"]["Density"]["a_exp"] == -3
