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


def test_fuzz_readers(tmp_path):
    shared_data("phantom/adiabatic_00000.h5")
    shared_data("splishsplash")
    fuzz = _fuzz_module()
    rep = fuzz.run(n_cases=2500, seed=12345, workdir=tmp_path, time_budget=25.0)
    assert not rep["failures"], "\n".join(
        f"{f['seed_file']} {f['mutation']}: {f['error']}\n{f['traceback']}"
        for f in rep["failures"][:5])
    assert rep["cases"] >= 1000, rep  # a slow machine still runs a real number of cases
    assert rep["reader_error"] > 0 and rep["ok"] > 0
