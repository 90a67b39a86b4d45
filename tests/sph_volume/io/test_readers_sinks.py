"""Phantom sink particles read on their own (issue 12 item 1): ``types="sinks"`` on the
HDF5 and native binary dumps, the size rule (h = hsoft, else accretion radius / 2),
merged sinks dropped, and the real dump's header (no sinks) giving a clear error."""
import numpy as np
import pytest

from tests.shared_data import shared_data
from tests.sph_volume.io.test_readers import write_phantom

from sph_volume import io as sio
from sph_volume.errors import ReaderError

PHANTOM = "phantom/adiabatic_00000.h5"
# Phantom's xyzmh_ptmass columns x y z m h(acc) hsoft maccreted; the third sink is a
# merged one (Phantom sets m = -1 on the sink that was swallowed)
SINKS = np.array([[0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 1e-3],
                  [1.0, 2.0, 3.0, 2.0e-3, 0.2, 0.3, 0.0],
                  [5.0, 5.0, 5.0, -1.0, 0.1, 0.0, 0.0]])
SINK_V = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5], [0.0, 0.0, 0.0]])
RNG = np.random.default_rng(3)
X, H = RNG.normal(size=(50, 3)), np.full(50, 0.1)


def check_sinks(p, rtol):
    """What a user should get from the SINKS above, whatever the file format."""
    alive = SINKS[:2]
    assert len(p) == 2 and p.attributes["n_dead_sinks"] == 1
    np.testing.assert_allclose(p.positions, alive[:, :3], rtol=rtol)
    np.testing.assert_allclose(p.mass, alive[:, 3], rtol=rtol)
    # sink 0: no softening -> support ends at the accretion radius; sink 1: h = hsoft
    np.testing.assert_allclose(p.smoothing_length, [0.25, 0.3], rtol=rtol)
    np.testing.assert_allclose(p.fields["h_acc"], alive[:, 4], rtol=rtol)
    np.testing.assert_allclose(p.fields["vx"], SINK_V[:2, 0], rtol=rtol)
    np.testing.assert_allclose(p.fields["speed"], np.linalg.norm(SINK_V[:2], axis=1),
                               rtol=rtol)
    np.testing.assert_allclose(p.density, p.mass * (1.2 / p.smoothing_length) ** 3,
                               rtol=1e-12)
    assert p.attributes["types"] == ["sinks"] and "hsoft (1)" in p.attributes["h_from"]


@pytest.mark.parametrize("nblocks", [1, 3])
def test_sinks_from_our_binary_writer(tmp_path, nblocks):
    path = sio.write_phantom_binary(tmp_path / "star_00001", X, H, massoftype=1e-6,
                                    sinks=SINKS, sink_vxyz=SINK_V, nblocks=nblocks)
    check_sinks(sio.read(path, types="sinks"), rtol=1e-15)   # double precision: exact
    gas = sio.read(path)                                      # the gas is unchanged
    assert len(gas) == 50 and gas.attributes["n_sinks"] == 3
    np.testing.assert_array_equal(gas.positions, X)


def test_sinks_from_a_phantom_hdf5_layout(tmp_path):
    path = tmp_path / "star_00001.h5"
    write_phantom(path, n=20, sinks={"xyz": SINKS[:, :3], "m": SINKS[:, 3],
                                     "h": SINKS[:, 4], "hsoft": SINKS[:, 5],
                                     "maccreted": SINKS[:, 6], "vxyz": SINK_V,
                                     "spinxyz": np.zeros((3, 3)), "tlast": np.zeros(3)})
    p = sio.read(path, types="sinks")
    check_sinks(p, rtol=1e-7)                                 # Phantom writes float32
    assert {"spinx", "spiny", "spinz", "tlast", "maccreted"} <= set(p.fields)
    only_v = sio.read(path, types="sinks", fields=["vxyz"])
    assert {"vx", "vy", "vz", "h_acc", "speed"} == set(only_v.fields)


def test_sinks_cannot_be_mixed_with_sph_types(tmp_path):
    path = sio.write_phantom_binary(tmp_path / "s_00000", X, H, massoftype=1e-6,
                                    sinks=SINKS)
    with pytest.raises(ReaderError) as e:
        sio.read(path, types=["gas", "sinks"])
    assert "on their own" in str(e.value) and e.value.field == "itype"


def test_a_sink_without_size_or_every_sink_merged_is_an_error(tmp_path):
    bare = SINKS.copy()
    bare[0, 4:6] = 0.0
    path = sio.write_phantom_binary(tmp_path / "a_00000", X, H, massoftype=1e-6, sinks=bare)
    with pytest.raises(ReaderError, match="neither an accretion radius"):
        sio.read(path, types="sinks")
    merged = SINKS.copy()
    merged[:, 3] = -1.0
    path = sio.write_phantom_binary(tmp_path / "b_00000", X, H, massoftype=1e-6,
                                    sinks=merged)
    with pytest.raises(ReaderError, match="merged"):
        sio.read(path, types="sinks")


def test_real_dump_without_sinks_says_so():
    """adiabatic_00000.h5 has an empty sinks/ group and header nptmass = 0."""
    path = shared_data(PHANTOM)
    gas = sio.read(path)
    assert gas.attributes["nptmass"] == 0 and gas.attributes["n_sinks"] == 0
    with pytest.raises(ReaderError) as e:
        sio.read(path, types="sinks")
    assert e.value.field == "sinks" and "nptmass = 0" in str(e.value)
    assert "adiabatic_00000.h5" in str(e.value)
