"""What compositing the volume over a scene render costs per frame, beside the scene render
alone, on the dam-break tank of tools/pictures.py (real SPlisHSPlasH frame, Cycles tank).

Rows, each the median of --repeat F12 renders in this one process, run alternately:
  scene alone      Cycles, compositor off
  composite        Cycles + the SPH Volume companion (surfaces rasterised, rays stopped)
and the share of the volume's own stages in the composite. On llvmpipe (no GPU) the volume's
times are the CPU's; report ratios, absolute times only from a GPU."""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import pictures  # noqa: E402  (the scene, built the way the README picture is)


def timed_render(bpy, scene, use_compositing):
    scene.render.use_compositing = use_compositing
    t0 = time.perf_counter()
    assert bpy.ops.render.render(write_still=False) == {"FINISHED"}
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    ext = pictures.load_extension.load()
    ext.register()
    import bpy
    from sph_volume_render.operators import render_engine
    stages = []
    original = render_engine.render_for_engine

    def recording(*a, **k):      # keep the volume's own stage times of each render
        rendered, timings = original(*a, **k)
        stages.append(timings)
        return rendered, timings

    render_engine.render_for_engine = recording
    out = Path(os.environ.get("TMPDIR", "/tmp"))
    pictures.dam_break(out, args.width, args.height, args.samples)   # also renders once (warm)
    scene = bpy.context.scene
    alone, both = [], []
    for _ in range(args.repeat):
        alone.append(timed_render(bpy, scene, False))
        both.append(timed_render(bpy, scene, True))
    a, b = statistics.median(alone), statistics.median(both)
    print(f"dam-break tank, {args.width}x{args.height}, Cycles {args.samples} samples (CPU), "
          f"median of {args.repeat}")
    print(f"{'render':<16}{'seconds':>10}{'x scene':>10}")
    print(f"{'scene alone':<16}{a:>10.2f}{1.0:>10.2f}")
    print(f"{'composite':<16}{b:>10.2f}{b / a:>10.2f}")
    last = stages[-1]
    total = sum(last.values())
    print("volume stages in the composite (share of the composite's time): " +
          ", ".join(f"{k} {v / b:.1%}" for k, v in last.items()) +
          f"; volume total {total / b:.1%}")
    ext.unregister()


if __name__ == "__main__":
    main()
    pictures.load_extension.exit_now()   # (bpy can hang at exit)
