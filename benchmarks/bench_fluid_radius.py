"""The particle-radius estimate of fluid files on frames SPlisHSPlasH writes itself.

    python benchmarks/bench_fluid_radius.py --sim-python /path/to/python [--radius 0.025]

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
    rb["geometryFile"] = os.path.abspath(os.path.join(os.path.dirname(scene_src), rb["geometryFile"]))
os.makedirs(out, exist_ok=True)
path = os.path.join(out, "scene.json")
json.dump(scene, open(path, "w"))
base = sph.Exec.SimulatorBase()
base.init(sceneFile=path, useGui=False, outputDir=out, stopAt=stop, initialPause=False, useCache=False)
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-python", required=True)
    ap.add_argument("--radius", type=float, default=0.025)
    ap.add_argument("--stop", type=float, default=0.6)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as out:
        frames = simulate(a.sim_python, a.radius, a.stop, out)
        rows = [measure(f, a.radius) for f in frames[1:]]   # frame 1 is the lattice
    for r in rows:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
