"""What voxel-averaged resampling costs against point sampling, side by side in one run.

For each dataset and resolution: the frame time and the resampling stage's time (the
particles' upload, the pixel-mass tiles and the splats, the GPU waited for at each stage's
end) of the default settings with footprint="point", "average" and "area", rendered in turn
--repeat rounds; the ratios to point sampling are medians over the rounds' ratios (llvmpipe
times drift by 10-30% between rounds; within a round the footprints see the same machine),
with the resampling ratio's quartiles over the rounds.
Also how the pairs split over the footprint rules. The dam-break frame also runs with h / 4
(particles under a pixel, where "area" draws pixel masses). On llvmpipe the times are the
CPU's; on a GPU they are the GPU's (ratios are what to compare). The first line names the
backend (bpy 5.3 picks Vulkan where lavapipe is installed; VK_ICD_FILENAMES=/nonexistent
gives OpenGL): on the same CPU the two give different ratios.

    .venv-py313/bin/python benchmarks/bench_footprint.py [--repeat 7] [--quick]
        [--per-fragment] [--exact] [--size W H]

--exact renders in exact mode (settings.EXACT_MODE, bench_quality.py's baseline: no LOD,
culling or early ray termination, min footprint 0); --size sets every image's size
(bench_quality's is 96 72).

--per-fragment adds "average" and "area" with the pixel masses computed in every pair's
fragments, as before the per-particle atlas (gpu_shaders/resample/pixel_tiles_plan.py).
"""
from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import load_extension  # noqa: E402

load_extension.load()

import numpy as np  # noqa: E402

from sph_volume_render.gpu_shaders.render import _Slabs, render  # noqa: E402  (bpy first)
from sph_volume_render.gpu_shaders.resample import resampler as resample  # noqa: E402
from sph_volume_render.gpu_shaders.device.capabilities import capabilities  # noqa: E402
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402
from sph_volume_render.gpu_shaders.device.textures import read_pixels  # noqa: E402
import gpu  # noqa: E402  (after bpy)
from sph_volume_render.sph_volume.plan import footprint  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.settings import (EXACT_MODE, FOOTPRINTS,  # noqa: E402
                                                  RenderSettings)

SHARED = ROOT.parent / "shared" / "data"


def framed(p, direction, distance):
    """A camera looking at the data's centre from ``distance`` extents along ``direction``."""
    c = p.positions.mean(axis=0)
    ext = np.ptp(p.positions, axis=0).max()
    return Camera.look_at(c + ext * distance * np.asarray(direction), c, fov_y=np.radians(40))


def datasets(quick):
    import sph_volume_render.sph_volume.io as io
    cloud = clustered_cloud(n=5000 if quick else 20000, seed=1)
    yield "demo cloud", cloud, Camera.look_at((0.6, -3.5, 1.0), (0, 0, 0),
                                              fov_y=np.radians(40)), (320, 240)
    files = (("SPlisHSPlasH dam break", "splishsplash/dam_break_frame_9_6859_particles.bgeo",
              (0.25, -1.0, 0.5), 1.8, (480, 270)),
             ("Phantom adiabatic", "phantom/adiabatic_00000.h5", (0.16, -1.0, 0.28), 1.9,
              (256, 256)))
    for name, relative, direction, distance, size in files:
        if (SHARED / relative).exists():
            p = io.read(SHARED / relative)
            yield name, p, framed(p, direction, distance), size
            if "dam" in name:   # the same frame with particles under a pixel
                small = type(p)(p.positions, p.smoothing_length / 4, p.mass, p.density,
                                p.fields)
                yield name + ", h / 4", small, framed(p, direction, distance), size


def collect_gpu_garbage():
    """Free what earlier renders left (Python's cycles, then the GPU's deferred deletes,
    which the backend carries out at its next submission: a 1-pixel draw and read)."""
    gc.collect()
    ensure_gpu_context()
    texture = gpu.types.GPUTexture((1, 1), format="RGBA32F")
    texture.clear(format="FLOAT", value=(0.0, 0.0, 0.0, 0.0))
    read_pixels(gpu.types.GPUFrameBuffer(color_slots=(texture,)), 1, 1)


def timed(particles, camera, size, settings):
    """(frame seconds, resampling-stage seconds, result) of one render, the previous
    renders' garbage collected and freed on the GPU first, outside the timing (else a
    render pays for freeing another's textures whenever Python's collector happens to
    run, and the point renders' times were bimodal, 27 or 47 ms); the collector is off
    during the render."""
    collect_gpu_garbage()
    gc.disable()   # (as timeit does: the collector's passes land in whichever render runs)
    try:
        t0 = time.perf_counter()
        res = render(particles, camera, *size, settings)
        return time.perf_counter() - t0, res.timings["resample"], res
    finally:
        gc.enable()


def rule_mix(plan, grid):
    """Shares of the (particle, slice) pairs per shader variant (the default footprint)."""
    particle, k = plan.pairs[:, 0].astype(np.int64), plan.pairs[:, 1].astype(np.int64)
    drawn = footprint.pairs_by_variant(plan.view[particle, 3], np.diff(grid.slice_edges())[k],
                                       plan.weights[particle, 3], plan.mass_share[particle],
                                       plan.centre_ray_share[particle])
    share = plan.mass_share[particle]
    blend = np.mean((share > 0.0) & (share < 1.0))
    parts = [f"pixel mass {np.mean(drawn[footprint.MASS]):.0%} (blend band {blend:.0%})"]
    for rule in footprint.RAY_RULES:
        parts.append(f"{footprint.RULE_NAMES[rule]} {np.mean(drawn[rule]):.0%}")
    return ", ".join(parts)


def variants(per_fragment):
    """(column name, footprint, pixel masses from the atlas) in the order they run."""
    out = [(fp, fp, True) for fp in FOOTPRINTS]
    if per_fragment:
        out += [(f"{fp} per fragment", fp, False) for fp in FOOTPRINTS if fp != "point"]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7, help="rounds (each renders every footprint)")
    ap.add_argument("--quick", action="store_true", help="smaller demo cloud")
    ap.add_argument("--only", default="", help="run the data whose name holds this text")
    ap.add_argument("--per-fragment", action="store_true",
                    help="also time pixel masses computed in every pair's fragments "
                         "(no atlas), as before the atlas")
    ap.add_argument("--exact", action="store_true", help="bench_quality.py's exact settings")
    ap.add_argument("--size", type=int, nargs=2, default=None, help="every image's size")
    args = ap.parse_args()
    _Slabs.sync_stages = True   # each stage's own time
    ensure_gpu_context()
    # (the backend changes the ratios: llvmpipe's OpenGL and lavapipe's Vulkan differ)
    print(f"GPU: {capabilities().describe()}\n")
    runs_of = variants(args.per_fragment)
    others = [name for name, _, _ in runs_of if name != "point"]
    extra = EXACT_MODE if args.exact else {}
    print(f"| data | image | h px (median) | pairs {' / '.join(FOOTPRINTS)} | point frame s | "
          "point resampling s | " + " | ".join(f"{c} frame / resampling (quartiles)"
                                                 for c in others)
          + " | rules (average) |")
    print("|---|---|---|---|---|---|" + "---|" * len(others) + "---|")
    for name, particles, camera, size in datasets(args.quick):
        if args.only not in name:
            continue
        size = tuple(args.size) if args.size else size
        rounds, last = [], {}
        for _ in range(args.repeat + 1):   # the first round warms up (shaders, tables)
            times = {}
            for column, fp, atlas in runs_of:
                resample.ATLAS_PIXEL_MASSES = atlas
                frame, stage, last[column] = timed(particles, camera, size,
                                                   RenderSettings(footprint=fp, **extra))
                times[column] = frame, stage
            rounds.append(times)
        rounds = rounds[1:]
        tp = [r["point"] for r in rounds]
        per_round = {c: np.array([[r[c][i] / r["point"][i] for i in (0, 1)] for r in rounds])
                     for c in others}
        ratio = {c: np.median(per_round[c], axis=0) for c in others}
        spread = {c: np.percentile(per_round[c][:, 1], [25, 75]) for c in others}
        pairs = " / ".join(f"{last[fp].plan.n_pairs:,}" for fp in FOOTPRINTS)
        area, average = last["area"], last["average"]
        h_px = np.median(footprint.h_pixels(area.plan.view, area.grid))
        cells = " | ".join(f"{ratio[c][0]:.2f}x / {ratio[c][1]:.2f}x "
                           f"({spread[c][0]:.2f}-{spread[c][1]:.2f})" for c in others)
        print(f"| {name} | {size[0]}x{size[1]} | {h_px:.2f} | {pairs} | "
              f"{np.median([t[0] for t in tp]):.3f} | {np.median([t[1] for t in tp]):.3f} | "
              f"{cells} | {rule_mix(average.plan, average.grid)} |", flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
