"""The device profiles side by side: the software profile's pixel-mass blocks against the
hardware profile's quad per pair (gpu_shaders/device/profile.py), on the same frames.

For each frame: the pixel-mass share of the pairs, the median frame and resampling-stage
times of each profile over --repeat alternating rounds (after one warm-up round), the
median of the rounds' ratios hardware / software, and how far the two grids are apart (max
over voxels, relative to the grid's peak: float32 rounding of sums taken in another
order). On a software rasteriser the software profile should win; on a hardware GPU the
hardware profile is the default and this table says what it saves. Times are the device's.

    .venv-py313/bin/python benchmarks/bench_device_profile.py [--repeat 5] [--quick] [--save]

--save writes the table to benchmarks/results/bench_device_profile_<date>.md.
"""
from __future__ import annotations

import argparse
import datetime
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "benchmarks"))
import load_extension  # noqa: E402

load_extension.load()

import numpy as np  # noqa: E402

from _report import device, interpreter  # noqa: E402
from sph_volume_render.gpu_shaders.render import _Slabs, render  # noqa: E402  (bpy first)
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402
from sph_volume_render.gpu_shaders.device.profile import PROFILES, use_profile  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.particles import Particles  # noqa: E402
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings  # noqa: E402


def frames(quick):
    """(name, particles, camera, (width, height), settings): the clustered cloud at the
    defaults, and the same particles at a quarter of their size in exact mode with
    footprint "area" (nearly every pair a pixel mass)."""
    n = 50_000 if quick else 300_000
    cloud = clustered_cloud(n=n, seed=3)
    small = Particles(cloud.positions, cloud.smoothing_length / 4, cloud.mass, cloud.density)
    camera = Camera.look_at((0.0, -6.0, 0.0), (0, 0, 0), fov_y=np.radians(40.0))
    size = (128, 96) if quick else (256, 192)
    return [(f"cloud {n:,}, defaults", cloud, camera, size, RenderSettings()),
            (f"cloud {n:,}, h/4, exact, area", small, camera, size,
             RenderSettings(**dict(EXACT_MODE, footprint="area")))]


def timed(name, particles, camera, size, settings):
    """(frame s, resampling s, render) with profile ``name``; garbage collected outside."""
    gc.collect()
    gc.disable()
    try:
        with use_profile(name):
            t0 = time.perf_counter()
            res = render(particles, camera, *size, settings, keep_grid=True)
            return time.perf_counter() - t0, res.timings["resample"], res
    finally:
        gc.enable()


def row(name, particles, camera, size, settings, repeat):
    rounds, last = [], {}
    for _ in range(repeat + 1):   # the first round warms up (shaders, tables)
        times = {}
        for profile in PROFILES:
            frame, stage, last[profile] = timed(profile, particles, camera, size, settings)
            times[profile] = (frame, stage)
        rounds.append(times)
    rounds = rounds[1:]
    median = {p: np.median([r[p] for r in rounds], axis=0) for p in PROFILES}
    ratio = np.median([[r["hardware"][i] / r["software"][i] for i in (0, 1)]
                       for r in rounds], axis=0)
    plan = last["software"].plan
    mass = np.mean(plan.mass_share[plan.pairs[:, 0].astype(np.int64)] > 0)
    a, b = last["software"].read_grid(), last["hardware"].read_grid()
    apart = np.abs(a.astype(np.float64) - b).max() / np.abs(a).max()
    return (f"| {name} | {size[0]}x{size[1]} | {plan.n_pairs:,} | {mass:.0%} | "
            f"{median['software'][0]:.2f} / {median['software'][1]:.2f} | "
            f"{median['hardware'][0]:.2f} / {median['hardware'][1]:.2f} | "
            f"{ratio[0]:.2f}x / {ratio[1]:.2f}x | {apart:.1e} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="50k particles at 128x96")
    ap.add_argument("--save", action="store_true")
    args = ap.parse_args()
    _Slabs.sync_stages = True   # each stage's own time
    ensure_gpu_context()
    lines = [f"# Device profiles, {datetime.date.today()}", "",
             f"Device: {device()}; {interpreter(ROOT)}; {args.repeat} rounds", "",
             "| frame | image | pairs | pixel-mass pairs | software frame / resampling s "
             "| hardware frame / resampling s | hardware / software | grids apart |",
             "|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    for frame in frames(args.quick):
        lines.append(row(*frame, args.repeat))
        print(lines[-1], flush=True)
    if args.save:
        out = ROOT / "benchmarks" / "results" / f"bench_device_profile_{datetime.date.today()}.md"
        out.write_text("\n".join(lines) + "\n")
        print(f"saved {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
