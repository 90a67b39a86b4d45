"""The speed/accuracy trade of every quality knob, measured against the exact answer.

One command builds its datasets, renders each from one view while sweeping every knob of
RenderSettings one at a time away from the exact baseline, and writes the tables and a
Pareto plot:

    .venv-py313/bin/python benchmarks/bench_quality.py            # docs/quality.md + .png

Datasets
  dam      a fluid dam break simulated here with SPlisHSPlasH (``pysplishsplash``, DFSPH, the
           shipped DamBreakModel scene at a finer particle radius, a short simulated time),
           exported as partio .bgeo (density;velocity) and cached under out/bench_data/.
           h = 2 r, m = rest density (2 r)^3 (sph_volume.io's bgeo reader, particle_radius).
           If the simulator cannot be installed or run, the real SPlisHSPlasH file in
           ../shared/data/splishsplash is used instead and the output says so.
  phantom  the Phantom snapshot ../shared/data/phantom/adiabatic_00000.h5
  cloud    sph_volume.demo.clustered_cloud (50 000 particles by default)

Errors
  image    against the exact reference image (sph_volume.reference_image: ray casting through
           the float64 SPH sum, no grid, samples on the baseline grid's slice planes),
           computed once per dataset on a sub-window chosen where the image has structure.
           RMS rel = RMS(diff) / RMS(reference); max rel = max|diff| / max(reference);
           PSNR = 10 log10(1 / mean(diff^2)) for RGBA in [0, 1].
  grid     the resampled field against the exact field at the render grid's voxel centres
           (sph_volume.reference.reference_grid, keep_grid=True), relative to the RMS / peak
           of the exact field. Computed where the grid is the baseline's (one exact
           evaluation per dataset) or where a new exact evaluation fits the time budget.
Times are the best of two renders (the first of a new shader variant also compiles it).
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import load_extension  # noqa: E402

load_extension.load()
from sph_volume_render.gpu_shaders.render import render  # noqa: E402
from sph_volume_render.sph_volume import io as sph_io  # noqa: E402
from sph_volume_render.sph_volume.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.reference import reference_grid, shepard  # noqa: E402
from sph_volume_render.sph_volume.reference_image import reference_image  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings, data_extent  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402

DATA = ROOT / "out" / "bench_data"
SHARED = ROOT.parent / "shared"
FALLBACK_BGEO = SHARED / "data" / "splishsplash" / "dam_break_frame_9_6859_particles.bgeo"
FALLBACK_RADIUS = 0.025     # the shipped DamBreakModel scene's particle radius
PHANTOM = SHARED / "data" / "phantom" / "adiabatic_00000.h5"
DOCS = ROOT / "docs"
MD_PATH = DOCS / "quality.md"
PNG_PATH = DOCS / "quality_pareto.png"
PAPER_BEGIN, PAPER_END = "<!-- paper-table:begin -->", "<!-- paper-table:end -->"
NOTES_BEGIN, NOTES_END = "<!-- notes:begin -->", "<!-- notes:end -->"

# ---------------------------------------------------------------------------------------
# the dam break, simulated with SPlisHSPlasH in a child process (it needs LD_PRELOAD)

SIM_CODE = r'''
import json, os, sys, time
import pysplishsplash as sph
scene_src, out_dir, radius, stop_at = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
scene = json.load(open(scene_src))
cfg = scene["Configuration"]
cfg["particleRadius"] = radius
cfg["particleAttributes"] = "density;velocity"   # never id or mass (see sph-conventions.md)
cfg["enablePartioExport"] = True
cfg["enableVTKExport"] = False
cfg["dataExportFPS"] = 1.0 / stop_at              # frames at t = 0 and t = stop_at
for rb in scene.get("RigidBodies", []):
    rb["geometryFile"] = os.path.abspath(os.path.join(os.path.dirname(scene_src), rb["geometryFile"]))
os.makedirs(out_dir, exist_ok=True)
path = os.path.join(out_dir, "scene.json")
json.dump(scene, open(path, "w"), indent=1)
t = time.time()
base = sph.Exec.SimulatorBase()
base.init(sceneFile=path, useGui=False, outputDir=out_dir, stopAt=stop_at, initialPause=False,
          useCache=False)
base.setValueFloat(base.STOP_AT, stop_at)
base.run()
print("SIMULATED_SECONDS", time.time() - t)
'''


def gldispatch():
    for d in ("/usr/lib/x86_64-linux-gnu", "/usr/lib64", "/usr/lib", "/lib/x86_64-linux-gnu"):
        p = Path(d) / "libGLdispatch.so.0"
        if p.exists():
            return str(p)
    return None


def dam_break(radius, stop_at, timeout=600):
    """(particles, description): the simulated frame at ``stop_at``, cached on disk."""
    out = DATA / f"dambreak_r{radius:g}_t{stop_at:g}"
    frame = out / "partio" / "ParticleData_Fluid_2.bgeo"
    note = ""
    if not frame.exists():
        try:
            import importlib.util
            spec = importlib.util.find_spec("pysplishsplash")
            if spec is None:
                raise RuntimeError("pysplishsplash is not installed in this interpreter")
            scene = Path(sys.executable).parent / "data" / "Scenes" / "DamBreakModel.json"
            if not scene.exists():
                raise RuntimeError(f"no shipped scene at {scene}")
            env = dict(os.environ)
            lib = gldispatch()
            if lib:
                env["LD_PRELOAD"] = lib
            t = time.perf_counter()
            print(f"simulating the dam break with SPlisHSPlasH (r = {radius}, {stop_at} s) ...",
                  flush=True)
            proc = subprocess.run([sys.executable, "-c", SIM_CODE, str(scene), str(out),
                                   str(radius), str(stop_at)], env=env, capture_output=True,
                                  text=True, timeout=timeout)
            if proc.returncode != 0 or not frame.exists():
                raise RuntimeError(f"simulator exit {proc.returncode}: {proc.stderr[-400:]}")
            note = f"simulated now in {time.perf_counter() - t:.0f} s"
        except Exception as exc:                                       # noqa: BLE001
            print(f"SPlisHSPlasH unavailable ({exc}); FALLING BACK to {FALLBACK_BGEO.name}")
            p = sph_io.read(str(FALLBACK_BGEO), particle_radius=FALLBACK_RADIUS)
            return p, (f"FALLBACK: real SPlisHSPlasH file {FALLBACK_BGEO.name} "
                       f"(r = {FALLBACK_RADIUS}); the simulation failed: {exc}")
    else:
        note = "cached"
    p = sph_io.read(str(frame), particle_radius=radius)
    import importlib.metadata as md
    try:
        ver = md.version("pysplishsplash")
    except md.PackageNotFoundError:
        ver = "?"
    return p, (f"SPlisHSPlasH {ver} (pysplishsplash) DamBreakModel, DFSPH, particle radius "
               f"{radius}, frame at t = {stop_at} s ({note}; {frame.relative_to(ROOT)})")


# ---------------------------------------------------------------------------------------


def view_camera(p, direction, up, fov_deg=40.0, margin=1.0):
    c = p.positions.mean(axis=0)
    r = 0.5 * data_extent(p)
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    dist = margin * r / np.sin(np.radians(fov_deg) / 2)
    return Camera.look_at(c + dist * d, c, up=up, fov_y=np.radians(fov_deg), near=dist * 0.01,
                          far=dist * 10)


def datasets(args):
    out = []
    p, desc = dam_break(args.radius, args.stop_at)
    ext = data_extent(p)
    tf = TransferFunction.preset("fire", 100.0, 1100.0, "linear", ext / 3)
    out.append(dict(name="dam", particles=p, desc=desc, tf=tf, rest_density=1000.0,
                    camera=view_camera(p, (0.9, 0.9, 2.2), (0, 1, 0), margin=0.75)))
    q = sph_io.read(str(PHANTOM))
    rho = q.density
    tf = TransferFunction.preset("fire", float(np.quantile(rho, 0.01)), float(rho.max()), "log",
                                 data_extent(q) / 10)
    out.append(dict(name="phantom", particles=q, tf=tf,
                    desc=f"Phantom {PHANTOM.name} ({q.attributes.get('code', 'phantom')})",
                    camera=view_camera(q, (0.6, -1.0, 0.5), (0, 0, 1), margin=0.8)))
    c = clustered_cloud(n=args.cloud, seed=11)
    tf = TransferFunction.preset("fire", float(np.quantile(c.density, 0.3)), float(c.density.max()),
                                 "log", 0.05)
    out.append(dict(name="cloud", particles=c, tf=tf,
                    desc=f"sph_volume.demo.clustered_cloud(n={args.cloud}, seed=11)",
                    camera=Camera.look_at((1.8, -3.4, 1.3), (0, 0, 0), fov_y=np.radians(40),
                                          near=0.5, far=100)))
    return out


EXACT = dict(lod_threshold=0.0, occlusion_transmittance=0.0, min_footprint_voxels=0.0,
             terminate_transmittance=0.0, grid_scale=1.0, depth_scale=1.0)
DEFAULTS = dict(lod_threshold=1.0, occlusion_transmittance=1e-3, min_footprint_voxels=1.0,
                terminate_transmittance=1e-4)


def sweeps(w, h):
    def mb(slices):
        return slices * w * h * 8 / 2 ** 20
    s = [("baseline", "exact", {})]
    s += [("grid_scale", f"{v}", dict(grid_scale=v)) for v in (0.75, 0.5)]
    s += [("depth_scale", f"{v}", dict(depth_scale=v)) for v in (2.0, 4.0)]
    s += [("lod_threshold", f"{v}", dict(lod_threshold=v)) for v in (0.5, 1.0, 2.0, 4.0)]
    s += [("memory_budget_mb", f"{mb(n):.2f} MiB ({n} slices)", dict(memory_budget_mb=mb(n)))
          for n in (64, 16, 4)]
    s += [("occlusion_transmittance", f"{v:g}", dict(occlusion_transmittance=v, cull_every=1,
                                                     memory_budget_mb=mb(16)))
          for v in (1e-3, 1e-2, 5e-2)]
    s += [("terminate_transmittance", f"{v:g}", dict(terminate_transmittance=v))
          for v in (1e-4, 1e-2)]
    s += [("min_footprint_voxels", "1", dict(min_footprint_voxels=1.0))]
    s += [("kernel", "wendland_c2 (model change)", dict(kernel="wendland_c2"))]
    s += [("normalise", "on (model change)", dict(normalise=True))]
    s += [("combined", "defaults", dict(DEFAULTS)),
          ("combined", "defaults + grid 0.75", dict(DEFAULTS, grid_scale=0.75)),
          ("combined", "defaults + grid 0.5 + depth 2", dict(DEFAULTS, grid_scale=0.5,
                                                             depth_scale=2.0)),
          ("combined", "defaults + grid 0.5 + depth 2 + LOD 2",
           dict(DEFAULTS, grid_scale=0.5, depth_scale=2.0, lod_threshold=2.0))]
    return s


MODEL_CHANGES = ("kernel", "normalise")
#: knobs the sweep starts from: its curve in the plot begins at the baseline point
KNOB_ORDER = ("grid_scale", "depth_scale", "lod_threshold", "memory_budget_mb",
              "occlusion_transmittance", "terminate_transmittance", "min_footprint_voxels",
              "kernel", "normalise", "combined")


def timed(p, cam, w, h, settings, hierarchy, repeat=2):
    best, res = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        res = render(p, cam, w, h, settings, hierarchy=hierarchy)
        best = min(best, time.perf_counter() - t)
    return res, best


def image_errors(img, ref):
    d = img - ref
    rms_ref = np.sqrt(np.mean(ref ** 2))
    mse = np.mean(d ** 2)
    return dict(rms=float(np.sqrt(mse) / rms_ref), max=float(np.abs(d).max() / np.abs(ref).max()),
                psnr=float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf"))


def pick_window(rgba, ww, wh, stride=4):
    """The ww x wh window with the most structure (variance of RGBA) in the exact image."""
    best, at = -1.0, (0, 0)
    H, W = rgba.shape[:2]
    for y in range(0, max(1, H - wh + 1), stride):
        for x in range(0, max(1, W - ww + 1), stride):
            s = rgba[y:y + wh, x:x + ww].var(axis=(0, 1)).sum() + rgba[y:y + wh, x:x + ww, 3].mean() * 1e-3
            if s > best:
                best, at = s, (x, y)
    x, y = at
    return (x, y, min(W, x + ww), min(H, y + wh))


def same_grid(a, b):
    return (a.shape == b.shape and np.isclose(a.near, b.near, rtol=1e-9)
            and np.isclose(a.far, b.far, rtol=1e-9))


def grid_errors(values, ref):
    d = values - ref
    return dict(grms=float(np.sqrt(np.mean(d ** 2)) / np.sqrt(np.mean(ref ** 2))),
                gmax=float(np.abs(d).max() / np.abs(ref).max()))


def run_dataset(ds, w, h, win_size, grid_budget_s):
    p, cam, tf = ds["particles"], ds["camera"], ds["tf"]
    t = time.perf_counter()
    hier = build(p)
    print(f"\n== {ds['name']}: {len(p)} particles; {ds['desc']}\n"
          f"   image {w}x{h}, hierarchy built in {time.perf_counter() - t:.2f} s", flush=True)

    def settings(**kw):
        return RenderSettings(**dict(EXACT, transfer=tf, **kw))

    exact, _ = timed(p, cam, w, h, settings(), hier)
    window = pick_window(exact.image.rgba, *win_size)
    x0, y0, x1, y1 = window
    t = time.perf_counter()
    ref = reference_image(p, "density", exact.camera, exact.grid, tf, w, h, window,
                          oversample=1, kernel="cubic_spline").rgba
    t_ref = time.perf_counter() - t
    print(f"   grid {exact.grid.res_x}x{exact.grid.res_y}x{exact.grid.res_z}; reference image of "
          f"window {window} in {t_ref:.1f} s (max alpha {ref[..., 3].max():.2f})", flush=True)

    ref_grids = {}
    spent = [0.0]

    def exact_grid(grid, camera):
        for (g, vals) in ref_grids.values():
            if same_grid(g, grid):
                return vals
        if ref_grids and spent[0] > grid_budget_s:
            return None
        t = time.perf_counter()
        vals = reference_grid(p, "density", camera, grid)[..., 0]
        spent[0] += time.perf_counter() - t
        ref_grids[len(ref_grids)] = (grid, vals)
        return vals

    rows = []
    for knob, label, kw in sweeps(w, h):
        st = settings(**kw)
        res, total = timed(p, cam, w, h, st, hier)
        e = image_errors(res.image.rgba[y0:y1, x0:x1], ref)
        full = image_errors(res.image.rgba, exact.image.rgba) if knob != "baseline" else \
            dict(rms=0.0)
        row = dict(knob=knob, label=label, total=total, **{k: res.timings[k] for k in
                   ("select", "plan", "resample", "raycast", "cull")}, resampled=len(res.resampled),
                   grid=f"{res.grid.res_x}x{res.grid.res_y}x{res.grid.res_z}", slabs=res.stats["slabs"],
                   culled=res.stats["particles_culled"], grms=None, gmax=None, gnote="",
                   full_rms=full["rms"], **e)
        if knob in ("occlusion_transmittance", "terminate_transmittance"):
            row["gnote"] = "skipped by design"
        elif knob == "normalise":
            row["gnote"] = "same grid (divides in the ray caster)"
        else:
            refg = exact_grid(res.grid, res.camera)
            if refg is None:
                row["gnote"] = "skipped (time budget)"
            else:
                kg = render(p, cam, w, h, st, keep_grid=True, hierarchy=hier)
                row.update(grid_errors(kg.read_grid()[..., 0], refg))
                if knob == "baseline":
                    ds["baseline_grid"] = kg
        rows.append(row)
        g = (f"{row['grms']:.2e} / {row['gmax']:.2e}" if row["grms"] is not None else row["gnote"])
        print(f"   {knob:24s} {label:38s} total {total:6.3f} s  sel {row['select']:.3f} "
              f"plan {row['plan']:.3f} res {row['resample']:.3f} ray {row['raycast']:.3f}  "
              f"img RMS {e['rms']:.2e} max {e['max']:.2e} PSNR {e['psnr']:.1f}  full-image RMS vs exact "
              f"render {full['rms']:.2e}  grid {g}", flush=True)
    print(f"   exact grid evaluations: {len(ref_grids)} in {spent[0]:.1f} s", flush=True)
    ds.update(rows=rows, window=window, t_ref=t_ref, exact=exact, grid=exact.grid)
    return ds


def shepard_at_free_surface(ds, w, h):
    """Plain SPH sum vs Shepard-normalised field at the dam break's free surface, on the
    baseline's resampled grid (the values the ray caster sees), and the image change."""
    kg = ds.get("baseline_grid")
    if kg is None:
        return None
    g = kg.read_grid()
    F, W = g[..., 0], g[..., 1]
    norm = shepard(g)
    rho0 = ds["rest_density"]
    surf = (W > 0.05) & (W < 0.9)
    inner = W >= 0.9
    p, cam, tf = ds["particles"], ds["camera"], ds["tf"]
    on = render(p, cam, w, h, RenderSettings(**dict(EXACT, transfer=tf, normalise=True)))
    off = ds["exact"]
    a_on, a_off = on.image.rgba[..., 3], off.image.rgba[..., 3]
    edge = (a_off > 0.02) & (a_off < 0.9)
    return dict(surf_voxels=int(surf.sum()), inner_voxels=int(inner.sum()),
                plain_surf=float(np.median(F[surf]) / rho0), norm_surf=float(np.median(norm[surf]) / rho0),
                plain_surf_p10=float(np.quantile(F[surf], 0.1) / rho0),
                norm_surf_p10=float(np.quantile(norm[surf], 0.1) / rho0),
                plain_inner=float(np.median(F[inner]) / rho0), norm_inner=float(np.median(norm[inner]) / rho0),
                edge_pixels=int(edge.sum()), alpha_off=float(a_off[edge].mean()),
                alpha_on=float(a_on[edge].mean()),
                image_rms=float(np.sqrt(np.mean((on.image.rgba - off.image.rgba) ** 2))))


def best_at(rows, tol):
    ok = [r for r in rows if r["knob"] not in MODEL_CHANGES and r["rms"] <= tol]
    return min(ok, key=lambda r: r["total"]) if ok else None


def pareto_plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.6))
    colours = dict(zip(KNOB_ORDER, plt.cm.tab10(np.linspace(0, 1, 10))))
    floor = 1e-6
    for ax, ds in zip(np.atleast_1d(axes), results):
        base = ds["rows"][0]
        for knob in KNOB_ORDER:
            pts = [r for r in ds["rows"] if r["knob"] == knob]
            if not pts:
                continue
            if knob not in ("combined",):
                pts = [base] + pts
            xs = [r["total"] for r in pts]
            ys = [max(r["rms"], floor) for r in pts]
            ax.plot(xs, ys, "o-" if knob != "combined" else "s--", color=colours[knob],
                    label=knob, ms=4, lw=1.2)
        ax.plot([base["total"]], [max(base["rms"], floor)], "k*", ms=12, label="exact baseline")
        for tol in (0.01, 0.05):
            ax.axhline(tol, color="grey", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("frame time (s, llvmpipe)")
        ax.set_ylabel("image RMS error / RMS of reference")
        ax.set_title(f"{ds['name']} ({len(ds['particles'])} particles)")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return matplotlib.__version__


def fmt(v, spec=".2e"):
    return "-" if v is None else format(v, spec)


def markdown(results, shep, env, w, h):
    L = ["# Speed and accuracy of each quality knob, against the exact answer", "",
         "Written by `benchmarks/bench_quality.py` (one command; it builds its own datasets). "
         "Every knob of `RenderSettings` is swept one at a time from the exact baseline "
         "(LOD 0, occlusion 0, min footprint 0, termination 0, grid scale 1, depth scale 1); "
         "`combined` rows change several at once (defaults = LOD 1, occlusion 1e-3, min "
         "footprint 1, termination 1e-4).", "",
         f"Machine: {env['machine']}. Image {w}x{h}. Times are the best of two frames, in "
         "seconds; `select` = level-of-detail selection, `plan` = near/far, grid and splat "
         "list (CPU), `resample` and `raycast` = the GPU passes (+ read-backs), `cull` = "
         "occlusion mipmaps.", "",
         "**Image error** is against the exact reference image (`sph_volume.reference_image`: "
         "ray casting through the float64 SPH sum, no grid, samples on the baseline grid's "
         "slice planes, oversample 1) on the sub-window given per dataset: RMS rel = "
         "RMS(diff)/RMS(reference), max rel = max|diff|/max(reference), PSNR for RGBA in [0, 1]. "
         "**Grid error** is the resampled field against the exact field at the render grid's "
         "voxel centres (`reference.reference_grid`), relative to the RMS and peak of the exact "
         "field (over the whole grid, so it also sees changes outside the reference window). "
         "**Whole image** compares the full frame with the exact baseline's GPU frame "
         "(RMS rel), for the parts of the image the reference window does not cover. Kernel and normalisation rows are model changes, not approximations: their "
         "error is the difference from the cubic-spline plain SPH sum.", "",
         f"Versions: {env['versions']}.", "",
         "![time vs RMS error, one curve per knob](quality_pareto.png)",
         "", "## Summary", "",
         "| dataset | particles | full-quality image RMS rel | max rel | PSNR dB | grid RMS rel | "
         "best time at <= 1% RMS | best time at <= 5% RMS |", "|---|---|---|---|---|---|---|---|"]
    for ds in results:
        b = ds["rows"][0]
        cells = []
        for tol in (0.01, 0.05):
            r = best_at(ds["rows"], tol)
            cells.append("none" if r is None else
                         f"{r['knob']} {r['label']}: {r['total']:.3f} s ({r['rms']:.1e}; "
                         f"exact {b['total']:.3f} s)")
        L.append(f"| {ds['name']} | {len(ds['particles'])} | {b['rms']:.2e} | {b['max']:.2e} | "
                 f"{b['psnr']:.1f} | {fmt(b['grms'])} | {cells[0]} | {cells[1]} |")
    L += ["", "\"Best time\" is the fastest single measured setting whose image RMS error is within "
          "the bound, kernel and normalisation rows excluded (they change the model). Frames here "
          "take 0.02-0.8 s on llvmpipe and repeat to about +-15%: a \"best\" within that of the "
          "exact time is no real gain.", "", NOTES_BEGIN, NOTES_END, ""]
    for ds in results:
        L += [f"## {ds['name']}", "", f"{ds['desc']}; {len(ds['particles'])} particles; grid "
              f"{ds['grid'].res_x}x{ds['grid'].res_y}x{ds['grid'].res_z}; reference window "
              f"(x0, y0, x1, y1) = {ds['window']}, computed in {ds['t_ref']:.1f} s.", "",
              "| knob | setting | resampled | slabs | culled | select | plan | resample | raycast "
              "| cull | total s | img RMS rel | img max rel | PSNR dB | whole image RMS rel vs exact render "
              "| grid RMS rel | grid max rel |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in ds["rows"]:
            gr = fmt(r["grms"]) if r["grms"] is not None else r["gnote"]
            gm = fmt(r["gmax"]) if r["gmax"] is not None else ""
            L.append(f"| {r['knob']} | {r['label']} | {r['resampled']} | {r['slabs']} | {r['culled']} | "
                     f"{r['select']:.3f} | {r['plan']:.3f} | {r['resample']:.3f} | {r['raycast']:.3f} | "
                     f"{r['cull']:.3f} | {r['total']:.3f} | {r['rms']:.2e} | {r['max']:.2e} | "
                     f"{r['psnr']:.1f} | {r['full_rms']:.2e} | {gr} | {gm} |")
        L.append("")
    if shep:
        L += ["## Shepard normalisation at the dam break's free surface", "",
              "On the baseline's resampled grid (the values the ray caster sees), voxels where the "
              "kernel weights sum to 0.05-0.9 lie within a smoothing length of the free surface "
              "(or of a wall, which is not in the data); voxels with weight >= 0.9 are inside the "
              "fluid. Values are in units of the rest density (1000 kg/m^3).", "",
              "| voxels | count | plain SPH sum, median (10th pct) | Shepard, median (10th pct) |",
              "|---|---|---|---|",
              f"| free-surface layer | {shep['surf_voxels']} | {shep['plain_surf']:.3f} "
              f"({shep['plain_surf_p10']:.3f}) | {shep['norm_surf']:.3f} ({shep['norm_surf_p10']:.3f}) |",
              f"| interior | {shep['inner_voxels']} | {shep['plain_inner']:.3f} | {shep['norm_inner']:.3f} |",
              "",
              f"In the image, the {shep['edge_pixels']} silhouette pixels (alpha 0.02-0.9 with the "
              f"plain sum) have mean alpha {shep['alpha_off']:.3f} plain and {shep['alpha_on']:.3f} "
              f"normalised; the whole image changes by RMS {shep['image_rms']:.3f} (RGBA).", ""]
    L += [PAPER_BEGIN, "", "## The paper's table", "",
          "Run `benchmarks/bench_paper_table.py` to fill this section.", "", PAPER_END, ""]
    return "\n".join(L)


def keep_paper_section(text):
    """Keep the hand-written notes and the section bench_paper_table.py wrote into an earlier
    docs/quality.md (both between their markers)."""
    if not MD_PATH.exists():
        return text
    old = MD_PATH.read_text()
    for begin, end in ((NOTES_BEGIN, NOTES_END), (PAPER_BEGIN, PAPER_END)):
        if begin in old and end in old and begin in text and end in text:
            sec = old[old.index(begin):old.index(end)]
            text = text[:text.index(begin)] + sec + text[text.index(end):]
    return text


def environment():
    import importlib.metadata as md
    import platform
    vers = [f"Python {platform.python_version()}", f"numpy {np.__version__}"]
    try:
        import bpy
        vers.append(f"bpy {bpy.app.version_string}")
    except Exception:                                                   # noqa: BLE001
        pass
    for pkg in ("pysplishsplash", "matplotlib"):
        try:
            vers.append(f"{pkg} {md.version(pkg)}")
        except md.PackageNotFoundError:
            vers.append(f"{pkg} not installed")
    renderer = "?"
    try:
        import gpu
        renderer = gpu.platform.renderer_get()
    except Exception:                                                   # noqa: BLE001
        pass
    return dict(versions=", ".join(vers),
                machine=f"{os.cpu_count()} CPU cores, OpenGL renderer {renderer}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--res", type=int, default=72, help="image height (width = 4/3 of it)")
    ap.add_argument("--window", type=int, nargs=2, default=(24, 18), help="reference window")
    ap.add_argument("--radius", type=float, default=0.0125, help="SPlisHSPlasH particle radius")
    ap.add_argument("--stop-at", type=float, default=0.4, help="simulated seconds")
    ap.add_argument("--cloud", type=int, default=50000, help="clustered cloud particles")
    ap.add_argument("--grid-budget", type=float, default=60.0,
                    help="seconds per dataset for extra exact grid evaluations")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    w, h = args.res * 4 // 3, args.res
    t0 = time.perf_counter()
    results = [run_dataset(ds, w, h, tuple(args.window), args.grid_budget)
               for ds in datasets(args)]
    shep = shepard_at_free_surface(results[0], w, h)
    env = environment()
    print("\nSummary")
    for ds in results:
        b = ds["rows"][0]
        print(f"  {ds['name']:8s} full quality: image RMS rel {b['rms']:.2e}, max rel {b['max']:.2e}, "
              f"PSNR {b['psnr']:.1f} dB, grid RMS rel {fmt(b['grms'])}")
        for tol in (0.01, 0.05):
            r = best_at(ds["rows"], tol)
            print(f"     best at <= {tol:.0%}: " + ("none" if r is None else
                  f"{r['knob']} {r['label']} {r['total']:.3f} s (RMS {r['rms']:.2e}) vs exact "
                  f"{b['total']:.3f} s"))
    if shep:
        print(f"  Shepard at the free surface: {json.dumps(shep)}")
    if not args.no_write:
        mpl = pareto_plot(results, PNG_PATH)
        MD_PATH.write_text(keep_paper_section(markdown(results, shep, env, w, h)))
        print(f"\nwrote {MD_PATH.relative_to(ROOT)} and {PNG_PATH.relative_to(ROOT)} "
              f"(matplotlib {mpl})")
    print(f"{env['versions']}; {env['machine']}; total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)   # bpy may hang in its exit-time destructors (GPU worker threads)
