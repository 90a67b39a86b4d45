"""A snapshot larger than memory: write it, build its out-of-core forest, render a frame.

    .venv-py311/bin/python benchmarks/bench_out_of_core.py [--particles 200000000]

1. writes a synthetic clustered snapshot (float32 .npy columns, written chunk by chunk:
   Plummer clumps and a Gaussian halo, h from the analytic density) under out/bench_data/;
2. builds its forest (sph_volume/lod/out_of_core.py) in a child process;
3. renders one frame from it, in child processes:
   * "cold": the forest's files dropped from the page cache first (posix_fadvise on our
     own files), so every selected item is read from disk;
   * "warm": right after, the pages the view needs already cached: what an in-memory
     hierarchy gives, since the 200M-particle forest itself (~20 GB) does not fit in
     memory beside everything else;
   * with --compare N, the same for an N-particle snapshot, plus its forest read wholly
     into memory (Forest.open(mmap=False)): the in-memory selection itself.

Each child prints its peak resident memory (ru_maxrss). The frame goes through the GPU
renderer (headless bpy, llvmpipe here) with the selected particles; select = the LOD walk
of every bucket, gather = reading the selected items into one Particles. A build's numbers
are kept in build.json beside its forest, so a later run reports them without building.
The 200M data takes about 36 GB of disk (input and forest); delete out/bench_data/ooc_*
afterwards.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT / "out" / "bench_data"


def peak_rss_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def write_snapshot(folder, n, seed=7, chunk=1 << 22):
    """Clustered float32 columns: 80% in 24 Plummer clumps, 20% in a Gaussian halo."""
    from numpy.lib.format import open_memmap
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    k = 24
    centres = rng.normal(size=(k, 3)) * 0.6
    scales = np.exp(rng.uniform(np.log(0.02), np.log(0.2), k))
    weights = rng.dirichlet(np.ones(k))
    m = 1.0 / n
    cols = {"positions": open_memmap(folder / "positions.npy", "w+", np.float32, (n, 3))}
    for name in ("smoothing_length", "mass", "density"):
        cols[name] = open_memmap(folder / f"{name}.npy", "w+", np.float32, (n,))
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        c = b - a
        halo = rng.random(c) < 0.2
        which = rng.choice(k, size=c, p=weights)
        u = rng.uniform(0.01, 0.99, c)
        r = np.minimum(scales[which] / np.sqrt(u ** (-2.0 / 3.0) - 1.0), 5 * scales[which])
        d = rng.normal(size=(c, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pos = centres[which] + d * r[:, None]
        pos[halo] = rng.normal(size=(int(halo.sum()), 3)) * 0.9
        # density of the particle's own component (the clump it came from, or the halo)
        a_c = scales[which]
        clump = 0.8 * weights[which] * 3 / (4 * np.pi * a_c ** 3) * (1 + (r / a_c) ** 2) ** -2.5
        rho = np.where(halo, 0.2 * np.exp(-0.5 * (pos ** 2).sum(1) / 0.81)
                       / (2 * np.pi * 0.81) ** 1.5, clump)
        rho = np.maximum(rho, 1e-6)
        cols["positions"][a:b] = pos
        cols["density"][a:b] = rho
        cols["mass"][a:b] = m
        cols["smoothing_length"][a:b] = 1.2 * np.cbrt(m / rho)
    for arr in cols.values():
        arr.flush()


def drop_from_page_cache(folder):
    for p in Path(folder).rglob("*.npy"):
        fd = os.open(p, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def camera():
    from sph_volume.frustum.camera import Camera
    return Camera.look_at((1.2, -2.6, 1.0), (0.0, 0.0, 0.0), (0, 0, 1), np.radians(45), 4 / 3,
                          0.05, 20.0)


# -- the child steps ----------------------------------------------------------------------
def step_build(columns, forest, max_bucket):
    from sph_volume.lod.out_of_core import build_forest
    t = time.perf_counter()
    f = build_forest(columns, forest, max_bucket=max_bucket)
    sizes = [h.n_original for h in f.hierarchies]
    disk = sum(p.stat().st_size for p in Path(forest).rglob("*") if p.is_file())
    return {"seconds": time.perf_counter() - t, "buckets": len(sizes),
            "largest_bucket": max(sizes), "forest_gb": disk / 2 ** 30}


def step_frame(forest, width, height, mmap, render, threshold):
    from sph_volume.lod.out_of_core import Forest
    t0 = time.perf_counter()
    f = Forest.open(forest, mmap=mmap)
    t1 = time.perf_counter()
    sel = f.select(camera(), height, threshold)
    t2 = time.perf_counter()
    particles = f.particles(sel)
    t3 = time.perf_counter()
    out = {"open": t1 - t0, "select": t2 - t1, "gather": t3 - t2, "resampled": len(particles),
           "represented": int(sum(s.n_represented for s in sel))}
    if render:
        sys.path.insert(0, str(ROOT / "tools"))
        import load_extension
        load_extension.load()
        from sph_volume_render.gpu_shaders.render import render as gpu_render
        from sph_volume_render.sph_volume.settings import RenderSettings
        from sph_volume_render.sph_volume.transfer import TransferFunction
        rho = particles.density
        tf = TransferFunction.preset("fire", float(np.quantile(rho, 0.05)), float(rho.max()),
                                     "log", 0.1)
        t4 = time.perf_counter()
        result = gpu_render(particles, camera(), width, height,
                            RenderSettings(transfer=tf, lod_threshold=0.0))
        out["render"] = time.perf_counter() - t4
        out["alpha_mean"] = float(np.mean(result.image.rgba[..., 3]))
    out["frame"] = time.perf_counter() - t0
    return out


def child(args):
    if args.step == "build":
        out = step_build(args.columns, args.forest, args.max_bucket)
    else:
        out = step_frame(args.forest, args.size[0], args.size[1], not args.in_memory,
                         args.render, args.threshold)
    out["peak_rss_gb"] = peak_rss_gb()
    print("RESULT " + json.dumps(out), flush=True)
    sys.stdout.flush()
    os._exit(0)          # (the bpy module can hang at exit)


def run_child(*argv):
    done = subprocess.run([sys.executable, __file__, *map(str, argv)], capture_output=True,
                          text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"child {argv} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
    return json.loads(lines[-1][7:])


def prepared(n, max_bucket):
    base = DATA / f"ooc_{n}"
    columns, forest = base / "columns", base / "forest"
    if not (columns / "density.npy").exists():
        t = time.perf_counter()
        write_snapshot(columns, n)
        print(f"wrote {n:,} particles in {time.perf_counter() - t:.0f} s "
              f"({sum(p.stat().st_size for p in columns.glob('*.npy')) / 2 ** 30:.1f} GB)",
              flush=True)
    record = base / "build.json"
    if not (forest / "forest.json").exists() or not record.exists():
        built = run_child("--step", "build", "--columns", columns, "--forest", forest,
                          "--max-bucket", max_bucket)
        record.write_text(json.dumps(built))
        print(f"built the forest of {n:,}: {built}", flush=True)
    return forest, json.loads(record.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--particles", type=int, default=200_000_000)
    ap.add_argument("--compare", type=int, default=20_000_000,
                    help="also measure an N-particle snapshot against its in-memory forest")
    ap.add_argument("--max-bucket", type=int, default=8_000_000)
    ap.add_argument("--size", type=int, nargs=2, default=(128, 96))
    ap.add_argument("--threshold", type=float, default=2.0,
                    help="LOD threshold in voxels (at 1, the 200M view selects 30.6M items, "
                         "more than the renderer's one batch of 2^24; at 2, 10.7M)")
    ap.add_argument("--no-render", action="store_true", help="select and gather only")
    # the child processes
    ap.add_argument("--step", choices=("build", "frame"))
    ap.add_argument("--columns")
    ap.add_argument("--forest")
    ap.add_argument("--in-memory", action="store_true")
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args()
    if args.step:
        return child(args)

    render = [] if args.no_render else ["--render"]
    frame = ["--step", "frame", "--size", *args.size, "--threshold", args.threshold, *render]
    print(f"frame {args.size[0]}x{args.size[1]}, LOD threshold {args.threshold:g}\n")
    print("| particles | run | open s | select s | gather s | render s | frame s | resampled "
          "| peak RSS GB | load avg |", flush=True)
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|", flush=True)
    for n in dict.fromkeys([args.compare, args.particles]):
        if not n:
            continue
        forest, built = prepared(n, args.max_bucket)
        print(f"| {n:,} | build: {built['buckets']} buckets, largest {built['largest_bucket']:,}"
              f", {built['forest_gb']:.1f} GB on disk | | | | | {built['seconds']:.0f} | | "
              f"{built['peak_rss_gb']:.2f} | |", flush=True)
        runs = [("memory-mapped, cold page cache", []), ("memory-mapped, warm page cache", [])]
        if n == args.compare:
            runs.append(("read into memory", ["--in-memory"]))
        for label, extra in runs:
            if "cold" in label:
                drop_from_page_cache(forest)
            load = os.getloadavg()[0]
            r = run_child(*frame, "--forest", forest, *extra)
            print(f"| {n:,} | {label} | {r['open']:.2f} | {r['select']:.2f} | "
                  f"{r['gather']:.2f} | {r.get('render', float('nan')):.2f} | "
                  f"{r['frame']:.2f} | {r['resampled']:,} | {r['peak_rss_gb']:.2f} | "
                  f"{load:.1f} |", flush=True)

if __name__ == "__main__":
    main()
