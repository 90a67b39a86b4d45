"""The paper's timing table (Fraedrich et al. 2010), reproduced on this machine.

For generated clustered clouds the size of the paper's data sets (80k, 2.5M, 3.2M, 8.7M
particles) it renders one frame at each viewport and prints the paper's columns --
resampling, rendering (ray casting), total, in ms -- beside the paper's own numbers (GTX 280;
../shared/reference/fraedrich2010-slides.txt). Default render settings (the paper's LOD rule,
occlusion culling on); all particles inside the view frustum, as in the paper.

    .venv-py313/bin/python benchmarks/bench_paper_table.py            # --quick: 80k, 256^2 + 512^2
    .venv-py313/bin/python benchmarks/bench_paper_table.py --full     # all sizes, 512^2 + 1024^2

--quick is the default (llvmpipe on 2 cores finishes it in a couple of minutes); --full is
for a GPU machine (Blender's OpenGL backend on the NVIDIA EGL driver). The table is also
written into docs/quality.md between its paper-table markers (--no-write: print only).
"""
import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import load_extension  # noqa: E402

load_extension.load()
from sph_volume_render.gpu_shaders.render import render  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings, data_extent  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402

MD_PATH = ROOT / "docs" / "quality.md"
PAPER_BEGIN, PAPER_END = "<!-- paper-table:begin -->", "<!-- paper-table:end -->"

#: the paper's results (ms, NVIDIA GTX 280): particles -> {viewport: (grid depth, resampling,
#: rendering, total)}, from ../shared/reference/fraedrich2010-slides.txt
PAPER = {
    80_000: ("Flume (100 to 80,000 particles)", {512: (364, 6, 43, 49), 1024: (728, 38, 76, 114)}),
    2_500_000: ("LWMO", {512: (544, 87, 65, 152), 1024: (1088, 549, 127, 676)}),
    3_200_000: ("LWSB", {512: (664, 135, 79, 214), 1024: (1328, 804, 178, 982)}),
    8_700_000: ("SNIaEjecta", {512: (396, 1560, 49, 1609), 1024: (792, 4574, 100, 4674)}),
}


def cloud(n):
    # the SPH density iterations cost O(n) neighbour sums: keep them for the small cloud,
    # use the mixture's analytic density (iterations=0) for the millions
    return clustered_cloud(n=n, seed=7, iterations=3 if n <= 200_000 else 0)


def camera_for(p, fov_deg=40.0):
    """Every particle's support inside the frustum (the paper: all particles in view)."""
    c = p.positions.mean(axis=0)
    r = 0.5 * data_extent(p)
    d = np.array([0.45, -0.85, 0.3])
    d /= np.linalg.norm(d)
    dist = r / np.sin(np.radians(fov_deg) / 2)
    return Camera.look_at(c + dist * d, c, fov_y=np.radians(fov_deg), near=dist * 0.01,
                          far=dist * 10)


def machine():
    try:
        import gpu
        return gpu.platform.renderer_get()
    except Exception:                                                   # noqa: BLE001
        return "?"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="80k at 256^2 and 512^2 (default)")
    g.add_argument("--full", action="store_true", help="80k, 2.5M, 3.2M, 8.7M at 512^2 and 1024^2")
    ap.add_argument("--repeat", type=int, default=2, help="frames per cell (best is kept)")
    ap.add_argument("--no-write", action="store_true", help="do not update docs/quality.md")
    args = ap.parse_args()
    sizes, views = ((list(PAPER), (512, 1024)) if args.full else ([80_000], (256, 512)))
    lines = ["Renderer: {renderer}, " f"{os.cpu_count()} CPU cores; "
             f"mode {'--full' if args.full else '--quick'}; best of {args.repeat} frames; "
             "default RenderSettings (LOD threshold 1, occlusion 1e-3, min footprint 1).", "",
             "| particles (paper data set) | viewport | grid (ours) | particles resampled | "
             "select+plan ms | resampling ms | rendering ms | culling ms | total ms | paper grid | "
             "paper resampling | paper rendering | paper total |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines[2:]), flush=True)
    for n in sizes:
        t = time.perf_counter()
        p = cloud(n)
        t_gen = time.perf_counter() - t
        t = time.perf_counter()
        hier = build(p)
        t_build = time.perf_counter() - t
        print(f"<!-- {n} particles generated in {t_gen:.1f} s, "
              f"hierarchy built in {t_build:.1f} s -->", flush=True)
        cam = camera_for(p)
        tf = TransferFunction.preset("fire", float(np.quantile(p.density, 0.3)),
                                     float(p.density.max()), "log", data_extent(p) / 20)
        name, paper = PAPER[n]
        for v in views:
            best = None
            for _ in range(args.repeat):
                t = time.perf_counter()
                res = render(p, cam, v, v, RenderSettings(transfer=tf), hierarchy=hier)
                wall = time.perf_counter() - t
                if best is None or wall < best[1]:
                    best = (res, wall)
            res, wall = best
            tm = res.timings
            pg = paper.get(v)
            ref = (f"{v}^2 x {pg[0]} | {pg[1]} | {pg[2]} | {pg[3]}" if pg else
                   "- | - | - | -")
            row = (f"| {n:,} ({name}) | {v}^2 | "
                   f"{res.grid.res_x}x{res.grid.res_y}x{res.grid.res_z} | "
                   f"{len(res.resampled):,} | {1e3 * (tm['select'] + tm['plan']):.0f} | "
                   f"{1e3 * tm['resample']:.0f} | {1e3 * tm['raycast']:.0f} | "
                   f"{1e3 * tm['cull']:.0f} | "
                   f"{1e3 * wall:.0f} | {ref} |")
            lines.append(row)
            print(row, flush=True)
    note = ("Resampling = the GPU splatting of all slabs, rendering = ray casting and "
            "compositing (read-backs included), total = the whole frame's wall time "
            "(selection, planning, occlusion culling and the Python between passes included). "
            "The paper's numbers are averages over "
            "all time steps of its real data sets on a GTX 280; ours are one view of a "
            "generated clustered cloud of the same particle count. The 256^2 row has no paper "
            "counterpart (it is the --quick stand-in for 1024^2).")
    lines[0] = lines[0].format(renderer=machine())
    print(lines[0])
    lines += ["", note]
    print("\n" + note)
    if not args.no_write:
        section = "\n".join([PAPER_BEGIN, "", "## The paper's table", "",
                             "Written by `benchmarks/bench_paper_table.py"
                             f"{' --full' if args.full else ''}`.", ""] + lines + ["", PAPER_END])
        text = MD_PATH.read_text() if MD_PATH.exists() else "# Quality and speed\n"
        if PAPER_BEGIN in text and PAPER_END in text:
            text = (text[:text.index(PAPER_BEGIN)] + section
                    + text[text.index(PAPER_END) + len(PAPER_END):])
        else:
            text = text.rstrip("\n") + "\n\n" + section + "\n"
        MD_PATH.write_text(text)
        print(f"\nwrote the table into {MD_PATH.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
