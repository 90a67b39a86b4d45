"""Refit the previous step's hierarchy vs build it afresh, on a real SPlisHSPlasH series.

    .venv-py313/bin/python benchmarks/bench_hierarchy_refit.py [--radius 0.02] [--seconds 0.8]

The series is simulated here with SPlisHSPlasH (``pysplishsplash``, tools/requirements-bench.txt;
its shipped DamBreakModel scene, DFSPH), exporting legacy VTK with the particle ``id``, and
kept under out/bench_data/. Step 0 is built with membership; every later step is refit from
the previous step's refit (a chain, the way a renderer walking the series would use it) and,
for comparison, built afresh. Per step it prints:

* build ms (fresh, with and without the membership a refit chain needs) and refit ms;
* drift: median growth of the leaves' bound volume since step 0 was built (1 = as built);
* the particles a threshold-1 selection resamples from a fixed camera, refit vs fresh
  build (more items = a looser hierarchy);
* the relative error of the selected particles' total mass and volume (m / rho) against the
  step's own totals, for the refit, from a camera that sees every particle of every step
  (the rule keeps both exact; what is left is float rounding of the sums).

* a policy: refit while the drift since the last build stays at most --max-drift, else
  build afresh (with membership; the next refits start from it): its choice, its time
  (refit, drift check and any build, one run) and what it resamples.

Timings are the best of --repeat runs (the policy's: one run). The machine's load average is
printed too.
"""
import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sph_volume import io as sph_io  # noqa: E402
from sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume.lod.refit import drift, refit  # noqa: E402
from sph_volume.lod.select import select  # noqa: E402

DATA = ROOT / "out" / "bench_data"

# In a child process: the simulator needs the system's libGLdispatch preloaded
# (../shared/notes/sph-conventions.md), and it runs until it is done.
SIM = r'''
import json, os, sys
import pysplishsplash as sph
scene_src, out, radius, stop_at, fps = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:6])
scene = json.load(open(scene_src))
cfg = scene["Configuration"]
cfg.update(particleRadius=radius, particleAttributes="id;density", enablePartioExport=False,
           enableVTKExport=True, dataExportFPS=fps)
for rb in scene.get("RigidBodies", []):
    rb["geometryFile"] = os.path.join(os.path.dirname(scene_src), rb["geometryFile"])
os.makedirs(out, exist_ok=True)
json.dump(scene, open(os.path.join(out, "scene.json"), "w"))
base = sph.Exec.SimulatorBase()
base.init(sceneFile=os.path.join(out, "scene.json"), useGui=False, outputDir=out,
          stopAt=stop_at, initialPause=False, useCache=False)
base.setValueFloat(base.STOP_AT, stop_at)
base.run()
'''


def simulate(radius, seconds, fps):
    out = DATA / f"refit_dambreak_r{radius:g}_t{seconds:g}_fps{fps:g}"
    frames = sorted((out / "vtk").glob("ParticleData_Fluid_*.vtk"),
                    key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    if len(frames) >= int(seconds * fps):
        return frames
    scene = Path(sys.executable).parent / "data" / "Scenes" / "DamBreakModel.json"
    env = dict(os.environ)
    for d in ("/usr/lib/x86_64-linux-gnu", "/usr/lib64", "/usr/lib"):
        if (Path(d) / "libGLdispatch.so.0").exists():
            env["LD_PRELOAD"] = str(Path(d) / "libGLdispatch.so.0")
            break
    print(f"simulating the dam break (radius {radius}, {seconds} s, {fps} fps) ...", flush=True)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", SIM, str(scene), str(out), str(radius), str(seconds),
                    str(fps)], env=env, check=True, capture_output=True)
    print(f"  {time.perf_counter() - t:.0f} s")
    return simulate(radius, seconds, fps)


def best_ms(fn, repeat):
    best, result = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t)
    return 1e3 * best, result


def view(steps):
    """A camera that sees every particle of every step: nothing is culled, so a selection
    must hold the step's whole mass and volume."""
    lo = np.min([p.positions.min(axis=0) for p in steps], axis=0)
    hi = np.max([p.positions.max(axis=0) for p in steps], axis=0)
    c = 0.5 * (lo + hi)
    r = 0.5 * np.linalg.norm(hi - lo) + 4.0 * max(p.smoothing_length.max() for p in steps)
    eye = c + 2.5 * r * np.array([0.5, 0.6, 1.0]) / np.linalg.norm([0.5, 0.6, 1.0])
    return Camera.look_at(eye, c, (0, 1, 0), np.radians(60), 1.0, 0.01 * r, 20 * r)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--radius", type=float, default=0.02, help="SPlisHSPlasH particle radius")
    ap.add_argument("--seconds", type=float, default=0.8, help="simulated time")
    ap.add_argument("--fps", type=float, default=10.0, help="frames exported per second")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--max-drift", type=float, default=2.0,
                    help="the policy column rebuilds when the drift passes this")
    ap.add_argument("--frames-dir", help="use these ParticleData_Fluid_*.vtk (ids exported) "
                                         "instead of simulating")
    ap.add_argument("--res", type=int, default=128, help="grid rows for the selection")
    opt = ap.parse_args()

    if opt.frames_dir:
        frames = sorted(Path(opt.frames_dir).glob("ParticleData_Fluid_*.vtk"),
                        key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    else:
        frames = simulate(opt.radius, opt.seconds, opt.fps)
    steps = [sph_io.read(str(f), particle_radius=opt.radius, fields=["id", "density"])
             for f in frames]
    print(f"\n{len(steps)} SPlisHSPlasH steps ({frames[0].parent}), {len(steps[0])} particles, "
          f"load average {os.getloadavg()[0]:.1f}; best of {opt.repeat}\n")
    camera = view(steps)

    def fields_of(p):           # the id rides along as a field; the hierarchy needs no copy
        ids = p.fields["id"].astype(np.int64)
        q = type(p)(p.positions, p.smoothing_length, p.mass, p.density,
                    {k: v for k, v in p.fields.items() if k != "id"})
        return q, ids

    p0, ids0 = fields_of(steps[0])
    first_ms, chain = best_ms(lambda: build(p0, keep_membership=True), opt.repeat)
    first = chain
    print("| step | build ms | build + membership ms | refit ms | refit vs build | drift "
          "| resampled (fresh) | resampled (refit) | mass rel err | volume rel err "
          f"| policy (drift <= {opt.max_drift:g}) | policy ms | resampled (policy) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    print(f"| 0 | - | {first_ms:.1f} | - | - | 1.00 | - | - | - | - | build | {first_ms:.1f} "
          "| - |")
    prev_ids = policy_ids = ids0
    base = policy = first          # the policy: refit while the drift is small, else build
    for k, step in enumerate(steps[1:], 1):
        p, ids = fields_of(step)
        plain_ms, fresh = best_ms(lambda: build(p), opt.repeat)
        member_ms, _ = best_ms(lambda: build(p, keep_membership=True), opt.repeat)
        refit_ms, chain_next = best_ms(lambda: refit(chain, p, prev_ids, ids), opt.repeat)
        chain, prev_ids = chain_next, ids
        sel = select(chain, camera, opt.res, 1.0)
        assert sel.n_nodes_culled == 0, "the camera must see everything"
        q = sel.particles()
        n_fresh = select(fresh, camera, opt.res, 1.0).n_particles
        mass_err = abs(q.mass.sum() / p.mass.sum() - 1.0)
        vol_err = abs((q.mass / q.density).sum() / (p.mass / p.density).sum() - 1.0)
        t = time.perf_counter()
        candidate, action = refit(policy, p, policy_ids, ids), "refit"
        if drift(base, candidate) > opt.max_drift:
            candidate, action = build(p, keep_membership=True), "build"
            base = candidate
        policy_ms = 1e3 * (time.perf_counter() - t)
        policy, policy_ids = candidate, ids
        n_policy = select(policy, camera, opt.res, 1.0).n_particles
        print(f"| {k} | {plain_ms:.1f} | {member_ms:.1f} | {refit_ms:.1f} | "
              f"{plain_ms / refit_ms:.1f}x | {drift(first, chain):.2f} | {n_fresh} | {len(q)} | "
              f"{mass_err:.1e} | {vol_err:.1e} | {action} | {policy_ms:.1f} | {n_policy} |")


if __name__ == "__main__":
    main()
