"""What voxel-averaged resampling costs against point sampling, side by side in one run.

For each dataset and resolution: the frame time of the default settings with
footprint="point", "average" and "area", rendered in turn (best of --repeat), the ratios to
point sampling, and how the pairs split over the footprint rules. The dam-break frame also
runs with h / 4 (particles under a pixel, where "area" draws pixel masses). On llvmpipe the
times are the CPU's; on a GPU they are the GPU's (ratios are what to compare).

    .venv-py313/bin/python benchmarks/bench_footprint.py [--repeat 3] [--quick] [--per-fragment]

--per-fragment adds "average" and "area" with the pixel masses computed in every pair's
fragments, as before the per-particle atlas (sph_volume/pixel_tiles.py).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import load_extension  # noqa: E402

load_extension.load()

import numpy as np  # noqa: E402

from sph_volume_render.gpu_shaders.render import render  # noqa: E402  (imports bpy first)
from sph_volume_render.gpu_shaders import resample  # noqa: E402
from sph_volume_render.sph_volume import footprint  # noqa: E402
from sph_volume_render.sph_volume.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.settings import FOOTPRINTS, RenderSettings  # noqa: E402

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


def best_time(particles, camera, size, settings, repeat):
    times, res = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = render(particles, camera, *size, settings)
        times.append(time.perf_counter() - t0)
    return min(times), res


def rule_mix(plan, grid):
    """Shares of the (particle, slice) pairs per footprint rule."""
    particle, k = plan.pairs[:, 0].astype(np.int64), plan.pairs[:, 1].astype(np.int64)
    share = plan.mass_share[particle]
    rules = footprint.ray_rules(plan.view[particle, 3], np.diff(grid.slice_edges())[k], grid)
    parts = [f"pixel mass {np.mean(share == 1):.0%}",
             f"blend {np.mean((share > 0) & (share < 1)):.0%}"]
    for rule in (footprint.POINT, footprint.SIMPSON, footprint.TABLE):
        parts.append(f"{footprint.RULE_NAMES[rule]} {np.mean((rules == rule) & (share < 1)):.0%}")
    return ", ".join(parts)


def variants(per_fragment):
    """(column name, footprint, pixel masses from the atlas) in the order they run."""
    out = [(fp, fp, True) for fp in FOOTPRINTS]
    if per_fragment:
        out += [(f"{fp} per fragment", fp, False) for fp in FOOTPRINTS if fp != "point"]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="smaller demo cloud")
    ap.add_argument("--only", default="", help="run the data whose name holds this text")
    ap.add_argument("--per-fragment", action="store_true",
                    help="also time pixel masses computed in every pair's fragments "
                         "(no atlas), as before the atlas")
    args = ap.parse_args()
    runs_of = variants(args.per_fragment)
    others = [name for name, _, _ in runs_of if name != "point"]
    print(f"| data | image | h px (median) | pairs {' / '.join(FOOTPRINTS)} | point s | "
          + " | ".join(others) + " | rules (area) |")
    print("|---|---|---|---|---|" + "---|" * len(others) + "---|")
    for name, particles, camera, size in datasets(args.quick):
        if args.only not in name:
            continue
        runs = {}
        for _ in range(2):   # in turn, so all see the same machine load
            for column, fp, atlas in runs_of:
                resample.ATLAS_PIXEL_MASSES = atlas
                t, res = best_time(particles, camera, size, RenderSettings(footprint=fp),
                                   max(1, args.repeat // 2))
                runs[column] = min(runs.get(column, (np.inf, None))[0], t), res
        tp = runs["point"][0]
        pairs = " / ".join(f"{runs[fp][1].plan.n_pairs:,}" for fp in FOOTPRINTS)
        area = runs["area"][1]
        h_px = np.median(area.plan.view[:, 3] / area.grid.voxel_width(area.plan.view[:, 2]))
        ratios = " | ".join(f"{runs[c][0] / tp:.2f}x" for c in others)
        print(f"| {name} | {size[0]}x{size[1]} | {h_px:.2f} | {pairs} | {tp:.2f} | "
              f"{ratios} | {rule_mix(area.plan, area.grid)} |", flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
