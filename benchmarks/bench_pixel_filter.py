"""How far each footprint is from the true image, for two meanings of "a pixel".

The continuous reference (sph_volume.reference.continuous) integrates one ray through each
pixel's centre; with ``supersample`` n it averages n x n rays over the pixel's area (a box
filter, what a sensor pixel collects). Where particles are under a pixel the two differ,
and each footprint is closest to one of them: point sampling to the pixel-centre rays,
pixel masses (``area``, and ``average`` under 0.4 px) to the box. This prints the RGB RMS /
max over the peak of every footprint against both, and of the two references against each
other, on a log-scaled clustered cloud (1 500 particles, 0.3-8 px) at 48x36, exact mode,
half-deep slices, for a pinhole and an orthographic camera.

    .venv-py313/bin/python benchmarks/bench_pixel_filter.py [--supersample 4]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import load_extension  # noqa: E402

load_extension.load()

import numpy as np  # noqa: E402

from sph_volume_render.gpu_shaders.render import render  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.reference.continuous import continuous_like  # noqa: E402
from sph_volume_render.sph_volume.settings import (EXACT_MODE, FOOTPRINTS,  # noqa: E402
                                                  RenderSettings)
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402

W, H, DIST, FOV = 48, 36, 4.0, np.radians(45.0)
EXACT = dict(EXACT_MODE, depth_scale=0.5)   # half-deep slices
LENSES = {"pinhole": {}, "orthographic": dict(ortho_height=2.0 * DIST * np.tan(FOV / 2))}


def errors(image, reference):
    d = image[..., :3] - reference[..., :3]
    peak = np.abs(reference[..., :3]).max()
    return f"{np.sqrt(np.mean(d ** 2)) / peak:.1e} / {np.abs(d).max() / peak:.1e}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--supersample", type=int, default=4, help="rays per pixel side (box)")
    args = ap.parse_args()
    n = args.supersample
    p = clustered_cloud(n=1500, seed=4)
    tf = TransferFunction.preset("fire", float(np.quantile(p.density, 0.05)),
                                 float(p.density.max()), "log", 0.3)
    print(f"| camera | footprint | vs pixel-centre rays | vs {n}x{n} box |")
    print("|---|---|---|---|")
    for lens, kw in LENSES.items():
        cam = Camera.look_at((0.3, -DIST, 0.8), (0.0, 0.0, 0.0), fov_y=FOV, aspect=W / H,
                             near=1e-3, far=1e3, **kw)
        fitted = render(p, cam, W, H, RenderSettings(transfer=tf, **EXACT)).camera
        refs = [continuous_like(p, RenderSettings(transfer=tf, **EXACT), fitted, W, H,
                                supersample=s)[0].rgba for s in (1, n)]
        for fp in FOOTPRINTS:
            image = render(p, cam, W, H, RenderSettings(transfer=tf, footprint=fp,
                                                        **EXACT)).image.rgba
            print(f"| {lens} | {fp} | {errors(image, refs[0])} | {errors(image, refs[1])} |",
                  flush=True)
        print(f"| {lens} | (pixel-centre reference) | 0 | {errors(refs[0], refs[1])} |",
              flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
