"""The renderer's speed/accuracy knobs, measured in one run (llvmpipe here, any GPU elsewhere).

For one dense clustered cloud and one view it prints, per setting:
  - LOD threshold: particles resampled, time per stage, error of the image against the
    image of the full particle set (LOD off) and of the grid against the exact field;
  - occlusion culling threshold: pairs drawn, time, image error against culling off
    (the bound is the threshold itself);
  - slab memory budget: number of slabs and time for the same image.
Errors: RMS and max over pixels/channels (RGBA in [0, 1]); grid errors relative to its peak.

    .venv-py313/bin/python benchmarks/bench_render_trade.py [--particles 30000] [--res 96]
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import load_extension  # noqa: E402

load_extension.load()
from sph_volume_render.gpu_shaders.render import render  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402


def err(a, b):
    d = np.asarray(a, float) - np.asarray(b, float)
    return np.sqrt(np.mean(d ** 2)), np.abs(d).max()


def timed(p, cam, w, h, settings, hierarchy=None, repeat=2):
    """(result, best wall time of ``repeat`` runs): the first run of a new shader variant
    also compiles it."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        res = render(p, cam, w, h, settings, hierarchy=hierarchy)
        best = min(best, time.perf_counter() - t)
    return res, best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=30000)
    ap.add_argument("--res", type=int, default=96)
    args = ap.parse_args()
    cloud = clustered_cloud(n=args.particles, seed=11)
    rho = cloud.density
    w, h = args.res * 4 // 3, args.res
    cam = Camera.look_at((1.8, -3.4, 1.3), (0, 0, 0), fov_y=np.radians(40), near=0.5, far=100)
    t = time.perf_counter()
    hier = build(cloud)
    print(f"{len(cloud)} particles, image {w}x{h}, "
          f"hierarchy built in {time.perf_counter() - t:.2f} s")

    def settings(unit_length=0.05, **kw):
        tf = TransferFunction.preset("fire", np.quantile(rho, 0.3), rho.max(), "log", unit_length)
        base = dict(transfer=tf, lod_threshold=0.0, occlusion_transmittance=0.0)
        base.update(kw)
        return RenderSettings(**base)

    exact, t_exact = timed(cloud, cam, w, h, settings())
    print("\nLOD threshold (culling off)")
    print("| threshold | resampled | select s | resample s | raycast s | total s | image RMS "
          "| image max |")
    print("|---|---|---|---|---|---|---|---|")
    for thr in (0.0, 0.5, 1.0, 2.0, 4.0):
        res, tt = timed(cloud, cam, w, h, settings(lod_threshold=thr), hier)
        rms, mx = err(res.image.rgba, exact.image.rgba)
        print(f"| {thr} | {len(res.resampled)} | {res.timings['select']:.3f} | "
              f"{res.timings['resample']:.3f} | {res.timings['raycast']:.3f} | {tt:.3f} | "
              f"{rms:.2e} | {mx:.2e} |")

    print("\nOcclusion culling (LOD off, 16-slice slabs, cull after every slab, a 10x denser "
          "transfer function so the clumps turn opaque)")
    print("| T threshold | pairs drawn | particles culled | slabs rendered | resample s | total s "
          "| image max err | bound |")
    print("|---|---|---|---|---|---|---|---|")
    budget = 16 * w * h * 8 / 2 ** 20
    base, _ = timed(cloud, cam, w, h, settings(0.005, memory_budget_mb=budget))
    for thr in (0.0, 1e-4, 1e-3, 1e-2, 5e-2):
        res, tt = timed(cloud, cam, w, h, settings(0.005, memory_budget_mb=budget,
                                                    occlusion_transmittance=thr))
        _, mx = err(res.image.rgba, base.image.rgba)
        s = res.stats
        print(f"| {thr:g} | {s['pairs_drawn']} / {s['pairs']} | {s['particles_culled']} | "
              f"{s['slabs_rendered']} / {s['slabs']} | {res.timings['resample']:.3f} | {tt:.3f} | "
              f"{mx:.2e} | {thr:g} |")

    print("\nSlab memory budget (same image)")
    print("| budget MiB | slabs | slices per slab | total s | image max diff vs 1 slab |")
    print("|---|---|---|---|---|")
    one = None
    for slices in (10 ** 6, 128, 32, 8):
        mb = slices * w * h * 8 / 2 ** 20
        res, tt = timed(cloud, cam, w, h, settings(memory_budget_mb=mb))
        one = res if one is None else one
        _, mx = err(res.image.rgba, one.image.rgba)
        print(f"| {min(mb, res.grid.res_z * w * h * 8 / 2**20):.2f} | {res.stats['slabs']} | "
              f"{res.stats['slab_slices']} | {tt:.3f} | {mx:.1e} |")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
