"""Where a frame's time goes, with each speed path on and off, in one run.

Scenes: the SPlisHSPlasH dam-break frame (hybrid and DVR, 480x270) and a clustered cloud
(default 1M particles at 256x256; --particles to change). Per scene and per setting
("before": every speed path of issue 14 off; "after": all on; the faster of two frames,
alternated) it prints the stage times
(select, plan, resample, raycast, cull; with a GPU wait at every stage boundary so each
stage's share is its own), pairs drawn, slabs drawn, and the image difference to "before".
The issue's targets are for a real GPU: on a software rasteriser (llvmpipe) the numbers
are printed, not judged.

    .venv-py313/bin/python benchmarks/bench_speed.py [--particles 1000000] [--res 256]
"""
import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import load_extension  # noqa: E402

load_extension.load()
from sph_volume_render.gpu_shaders import render as render_mod  # noqa: E402
from sph_volume_render.sph_volume import io  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings, data_extent  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402

DAM = (Path(__file__).resolve().parents[2] / "shared" / "data" / "splishsplash"
       / "dam_break_frame_9_6859_particles.bgeo")
STAGES = ("select", "plan", "resample", "raycast", "cull")
#: Frames per setting; the machine is shared, so the faster of each is reported.
REPEAT = 2


def view_camera(p, direction, up, fov_deg=40.0):
    c = p.positions.mean(axis=0)
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    dist = 0.5 * data_extent(p) / np.sin(np.radians(fov_deg) / 2)
    return Camera.look_at(c + dist * d, c, up=up, fov_y=np.radians(fov_deg), near=dist * 0.01,
                          far=dist * 10)


def dam_break_scene(mode):
    p = io.read(str(DAM))
    rest = 1000.0   # SPlisHSPlasH's default rest density (the reader assumes it too)
    tf = TransferFunction.preset("ocean", 0.3 * rest, 1.05 * rest, "linear",
                                 0.4, max_opacity=0.6)
    kw = dict(mode=mode, iso_values=(0.5 * rest,), iso_colours=((0.35, 0.6, 0.95, 0.45),)) \
        if mode != "dvr" else {}
    cam = view_camera(p, (0.35, 0.55, 0.75), (0.0, 1.0, 0.0))
    return p, cam, dict(transfer=tf, **kw)


def cloud_scene(n):
    p = clustered_cloud(n=n, seed=7, iterations=3 if n <= 200_000 else 0)
    tf = TransferFunction.preset("fire", float(np.quantile(p.density, 0.3)),
                                 float(p.density.max()), "log", data_extent(p) / 20)
    cam = view_camera(p, (0.45, -0.85, 0.3), (0.0, 0.0, 1.0))
    return p, cam, dict(transfer=tf)


def frame(p, cam, w, h, kw, hier, paths):
    """(result, wall seconds) with the speed paths ``paths`` (a dict of switches) set."""
    for name, on in paths.items():
        setattr(render_mod.SPEED, name, on)
    t = time.perf_counter()
    res = render_mod.render(p, cam, w, h, RenderSettings(**kw), hierarchy=hier)
    return res, time.perf_counter() - t


def report(label, res, wall, ref=None):
    tm = res.timings
    shares = " ".join(f"{k} {tm[k]:.2f}s ({100 * tm[k] / wall:.0f}%)" for k in STAGES)
    diff = "" if ref is None else \
        f" | max|d rgba| vs before {np.abs(res.image.rgba - ref.image.rgba).max():.1e}"
    s = res.stats
    print(f"  {label:7s} total {wall:.2f}s: {shares} | pairs drawn {s['pairs_drawn']}/"
          f"{s['pairs']} | slabs cast {s.get('slabs_cast', '?')}/{s['slabs']} | "
          f"cull steps {s.get('cull_steps', '?')}{diff}", flush=True)
    return wall


def compare(title, p, cam, w, h, kw):
    print(f"\n{title}: {len(p)} particles, {w}x{h}", flush=True)
    hier = build(p)
    off = {name: False for name in vars(render_mod.SPEED)}
    on = {name: True for name in vars(render_mod.SPEED)}
    frame(p, cam, w, h, kw, hier, on)        # compiles the shader variants
    runs = {"off": [], "on": []}
    for _ in range(REPEAT):                  # alternated, the faster of each kept
        runs["off"].append(frame(p, cam, w, h, kw, hier, off))
        runs["on"].append(frame(p, cam, w, h, kw, hier, on))
    (before, t0), (after, t1) = (min(runs[k], key=lambda r: r[1]) for k in ("off", "on"))
    report("before", before, t0)
    report("after", after, t1, before)
    cull = before.timings["cull"]
    if before.stats["cull_steps"] or after.stats["cull_steps"]:
        print(f"  culling: before {cull:.3f}s ({100 * cull / t0:.1f}%) in "
              f"{before.stats['cull_steps']} steps, after {after.timings['cull']:.3f}s "
              f"({100 * after.timings['cull'] / t1:.1f}%) in {after.stats['cull_steps']} steps, "
              f"culled {before.stats['particles_culled']} / {after.stats['particles_culled']}")
    print(f"  after / before: {t1 / t0:.2f}x  (grid {before.grid.res_x}x{before.grid.res_y}"
          f"x{before.grid.res_z})", flush=True)
    return t1, before


def pair_costs(res, kernel_name="cubic_spline", bins=4, per_draw=(16, 4096)):
    """Resampling time per (particle, slice) pair against its quad's area (grid pixels,
    the vertex shader's box with its one-pixel margin): the frame's pairs split into
    area quantiles, each drawn alone between GPU waits; then the same pairs in draws of
    ``per_draw`` pairs, for the overhead of a draw."""
    from sph_volume_render.gpu_shaders.resample.resampler import SlabResampler
    from sph_volume_render.sph_volume.kernels import get_kernel
    from sph_volume_render.sph_volume.plan.splatting import centre_plane_boxes
    plan, grid, kernel = res.plan, res.grid, get_kernel(kernel_name)
    if plan.footprint != "point":
        return
    pairs = plan.pairs[np.argsort(plan.pairs[:, 1], kind="stable")]
    x0, x1, y0, y1 = centre_plane_boxes(plan.view, pairs, grid, kernel.support)
    area = (x1 - x0 + 2) * (y1 - y0 + 2)
    rs = SlabResampler(plan, grid, kernel, grid.res_z)
    edges = np.quantile(area, np.linspace(0, 1, bins + 1))
    print("  resampling cost per pair by quad area (grid pixels):")
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = pairs[(area >= lo) & (area <= hi)]
        rs.wait()
        t = time.perf_counter()
        rs.resample(sel, 0)
        rs.wait()
        dt = time.perf_counter() - t
        print(f"    area {lo:8.1f}-{hi:8.1f}: {len(sel)} pairs, {1e6 * dt / len(sel):.2f} us/pair",
              flush=True)
    from sph_volume_render.sph_volume.plan import footprint
    pick = np.random.default_rng(0).choice(len(pairs), min(20000, len(pairs)), replace=False)
    sample = pairs[np.sort(pick)]   # (in slice order, as the slabs draw them)
    for size in per_draw:
        rs.wait()
        t = time.perf_counter()
        for start in range(0, len(sample), size):
            rs._draw(rs.framebuffer or rs.layer_framebuffers()[0], sample[start:start + size],
                     footprint.POINT)
        rs.wait()
        dt = time.perf_counter() - t
        n_draws = -(-len(sample) // size)
        print(f"    {len(sample)} pairs in draws of {size}: {1e6 * dt / len(sample):.2f} us/pair, "
              f"{1e3 * dt / n_draws:.2f} ms/draw", flush=True)


def swift_deposit(p, res):
    """A call that runs swiftsimio's own voxel deposition of the cloud into res^3 (compiled
    on a few particles first), or None without swiftsimio."""
    try:
        from swiftsimio.visualisation.volume_render_backends import scatter
    except ImportError:
        print("  (swiftsimio not installed: no deposition to compare with)")
        return None
    lo = p.positions.min(axis=0)
    size = float((p.positions.max(axis=0) - lo).max())
    x, y, z = ((p.positions - lo) / size).T
    m = p.mass.astype(np.float32)
    h = (p.smoothing_length / size).astype(np.float32)
    scatter(x[:100], y[:100], z[:100], m[:100], h[:100], 8)
    return lambda: scatter(x, y, z, m, h, res)


def swift_deposition(p, res):
    """Seconds of swiftsimio's deposition of the cloud into res^3 (the faster of two
    calls after one that compiles it), or None without swiftsimio."""
    deposit = swift_deposit(p, res)
    if deposit is None:
        return None
    best = np.inf
    for _ in range(2):
        t = time.perf_counter()
        deposit()
        best = min(best, time.perf_counter() - t)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--skip-dam", action="store_true")
    args = ap.parse_args()
    import gpu
    from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
    ensure_gpu_context()
    print(f"renderer: {gpu.platform.renderer_get()}, {os.cpu_count()} CPU cores; stage "
          "times with a GPU wait at every stage boundary", flush=True)
    render_mod._Slabs.sync_stages = True
    if not args.skip_dam and DAM.exists():
        for mode in ("hybrid", "dvr"):
            p, cam, kw = dam_break_scene(mode)
            t, _ = compare(f"dam-break ({mode})", p, cam, 480, 270, kw)
            if mode == "hybrid":
                print(f"  target: dam-break hybrid <= 2 s; measured {t:.2f} s here (software "
                      "GPU: not judged)")
                slabs = dict(kw, memory_budget_mb=16 * 480 * 270 * 8 / 2 ** 20)
                compare("dam-break (hybrid, 16-slice slabs: a cull step after each)", p, cam,
                        480, 270, slabs)
    p, cam, kw = cloud_scene(args.particles)
    t_default, before = compare("clustered cloud (defaults)", p, cam, args.res, args.res, kw)
    pair_costs(before)
    t_exact, _ = compare("clustered cloud (exact: LOD, culling, termination off)", p, cam,
                         args.res, args.res, dict(kw, lod_threshold=0.0,
                                                  occlusion_transmittance=0.0,
                                                  terminate_transmittance=0.0))
    t_swift = swift_deposition(p, args.res)
    if t_swift:
        print(f"  swiftsimio scatter into {args.res}^3 (numba, compiled before timing): "
              f"{t_swift:.2f} s; ours after: defaults {t_default / t_swift:.2f}x (target "
              f"<= 0.5x), exact {t_exact / t_swift:.2f}x (target <= 1.0x), same run",
              flush=True)
    budget = dict(kw, memory_budget_mb=16 * args.res * args.res * 8 / 2 ** 20,
                  transfer=replace(kw["transfer"], unit_length=kw["transfer"].unit_length / 1e3))
    compare("clustered cloud (16-slice slabs, a 1000x denser table: clumps turn opaque)", p, cam,
            args.res, args.res, budget)
    import gpu
    if "llvmpipe" in gpu.platform.renderer_get() or "lavapipe" in gpu.platform.renderer_get():
        print("  a software rasteriser ran the GPU stages: the targets (1M at 256^2: defaults "
              "<= 0.5x, exact <= 1.0x swiftsimio's 256^3 deposition; dam-break <= 2 s) are "
              "for a real GPU and are not judged here")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
