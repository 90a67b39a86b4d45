"""Fuzz the readers with mutated real files: bit flips, truncation, swapped blocks.

Each case must either read (Particles) or raise the readers' own errors (ReaderError or
ParticleDataError) with a one-line message naming the file; anything else -- another
exception, a hang over 10 s, a truncated file that reads into different particles (silent
damage) -- is a bug. Reads are told apart: ``ok_same`` (equal to the unmutated file)
and ``ok_changed`` (a flipped value is still a valid file) are counted separately.

    python benchmarks/fuzz_readers.py [--cases 20000] [--seed 1] [--out report.json]
                                      [--memory]   # + peak allocation per seed and mutation

tests/sph_volume/io/test_readers_fuzz.py runs a few thousand cases through :func:`run`.
"""
from __future__ import annotations

import argparse
import gzip
import json
import os
import sys
import tempfile
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sph_volume.errors import MAX_MESSAGE, ParticleDataError, ReaderError  # noqa: E402


def seed_files(workdir):
    """(name, bytes, format, options) of the files to mutate: the real ones in
    ../shared/data plus files our writers make (npz, GADGET binary, Phantom binary in
    Phantom's layout) and PySPH layouts (.npz with its pickled dicts, .hdf5)."""
    from sph_volume import io as sio
    out = []
    ph = SHARED / "phantom" / "adiabatic_00000.h5"
    sp = SHARED / "splishsplash"
    fluid = {"particle_radius": 0.025}
    if ph.exists():
        out.append(("phantom.h5", ph.read_bytes(), "phantom_hdf5", {}))
        p = sio.read_phantom_hdf5(ph, types="all")
        sub = p.subset(slice(0, 2000))
        npz = Path(workdir) / "seed.npz"
        sio.write_npz(npz, sub, compressed=False)
        out.append(("seed.npz", npz.read_bytes(), "npz", {}))
        g = Path(workdir) / "seed.g2"
        for fmt, endian in ((2, "<"), (1, ">")):
            sio.write_gadget(g, sub.positions, np.column_stack([sub.fields[c] for c in
                                                                 ("vx", "vy", "vz")]),
                             np.arange(len(sub)), masses=sub.mass, u=sub.fields["u"],
                             rho=sub.density, hsml=2 * sub.smoothing_length, fmt=fmt,
                             endian=endian)
            out.append((f"seed_f{fmt}{endian}.g2", g.read_bytes(), "gadget", {}))
        vel = np.column_stack([sub.fields[c] for c in ("vx", "vy", "vz")])
        for double, endian, nblocks in ((True, "<", 2), (False, ">", 1)):
            pb = Path(workdir) / "seed_00000"
            sio.write_phantom_binary(pb, sub.positions, sub.smoothing_length,
                                     massoftype=p.attributes["massoftype"],
                                     hfact=p.attributes["hfact"], itype=sub.fields["itype"],
                                     vxyz=vel, u=sub.fields["u"], double=double,
                                     endian=endian, nblocks=nblocks,
                                     sinks=np.ones((2, 4)) if nblocks > 1 else None)
            out.append((f"phantom_{'r8' if double else 'r4'}{endian}_00000", pb.read_bytes(),
                        "phantom_binary", {"types": "all"}))
        out.extend(_pysph_seeds(workdir, sub, vel))
    if (sp / "dam_break_frame_9_6859_particles.bgeo").exists():
        raw = (sp / "dam_break_frame_9_6859_particles.bgeo").read_bytes()
        out.append(("dam.bgeo", raw, "bgeo", fluid))
        out.append(("dam_raw.bgeo", gzip.decompress(raw), "bgeo", fluid))
    if (sp / "double_dam_break_frame_01_4732_particles.vtk").exists():
        out.append(("dam.vtk", (sp / "double_dam_break_frame_01_4732_particles.vtk")
                    .read_bytes(), "vtk", fluid))
    if (sp / "fluid_250_particles.vtu").exists():
        out.append(("fluid.vtu", (sp / "fluid_250_particles.vtu").read_bytes(), "vtu", fluid))
    return out


def _pysph_seeds(workdir, sub, vel):
    """The same particles in PySPH's two output layouts (pysph/solver/output.py)."""
    props = {"x": sub.positions[:, 0], "y": sub.positions[:, 1], "z": sub.positions[:, 2],
             "h": sub.smoothing_length, "m": sub.mass, "rho": sub.density,
             "u": vel[:, 0], "v": vel[:, 1], "w": vel[:, 2]}
    info = {k: {"name": k, "type": "double", "default": 0.0, "stride": 1, "data": None}
            for k in props}
    solver = {"t": 0.0, "dt": 1e-3, "count": 0}
    npz = Path(workdir) / "seed_pysph.npz"
    np.savez(npz, version=2, solver_data=solver,
             particles={"fluid": {"properties": info, "constants": {}, "arrays": props,
                                  "output_property_arrays": list(props)}})
    out = [("pysph.npz", npz.read_bytes(), "pysph", {})]
    try:
        import h5py
    except ImportError:
        return out
    h5 = Path(workdir) / "seed_pysph.hdf5"
    with h5py.File(h5, "w") as f:
        f.create_group("solver_data").attrs.update(solver)
        arrays = f.create_group("particles/fluid/arrays")
        f.create_group("particles/fluid/constants")
        for k, v in props.items():
            ds = arrays.create_dataset(k, data=v)
            ds.attrs.update({"stored": True, "stride": 1, "name": k, "type": "double"})
    out.append(("pysph.hdf5", h5.read_bytes(), "pysph", {}))
    return out


def mutate(data, rng):
    """One random mutation: (kind, bytes)."""
    b = bytearray(data)
    n = len(b)
    kind = rng.choice(["flip", "flip", "flip", "truncate", "swap", "zero", "head_flip"])
    if kind in ("flip", "head_flip"):
        lim = min(n, 4096) if kind == "head_flip" else n  # headers hold the structure
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(0, lim))
            b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == "truncate":
        b = b[: int(rng.integers(0, n))]
    elif kind == "swap":
        size = int(rng.integers(1, max(2, n // 8)))
        i, j = sorted(int(x) for x in rng.integers(0, max(1, n - size), 2))
        if j - i >= size:
            b[i:i + size], b[j:j + size] = b[j:j + size], b[i:i + size]
    else:
        i = int(rng.integers(0, n))
        size = int(rng.integers(1, 64))
        b[i:i + size] = bytes(len(b[i:i + size]))
    return kind, bytes(b)


HANG_SECONDS = 10.0


def same_particles(a, b):
    """True if two Particles hold the same values (a mutation that changed nothing read)."""
    if len(a) != len(b) or set(a.fields) != set(b.fields):
        return False
    pairs = [(a.positions, b.positions), (a.smoothing_length, b.smoothing_length),
             (a.mass, b.mass), (a.density, b.density)]
    pairs += [(a.fields[k], b.fields[k]) for k in a.fields]
    return all(np.array_equal(x, y) for x, y in pairs)


def _bad_message(exc, path):
    """Why a reader error's text breaks the rules (one printable line of at most 300
    characters naming the file), or None."""
    msg = str(exc)
    if len(msg) > MAX_MESSAGE or not msg.isprintable():
        return f"message of {len(msg)} characters, printable={msg.isprintable()}"
    if os.path.basename(path) not in msg:
        return "message does not name the file"
    return None


def classify(path, fmt, opts, kind, reference):
    """(outcome, failure text or None) of reading one mutated file.

    Outcomes: ``ok_same`` (reads, equal to the unmutated file), ``ok_changed`` (reads,
    different values: a flipped value bit is still a valid file), ``reader_error``,
    ``particle_error``. Failures: any other exception, an error message that breaks the
    rules, and a *truncated* file that reads into different particles (silent damage:
    cutting bytes off must never go unnoticed)."""
    from sph_volume import io as sio
    try:
        got = sio.read(path, format=fmt, **opts)
    except ReaderError as exc:
        return "reader_error", _bad_message(exc, path)
    except ParticleDataError as exc:
        return "particle_error", _bad_message(exc, path)
    except Exception as exc:  # noqa: BLE001 - this is what we hunt
        return "exception", f"{type(exc).__name__}: {exc}"
    if reference is not None and same_particles(got, reference):
        return "ok_same", None
    if kind == "truncate":
        return "ok_changed", (f"truncated file read into {len(got)} particles "
                              f"(unmutated: {len(reference) if reference else '?'})")
    return "ok_changed", None


def _references(seeds, tmp):
    """The unmutated read of every seed (None where the seed itself does not read)."""
    from sph_volume import io as sio
    out = {}
    for name, data, fmt, opts in seeds:
        path = os.path.join(tmp, f"ref_{name}")
        with open(path, "wb") as fh:
            fh.write(data)
        try:
            out[name] = sio.read(path, format=fmt, **opts)
        except (ReaderError, ParticleDataError):
            out[name] = None
    return out


def _decoded_size(blob):
    """Bytes of the file once decompressed (gzip'ed .bgeo)."""
    if blob[:2] == b"\x1f\x8b":
        try:
            return len(gzip.decompress(blob))
        except (OSError, EOFError, ValueError, zlib.error):
            return len(blob)
    return len(blob)


def _hdf5_dataset_bytes(path):
    """Bytes of an HDF5 file's datasets uncompressed (0 if it is not HDF5)."""
    try:
        import h5py
        total = [0]
        with h5py.File(path, "r") as f:
            f.visititems(lambda _, o: total.__setitem__(0, total[0] + o.nbytes)
                         if isinstance(o, h5py.Dataset) else None)
        return total[0]
    except Exception:  # noqa: BLE001 - not HDF5, or unreadable: no such yardstick
        return 0


def particles_bytes(p):
    """Bytes of the arrays a Particles holds (what the file decodes into)."""
    arrays = [p.positions, p.smoothing_length, p.mass, p.density, *p.fields.values()]
    return sum(a.nbytes for a in arrays)


def decoded_bytes(blob, path, reference):
    """The memory yardstick of a seed: what the undamaged file decodes into, the larger of
    its bytes decompressed (gzip; HDF5 datasets uncompressed) and the arrays of the
    Particles it reads into (float64: a float32 file's values take twice its bytes)."""
    return max(_decoded_size(blob), _hdf5_dataset_bytes(path),
               particles_bytes(reference) if reference is not None else 0)


#: the memory target: peak <= MEMORY_RATIO x the decoded file + MEMORY_FIXED bytes (the
#: parsers' fixed costs: meshio's XML parse of the 16 KB VTU seed alone takes 187 KB)
MEMORY_RATIO, MEMORY_FIXED = 2.0, 256 * 1024


def run(n_cases=3000, seed=1, seeds=None, workdir=None, verbose=False, track_memory=False):
    """Run exactly ``n_cases`` mutations spread over the seed files; returns a report.

    ``report["failures"]`` lists every case that raised something other than the
    readers' own errors, broke the message rules, took over 10 s (a hang), or read a
    truncated file into different particles. ``track_memory``: also each case's peak
    Python/NumPy allocation (tracemalloc) against the seed's decoded size
    (:func:`decoded_bytes`): ``report["memory"]`` has the worst ratio per seed and
    mutation, and a case over MEMORY_RATIO x decoded + MEMORY_FIXED is a failure."""
    rng = np.random.default_rng(seed)
    tmp = tempfile.mkdtemp(prefix="sph_fuzz_") if workdir is None else str(workdir)
    seeds = seed_files(tmp) if seeds is None else seeds
    if not seeds:
        raise RuntimeError(f"no seed files (is {SHARED} there?)")
    refs = _references(seeds, tmp)
    decoded = {name: decoded_bytes(data, os.path.join(tmp, f"ref_{name}"), refs[name])
               for name, data, _, _ in seeds}
    stats = {k: 0 for k in ("ok_same", "ok_changed", "reader_error", "particle_error",
                            "exception")}
    failures, slowest, memory = [], (0.0, None), {}
    t0 = time.perf_counter()
    for k in range(n_cases):
        name, data, fmt, opts = seeds[k % len(seeds)]
        kind, blob = mutate(data, rng)
        path = os.path.join(tmp, f"case_{name}")
        with open(path, "wb") as fh:
            fh.write(blob)
        use_fmt = fmt if k % 2 == 0 else None  # half by name, half sniffed
        if track_memory:
            tracemalloc.start()
        t = time.perf_counter()
        outcome, problem = classify(path, use_fmt, opts, kind, refs[name])
        dt = time.perf_counter() - t
        if track_memory:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            if peak > memory.get((name, kind), (0,))[0]:
                memory[(name, kind)] = (peak, k)
                if peak > MEMORY_RATIO * decoded[name] + MEMORY_FIXED:
                    problem = problem or (f"peak allocation {peak} bytes, over "
                                          f"{MEMORY_RATIO:g} x the decoded file "
                                          f"({decoded[name]} bytes) + {MEMORY_FIXED}")
        stats[outcome] += 1
        if dt > HANG_SECONDS:
            problem = f"took {dt:.1f} s (a hang)"
        if problem:
            failures.append({"case": k, "seed_file": name, "mutation": kind,
                             "format": use_fmt, "outcome": outcome, "error": problem})
            if verbose:
                print(failures[-1], file=sys.stderr)
        if dt > slowest[0]:
            slowest = (dt, f"{name} {kind}")
    return {"cases": n_cases, "seconds": time.perf_counter() - t0, **stats,
            "ok": stats["ok_same"] + stats["ok_changed"], "failures": failures,
            "slowest_case": {"seconds": slowest[0], "what": slowest[1]},
            "memory": _memory_table(memory, decoded, seeds) if track_memory else None}


def _memory_table(memory, decoded, seeds):
    """Per seed file: decoded bytes and, per mutation kind, the worst peak allocation over
    the decoded size; plus the worst case of all."""
    rows = []
    for name, data, _, _ in seeds:
        kinds = {kind: round(peak / decoded[name], 2)
                 for (n, kind), (peak, _) in sorted(memory.items()) if n == name}
        rows.append({"seed": name, "file_bytes": len(data), "decoded_bytes": decoded[name],
                     "worst_ratio": max(kinds.values(), default=None), **kinds})
    worst = max(memory.items(), key=lambda kv: kv[1][0] / decoded[kv[0][0]], default=None)
    return {"rows": rows, "worst": None if worst is None else {
        "seed": worst[0][0], "mutation": worst[0][1], "case": worst[1][1],
        "peak_bytes": worst[1][0], "ratio": round(worst[1][0] / decoded[worst[0][0]], 2)}}


def print_memory_table(table):
    kinds = ["flip", "head_flip", "truncate", "swap", "zero"]
    print(f"{'seed':28s} {'file B':>9s} {'decoded B':>10s} "
          + " ".join(f"{k:>9s}" for k in kinds) + f" {'worst':>7s}")
    for r in table["rows"]:
        print(f"{r['seed']:28s} {r['file_bytes']:9d} {r['decoded_bytes']:10d} "
              + " ".join(f"{r.get(k, float('nan')):9.2f}" for k in kinds)
              + f" {r['worst_ratio'] or float('nan'):7.2f}")
    w = table["worst"]
    if w:
        print(f"worst peak / decoded file: {w['ratio']} ({w['seed']}, {w['mutation']}, "
              f"case {w['case']}, {w['peak_bytes']} bytes); target <= {MEMORY_RATIO:g} x "
              f"decoded + {MEMORY_FIXED // 1024} KiB")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="write the report as JSON here")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--memory", action="store_true",
                    help="measure each case's peak allocation (tracemalloc; slower)")
    a = ap.parse_args(argv)
    rep = run(a.cases, a.seed, verbose=a.verbose, track_memory=a.memory)
    brief = {k: v for k, v in rep.items() if k not in ("failures", "memory")}
    brief["n_failures"] = len(rep["failures"])
    print(json.dumps(brief, indent=2))
    if rep["memory"]:
        print_memory_table(rep["memory"])
    for f in rep["failures"][:20]:
        print(f"case {f['case']} {f['seed_file']} {f['mutation']} ({f['outcome']}): "
              f"{f['error']}")
    if a.out:
        Path(a.out).write_text(json.dumps(rep, indent=2))
    return 1 if rep["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
