"""Run time of sph_volume.views at 1M particles on a 512 x 512 image (pure NumPy, one process).

    .venv-py313/bin/python benchmarks/bench_views.py [--particles 1000000] [--res 512]

Dataset: the clustered cloud as bench_speed and bench_bake make it (clustered_cloud, seed 7,
no SPH iterations), given a velocity: a rotation about z through the centre plus Gaussian
noise of a tenth of its typical speed (seed 8). The plane: the data's x-y extent (its longest
side, square), through the centre in z. Rows: cross_section, projection,
projection(weighted=True), projection(exact=True) (the first exact call in a process
includes building its kernel's corner table, timed apart); then the vectors: vector_map on
the slice and in projection, arrows 16 px apart on each, streamlines 8 px apart on the slice
(the map and the tracing timed apart) and in projection, and draw_segments of the slice's
streamlines. Prints one line per row; docs/views.md quotes a run.
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from sph_volume import Particles  # noqa: E402
from sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume.kernels import get_kernel  # noqa: E402
from sph_volume.views import cross_section, projection  # noqa: E402
from sph_volume.views import arrows, draw_segments, streamlines, vector_map  # noqa: E402
from sph_volume.views.vectors import streamlines_from_map  # noqa: E402
from sph_volume.views._kernel_integrals import column_table, corner_table  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--res", type=int, default=512)
    args = ap.parse_args()
    p = clustered_cloud(n=args.particles, seed=7, iterations=0)
    lo, hi = p.positions.min(0), p.positions.max(0)
    side = float((hi - lo)[:2].max())
    centre = 0.5 * (lo + hi)
    origin = centre - 0.5 * side * np.array([1.0, 1.0, 0.0])
    plane = (origin, [side, 0, 0], [0, side, 0], (args.res, args.res))
    pixel = side / args.res
    h = np.percentile(p.smoothing_length / pixel, [1, 50, 99])
    print(f"clustered cloud, {len(p):,} particles, {args.res}^2 pixels; h in pixels: "
          f"1% {h[0]:.2f}, median {h[1]:.2f}, 99% {h[2]:.2f}")
    k = get_kernel("cubic_spline")
    t = time.perf_counter()
    column_table(k)
    corner_table(k)
    print(f"tables (once per process and kernel): {time.perf_counter() - t:.2f} s")
    rows = [("cross_section", lambda: cross_section(p, *plane)),
            ("projection", lambda: projection(p, *plane)),
            ("projection weighted", lambda: projection(p, *plane, field="density",
                                                      weighted=True)),
            ("projection exact", lambda: projection(p, *plane, exact=True))]
    for name, f in rows:
        t = time.perf_counter()
        image = f()
        print(f"{name}: {time.perf_counter() - t:.2f} s (max {image.max():.4g})")
    vectors(with_velocity(p, centre), plane)


def with_velocity(p, centre):
    rng = np.random.default_rng(8)
    rel = p.positions - centre
    v = np.stack([-rel[:, 1], rel[:, 0], np.zeros(len(p))], axis=1)
    v += 0.1 * np.sqrt(np.mean(v ** 2)) * rng.normal(size=v.shape)
    fields = dict(p.fields, vx=v[:, 0], vy=v[:, 1], vz=v[:, 2])
    return Particles(p.positions, p.smoothing_length, p.mass, p.density, fields)


def vectors(p, plane):
    def timed(name, f, what):
        t = time.perf_counter()
        out = f()
        print(f"{name}: {time.perf_counter() - t:.2f} s ({what(out)})")
        return out

    maps = timed("vector_map slice", lambda: vector_map(p, *plane), lambda w: f"{w.shape}")
    timed("vector_map projection", lambda: vector_map(p, *plane, mode="projection"),
          lambda w: f"{w.shape}")
    for mode in ("slice", "projection"):
        timed(f"arrows {mode} (16 px)", lambda: arrows(p, *plane, mode=mode, spacing_px=16),
              lambda a: f"{len(a.base_px)} arrows")
    lines = timed("streamlines of the slice's map (8 px)",
                  lambda: streamlines_from_map(maps, separation_px=8),
                  lambda s: f"{len(s)} lines, {sum(len(x) for x in s)} points")
    timed("streamlines projection (8 px, map included)",
          lambda: streamlines(p, *plane, mode="projection", separation_px=8),
          lambda s: f"{len(s)} lines")
    rgba = np.zeros(plane[3] + (4,))
    timed("draw_segments of the slice's streamlines", lambda: draw_segments(rgba, lines,
                                                                             (1, 1, 1)),
          lambda im: f"{int(np.count_nonzero(im[..., 3]))} pixels inked")


if __name__ == "__main__":
    main()
