"""Fuzz: mutated real files (bit flips, truncation, swapped and zeroed blocks) must read or
raise the readers' own error -- nothing else. benchmarks/fuzz_readers.py runs more cases."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from shared_data import shared_data

pytest.importorskip("h5py")
ROOT = Path(__file__).resolve().parents[1]


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_readers",
                                                  ROOT / "benchmarks" / "fuzz_readers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CASES = 2500   # docs/readers.md promises 2 500 mutations per run (about 20 s here)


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
