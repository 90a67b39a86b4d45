"""How much each Quality preset's picture flickers as the camera moves by less than a pixel.

The 1M clustered cloud (bench_speed.cloud_scene, 256x256, particles a fifth of a pixel) is
rendered with the camera panned sideways by 0, 1/8, ..., 1 pixel (at the cloud's centre);
the whole image's RGB sum (its flux: the cloud stays inside the frame) should not change
with such a pan. Printed per setting: the flux's spread (max - min) and standard deviation
over the nine frames, over its mean. Pixel-centre sampling (Centre Rays, and the continuous
reference it matches) sees sub-pixel particles only where a ray passes, so its flux moves;
pixel masses (Voxel Average) keep every particle's mass wherever it sits.

    .venv-py313/bin/python benchmarks/bench_flicker.py [--particles 1000000] [--res 256]
"""
import argparse
import datetime
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import cloud_scene  # noqa: E402  (loads the extension)
from _report import device, interpreter  # noqa: E402
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402
from sph_volume_render.gpu_shaders.render import render  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings, quality_knobs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROWS = [("Default", quality_knobs("default")),
        ("Exact (Centre Rays)", quality_knobs("exact")),
        ("exact mode, Voxel Average", dict(quality_knobs("exact"), footprint="average"))]
SHIFTS = np.arange(9) / 8.0   # pixels


def fluxes(p, cam, hier, kw, knobs, res):
    """The image's RGB sum at each pan of SHIFTS pixels along the camera's right axis."""
    pixel = float(cam.voxel_width_at(p.positions.mean(axis=0)[None], res)[0])
    settings = RenderSettings(**dict(kw, **knobs))
    out = []
    for shift in SHIFTS:
        moved = replace(cam, position=cam.position + shift * pixel * cam.rotation[:, 0])
        out.append(float(render(p, moved, res, res, settings, hierarchy=hier)
                         .image.rgba[..., :3].sum()))
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--res", type=int, default=256)
    args = ap.parse_args()
    ensure_gpu_context()
    p, cam, kw = cloud_scene(args.particles)
    hier = build(p)
    lines = [f"# bench_flicker, {datetime.date.today()}", "",
             f"- Device: {device()}",
             f"- Command: `{interpreter(ROOT)} benchmarks/bench_flicker.py "
             f"--particles {args.particles} --res {args.res}`",
             f"- {len(p):,} clustered particles at {args.res}x{args.res}; the camera panned "
             "by 0, 1/8, ..., 1 pixel; the image's RGB sum (flux) per frame.", "",
             "| setting | flux spread (max - min) / mean | flux std / mean |", "|---|---|---|"]
    for label, knobs in ROWS:
        flux = fluxes(p, cam, hier, kw, knobs, args.res)
        lines.append(f"| {label} | {np.ptp(flux) / flux.mean():.2e} | "
                     f"{flux.std() / flux.mean():.2e} |")
        print(lines[-1], flush=True)
    out = ROOT / "benchmarks" / "results" / f"bench_flicker_{datetime.date.today()}.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
