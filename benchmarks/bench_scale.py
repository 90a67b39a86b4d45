"""The speed/accuracy trade measured where users work (issue 34, item 3).

Frames (a row group each): a clustered cloud of 1M particles at 256x256 and 512x512
(bench_speed.cloud_scene), 10M at 512x512 with --full, and the SPlisHSPlasH dam-break frame
(bench_speed.DAM, bench_speed.dam_break_scene("dvr")) at 64x48 seen small (the camera moved
back until the median h is 0.45 voxel), 128x96 and 480x270. Settings (a row each, the
module-level SETTINGS plus any --extra): changes on top of RenderSettings' own defaults, so
the table follows whatever the defaults are when it runs.

Per row: the faster of --repeat frames (settings alternated round-robin so machine load is
shared; one untimed defaults frame per frame first, since the first render compiles
shaders), particle-slice pairs, slices, the LOD selection, and the RGB RMS and max error
over the reference's RGB peak against the continuous reference
(sph_volume.reference.continuous.continuous_like, exact settings, once per frame, on a
window: the whole image for the small fluid frames, else the brightest window of the
defaults image). Cloud frames also time swiftsimio's own deposition into a res^3 grid
(bench_speed.swift_deposit) in every round, after the rows, so that it shares the machine's
load with them, and give each row's time as a multiple of its fastest.

    .venv-py313/bin/python benchmarks/bench_scale.py [--quick | --full] [--particles N]
        [--repeat 2] [--extra 'label:name=value,...' ...] [--area-reference N]

--area-reference N also judges every row against the box-filtered reference, N x N rays
averaged over each pixel's area (what a sensor pixel collects), and gives how far the two
references are apart.
A row's changes may also be render_scale=N: rendered at N x the resolution and each
N x N block averaged (what Blender's resolution % and scaling the image down give).

Prints one markdown table and writes it (date, device, command line) to
benchmarks/results/bench_scale_<YYYY-MM-DD>.md.
"""
import argparse
import datetime
import shlex
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
# importing bench_speed loads the extension as sph_volume_render
from bench_speed import DAM, cloud_scene, dam_break_scene, swift_deposit  # noqa: E402
import load_extension  # noqa: E402  (on sys.path through bench_speed)
from _report import cell, device, interpreter  # noqa: E402
from sph_volume_render.gpu_shaders import render as render_module  # noqa: E402
from sph_volume_render.gpu_shaders.render import frame_grid, render  # noqa: E402
from sph_volume_render.sph_volume.lod.hierarchy import build  # noqa: E402
from sph_volume_render.sph_volume.reference.continuous import continuous_like  # noqa: E402
from sph_volume_render.sph_volume.settings import EXACT_MODE, RenderSettings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

#: The rows of every frame: (label, changes on top of RenderSettings' defaults). The
#: defaults row changes nothing, so it measures the shipped defaults of the day.
SETTINGS = [
    ("defaults", {}),
    ("defaults, no pre-integration", dict(preintegrate=False)),
    ("exact", dict(EXACT_MODE)),
    ("cubic, no LOD", dict(depth_scale=1.0, lod_threshold=0.0)),
    ("cubic, no LOD, no pre-integration", dict(depth_scale=1.0, lod_threshold=0.0,
                                               preintegrate=False)),
    ("cubic + LOD 1 always (no budget)", dict(depth_scale=1.0, lod_threshold=1.0,
                                              pair_budget=0)),
    ("quarter slices, no LOD", dict(depth_scale=0.25, lod_threshold=0.0)),
    ("quarter slices, no LOD, no pre-integration", dict(depth_scale=0.25, lod_threshold=0.0,
                                                        preintegrate=False)),
    ("point", dict(footprint="point")),
    # the continuous reference's own picture: one ray per pixel centre at every size
    ("exact, centre rays", dict(EXACT_MODE, footprint="ray")),
    ("exact, centre rays, neighbours' slopes (no depth moments)",
     dict(EXACT_MODE, footprint="ray", depth_moments=False)),
    ("exact, centre rays, half slices", dict(EXACT_MODE, footprint="ray", depth_scale=0.5)),
    ("exact, centre rays, slices as thin as needed (no budget)",
     dict(EXACT_MODE, footprint="ray", pair_budget=0)),
]

#: The frames, in run order. scale: cloud particles as a multiple of --particles; ref: the
#: reference window's size (None: the whole image; "cloud": --ref-window); swift: the
#: swiftsimio grid to compare with; when: the smallest run that includes the frame.
FRAMES = [
    dict(scene="cloud", scale=1, size=(256, 256), ref="cloud", swift=256, when="quick"),
    dict(scene="cloud", scale=1, size=(512, 512), ref="cloud", swift=512, when="default"),
    dict(scene="cloud", scale=10, size=(512, 512), ref="cloud", swift=512, when="full"),
    dict(scene="dam_small", size=(64, 48), ref=None, when="quick"),
    dict(scene="dam", size=(128, 96), ref=None, when="default"),
    dict(scene="dam", size=(480, 270), ref=(160, 90), when="default"),
]

#: The continuous reference's convergence, as bench_quality's defaults (--tol, --max-levels):
#: step halved until the estimated max error (RGBA, absolute) is below REF_TOL.
REF_TOL = 5e-5
REF_MAX_LEVELS = 8
#: median h in voxels the 64x48 fluid frame is seen at (sub-voxel particles)
SMALL_H_VOXELS = 0.45


# --------------------------------------------------------------------------- settings

def parse_value(text, default):
    """A command-line value as int, float, bool or str; an integral float for an int field
    becomes an int (so 'work_budget_pairs=2e6' is 2000000)."""
    value = text
    for conv in (int, float):
        try:
            value = conv(text)
            break
        except ValueError:
            pass
    else:
        value = {"true": True, "false": False}.get(text.lower(), text)
    if isinstance(default, int) and not isinstance(default, bool) and \
            isinstance(value, float) and value.is_integer():
        value = int(value)
    return value


def parse_extra(spec):
    """'label:name=value,...' (the label optional) -> (label, changes), checked against
    RenderSettings' fields now rather than after an hour of frames."""
    head, sep, tail = spec.partition(":")
    label, body = (head, tail) if sep and "=" not in head else (spec, spec)
    defaults = dict(vars(RenderSettings()), **ROW_SWITCHES)
    changes = {}
    for item in filter(None, body.split(",")):
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or name not in defaults:
            raise SystemExit(f"--extra {spec!r}: {item!r} is not name=value with a "
                             f"RenderSettings field or {' or '.join(ROW_SWITCHES)} "
                             f"({', '.join(sorted(defaults))})")
        changes[name] = parse_value(text.strip(), defaults[name])
    _row_settings({}, changes)   # raises now on a bad value
    return label, changes


def describe(changes):
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in changes.items()) or "(none)"


# --------------------------------------------------------------------------- scenes

def median_h_voxels(p, cam, res_y):
    """Median smoothing length in voxels (a voxel as deep as wide) for an image res_y high."""
    return float(np.median(p.smoothing_length / cam.voxel_width_at(p.positions, res_y)))


def seen_small(p, cam, res_y, target=SMALL_H_VOXELS):
    """The camera moved back along its view axis (about the centroid it looks at) until the
    median h is ``target`` voxels; near and far scale with the distance."""
    c = p.positions.mean(axis=0)
    for _ in range(5):   # depth is not exactly proportional to distance: a few passes
        f = median_h_voxels(p, cam, res_y) / target
        cam = replace(cam, position=c + f * (cam.position - c), near=cam.near * f,
                      far=cam.far * f)
    return cam


def scene(frame, args, cache):
    """(particles, camera, scene kwargs, hierarchy, name) of a frame; the last scene is kept
    so the cloud's two resolutions share particles and hierarchy."""
    n = frame.get("scale", 0) * args.particles
    key = (frame["scene"], n, frame["size"] if frame["scene"] == "dam_small" else None)
    if cache.get("key") != key:
        cache.clear()   # frees the previous scene (10M particles are GBs)
        t = time.perf_counter()
        if frame["scene"] == "cloud":
            p, cam, kw = cloud_scene(n)
            name = f"clustered cloud, {len(p):,} particles"
        else:
            p, cam, kw = dam_break_scene("dvr")
            name = f"dam break (SPlisHSPlasH), {len(p):,} particles"
            if frame["scene"] == "dam_small":
                cam = seen_small(p, cam, frame["size"][1])
                name += ", seen small"
        t_scene = time.perf_counter() - t
        hier = build(p)   # once per scene, as a user's cached hierarchy
        print(f"  {name}: built in {t_scene:.1f} s, hierarchy in "
              f"{time.perf_counter() - t - t_scene:.1f} s", flush=True)
        cache.update(key=key, value=(p, cam, kw, hier, name))
    return cache["value"]


# --------------------------------------------------------------------------- measuring

def lod_used(res, settings):
    """'resampled / represented, threshold t' of a render's LOD selection; the threshold
    the renderer reports if it chose one, else the setting's."""
    lod = res.lod or {}
    thr = lod.get("threshold", settings.lod_threshold)
    n, m = lod.get("resampled", "?"), lod.get("represented", "?")
    fmt = (lambda v: f"{v:,}" if isinstance(v, (int, np.integer)) else str(v))
    return f"{fmt(n)} / {fmt(m)}, threshold {thr:g}"


#: Row changes that are not RenderSettings fields: the renderer's depth-moments switch
#: (render.DEPTH_MOMENTS), and rendering at render_scale x the resolution, box-filtered
#: down to it (what a user gets from Blender's resolution % and scaling the image down).
ROW_SWITCHES = {"depth_moments": True, "render_scale": 1}


def _row_settings(kw, changes):
    """(RenderSettings, depth moments on, render scale) of a row (ROW_SWITCHES)."""
    changes = dict(changes)
    switches = [changes.pop(name, default) for name, default in ROW_SWITCHES.items()]
    return (RenderSettings(**dict(kw, **changes)), *switches)


def scaled_down(rgba, n):
    """An image rendered at n x the resolution, each n x n block of pixels averaged (a box
    filter; premultiplied RGBA averages as the light does)."""
    h, w = rgba.shape[0] // n, rgba.shape[1] // n
    return rgba.reshape(h, n, w, n, rgba.shape[2]).mean(axis=(1, 3))


def timed_rows(p, cam, w, h, rows, hier, repeat, deposit=None):
    """Each row's fastest of ``repeat`` renders, the rows alternated round-robin; per row
    the time, counts and image of that render (the result itself is dropped: its plan
    holds every pair). ``deposit``: swiftsimio's deposition, timed once per round after
    the rows; its fastest and every time are returned under None."""
    best, swift_times = {}, []
    for r in range(repeat):
        for label, (settings, moments, scale) in rows:
            render_module.DEPTH_MOMENTS = moments
            t = time.perf_counter()
            res = render(p, cam, scale * w, scale * h, settings, hierarchy=hier)
            dt = time.perf_counter() - t
            render_module.DEPTH_MOMENTS = True
            print(f"    round {r + 1}/{repeat}  {label:28s} {dt:7.2f} s  "
                  f"{res.stats['pairs']:,} pairs, {res.grid.res_z} slices", flush=True)
            if label not in best or dt < best[label]["seconds"]:
                best[label] = dict(seconds=dt, pairs=res.stats["pairs"], slices=res.grid.res_z,
                                   lod=lod_used(res, settings),
                                   rgba=scaled_down(res.image.rgba, scale))
            del res
        if deposit is not None:
            t = time.perf_counter()
            deposit()
            swift_times.append(time.perf_counter() - t)
            print(f"    round {r + 1}/{repeat}  {'swiftsimio deposition':28s} "
                  f"{swift_times[-1]:7.2f} s", flush=True)
    best[None] = dict(seconds=min(swift_times), times=swift_times) if swift_times else None
    return best


def brightest_window(rgba, ww, wh):
    """(x0, y0, x1, y1) of the ww x wh window holding the most RGB light (top-down rows,
    as Image.rgba and the reference's window)."""
    H, W = rgba.shape[:2]
    ww, wh = min(ww, W), min(wh, H)
    s = np.pad(rgba[..., :3].sum(axis=2), ((1, 0), (1, 0))).cumsum(0).cumsum(1)
    box = s[wh:, ww:] - s[:-wh, ww:] - s[wh:, :-ww] + s[:-wh, :-ww]
    y, x = np.unravel_index(int(np.argmax(box)), box.shape)
    return int(x), int(y), int(x + ww), int(y + wh)


def reference(p, cam, w, h, kw, window, supersample=1):
    """The continuous reference of ``window`` with the exact settings: one ray through each
    pixel centre, or the mean of ``supersample`` x ``supersample`` rays over each pixel's
    area (the box-filtered picture). Its camera is the exact render's (near/far fitted to
    every particle's support, on the CPU), so it shares nothing with any render's grid."""
    exact = RenderSettings(**dict(kw, **EXACT_MODE))
    fitted, _, _ = frame_grid(p, replace(cam, aspect=w / h), w, h, exact)
    ref, conv = continuous_like(p, exact, fitted, w, h, window=window, tol=REF_TOL,
                                max_levels=REF_MAX_LEVELS, supersample=supersample)
    area = f" ({supersample}x{supersample} rays a pixel)" if supersample > 1 else ""
    print(f"    continuous reference{area} of {window}: {conv.summary()}", flush=True)
    return ref.rgba, conv


def errors(rgba, ref, window):
    """RGB RMS and max of the difference over the reference's RGB peak, on the window."""
    x0, y0, x1, y1 = window
    d = rgba[y0:y1, x0:x1, :3] - ref[..., :3]
    peak = float(np.abs(ref[..., :3]).max()) or 1.0
    return float(np.sqrt(np.mean(d ** 2)) / peak), float(np.abs(d).max() / peak)


def run_frame(frame, args, rows, cache):
    """One frame's rows (dicts for the table) and its reference note."""
    w, h = frame["size"]
    print(f"\n== {frame['scene']} {w}x{h}", flush=True)
    p, cam, kw, hier, name = scene(frame, args, cache)
    h_vox = median_h_voxels(p, cam, h)
    print(f"  median h = {h_vox:.2f} voxels", flush=True)
    settings = [(label, _row_settings(kw, changes)) for label, changes in rows]
    t = time.perf_counter()
    warm = render(p, cam, w, h, RenderSettings(**kw), hierarchy=hier)   # compiles shaders
    print(f"  warm-up (defaults, untimed) {time.perf_counter() - t:.2f} s", flush=True)
    size = tuple(args.ref_window) if frame["ref"] == "cloud" else frame["ref"]
    window = (0, 0, w, h) if size is None else brightest_window(warm.image.rgba, *size)
    del warm
    deposit = swift_deposit(p, frame["swift"]) if frame.get("swift") else None
    best = timed_rows(p, cam, w, h, settings, hier, args.repeat, deposit)
    ref, conv = reference(p, cam, w, h, kw, window)
    n = args.area_reference
    area, area_conv = reference(p, cam, w, h, kw, window, n) if n > 1 else (None, None)
    swift = best[None]["seconds"] if best[None] else None
    title = (f"{name}, {w}x{h}, median h {h_vox:.2f} voxels, reference window "
             f"(x0, y0, x1, y1) = {window}")
    out = []
    for label, _ in rows:
        b = best[label]
        rms, mx = errors(b["rgba"], ref, window)
        out.append(dict(setting=label, seconds=b["seconds"], swift=swift, pairs=b["pairs"],
                        slices=b["slices"], lod=b["lod"], rms=rms, max=mx))
        if area is not None:
            out[-1]["area_rms"], out[-1]["area_max"] = errors(b["rgba"], area, window)
    if swift:
        times = ", ".join(f"{t:.2f}" for t in best[None]["times"])
        out.append(dict(setting=f"swiftsimio {frame['swift']}^3 deposition (rounds: {times} s)",
                        seconds=swift, swift=swift))
    note = (f"{name}, {w}x{h}: window {window}, {conv.summary()}")
    if area is not None:
        both = (0, 0, ref.shape[1], ref.shape[0])   # (both are the window's pixels)
        apart = "RMS {:.2e} / max {:.2e}".format(*errors(ref, area, both))
        note += (f"; {n}x{n} rays a pixel: {area_conv.summary()}; the two references "
                 f"differ by {apart}")
    return dict(title=title, rows=out, note=note)


# --------------------------------------------------------------------------- output

def table(frames, area=0):
    """One markdown table, a row group per frame (its first row names the frame); with
    ``area`` (n > 1), also the errors against the n x n rays a pixel reference."""
    extra = f" RGB RMS / max vs {area}x{area} pixel area |" if area > 1 else ""
    L = ["| frame | setting | seconds | x swiftsimio | particle-slice pairs | slices | "
         "LOD: resampled / represented, threshold | RGB RMS / peak | RGB max / peak |" + extra,
         "|---|---|---|---|---|---|---|---|---|" + ("---|" if extra else "")]
    for fr in frames:
        for i, r in enumerate(fr["rows"]):
            ratio = r["seconds"] / r["swift"] if r.get("swift") else None
            more = (f" {cell(r.get('area_rms'), '.2e')} / {cell(r.get('area_max'), '.2e')} |"
                    if extra else "")
            L.append(f"| {fr['title'] if i == 0 else ''} | {r['setting']} | "
                     f"{r['seconds']:.3f} | {cell(ratio, '.2f')} | {cell(r.get('pairs'), ',')} | "
                     f"{cell(r.get('slices'), 'd')} | {r.get('lod', '-')} | "
                     f"{cell(r.get('rms'), '.2e')} | {cell(r.get('max'), '.2e')} |" + more)
    return "\n".join(L)


def _versions():
    """The versions of what the baseline's time depends on (its numba-compiled deposition)."""
    from importlib.metadata import PackageNotFoundError, version
    found = []
    for name in ("swiftsimio", "numba", "numpy"):
        try:
            found.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            found.append(f"no {name}")
    return ", ".join(found)


def header(args, rows):
    """Date, device, command line and what the rows and errors mean."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                                capture_output=True).stdout.strip() or "?"
    except OSError:
        commit = "?"
    defaults = RenderSettings()
    shipped = {k: getattr(defaults, k) for k in (*EXACT_MODE, "footprint")}
    lines = [f"# bench_scale, {datetime.date.today().isoformat()}", "",
             f"- Device: {device()}",
             f"- Command: `{shlex.join([interpreter(ROOT), *sys.argv])}` "
             f"(commit {commit}); {_versions()}",
             f"- Seconds: the faster of {args.repeat} frame(s) per setting, settings "
             "alternated round-robin, after one untimed defaults frame per frame; "
             "swiftsimio's deposition likewise, once per round after the settings (every "
             "round's time in its row).",
             f"- Defaults of this run (RenderSettings): {describe(shipped)}.",
             "- Settings (changes on top of the defaults): "
             + "; ".join(f"`{label}`: {describe(ch)}" for label, ch in rows) + ".",
             "- Errors: RGB RMS and max of the difference over the reference's RGB peak, on "
             "the reference window only, against the continuous reference "
             "(`continuous_like`, exact settings, the step halved until the estimated max "
             f"error is below {REF_TOL:g}, at most {REF_MAX_LEVELS} levels). The window is "
             "the whole image or the brightest window of the defaults image."]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the 1M@256 and 64x48 frames")
    ap.add_argument("--full", action="store_true", help="also the 10M cloud at 512x512")
    ap.add_argument("--particles", type=int, default=1_000_000,
                    help="cloud particles (the 10M frame has 10x this)")
    ap.add_argument("--repeat", type=int, default=2, help="timed frames per setting")
    ap.add_argument("--extra", "--settings", action="append", default=[], metavar="SPEC",
                    help="extra row 'label:name=value,...' (RenderSettings fields, "
                    "depth_moments, render_scale)")
    ap.add_argument("--ref-window", type=int, nargs=2, default=(48, 48), metavar=("W", "H"),
                    help="the cloud frames' reference window size")
    ap.add_argument("--only", nargs="+", type=int, metavar="I",
                    help="only these FRAMES (indices, 0-based), e.g. to rerun one")
    ap.add_argument("--area-reference", type=int, default=0, metavar="N",
                    help="also judge every row against the N x N rays a pixel reference "
                    "(the box-filtered picture; N^2 times the reference's cost)")
    ap.add_argument("--tag", default="", help="suffix of the results file (runs of a day)")
    ap.add_argument("--rows", nargs="+", type=int, metavar="I",
                    help="only these SETTINGS rows (indices, 0-based; extras always run)")
    args = ap.parse_args()
    rows = [r for i, r in enumerate(SETTINGS) if args.rows is None or i in args.rows]
    rows += [parse_extra(s) for s in args.extra]
    runs = {"quick"} if args.quick else {"quick", "default"} | ({"full"} if args.full else set())
    todo = [f for i, f in enumerate(FRAMES)
            if (f["when"] in runs if args.only is None else i in args.only)]
    if not DAM.exists():
        print(f"no {DAM}: the fluid frames are skipped", flush=True)
        todo = [f for f in todo if f["scene"] == "cloud"]
    from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
    ensure_gpu_context()
    print(f"device: {device()}", flush=True)
    t0 = time.perf_counter()
    cache = {}
    frames = [run_frame(f, args, rows, cache) for f in todo]
    text = header(args, rows) + "\n\nReferences:\n\n" + "\n".join(
        f"- {fr['note']}" for fr in frames) + "\n\n" + table(frames, args.area_reference) + "\n"
    print("\n" + text, flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    tag = f"_{args.tag}" if args.tag else ""
    path = RESULTS / f"bench_scale_{datetime.date.today().isoformat()}{tag}.md"
    path.write_text(text)
    print(f"wrote {path.relative_to(ROOT)}; total {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
