"""The particle-radius estimate of fluid files on frames SPlisHSPlasH writes itself.

    python benchmarks/bench_fluid_radius.py                 # the real frames in ../shared/data
    python benchmarks/bench_fluid_radius.py --sim-python /path/to/python [--radius 0.025]

Without ``--sim-python`` the real SPlisHSPlasH frames in ../shared/data are read with
nothing given (``io.read(path)``): h and mass against the simulator's (r = 0.025, rest
density 1000; m = c rho0 (2r)^3 with the c the frame's densities tell), and the read +
estimate time in seconds per million particles, on the frame itself (fixed costs
dominate a 7k-particle frame) and on the frame tiled to about a million particles,
gzip'ed as partio writes it and raw, side by side with the split into stages (target
<= 1 s/M), and the peak allocation against the decoded file. ``--baseline HEAD`` also
times the default read by that revision's readers, taking turns with this tree's.

``--sim-python`` is an interpreter with ``pysplishsplash`` installed (it cannot live in the
test venvs: it pins its own NumPy and needs ``LD_PRELOAD`` of the system libGLdispatch, see
../shared/notes/sph-conventions.md). The shipped DamBreakModel scene runs at the given
radius for ``--stop`` seconds, exporting .bgeo frames; each frame is read with no radius
given and the estimate is printed next to the simulator's radius, with the spacing-only
estimate and the former k = 32 nearest-neighbour median for comparison.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIM = r'''
import json, os, sys
import pysplishsplash as sph
scene_src, out, radius, stop = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
scene = json.load(open(scene_src))
cfg = scene["Configuration"]
cfg.update(particleRadius=radius, particleAttributes="density;velocity",
           enablePartioExport=True, enableVTKExport=False, dataExportFPS=2.0 / stop)
for rb in scene.get("RigidBodies", []):
    rb["geometryFile"] = os.path.abspath(os.path.join(os.path.dirname(scene_src),
                                                      rb["geometryFile"]))
os.makedirs(out, exist_ok=True)
path = os.path.join(out, "scene.json")
json.dump(scene, open(path, "w"))
base = sph.Exec.SimulatorBase()
base.init(sceneFile=path, useGui=False, outputDir=out, stopAt=stop, initialPause=False,
          useCache=False)
base.setValueFloat(base.STOP_AT, stop)
base.run()
'''


def simulate(python, radius, stop, out):
    scene = Path(python).parent / "data" / "Scenes" / "DamBreakModel.json"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    lib = Path("/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0")
    if lib.exists():
        env["LD_PRELOAD"] = str(lib)
    subprocess.run([python, "-c", SIM, str(scene), str(out), str(radius), str(stop)],
                   env=env, check=True, capture_output=True)
    return sorted((Path(out) / "partio").glob("*.bgeo"))


def measure(path, radius):
    from sph_volume.io import read
    from sph_volume.io.spacing import radius_from_spacing
    t = time.perf_counter()
    p = read(path)
    dt = time.perf_counter() - t
    r = p.attributes["particle_radius_estimate"]
    s = radius_from_spacing(p.positions)[0]
    k = float(np.median(read(path, knn=32).smoothing_length)) / 2
    return {"frame": path.name, "n": len(p), "r": radius, "estimate": r,
            "estimate_rel": r / radius - 1, "spacing_rel": s / radius - 1,
            "knn32_rel": k / radius - 1, "mass_from": p.attributes["mass_from"],
            "seconds": dt}


SHARED = ROOT.parent / "shared" / "data" / "splishsplash"
#: the real frames, their simulator's particle radius (splashsurf's own tests and
#: benchmarks reconstruct both at r = 0.025, rest density 1000) and mass factor c where the
#: frame's stored densities tell it (None: no density stored, c cannot be checked)
REAL_FRAMES = (("dam_break_frame_9_6859_particles.bgeo", 0.025, 0.8),
               ("double_dam_break_frame_01_4732_particles.vtk", 0.025, None))


def timed_read(path, repeat=3):
    """(Particles, best seconds of ``repeat`` default reads)."""
    from sph_volume.io import read
    best, p = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        p = read(path)
        best = min(best, time.perf_counter() - t)
    return p, best


def tiled_bgeo(p, out, target=1_000_000, compress=True):
    """The frame's particles tiled side by side (a gap of one spacing) to about
    ``target`` particles, written as a .bgeo (gzip'ed as partio writes them, or raw)
    with their stored densities."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_readers_formats import write_bgeo
    k = int(np.ceil((target / len(p)) ** (1 / 3)))
    lo, hi = p.positions.min(0), p.positions.max(0)
    step = hi - lo + p.smoothing_length[0]
    shifts = np.stack(np.meshgrid(*[np.arange(k)] * 3), -1).reshape(-1, 3) * step
    x = (p.positions[None] + shifts[:, None]).reshape(-1, 3)
    v = np.tile(np.column_stack([p.fields[c] for c in ("vx", "vy", "vz")]), (len(shifts), 1))
    write_bgeo(Path(out), x, np.tile(p.density, len(shifts)), v, compress=compress)
    return len(x)


STAGES = ("decompress", "parse", "float64", "tree", "solve")


def stages(path, repeat=3):
    """Median seconds of the default read of a .bgeo ("total") and of its stages, each
    run on its own: decompress (or read), parse (views of the records), float64
    positions, k-d tree (build + the sample's 64 nearest), density solve; "rest" is the
    total less these (fields, checks, Particles)."""
    from sph_volume.io import read
    from sph_volume.io.bgeo import _payload, parse_bgeo
    from sph_volume.io.spacing import radius_from_density, sample_distances
    steps = (lambda v: _payload(path), lambda v: parse_bgeo(path, v),
             lambda v: (np.asarray(v[0], dtype=np.float64), v[1]["density"]),
             lambda v: (v, sample_distances(v[0])),
             lambda v: radius_from_density(v[0][0], v[0][1], 1000.0, v[1]))
    read(path)   # a first read (imports, fresh heap) apart: see alternate()
    rows = []
    for _ in range(repeat):
        row, v = [], None
        for step in steps:
            t = time.perf_counter()
            v = step(v)
            row.append(time.perf_counter() - t)
        del v
        t = time.perf_counter()
        read(path)
        rows.append(row + [time.perf_counter() - t])
    out = dict(zip(STAGES + ("total",), np.median(rows, axis=0).tolist()))
    out["rest"] = out["total"] - sum(out[k] for k in STAGES)
    return out


TIMER = r"""
import json, sys, time, tracemalloc
sys.path.insert(0, sys.argv[1])
from sph_volume.io import read
out = []
for f in sys.argv[2:]:
    t = [time.perf_counter()]
    for _ in range(2):   # the process's first read (imports, fresh heap), then another
        read(f)
        t.append(time.perf_counter())
    tracemalloc.start()
    read(f)
    out.append([t[1] - t[0], t[2] - t[1], tracemalloc.get_traced_memory()[1]])
    tracemalloc.stop()
print(json.dumps(out))
"""


def alternate(files, baseline, rounds=5):
    """{"baseline": per file [first read s, second read s, peak bytes], "this tree":
    ...}: medians of the default read by the readers of git revision ``baseline`` and by
    this tree's, in subprocesses that take turns (other load hits both alike)."""
    times = {"baseline": [], "this tree": []}
    with tempfile.TemporaryDirectory() as tmp:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", baseline, "sph_volume"],
                             check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
        for _ in range(rounds):
            for key, root in (("baseline", tmp), ("this tree", str(ROOT))):
                r = subprocess.run([sys.executable, "-c", TIMER, root, *map(str, files)],
                                   check=True, capture_output=True, text=True)
                times[key].append(json.loads(r.stdout))
    return {k: np.median(v, axis=0) for k, v in times.items()}


def decoded_size(path):
    from sph_volume.io.bgeo import _payload
    return len(_payload(path))


def peak_ratio(path):
    """Peak Python/NumPy allocation of a default read (tracemalloc) / the decoded size."""
    import tracemalloc
    from sph_volume.io import read
    decoded = decoded_size(path)
    tracemalloc.start()
    read(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / decoded


def tiled_table(p, r, c, baseline=None):
    """The frame tiled to about a million particles, gzip'ed and raw: h and mass against
    the simulator's, s/M of the read and of its stages side by side, peak memory."""
    from sph_volume.io import read
    with tempfile.TemporaryDirectory() as tmp:
        files = {gz: Path(tmp) / f"tiled_{gz}.bgeo" for gz in ("gzip", "raw")}
        n = [tiled_bgeo(p, f, compress=gz == "gzip") for gz, f in files.items()][0]
        cols = {gz: stages(f) for gz, f in files.items()}
        q = read(files["gzip"])
        peaks = {gz: peak_ratio(f) for gz, f in files.items()}
        decoded = {gz: decoded_size(f) for gz, f in files.items()}
        alt = alternate(list(files.values()), baseline) if baseline else None
    m = _rel(q.mass, c * 1000.0 * (2 * r) ** 3) if c else "n/a"
    print(f"\nthe frame tiled x{n // len(p)} ({n} particles): h "
          f"{_rel(q.smoothing_length, 2 * r)}, mass {m} vs the simulator's")
    print(f"{'s per million particles':30s} {'gzip':>7s} {'raw':>7s}")
    for k in STAGES + ("rest", "total"):
        print(f"{k:30s} {cols['gzip'][k] / n * 1e6:7.3f} {cols['raw'][k] / n * 1e6:7.3f}")
    print(f"{'peak memory / decoded file':30s} {peaks['gzip']:7.2f} {peaks['raw']:7.2f}")
    if alt:
        print("alternating subprocesses, median of 5: s/M of the first read / of another, "
              "peak / decoded")
        for k, v in alt.items():
            label = f"{k} ({baseline})" if k == "baseline" else k
            print(f"{label[:30]:30s} " + "   ".join(
                f"{gz} {t1 / n * 1e6:.3f} / {t2 / n * 1e6:.3f}, {pk / decoded[gz]:.2f}"
                for gz, (t1, t2, pk) in zip(files, v)))
    print("target: read + estimate <= 1 s/M")


def _rel(values, truth):
    return f"{float(np.median(values)) / truth - 1:+.2%}"


def real_frames(baseline=None):
    rows = []
    for name, r, c in REAL_FRAMES:
        path = SHARED / name
        if not path.exists():
            print(f"{path} missing: skipped")
            continue
        p, dt = timed_read(path)
        est = p.attributes["particle_radius_estimate"]
        rows.append({"frame": name, "n": len(p), "r_true": r, "r_estimate": est,
                     "h_rel": float(np.median(p.smoothing_length)) / (2 * r) - 1,
                     "mass_rel": (float(np.median(p.mass)) / (c * 1000.0 * (2 * r) ** 3) - 1)
                     if c else None, "seconds": dt, "s_per_million": dt / len(p) * 1e6})
    print(f"{'frame':46s} {'n':>8s} {'h vs sim':>9s} {'m vs sim':>9s} {'s':>7s}")
    for row in rows:
        m = f"{row['mass_rel']:+9.2%}" if row["mass_rel"] is not None else f"{'n/a':>9s}"
        print(f"{row['frame']:46s} {row['n']:8d} {row['h_rel']:+9.2%} {m} "
              f"{row['seconds']:7.3f}")
    print("target: h and mass within 2% of the simulator's")
    for name, r, c in REAL_FRAMES:
        if name.endswith(".bgeo") and (SHARED / name).exists():
            tiled_table(timed_read(SHARED / name)[0], r, c, baseline)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-python", default=None,
                    help="an interpreter with pysplishsplash: simulate fresh frames")
    ap.add_argument("--radius", type=float, default=0.025)
    ap.add_argument("--stop", type=float, default=0.6)
    ap.add_argument("--baseline", default=None, metavar="GIT_REV",
                    help="also time the default read by this revision's readers, taking "
                         "turns with this tree's (e.g. HEAD)")
    a = ap.parse_args(argv)
    if a.sim_python is None:
        real_frames(a.baseline)
        return
    with tempfile.TemporaryDirectory() as out:
        frames = simulate(a.sim_python, a.radius, a.stop, out)
        rows = [measure(f, a.radius) for f in frames[1:]]   # frame 1 is the lattice
    for r in rows:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
