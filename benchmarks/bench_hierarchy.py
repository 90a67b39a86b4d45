"""Build and per-view selection speed of the particle hierarchy (issue 3).

    python benchmarks/bench_hierarchy.py                 # 1M, 3M, 10M particles
    python benchmarks/bench_hierarchy.py --sizes 100k 300k

Targets (one core): build <= 2 s per million particles; selection <= 50 ms per frame for
10 million particles. NumPy here runs its kernels on one thread; set OMP_NUM_THREADS=1
etc. (done below) so nothing else does either.

The clouds are clustered (Plummer spheres of log-uniform size and power-law mass on a
uniform background, equal-mass particles). h comes from the analytic density,
h = eta (m / rho)^(1/3) with eta in [1.0, 1.2] (support 2h), i.e. 33 to 58 neighbours, the
closed form of "h from the distance to the ~32nd-57th neighbour" (a k-d tree on 10M points
would take minutes). bench_lod_trade.py uses the k-d tree version.

Selection is timed three ways per view: "traverse" (the octree walk: culling, LOD test,
node ranges; this is what the 50 ms target is about), "index" (item indices of the
selected particles) and "gather" (copying them into a Particles object).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume.particles import Particles  # noqa: E402


def parse_size(text):
    text = text.lower().replace("_", "")
    mult = 1
    if text.endswith("k"):
        mult, text = 1_000, text[:-1]
    elif text.endswith("m"):
        mult, text = 1_000_000, text[:-1]
    return int(float(text) * mult)


def _uniform3(rng, n, quasi, seed):
    if not quasi:
        return rng.uniform(0.0, 1.0, (n, 3))
    import warnings
    from scipy.stats import qmc
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return qmc.Halton(3, seed=seed).random(n)


def clustered_cloud(n, seed=0, n_clusters=40, background=0.15, eta=(1.0, 1.2), quasi=False):
    """n equal-mass particles in the unit cube [0, 1]^3: Plummer clusters plus background.

    quasi=True draws from a scrambled Halton sequence (mapped to each Plummer sphere through
    radius and angles) instead of a pseudo-random one: locally far more regular, like
    relaxed SPH particles, so the SPH sums are much less noisy than on a Poisson cloud.
    Returns (positions, mass, analytic density, h, cluster parameters)."""
    rng = np.random.default_rng(seed)
    a = np.exp(rng.uniform(np.log(0.004), np.log(0.08), n_clusters))     # scale radii
    w = rng.pareto(1.5, n_clusters) + 0.2                                  # cluster masses
    w = (1.0 - background) * w / w.sum()
    centre = rng.uniform(0.2, 0.8, (n_clusters, 3))
    counts = rng.multinomial(n, np.append(w, background))
    pos = np.empty((n, 3))
    k = 0
    for c in range(n_clusters):
        nc = counts[c]
        u3 = _uniform3(rng, nc, quasi, seed * 1000 + c)
        u = np.clip(u3[:, 0], 1e-9, 1.0 - 1e-3)
        r = a[c] / np.sqrt(u ** (-2.0 / 3.0) - 1.0)          # Plummer enclosed-mass inverse
        r = np.minimum(r, 20 * a[c])
        cos_t = 2.0 * u3[:, 1] - 1.0
        sin_t = np.sqrt(np.maximum(1.0 - cos_t ** 2, 0.0))
        phi = 2.0 * np.pi * u3[:, 2]
        d = np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t])
        pos[k:k + nc] = centre[c] + r[:, None] * d
        k += nc
    pos[k:] = _uniform3(rng, counts[-1], quasi, seed * 1000 + 999)
    mass = np.full(n, 1.0 / n)
    rho = np.full(n, background)              # background density (unit volume)
    for c in range(n_clusters):               # per cluster, vectorised over particles
        r2 = np.einsum("ij,ij->i", pos - centre[c], pos - centre[c])
        rho += 3.0 * w[c] / (4.0 * np.pi * a[c] ** 3) * (1.0 + r2 / a[c] ** 2) ** -2.5
    h = rng.uniform(*eta, n) * np.cbrt(mass / rho)
    return pos, mass, rho, h, dict(a=a, w=w, centre=centre)


def make_particles(n, seed=0):
    pos, mass, rho, h, _ = clustered_cloud(n, seed)
    rng = np.random.default_rng(seed + 1)
    temperature = np.log10(rho) + 0.1 * rng.normal(size=n)
    return Particles(pos, h, mass, rho, {"temperature": temperature})


def views():
    """A few cameras around the unit cube: whole cloud in view, close-up, inside."""
    up = (0.0, 0.0, 1.0)
    return [
        ("overview", Camera.look_at((0.5, -1.6, 0.9), (0.5, 0.5, 0.5), up, np.radians(40), 1.0,
                                    0.05, 10.0)),
        ("close-up", Camera.look_at((0.45, 0.05, 0.55), (0.5, 0.5, 0.5), up, np.radians(40),
                                    1.0, 0.01, 10.0)),
        ("inside", Camera.look_at((0.5, 0.5, 0.5), (1.0, 0.9, 0.6), up, np.radians(60), 16 / 9,
                                  0.001, 10.0)),
    ]


def bench(n, res_y=(1024, 512, 256), threshold=1.0, repeats=5, seed=0):
    from sph_volume.lod.hierarchy import build
    from sph_volume.lod.select import select

    t0 = time.perf_counter()
    p = make_particles(n, seed)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    hier = build(p)
    t_build = time.perf_counter() - t0
    rows = []
    for name, cam in views():
        for ry in res_y:
            best = [np.inf] * 3
            for _ in range(repeats):
                t0 = time.perf_counter()
                sel = select(hier, cam, ry, threshold)
                t1 = time.perf_counter()
                idx = sel.index()
                t2 = time.perf_counter()
                sel.particles(index=idx)
                t3 = time.perf_counter()
                best = [min(b, t) for b, t in zip(best, (t1 - t0, t2 - t1, t3 - t2))]
            rows.append((name, ry, sel.n_particles, sel.n_represented, sel.n_nodes_visited,
                         *best))
    return dict(n=n, t_gen=t_gen, t_build=t_build, n_nodes=hier.n_nodes,
                n_items=hier.n_items, depth=hier.depth, rows=rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["1M", "3M", "10M"])
    ap.add_argument("--threshold", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"numpy {np.__version__}, threshold {args.threshold} voxel")
    summary = []
    for size in args.sizes:
        n = parse_size(size)
        r = bench(n, threshold=args.threshold, repeats=args.repeats)
        summary.append(r)
        print(f"\n{n:,} particles: generated in {r['t_gen']:.1f} s; build {r['t_build']:.2f} s "
              f"= {r['t_build'] / (n / 1e6):.2f} s per million (target <= 2); "
              f"{r['n_nodes']:,} nodes, depth {r['depth']}, "
              f"{r['n_items'] - n:,} merged/passed-up items stored")
        print(f"  {'view':<9} {'res':>5} {'resampled':>11} {'represents':>11} {'nodes':>7} "
              f"{'traverse ms':>12} {'index ms':>9} {'gather ms':>10}")
        for name, ry, npart, nrep, nvis, tt, ti, tg in r["rows"]:
            print(f"  {name:<9} {ry:>4}² {npart:>11,} {nrep:>11,} {nvis:>7,} "
                  f"{tt * 1e3:>12.1f} {ti * 1e3:>9.1f} {tg * 1e3:>10.1f}")
    print("\nsummary: particles, build s, s per million, worst traverse ms, "
          "worst traverse+index ms")
    for r in summary:
        wt = max(row[5] for row in r["rows"])
        wti = max(row[5] + row[6] for row in r["rows"])
        print(f"  {r['n']:>11,}  {r['t_build']:7.2f}  {r['t_build'] / (r['n'] / 1e6):6.2f}  "
              f"{wt * 1e3:8.1f}  {wti * 1e3:8.1f}")


if __name__ == "__main__":
    main()
