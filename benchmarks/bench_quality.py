"""The speed/accuracy trade of every quality knob, measured against the true answer.

One command builds its datasets, renders each from one view while sweeping every knob of
RenderSettings one at a time away from the exact baseline, and writes the tables and a
Pareto plot:

    .venv-py313/bin/python benchmarks/bench_quality.py            # docs/quality.md + .png
    .venv-py313/bin/python benchmarks/bench_quality.py --size 480 270 --ref-window 160 90 --quick
                                        # its own section of docs/quality.md + its own .png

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
  image    against the continuous reference (sph_volume.reference.continuous): emission and
           absorption integrated along each pixel-centre ray through the exact float64 SPH
           field with its own steps, halved until the estimated max error is below --tol.
           It shares nothing with the render grid. Computed once per dataset, on the whole
           frame or a --ref-window chosen where the image has structure (the cloud's window
           is half as wide and high: its halo of large particles makes rays costly).
           RGB RMS / peak = RMS over RGB of the difference / the reference's RGB peak; RGB
           max / peak likewise; alpha max = max |difference| of alpha; PSNR for RGBA in [0, 1].
  same planes (diagnostic only) against sph_volume.reference.same_planes: the float64 SPH sum
           sampled on the exact render grid's own slice planes. It shares the grid's depth
           discretisation, so it cannot see it; it isolates how the field was resampled.
  grid     the resampled field against the exact field at the render grid's voxel centres
           (sph_volume.reference.reference_grid, keep_grid=True), relative to the RMS / peak
           of the exact field. Computed where the grid is the baseline's (one exact
           evaluation per dataset) or where a new exact evaluation fits the time budget.
Times are the best of --repeat renders (the first of a new shader variant also compiles it).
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
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.reference import reference_grid, shepard  # noqa: E402
from sph_volume_render.sph_volume.reference.continuous import continuous_image  # noqa: E402
from sph_volume_render.sph_volume.reference.same_planes import reference_image  # noqa: E402
from sph_volume_render.sph_volume.settings import (EXACT_MODE, FOOTPRINTS,  # noqa: E402
                                                  RenderSettings, data_extent)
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
BASE_SIZE = (96, 72)


def size_markers(w, h):
    """Markers of the section a run at another image size writes into docs/quality.md."""
    return f"<!-- size-{w}x{h}:begin -->", f"<!-- size-{w}x{h}:end -->"


def png_path(w, h):
    return PNG_PATH if (w, h) == BASE_SIZE else DOCS / f"quality_pareto_{w}x{h}.png"

# ---------------------------------------------------------------------------------------
# the dam break, simulated with SPlisHSPlasH in a child process (it needs LD_PRELOAD)

SIM_CODE = r'''
import json, os, sys, time
import pysplishsplash as sph
scene_src, out_dir, radius, stop_at = (sys.argv[1], sys.argv[2], float(sys.argv[3]),
                                       float(sys.argv[4]))
scene = json.load(open(scene_src))
cfg = scene["Configuration"]
cfg["particleRadius"] = radius
cfg["particleAttributes"] = "density;velocity"   # never id or mass (see sph-conventions.md)
cfg["enablePartioExport"] = True
cfg["enableVTKExport"] = False
cfg["dataExportFPS"] = 1.0 / stop_at              # frames at t = 0 and t = stop_at
for rb in scene.get("RigidBodies", []):
    rb["geometryFile"] = os.path.abspath(os.path.join(os.path.dirname(scene_src),
                                                      rb["geometryFile"]))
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
    out.append(dict(name="cloud", particles=c, tf=tf, ref_shrink=2,
                    desc=f"sph_volume.demo.clustered_cloud(n={args.cloud}, seed=11)",
                    camera=Camera.look_at((1.8, -3.4, 1.3), (0, 0, 0), fov_y=np.radians(40),
                                          near=0.5, far=100)))
    return out


#: the shipped defaults of the knobs exact mode (settings.EXACT_MODE) turns off, read from
#: RenderSettings so a re-run measures whatever the defaults are then (the footprint rule is
#: left at its default in both; a sweep row sets depth_scale 1, the paper's cubic voxels, to
#: show what the automatic slices buy)
DEFAULTS = {k: getattr(RenderSettings(), k) for k in EXACT_MODE}


def describe(kw):
    return ", ".join(f"{k} {v:g}" for k, v in kw.items())


def footprint_sweep():
    """The footprint rules other than the default (point samples vs voxel averages)."""
    default = RenderSettings.footprint
    return [("footprint", v, dict(footprint=v)) for v in FOOTPRINTS if v != default]


def sweeps(w, h, quick=False):
    def mb(slices):
        return slices * w * h * 8 / 2 ** 20
    s = [("baseline", "exact", {})]
    if quick:   # the settings that matter most, for large images on a slow renderer
        s += [("grid_scale", "0.5", dict(grid_scale=0.5)),
              ("depth_scale", "0.5", dict(depth_scale=0.5)),
              ("depth_scale", "1.0 (cubic)", dict(depth_scale=1.0)),
              ("depth_scale", "2.0", dict(depth_scale=2.0)),
              ("lod_threshold", "1.0", dict(lod_threshold=1.0)),
              ("min_footprint_voxels", "1", dict(min_footprint_voxels=1.0))]
        s += footprint_sweep() + [("combined", "defaults", dict(DEFAULTS))]
        return s
    s += [("grid_scale", f"{v}", dict(grid_scale=v)) for v in (0.75, 0.5)]
    s += [("depth_scale", f"{v}" + (" (cubic)" if v == 1.0 else ""), dict(depth_scale=v))
          for v in (0.25, 0.5, 1.0, 2.0, 4.0)]
    s += [("lod_threshold", f"{v}", dict(lod_threshold=v)) for v in (0.5, 1.0, 2.0, 4.0)]
    s += [("memory_budget_mb", f"{mb(n):.2f} MiB ({n} slices)", dict(memory_budget_mb=mb(n)))
          for n in (64, 16, 4)]
    s += [("occlusion_transmittance", f"{v:g}", dict(occlusion_transmittance=v, cull_every=1,
                                                     memory_budget_mb=mb(16)))
          for v in (1e-3, 1e-2, 5e-2)]
    s += [("terminate_transmittance", f"{v:g}", dict(terminate_transmittance=v))
          for v in (1e-4, 1e-2)]
    s += [("min_footprint_voxels", "1", dict(min_footprint_voxels=1.0))]
    s += footprint_sweep()
    s += [("kernel", "wendland_c2 (model change)", dict(kernel="wendland_c2"))]
    s += [("normalise", "on (model change)", dict(normalise=True))]
    s += [("combined", "defaults", dict(DEFAULTS)),
          ("combined", "defaults + cubic voxels", dict(DEFAULTS, depth_scale=1.0)),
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
              "footprint", "kernel", "normalise", "combined")


def timed(p, cam, w, h, settings, hierarchy, repeat=2):
    best, res = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        res = render(p, cam, w, h, settings, hierarchy=hierarchy)
        best = min(best, time.perf_counter() - t)
    return res, best


def image_errors(img, ref):
    """Errors relative to the reference's RGB peak (what a viewer sees), and PSNR."""
    d = img - ref
    peak = np.abs(ref[..., :3]).max()
    mse = np.mean(d ** 2)
    return dict(rms=float(np.sqrt(np.mean(d[..., :3] ** 2)) / peak),
                max=float(np.abs(d[..., :3]).max() / peak),
                amax=float(np.abs(d[..., 3]).max()),
                psnr=float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf"))


def crop(rgba, window):
    x0, y0, x1, y1 = window
    return rgba[y0:y1, x0:x1]


def pick_window(rgba, ww, wh, stride=4):
    """The ww x wh window with the most structure (variance of RGBA) in the exact image."""
    best, at = -1.0, (0, 0)
    H, W = rgba.shape[:2]
    for y in range(0, max(1, H - wh + 1), stride):
        for x in range(0, max(1, W - ww + 1), stride):
            s = (rgba[y:y + wh, x:x + ww].var(axis=(0, 1)).sum()
                 + rgba[y:y + wh, x:x + ww, 3].mean() * 1e-3)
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


def references(ds, exact, w, h, args):
    """The continuous reference (and its convergence) and the same-planes diagnostic."""
    p, tf = ds["particles"], ds["tf"]
    rw, rh = args.ref_window if args.ref_window[0] > 0 else (w, h)
    shrink = ds.get("ref_shrink", 1)
    window = pick_window(exact.image.rgba, max(1, rw // shrink), max(1, rh // shrink))
    ref, conv = continuous_image(p, "density", exact.camera, tf, w, h, window, tol=args.tol,
                                 max_levels=args.max_levels)
    print(f"   continuous reference of window {window}: {conv.summary()}", flush=True)
    sp_window = pick_window(exact.image.rgba, *args.sp_window)
    t = time.perf_counter()
    sp = reference_image(p, "density", exact.camera, exact.grid, tf, w, h, sp_window).rgba
    t_sp = time.perf_counter() - t
    print(f"   same-planes diagnostic of window {sp_window} in {t_sp:.1f} s", flush=True)
    return dict(window=window, ref=ref.rgba, conv=conv, sp_window=sp_window, sp=sp, t_sp=t_sp)


def run_dataset(ds, w, h, args):
    p, cam, tf = ds["particles"], ds["camera"], ds["tf"]
    cam = Camera(cam.position, cam.rotation, cam.fov_y, w / h, cam.near, cam.far)
    t = time.perf_counter()
    hier = build(p)
    print(f"\n== {ds['name']}: {len(p)} particles; {ds['desc']}\n"
          f"   image {w}x{h}, hierarchy built in {time.perf_counter() - t:.2f} s", flush=True)

    def settings(**kw):
        return RenderSettings(**dict(EXACT_MODE, transfer=tf, **kw))

    exact, _ = timed(p, cam, w, h, settings(), hier, args.repeat)
    print(f"   grid {exact.grid.res_x}x{exact.grid.res_y}x{exact.grid.res_z}", flush=True)
    refs = references(ds, exact, w, h, args)
    grid_errors_of = exact_grids(p, args.grid_budget)

    rows = []
    for knob, label, kw in sweeps(w, h, args.quick):
        st = settings(**kw)
        res, total = timed(p, cam, w, h, st, hier, args.repeat)
        e = image_errors(crop(res.image.rgba, refs["window"]), refs["ref"])
        sp = image_errors(crop(res.image.rgba, refs["sp_window"]), refs["sp"])
        full = image_errors(res.image.rgba, exact.image.rgba) if knob != "baseline" else \
            dict(rms=0.0)
        row = dict(knob=knob, label=label, total=total, **{k: res.timings[k] for k in
                   ("select", "plan", "resample", "raycast", "cull")}, resampled=len(res.resampled),
                   grid=f"{res.grid.res_x}x{res.grid.res_y}x{res.grid.res_z}",
                   slabs=res.stats["slabs"],
                   culled=res.stats["particles_culled"], grms=None, gmax=None, gnote="",
                   full_rms=full["rms"], sp_rms=sp["rms"], **e)
        if knob in ("occlusion_transmittance", "terminate_transmittance"):
            row["gnote"] = "skipped by design"
        elif knob == "normalise":
            row["gnote"] = "same grid (divides in the ray caster)"
        elif args.grid_budget <= 0:
            row["gnote"] = "not measured (--grid-budget 0)"
        else:
            refg = grid_errors_of(res.grid, res.camera)
            if refg is None:
                row["gnote"] = "skipped (time budget)"
            else:
                kg = render(p, cam, w, h, st, keep_grid=True, hierarchy=hier)
                row.update(grid_errors(kg.read_grid()[..., 0], refg))
                if knob == "baseline":
                    ds["baseline_grid"] = kg
        rows.append(row)
        g = (f"{row['grms']:.2e} / {row['gmax']:.2e}" if row["grms"] is not None else row["gnote"])
        print(f"   {knob:24s} {label:38s} total {total:6.3f} s  res {row['resample']:.3f} "
              f"ray {row['raycast']:.3f}  RGB RMS/peak {e['rms']:.2e} max/peak {e['max']:.2e} "
              f"alpha max {e['amax']:.1e}  (same planes {sp['rms']:.1e})  whole image vs exact "
              f"{full['rms']:.2e}  grid {g}", flush=True)
    ds.update(rows=rows, exact=exact, grid=exact.grid, camera=cam, **refs)
    return ds


#: Voxels above which no exact grid is evaluated (the float64 sum over all particles at
#: every voxel centre: a 96x72x1024 grid of the 50 000-particle cloud ran past 20 minutes).
MAX_EXACT_VOXELS = 3_000_000


def exact_grids(p, budget_s):
    """Exact field at a render grid's voxel centres, cached per grid, within a time budget
    (and MAX_EXACT_VOXELS)."""
    cache, spent = [], [0.0]

    def values(grid, camera):
        for g, vals in cache:
            if same_grid(g, grid):
                return vals
        if (cache and spent[0] > budget_s) or \
                grid.res_x * grid.res_y * grid.res_z > MAX_EXACT_VOXELS:
            return None
        t = time.perf_counter()
        vals = reference_grid(p, "density", camera, grid)[..., 0]
        spent[0] += time.perf_counter() - t
        cache.append((grid, vals))
        return vals
    return values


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
    on = render(p, cam, w, h, RenderSettings(**dict(EXACT_MODE, transfer=tf, normalise=True)))
    off = ds["exact"]
    a_on, a_off = on.image.rgba[..., 3], off.image.rgba[..., 3]
    edge = (a_off > 0.02) & (a_off < 0.9)
    return dict(surf_voxels=int(surf.sum()), inner_voxels=int(inner.sum()),
                plain_surf=float(np.median(F[surf]) / rho0),
                norm_surf=float(np.median(norm[surf]) / rho0),
                plain_surf_p10=float(np.quantile(F[surf], 0.1) / rho0),
                norm_surf_p10=float(np.quantile(norm[surf], 0.1) / rho0),
                plain_inner=float(np.median(F[inner]) / rho0),
                norm_inner=float(np.median(norm[inner]) / rho0),
                edge_pixels=int(edge.sum()), alpha_off=float(a_off[edge].mean()),
                alpha_on=float(a_on[edge].mean()),
                image_rms=float(np.sqrt(np.mean((on.image.rgba - off.image.rgba) ** 2))))


def best_at(rows, tol):
    ok = [r for r in rows if r["knob"] not in MODEL_CHANGES and r["rms"] <= tol]
    return min(ok, key=lambda r: r["total"]) if ok else None


RENDERER = ["llvmpipe"]


def pareto_plot(results, path, w, h):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.6))
    colours = dict(zip(KNOB_ORDER, plt.cm.tab20(np.linspace(0, 1, len(KNOB_ORDER)))))
    floor = 1e-6
    for ax, ds in zip(np.atleast_1d(axes), results):
        base = ds["rows"][0]
        for knob in KNOB_ORDER:
            pts = [r for r in ds["rows"] if r["knob"] == knob]
            if not pts:
                continue
            if knob not in ("combined",):
                pts = sorted([base] + pts, key=lambda r: r["total"])   # a curve in time
            xs = [r["total"] for r in pts]
            ys = [max(r["rms"], floor) for r in pts]
            ax.plot(xs, ys, "o-" if knob != "combined" else "s--", color=colours[knob],
                    label=knob, ms=4, lw=1.2)
        ax.plot([base["total"]], [max(base["rms"], floor)], "k*", ms=12, label="exact baseline")
        for tol in (0.01, 0.05):
            ax.axhline(tol, color="grey", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())   # no crowded labels
        ax.set_xlabel(f"frame time (s, {RENDERER[0]})")
        ax.set_ylabel("RGB RMS error / peak, vs the continuous reference")
        ax.set_title(f"{ds['name']} ({len(ds['particles'])} particles, {w}x{h})")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return matplotlib.__version__


def fmt(v, spec=".2e"):
    return "-" if v is None else format(v, spec)


def intro(env, w, h, args):
    return [
        f"Machine: {env['machine']}. Image {w}x{h}. Renderer: the GPU path at commit "
        f"{env['commit']}. Times are the best of {args.repeat} frame(s), in seconds; `select` = "
        "level-of-detail selection, `plan` = near/far, grid and splat list (CPU), `resample` "
        "and `raycast` = the GPU passes (+ read-backs), `cull` = occlusion mipmaps.", "",
        "**Image error** is against the **continuous reference** "
        "(`sph_volume.reference.continuous.continuous_image`): emission and absorption "
        "integrated along each pixel-centre ray through the exact float64 SPH field, with "
        "steps of its own placed between the particles' support entries and exits (no render "
        "grid), halved until the estimated max error is below "
        f"{args.tol:g} (RGBA, absolute); the levels and the estimate are listed per dataset. "
        "`RGB RMS / peak` and `RGB max / peak` are the RMS and max over RGB of the difference, "
        "divided by the reference's RGB peak; `alpha max` is absolute; PSNR is for RGBA in "
        "[0, 1]. **Same planes (diagnostic)** is the RGB RMS / peak against "
        "`sph_volume.reference.same_planes`, the float64 SPH sum sampled on the exact render "
        "grid's "
        "own slice planes: it shares the grid's depth sampling and so cannot see it; it only "
        "isolates how the field was resampled. **Whole image** compares the full frame with "
        "the exact baseline's GPU frame, for parts the reference window does not cover. "
        "**Grid error** is the resampled field against the exact field at the render grid's "
        "voxel centres (`reference.reference_grid`), relative to the RMS and peak of the exact "
        "field. Kernel and normalisation rows are model changes, not approximations: their "
        "error is the difference from the cubic-spline plain SPH sum.", ""]


def summary_rows(results):
    L = ["| dataset | particles | reference window (x0, y0, x1, y1) "
         "| reference levels (samples per h) "
         "| reference error estimate | exact: RGB RMS / peak | exact: RGB max / peak | "
         "defaults: RGB RMS / peak | defaults: RGB max / peak | exact vs same planes (diagnostic) "
         "| best time at <= 1% RMS | best time at <= 5% RMS |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for ds in results:
        b = ds["rows"][0]
        d = next((r for r in ds["rows"] if r["label"] == "defaults"), None)
        cells = []
        for tol in (0.01, 0.05):
            r = best_at(ds["rows"], tol)
            cells.append("none" if r is None else
                         f"{r['knob']} {r['label']}: {r['total']:.3f} s ({r['rms']:.1e}; "
                         f"exact {b['total']:.3f} s)")
        c = ds["conv"]
        L.append(f"| {ds['name']} | {len(ds['particles'])} | {ds['window']} | "
                 f"{', '.join(f'{v:g}' for v in c.samples_per_h)} ({c.seconds:.0f} s) | "
                 f"{c.error_estimate:.1e}{'' if c.converged else ' (NOT converged)'} | "
                 f"{b['rms']:.2e} | {b['max']:.2e} | "
                 f"{fmt(d and d['rms'])} | {fmt(d and d['max'])} | "
                 f"{b['sp_rms']:.1e} | {cells[0]} | {cells[1]} |")
    return L


def dataset_table(ds):
    c = ds["conv"]
    L = [f"{ds['desc']}; {len(ds['particles'])} particles; exact grid "
         f"{ds['grid'].res_x}x{ds['grid'].res_y}x{ds['grid'].res_z}. Continuous reference on "
         f"(x0, y0, x1, y1) = {ds['window']}: {c.summary()}. Same-planes diagnostic on "
         f"{ds['sp_window']} ({ds['t_sp']:.1f} s).", "",
         "| knob | setting | resampled | slabs | culled | select | plan | resample | raycast "
         "| cull | total s | RGB RMS / peak | RGB max / peak | alpha max | PSNR dB | same planes "
         "(diagnostic) | whole image vs exact render | grid RMS rel | grid max rel |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in ds["rows"]:
        gr = fmt(r["grms"]) if r["grms"] is not None else r["gnote"]
        gm = fmt(r["gmax"]) if r["gmax"] is not None else ""
        L.append(f"| {r['knob']} | {r['label']} | {r['resampled']} | {r['slabs']} | "
                 f"{r['culled']} | "
                 f"{r['select']:.3f} | {r['plan']:.3f} | {r['resample']:.3f} | "
                 f"{r['raycast']:.3f} | "
                 f"{r['cull']:.3f} | {r['total']:.3f} | {r['rms']:.2e} | {r['max']:.2e} | "
                 f"{r['amax']:.1e} | {r['psnr']:.1f} | {r['sp_rms']:.1e} | {r['full_rms']:.2e} | "
                 f"{gr} | {gm} |")
    return L + [""]


BEST_NOTE = ("\"Best time\" is the fastest single measured setting whose RGB RMS / peak is "
             "within the bound, kernel and normalisation rows excluded (they change the model). "
             "Frames repeat to about +-15%: a \"best\" within that of the exact time is no real "
             "gain.")


def markdown(results, shep, env, w, h, args):
    L = ["# Speed and accuracy of each quality knob, against the true answer", "",
         "Written by `benchmarks/bench_quality.py` (one command; it builds its own datasets): "
         "`.venv-py313/bin/python benchmarks/bench_quality.py`. Every knob of "
         "`RenderSettings` is swept one at a time from the exact baseline "
         f"({describe(EXACT_MODE)}; footprint rule {RenderSettings.footprint}); "
         f"`combined` rows change several at once (defaults = {describe(DEFAULTS)}).", ""
         ] + intro(env, w, h, args) + [
         f"Versions: {env['versions']}.", "",
         "![time vs RMS error, one curve per knob](quality_pareto.png)",
         "", "## Summary", ""] + summary_rows(results) + [
         "", BEST_NOTE, "", NOTES_BEGIN, NOTES_END, ""]
    for ds in results:
        L += [f"## {ds['name']}", ""] + dataset_table(ds)
    if shep:
        L += ["## Shepard normalisation at the dam break's free surface", "",
              "On the baseline's resampled grid (the values the ray caster sees), voxels where the "
              "kernel weights sum to 0.05-0.9 lie within a smoothing length of the free surface "
              "(or of a wall, which is not in the data); voxels with weight >= 0.9 are inside the "
              "fluid. Values are in units of the rest density (1000 kg/m^3).", "",
              "| voxels | count | plain SPH sum, median (10th pct) | Shepard, median (10th pct) |",
              "|---|---|---|---|",
              f"| free-surface layer | {shep['surf_voxels']} | {shep['plain_surf']:.3f} "
              f"({shep['plain_surf_p10']:.3f}) | {shep['norm_surf']:.3f} "
              f"({shep['norm_surf_p10']:.3f}) |",
              f"| interior | {shep['inner_voxels']} | {shep['plain_inner']:.3f} | "
              f"{shep['norm_inner']:.3f} |",
              "",
              f"In the image, the {shep['edge_pixels']} silhouette pixels (alpha 0.02-0.9 with the "
              f"plain sum) have mean alpha {shep['alpha_off']:.3f} plain and "
              f"{shep['alpha_on']:.3f} "
              f"normalised; the whole image changes by RMS {shep['image_rms']:.3f} (RGBA).", ""]
    for other in OTHER_SIZES:
        L += [*size_markers(*other), ""]
    L += [PAPER_BEGIN, "", "## The paper's table", "",
          "Run `benchmarks/bench_paper_table.py` to fill this section.", "", PAPER_END, ""]
    return "\n".join(L)


#: image sizes whose sections (written by their own runs) the base run keeps in place
OTHER_SIZES = ((480, 270),)


def size_section(results, env, w, h, args):
    """The section a run at a non-base size writes between its markers."""
    cmd = " ".join(["benchmarks/bench_quality.py"] + sys.argv[1:])
    L = [f"## At {w}x{h}", "",
         f"Written by `.venv-py313/bin/python {cmd}`"
         f"{' (a reduced sweep: the settings that matter most)' if args.quick else ''}. "
         "Columns as above."] + [""] + intro(env, w, h, args) + [
         f"![time vs RMS error at {w}x{h}]({png_path(w, h).name})", ""] + summary_rows(results) + [
         "", BEST_NOTE, ""]
    for ds in results:
        L += [f"### {ds['name']} at {w}x{h}", ""] + dataset_table(ds)
    return "\n".join(L)


def keep_sections(text):
    """Keep the hand-written notes and the sections other scripts and runs wrote into an
    earlier docs/quality.md (each between its markers)."""
    if not MD_PATH.exists():
        return text
    old = MD_PATH.read_text()
    pairs = [(NOTES_BEGIN, NOTES_END), (PAPER_BEGIN, PAPER_END)]
    pairs += [size_markers(*o) for o in OTHER_SIZES]
    for begin, end in pairs:
        if begin in old and end in old and begin in text and end in text:
            sec = old[old.index(begin):old.index(end)]
            text = text[:text.index(begin)] + sec + text[text.index(end):]
    return text


def write_size_section(section, w, h):
    begin, end = size_markers(w, h)
    old = MD_PATH.read_text() if MD_PATH.exists() else ""
    block = f"{begin}\n\n{section}\n{end}"
    if begin in old and end in old:
        new = old[:old.index(begin)] + block + old[old.index(end) + len(end):]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    MD_PATH.write_text(new)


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
    RENDERER[0] = renderer.split(" (")[0]
    commit = os.environ.get("BENCH_COMMIT")   # set when running from an exported tree
    if not commit:
        try:
            commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                                    capture_output=True).stdout.strip() or "?"
        except OSError:
            commit = "?"
    return dict(versions=", ".join(vers), commit=commit,
                machine=f"{os.cpu_count()} CPU cores, renderer {renderer}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, nargs=2, default=BASE_SIZE, help="image width height")
    ap.add_argument("--ref-window", type=int, nargs=2, default=(0, 0),
                    help="continuous reference window (0 0 = whole frame; the cloud's is halved)")
    ap.add_argument("--sp-window", type=int, nargs=2, default=(24, 18),
                    help="window of the same-planes diagnostic")
    ap.add_argument("--tol", type=float, default=5e-5,
                    help="continuous reference: estimated max error to converge to (RGBA)")
    ap.add_argument("--max-levels", type=int, default=8, help="continuous reference step halvings")
    ap.add_argument("--quick", action="store_true", help="the main settings only")
    ap.add_argument("--datasets", nargs="+", default=("dam", "phantom", "cloud"))
    ap.add_argument("--repeat", type=int, default=2, help="renders per setting (best time)")
    ap.add_argument("--radius", type=float, default=0.0125, help="SPlisHSPlasH particle radius")
    ap.add_argument("--stop-at", type=float, default=0.4, help="simulated seconds")
    ap.add_argument("--cloud", type=int, default=50000, help="clustered cloud particles")
    ap.add_argument("--grid-budget", type=float, default=60.0,
                    help="seconds per dataset for extra exact grid evaluations (0 = none)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    w, h = args.size
    t0 = time.perf_counter()
    results = [run_dataset(ds, w, h, args) for ds in datasets(args)
               if ds["name"] in args.datasets]
    base = (w, h) == tuple(BASE_SIZE) and not args.quick
    shep = shepard_at_free_surface(results[0], w, h) if base and results[0]["name"] == "dam" \
        else None
    env = environment()
    print("\nSummary")
    for ds in results:
        b = ds["rows"][0]
        print(f"  {ds['name']:8s} exact: RGB RMS/peak {b['rms']:.2e}, max/peak {b['max']:.2e} "
              f"(same planes {b['sp_rms']:.1e}); reference {ds['conv'].summary()}")
        for r in ds["rows"][1:]:
            if r["label"] == "defaults":
                print(f"           defaults: RGB RMS/peak {r['rms']:.2e}, max/peak {r['max']:.2e}")
        for tol in (0.01, 0.05):
            r = best_at(ds["rows"], tol)
            print(f"     best at <= {tol:.0%}: " + ("none" if r is None else
                  f"{r['knob']} {r['label']} {r['total']:.3f} s (RMS {r['rms']:.2e}) vs exact "
                  f"{b['total']:.3f} s"))
    if shep:
        print(f"  Shepard at the free surface: {json.dumps(shep)}")
    if not args.no_write:
        mpl = pareto_plot(results, png_path(w, h), w, h)
        if base:
            MD_PATH.write_text(keep_sections(markdown(results, shep, env, w, h, args)))
        else:
            write_size_section(size_section(results, env, w, h, args), w, h)
        print(f"\nwrote {MD_PATH.relative_to(ROOT)} and {png_path(w, h).relative_to(ROOT)} "
              f"(matplotlib {mpl})")
    print(f"{env['versions']}; {env['machine']}; total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
