"""The measured trade of the LOD threshold: particles resampled vs field error (issue 3).

    python benchmarks/bench_lod_trade.py                  # 3.2M and 8.7M particles
    python benchmarks/bench_lod_trade.py --sizes 100k 300k --samples 5000

Clouds: clustered (bench_hierarchy.clustered_cloud: 40 Plummer spheres on a 15% uniform
background, equal-mass particles in the unit cube, drawn from a scrambled Halton sequence
so that they are locally regular like relaxed SPH particles rather than Poisson-noisy),
with h from the distance d_K to the K-th nearest neighbour, K in {32, 37, ..., 57} at
random per particle (scipy.spatial.cKDTree, benchmark only): support 2h = d_K, density
rho = m K / (4/3 pi d_K^3). Sizes 3.2M and 8.7M are those of the paper's LWSB and
SNIaEjecta data. One camera frames the whole cloud, as in the paper ("all particles within
frustum").

Table 1, in the style of the paper's multi-resolution table: for grids of 1024^2, 512^2 and
256^2 columns (res_z from PerspectiveGrid.from_camera) and the paper's rule (threshold 1
voxel): particles resampled, their ratio to the full set, and two proxies of the
resampling work, since the GPU time is not measured here: "slices" = the sum over particles
of the slices each is splatted into (grid.slice_ranges), "texels" = the texels covered by
the paper's equilateral triangle around each cross-section (area 3 sqrt(3) r^2), summed over
slices (~ 4 sqrt(3) (R / w)^3 per particle, at least one per slice). Speed-ups are relative
to 1024^2 with all particles. The paper's rows are printed first.

How ours compares, and why. The paper reports 3.2M -> 2.1M -> 0.7M particles (LWSB) and
8.7M -> 4.6M -> 3.3M (SNIaEjecta) for 1024^2 -> 512^2 -> 256^2, with speed-ups 1x / 4.2x /
10x and 1x / 2.9x / 8.2x. How many particles merge depends only on how many are smaller than
a voxel (R < bin < voxel) in that view, i.e. on the data's resolution against the grid's:
at 1024^2 the paper merged nothing; the same holds for most of our cloud (only the cores of
the dense clusters, where particles are far below a voxel, merge). Each halving of the
resolution doubles the voxel, and the next, coarser particles merge. The paper's speed-up is
GPU time, which falls both with fewer particles and with fewer texels per particle (a grid
of half the resolution has 1/8 of the voxels, so every particle covers 1/8 of the texels):
compare it with our "texels" proxy (which is dominated by the big particles and so shows
roughly the 8x per halving of the voxel count) and the "slices" proxy (per-particle-slice
cost), not with the particle ratio alone. The measured GPU resampling time is to be added to
this table.

Table 2, the trade: for LOD thresholds t at each grid resolution, particles resampled,
selection time ("select": octree walk and item index, best of 3; "gather": copying the
items into a Particles object) and the error of the LOD field against the exact field of all
particles (both evaluated like sph_volume.reference.reference_grid: neighbours.sph_sum in
view space). The points are voxel centres of that grid: the voxels holding randomly drawn
particles (--samples of them: where the matter is, so dense clusters are sampled; columns
dens/temp) and as many uniformly drawn voxels (column "unif", the density RMS; most of
the frustum is empty or background, which LOD hardly changes). A coarse full grid
(reference_grid on e.g. 48^2) was tried first and is not used: its voxel centres almost
never fall into the small dense clusters where merging happens, so it reports zero error
where there is some. RMS relative = sqrt(sum (lod - exact)^2 / sum exact^2), max relative =
max |lod - exact| / max |exact|, for the density field channel (sum m_j W) and the
temperature field channel (sum T_j V_j W). "vs true" is the RMS relative error of the LOD
density field against the analytic density of the generating Plummer mixture (the line
below each block gives the exact SPH field's own error against it): the exact SPH field is
not the truth either, and at small t the LOD field is often closer to the analytic density
than the exact one (merging averages particle noise away); at large t it smooths the
cluster cores over several voxels and the peaks drop. "vs box" compares with what an
ideal anti-aliased resampling would store: the exact density averaged over the voxel (27
point midpoint rule over the first 4000 particle-drawn voxels), the LOD density averaged
the same way; the line below each block also gives the exact point samples' own RMS
deviation from that box average (their aliasing error, which LOD is there to remove).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from bench_hierarchy import clustered_cloud, parse_size  # noqa: E402
from sph_volume.frustum.camera import Camera, fit_near_far  # noqa: E402
from sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume.lod.select import select  # noqa: E402
from sph_volume.particles import Particles  # noqa: E402
from sph_volume.frustum.perspective_grid import PerspectiveGrid  # noqa: E402
from sph_volume.kernels import get_kernel  # noqa: E402
from sph_volume.neighbours import sph_sum  # noqa: E402

PAPER = {  # Fraedrich et al. 2010, "Results: Multi-resolution hierarchy" (viewport 1024^2)
    "LWSB 3.2M": [("1024² x 1324", 3.2e6, 1.0), ("512² x 664", 2.1e6, 4.2),
                  ("256² x 364", 0.7e6, 10.0)],
    "SNIaEjecta 8.7M": [("1024² x 788", 8.7e6, 1.0), ("512² x 396", 4.6e6, 2.9),
                        ("256² x 200", 3.3e6, 8.2)],
}
RESOLUTIONS = (1024, 512, 256)


NEIGHBOURS = (32, 37, 42, 47, 52, 57)


def knn_cloud(n, seed=0, workers=2, quasi=True):
    """Clustered cloud; each particle's support 2h reaches its K-th neighbour, K one of
    NEIGHBOURS at random."""
    from scipy.spatial import cKDTree
    pos, mass, _, _, params = clustered_cloud(n, seed, quasi=quasi)
    rng = np.random.default_rng(seed + 7)
    k = rng.choice(NEIGHBOURS, n)
    tree = cKDTree(pos)
    dk = np.empty(n)
    for kk in NEIGHBOURS:
        sel = np.flatnonzero(k == kk)
        # k=[kk + 1]: only that column (column 1 is the point itself)
        dk[sel] = tree.query(pos[sel], k=[kk + 1], workers=workers)[0][:, 0]
    del tree
    h = 0.5 * dk
    rho = mass * k / (4.0 / 3.0 * np.pi * dk ** 3)
    temperature = np.log10(rho) + 0.1 * rng.normal(size=n)
    return Particles(pos, h, mass, rho, {"temperature": temperature}), params


def analytic_density(params, world, background=0.15):
    rho = np.full(len(world), background)
    for a, w, c in zip(params["a"], params["w"], params["centre"]):
        r2 = np.einsum("ij,ij->i", world - c, world - c)
        rho += 3.0 * w / (4.0 * np.pi * a ** 3) * (1.0 + r2 / a ** 2) ** -2.5
    return rho


def overview_camera(particles):
    fov = np.radians(40.0)
    lo, hi = particles.positions.min(0), particles.positions.max(0)
    centre, radius = 0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo)
    direction = np.array([0.3, -1.0, 0.35])
    direction /= np.linalg.norm(direction)
    eye = centre + direction * radius / np.sin(0.5 * fov)
    cam = Camera.look_at(eye, centre, (0, 0, 1), fov, 1.0, 1e-3, 100.0)
    cam, _ = fit_near_far(cam, particles.positions, 2.0 * particles.smoothing_length)
    return cam


def work_proxies(particles, camera, grid):
    """(particle-slices, texels) the splatting of ``particles`` into ``grid`` costs."""
    view = camera.to_view(particles.positions)
    z, r = view[:, 2], 2.0 * particles.smoothing_length
    first, last = grid.slice_ranges(z, r)
    nsl = np.maximum(last - first + 1, 0)
    w = grid.voxel_width(np.maximum(z, grid.near))
    texels = np.maximum(4.0 * np.sqrt(3.0) * (r / w) ** 3, nsl)
    return int(nsl.sum()), float(texels.sum())


def rms(lod, exact):
    """RMS relative error: sqrt(sum (lod - exact)^2 / sum exact^2)."""
    return float(np.sqrt(np.sum((lod - exact) ** 2) / np.sum(exact ** 2)))


def maxrel(lod, exact):
    """max |lod - exact| / max |exact|."""
    return float(np.abs(lod - exact).max() / np.abs(exact).max())


def voxel_centres_of(grid, view):
    """View-space centres of the voxels holding the view points (those inside the grid)."""
    s = np.floor(grid.to_grid(view))
    inside = np.all((s >= 0) & (s < np.array([grid.res_x, grid.res_y, grid.res_z])), axis=1)
    return grid.to_view(s[inside] + 0.5)


def channels(particles, camera, points):
    """Exact SPH sums at view-space points: density (sum m W) and temperature (sum T V W),
    evaluated like reference.reference_grid (view space, neighbours.sph_sum)."""
    vol = particles.volume
    w = np.column_stack([particles.density * vol, particles.fields["temperature"] * vol])
    return sph_sum(camera.to_view(particles.positions), particles.smoothing_length, w,
                   points, get_kernel("cubic_spline"))


def run(n, thresholds, samples, seed=0, workers=2, box_samples=4000):
    t0 = time.perf_counter()
    p, params = knn_cloud(n, seed, workers=workers)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    hier = build(p)
    t_build = time.perf_counter() - t0
    cam = overview_camera(p)
    print(f"\n=== {n:,} particles (h from 32..57 neighbours; generated in {t_gen:.0f} s, "
          f"hierarchy built in {t_build:.1f} s, {hier.n_nodes:,} nodes)")

    # -- table 1: paper style ------------------------------------------------------------
    rows = []
    full_sl, full_tx = None, None
    for res in RESOLUTIONS:
        grid = PerspectiveGrid.from_camera(cam, res, res)
        sel = select(hier, cam, res, 1.0)
        q = sel.particles()
        sl, tx = work_proxies(q, cam, grid)
        if full_sl is None:
            full_sl, full_tx = work_proxies(p, cam, grid)
        rows.append((f"{res}² x {grid.res_z}", len(q), sl, tx))
    print("\nTable 1 (threshold 1 voxel; work proxies relative to 1024² with all particles)")
    print(f"  {'grid':<14} {'resampled':>11} {'of all':>7} {'slices':>14} {'speed-up':>9} "
          f"{'texels':>14} {'speed-up':>9}")
    print(f"  {'1024² full':<14} {n:>11,} {1.0:>7.2f} {full_sl:>14,} {1.0:>8.1f}x "
          f"{full_tx:>14,.0f} {1.0:>8.1f}x")
    for name, m, sl, tx in rows:
        print(f"  {name:<14} {m:>11,} {m / n:>7.2f} {sl:>14,} {full_sl / sl:>8.1f}x "
              f"{tx:>14,.0f} {full_tx / tx:>8.1f}x")

    # -- table 2: trade ------------------------------------------------------------------
    print(f"\nTable 2 (errors at {samples:,} voxel centres of each grid holding a random "
          f"particle, and {samples:,} uniformly drawn voxel centres; see the docstring)")
    print(f"  {'grid':>5} {'t':>5} {'resampled':>11} {'of all':>7} {'select ms':>10} "
          f"{'gather ms':>10} {'dens RMS':>9} {'dens max':>9} {'temp RMS':>9} "
          f"{'temp max':>9} {'unif RMS':>9} {'vs true':>8} {'vs box':>7}")
    rng = np.random.default_rng(seed + 11)
    view_all = cam.to_view(p.positions)
    for res in RESOLUTIONS:
        grid = PerspectiveGrid.from_camera(cam, res, res)
        pts_p = voxel_centres_of(grid, view_all[rng.integers(0, n, 2 * samples)])[:samples]
        flat = rng.integers(0, grid.res_x * grid.res_y * grid.res_z, samples)
        kk, rem = np.divmod(flat, grid.res_x * grid.res_y)
        jj, ii = np.divmod(rem, grid.res_x)
        pts_u = grid.to_view(np.stack([ii + 0.5, jj + 0.5, kk + 0.5], -1))
        # box filter: 27 points per voxel (midpoint rule on 3^3 sub-cells, grid coordinates)
        nb = min(len(pts_p), box_samples)
        sub = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1)
                        for k in (-1, 0, 1)], dtype=float) / 3.0
        pts_b = grid.to_view((grid.to_grid(pts_p[:nb])[:, None, :] + sub).reshape(-1, 3))
        pts = np.vstack([pts_p, pts_u, pts_b])
        npp, npu = len(pts_p), len(pts_u)
        t0 = time.perf_counter()
        ex = channels(p, cam, pts)
        t_ref = time.perf_counter() - t0
        box = ex[npp + npu:, 0].reshape(nb, 27).mean(axis=1)      # voxel-averaged density
        exact_vs_box = rms(ex[:nb, 0], box)
        true = analytic_density(params, cam.to_world(pts_p))
        vs_true_exact = rms(ex[:npp, 0], true)
        for t in thresholds:
            best_sel, best_gather = np.inf, np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                sel = select(hier, cam, res, t)
                idx = sel.index()
                t1 = time.perf_counter()
                q = sel.particles(index=idx)
                t2 = time.perf_counter()
                best_sel, best_gather = min(best_sel, t1 - t0), min(best_gather, t2 - t1)
            lod = ex if t == 0 else channels(q, cam, pts)
            e, l = ex[:npp], lod[:npp]
            lod_box = lod[npp + npu:, 0].reshape(nb, 27).mean(axis=1)
            print(f"  {res:>4}² {t:>5g} {len(q):>11,} {len(q) / n:>7.3f} "
                  f"{best_sel * 1e3:>10.1f} {best_gather * 1e3:>10.1f} "
                  f"{rms(l[:, 0], e[:, 0]):>9.4f} {maxrel(l[:, 0], e[:, 0]):>9.4f} "
                  f"{rms(l[:, 1], e[:, 1]):>9.4f} {maxrel(l[:, 1], e[:, 1]):>9.4f} "
                  f"{rms(lod[npp:npp + npu, 0], ex[npp:npp + npu, 0]):>9.4f} "
                  f"{rms(l[:, 0], true):>8.4f} {rms(lod_box, box):>7.4f}")
        print(f"        (exact field at the {len(pts):,} points: {t_ref:.1f} s; the exact "
              f"SPH density's RMS error vs true: {vs_true_exact:.4f}, exact point samples "
              f"vs box: {exact_vs_box:.4f})")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["3.2M", "8.7M"])
    ap.add_argument("--thresholds", nargs="+", type=float, default=[0, 0.5, 1, 2, 4])
    ap.add_argument("--samples", type=int, default=20000,
                    help="voxel centres per sample set for the errors (default 20000)")
    ap.add_argument("--workers", type=int, default=2, help="k-d tree query threads")
    args = ap.parse_args(argv)
    print(f"numpy {np.__version__}")
    print("\nThe paper (Fraedrich et al. 2010, multi-resolution hierarchy, viewport 1024²):")
    for name, rows in PAPER.items():
        print(f"  {name:<16} " + "   ".join(f"{g}: {m / 1e6:.1f}M ({s:g}x)" for g, m, s in rows))
    for size in args.sizes:
        run(parse_size(size), args.thresholds, args.samples, workers=args.workers)


if __name__ == "__main__":
    main()
