"""First-light accuracy: the GPU grid and image against the exact CPU reference.

Prints, for a few scenes, the max and RMS error of the GPU grid against the float64 kernel
sum at the same voxel centres (relative to the grid's peak), and of the GPU image against
the CPU ray cast of that grid (absolute, RGBA in [0, 1]), with the time of each stage.

    .venv-py313/bin/python benchmarks/first_light_accuracy.py [--particles 5000] [--res 64]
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
from sph_volume_render.sph_volume.reference import raycast_grid, reference_grid  # noqa: E402
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=5000)
    ap.add_argument("--res", type=int, default=64)
    args = ap.parse_args()
    cloud = clustered_cloud(n=args.particles, seed=3)
    rho = cloud.density
    tf = TransferFunction.preset("fire", np.quantile(rho, 0.3), rho.max(), "log", 0.3)
    w, h = args.res * 4 // 3, args.res
    print(f"{args.particles} particles, image {w}x{h}")
    print("| scene | kernel | grid | grid max rel | grid RMS rel | image max | image RMS |"
          " plan s | resample s | raycast s | reference s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, offset in (("at origin", np.zeros(3)),
                         ("3e7 from origin", np.array([1e7, -3e7, 2e7]))):
        for kernel in ("cubic_spline", "wendland_c2"):
            from sph_volume_render.sph_volume.particles import Particles
            p = Particles(cloud.positions + offset, cloud.smoothing_length, cloud.mass,
                          cloud.density)
            cam = Camera.look_at(offset + (1.8, -3.4, 1.3), offset, fov_y=np.radians(40),
                                 near=0.1, far=100)
            # exact mode (no LOD, culling or termination) and point sampling: the GPU
            # against the exact sum at the same voxel centres (the default footprint
            # averages over each slice's depth, which a point sum is not); cubic voxels
            # (depth_scale 1), not the automatic depth scale's thin slices
            settings = RenderSettings(**dict(EXACT_MODE, kernel=kernel, transfer=tf,
                                             footprint="point", depth_scale=1.0))
            res = render(p, cam, w, h, settings, keep_grid=True)
            grid = res.read_grid()[..., 0]
            t = time.perf_counter()
            ref = reference_grid(p, "density", res.camera, res.grid, kernel)[..., 0]
            t_ref = time.perf_counter() - t
            g_err = (grid - ref) / ref.max()
            cpu = raycast_grid(res.grid, grid, tf, w, h, 0.0)
            i_err = res.image.rgba - cpu.rgba
            g = res.grid
            print(f"| {name} | {kernel} | {g.res_x}x{g.res_y}x{g.res_z} "
                  f"| {np.abs(g_err).max():.2e} "
                  f"| {np.sqrt(np.mean(g_err ** 2)):.2e} | {np.abs(i_err).max():.2e} "
                  f"| {np.sqrt(np.mean(i_err ** 2)):.2e} | {res.timings['plan']:.3f} "
                  f"| {res.timings['resample']:.3f} | {res.timings['raycast']:.3f} | {t_ref:.2f} |")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
