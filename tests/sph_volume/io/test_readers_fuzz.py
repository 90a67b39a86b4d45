"""Fuzz: mutated real files (bit flips, truncation, swapped and zeroed blocks) must read or
raise the readers' own error -- nothing else. benchmarks/fuzz_readers.py runs more cases."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from tests.shared_data import shared_data

pytest.importorskip("h5py")
ROOT = Path(__file__).resolve().parents[3]


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_readers",
                                                  ROOT / "benchmarks" / "fuzz_readers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CASES = 2500   # docs/readers.md promises 2 500 mutations per run (about 55 s here)


def test_fuzz_readers(tmp_path):
    shared_data("phantom/adiabatic_00000.h5")
    shared_data("splishsplash")
    fuzz = _fuzz_module()
    rep = fuzz.run(n_cases=CASES, seed=12345, workdir=tmp_path)
    assert not rep["failures"], "\n".join(
        f"{f['seed_file']} {f['mutation']} ({f['outcome']}): {f['error']}"
        for f in rep["failures"][:5])
    assert rep["cases"] == CASES, rep
    # every outcome happens: errors, mutations that changed nothing, values that changed
    assert rep["reader_error"] > 0 and rep["ok_same"] > 0 and rep["ok_changed"] > 0, rep
    assert rep["slowest_case"]["seconds"] < fuzz.HANG_SECONDS, rep["slowest_case"]


def test_fuzz_classifies_silent_truncation_as_failure(tmp_path):
    """The classifier itself: a truncated file that reads into fewer particles fails."""
    import numpy as np
    fuzz = _fuzz_module()
    rng = np.random.default_rng(0)
    x = rng.random((20, 3))
    full, cut = tmp_path / "full.csv", tmp_path / "cut.csv"
    rows = ["x,y,z,h,mass"] + [",".join(f"{v:.17g}" for v in (*p, 0.1, 1.0)) for p in x]
    full.write_text("\n".join(rows) + "\n")
    cut.write_text("\n".join(rows[:15]) + "\n")     # cut at a line end: still a valid CSV
    from sph_volume.io import read
    ref = read(full)
    outcome, problem = fuzz.classify(str(cut), None, {}, "truncate", ref)
    assert outcome == "ok_changed" and "truncated" in problem
    assert fuzz.classify(str(full), None, {}, "flip", ref) == ("ok_same", None)


# -- memory: damaged headers must not make a reader allocate what they claim -------------

def peak_bytes(fn):
    """(result or exception, peak bytes NumPy/Python allocated while ``fn`` ran)."""
    import tracemalloc
    tracemalloc.start()
    try:
        try:
            out = fn()
        except Exception as exc:  # noqa: BLE001 - the error is part of the result
            out = exc
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


#: fixed allowance beside 2 x the file: h5py's and zipfile's own buffers (measured 11 KB
#: and 69 KB for the cases below)
OVERHEAD = 256 * 1024


def test_damaged_hdf5_dataspace_is_refused_before_it_is_allocated(tmp_path):
    """The worst case the memory fuzz found: a compressed dataset's dims (here xyz and
    vxyz: 1000 -> 1 000 000 rows, in both dims and maxdims, so HDF5 opens it) made h5py
    allocate 24 MB for a 70 KB file before the read failed. The stored chunks tell how
    much the file really holds."""
    import struct
    import h5py
    from tests.sph_volume.io.test_readers import write_phantom
    from sph_volume.errors import ReaderError
    from sph_volume.io import read
    path = tmp_path / "d.h5"
    write_phantom(path, n=1000)
    with h5py.File(path, "a") as f:
        x = f["particles/xyz"][()]
        del f["particles/xyz"]
        f.create_dataset("particles/xyz", data=x, compression="gzip", chunks=(1000, 3))
    blob = bytearray(path.read_bytes())
    dims = struct.pack("<QQ", 1000, 3)
    at = [i for i in range(len(blob) - 15) if blob[i:i + 16] == dims]
    assert at, "no dataspace found to damage"
    for i in at:
        blob[i:i + 8] = struct.pack("<Q", 1_000_000)
    path.write_bytes(bytes(blob))
    err, peak = peak_bytes(lambda: read(path))
    assert isinstance(err, ReaderError) and "claims" in str(err), err
    assert peak < 2 * len(blob) + OVERHEAD, peak


def test_damaged_npy_header_in_an_npz_is_refused_before_it_is_allocated(tmp_path):
    """An .npz member whose header claims 1e8 rows (2.4 GB) for 24 KB of data: NumPy
    allocates the claimed array before reading an archive member."""
    import numpy as np
    from sph_volume.errors import ReaderError
    from sph_volume.io import read
    path = tmp_path / "d.npz"
    np.savez(path, positions=np.random.default_rng(0).random((1000, 3)),
             smoothing_length=np.full(1000, 0.1), mass=np.ones(1000))
    blob = path.read_bytes()
    old, new = b"(1000, 3), }", b"(100000000, 3), }"
    i = blob.index(old)
    pad = len(new) - len(old)    # taken from the header's padding spaces: same length
    assert blob[i + len(old):i + len(old) + pad] == b" " * pad
    path.write_bytes(blob[:i] + new + blob[i + len(old) + pad:])
    err, peak = peak_bytes(lambda: read(path))
    assert isinstance(err, ReaderError) and err.field == "positions", err
    assert peak < 2 * len(blob) + OVERHEAD, peak


def test_fuzz_memory_per_seed(tmp_path):
    """Three mutations of every seed with tracemalloc on: no case allocates more than
    2 x what its file decodes into + MEMORY_FIXED (a failure of the run otherwise)."""
    shared_data("phantom/adiabatic_00000.h5")
    shared_data("splishsplash")
    fuzz = _fuzz_module()
    seeds = fuzz.seed_files(tmp_path)
    rep = fuzz.run(n_cases=3 * len(seeds), seed=7, seeds=seeds, workdir=tmp_path,
                   track_memory=True)
    assert not rep["failures"], rep["failures"][:3]
    rows = rep["memory"]["rows"]
    assert len(rows) == len(seeds) and all(r["worst_ratio"] for r in rows), rows
    assert rep["memory"]["worst"]["ratio"] == max(r["worst_ratio"] for r in rows)
