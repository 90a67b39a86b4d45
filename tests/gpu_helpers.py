"""Import bpy (headless) and get a GPU context once for the tests that need Blender's gpu;
and the float32 rounding bounds of tests that compare two GPU code paths."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="headless bpy is not installed; run tools/test.sh")

from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402

ensure_gpu_context()


def reference_errors(particles, camera, settings, width, height, window=None):
    """(RMS, max, render, reference) of the GPU image against the continuous reference over
    ``window`` (x0, y0, x1, y1), both over the reference's RGB peak."""
    import numpy as np
    from sph_volume_render.gpu_shaders.render import render
    from sph_volume_render.sph_volume.reference.continuous import continuous_like
    res = render(particles, camera, width, height, settings)
    ref, conv = continuous_like(particles, settings, res.camera, width, height, window=window)
    assert conv.error_estimate < 2e-5, conv.summary()
    x0, y0, x1, y1 = window or (0, 0, width, height)
    d = res.image.rgba[y0:y1, x0:x1, :3] - ref.rgba[..., :3]
    peak = np.abs(ref.rgba[..., :3]).max()
    assert peak > 0.1
    return float(np.sqrt(np.mean(d ** 2)) / peak), float(np.abs(d).max() / peak), res, ref


def run_in_fresh_process(tmp_path, source, name="script.py"):
    """Run ``source`` as a script in a new Python (argument: the tools folder, for
    load_extension); returns its stdout + stderr. For GPU states that must not leak into
    this process (a forced per-slice path spoils later engine renders)."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    script = tmp_path / name
    script.write_text(source)
    tools = Path(__file__).resolve().parents[1] / "tools"
    out = subprocess.run([sys.executable, str(script), str(tools)], capture_output=True,
                         text=True, timeout=300, env=dict(os.environ))
    return out.stdout, out.stderr


def linear_extinction_table(top_opacity=0.05, rgb=(1.0, 0.5, 0.0)):
    """A 256-entry table of constant colour whose extinction -ln(1 - A) is linear in t up
    to the opacity ``top_opacity``: the optical depth is then linear in the field, so the
    mean over any profile is its mean's (what "a linear transfer function" claims)."""
    import numpy as np
    lut = np.zeros((256, 4), np.float32)
    lut[:, :3] = rgb
    lut[:, 3] = -np.expm1(-np.linspace(0.0, -np.log1p(-top_opacity), 256))
    return lut


# -- comparing two GPU code paths ---------------------------------------------------------
#
# Different shader variants (a #define on or off), gl_Layer or per-slice attachments, one
# slab or many, a speed path on or off: the same arithmetic, but compiled or ordered apart.
# On llvmpipe the results are bit-identical; a hardware GPU's compiler may contract a*b + c
# into one FMA in one path and not in the other, so every float32 operation may round
# differently (by at most 2^-24 of the value it rounds). These tests bound the difference
# by counted roundings instead of demanding bit equality.

#: float32's unit roundoff: one correctly rounded operation moves a value by at most this
#: share of its magnitude.
EPS32 = 2.0 ** -24

#: Roundings one (particle, slice) pair's contribution to a voxel can differ by: its
#: weight's evaluation (distance, kernel polynomial, footprint rule, weight products; the
#: pixel mass's differences of the cumulative table, the slice shares, a scratch flush)
#: and its addition into the voxel (blend ONE, ONE), relative to that slice's largest sum.
PAIR_ROUNDINGS = 10

#: Roundings per slice of a ray's front-to-back composite (raycast_frag.glsl), relative to
#: the image's peak: the colour update's product and sum, the compensated optical depth and
#: exp(-tau) (each relative to the running value), and the slice's sample (bilinear fetch,
#: value scaling, table or pre-integrated mean: the table's slope carries a rounding of t
#: into the opacity). A ray that skips a slice (nothing there) rounds less.
SLICE_ROUNDINGS = 8


def image_roundings(grid):
    """Roundings an image (RGBA, transmittance) of two code paths may differ by: every ray
    composites at most ``grid.res_z`` slices, SLICE_ROUNDINGS each (and a few more for the
    pass hand-over and the final 1 - T)."""
    return SLICE_ROUNDINGS * (grid.res_z + 1)


def pairs_per_slice(pairs, res_z):
    """(res_z,) pair count of every slice: a bound on the pairs any voxel of it sums."""
    return np.bincount(np.asarray(pairs)[:, 1].astype(np.int64), minlength=res_z)[:res_z]


def assert_same_grids_in_float32(a, b, pairs, what="grid"):
    """Two resampled grids (res_z, res_y, res_x, channels) of the same pairs through two
    code paths: every voxel sums at most its slice's pair count of non-negative
    contributions, each PAIR_ROUNDINGS apart, relative to the slice's largest sum (per
    channel: a sum rounds relative to its running magnitude, at most its final one)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    n = pairs_per_slice(pairs, a.shape[0]).reshape((-1,) + (1,) * (a.ndim - 1))
    peak = np.maximum(np.abs(a), np.abs(b)).max(axis=(1, 2), keepdims=True)
    assert_same_in_float32(a, b, PAIR_ROUNDINGS * n, scale=peak, what=what)


def assert_same_in_float32(a, b, roundings, scale=None, what=""):
    """|a - b| <= roundings 2^-24 scale elementwise (equal values, infinities included,
    always pass; NaN never does).

    ``roundings``: how many float32 roundings the two paths' results can differ by, derived
    by the caller from the scene (pairs per voxel, slices per ray); a number or an array
    that broadcasts. ``scale`` defaults to the peak max(|a|, |b|) over the whole array: a
    float32 sum or a front-to-back composite rounds relative to its running magnitude, not
    to the element's own value (which may be far smaller than what it passed through)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{what}: shapes {a.shape} and {b.shape}"
    if scale is None:
        scale = max(float(np.abs(a).max(initial=0.0)), float(np.abs(b).max(initial=0.0)))
    bound = np.broadcast_to(np.asarray(roundings, np.float64) * EPS32 * np.asarray(scale),
                            a.shape)
    with np.errstate(invalid="ignore"):
        diff = np.abs(a - b)
        ok = (a == b) | (diff <= bound)
    if not ok.all():
        bad = np.flatnonzero(~ok.ravel())
        excess = np.where(ok, -np.inf, np.nan_to_num(diff - bound, nan=np.inf)).ravel()
        i = np.unravel_index(int(np.argmax(excess)), a.shape)
        raise AssertionError(
            f"{what}: {len(bad)} of {a.size} values differ by more than their float32 bound; "
            f"worst at {tuple(int(j) for j in i)}: {a[i]!r} vs {b[i]!r}, |a - b| = "
            f"{diff[i]:.3g} > bound {bound[i]:.3g} ({np.broadcast_to(roundings, a.shape)[i]:g}"
            f" roundings of {np.broadcast_to(scale, a.shape)[i]:.3g}); max |a - b| "
            f"{np.nanmax(diff):.3g}")


def assert_same_hits(depth_a, depth_b, trans_a, trans_b, trans_bound, what="hits"):
    """Which pixels got a depth (< BACKGROUND_DEPTH), in two images whose transmittances
    agree to ``trans_bound``: a ray's transmittance only falls (a Kahan sum of positive
    optical depths), and it gets a depth where T first drops below DEPTH_TRANSMITTANCE, so
    a pixel has a depth iff its final T is below it. Two paths can then disagree only where
    both final T lie within the bound of the threshold (plus an ulp for the compensated
    sum's last rounding)."""
    from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE
    hit_a, hit_b = depth_a < BACKGROUND_DEPTH, depth_b < BACKGROUND_DEPTH
    near = (np.abs(trans_a - DEPTH_TRANSMITTANCE) <= trans_bound + 2 * EPS32) & \
        (np.abs(trans_b - DEPTH_TRANSMITTANCE) <= trans_bound + 2 * EPS32)
    flipped = (hit_a != hit_b) & ~near
    assert not flipped.any(), (f"{what}: {flipped.sum()} pixels hit in one image only, "
                               f"their transmittance not within {trans_bound:.3g} of "
                               f"{DEPTH_TRANSMITTANCE}: {trans_a[flipped][:5]} vs "
                               f"{trans_b[flipped][:5]}")
    return hit_a & hit_b


def assert_same_depths(a, b, trans_a, trans_b, trans_bound, depth_roundings=4,
                       sensitivity=0.0, moved_share=0.01, what="depth"):
    """Depth images (Image.depth) of two code paths whose transmittances agree to
    ``trans_bound`` (absolute: what the test asserts of them).

    A depth is where the ray's transmittance first falls below DEPTH_TRANSMITTANCE: a slice
    centre or the stop depth (DVR; float32 copies of float64 values, the same in both
    paths), or a crossing interpolated between two slice centres (iso). So:
    - a pixel hits in one image only where both final T are within the bound of the
      threshold (assert_same_hits);
    - where both hit, the depths agree to ``depth_roundings`` 2^-24 of the depth (the
      interpolation's exp, log and product) plus ``sensitivity`` (absolute, may be per
      pixel: how far rounding of the grid moves an iso crossing), except for rays whose T
      passes within the bound of the threshold at a slice or surface: those may cross it
      one step (slice or surface) earlier or later. A ray whose T falls by dT over the
      crossing's step does so with odds about 2 trans_bound / dT (the bound 1e-5 to 5e-4,
      dT some 1e-2 or more here): at most ``moved_share`` of the hits may."""
    both = assert_same_hits(a, b, trans_a, trans_b, trans_bound, what)
    bound = depth_roundings * EPS32 * np.maximum(np.abs(a), np.abs(b)) + sensitivity
    moved = both & (np.abs(a - b) > bound)
    allowed = int(moved_share * both.sum())
    assert moved.sum() <= allowed, (
        f"{what}: {moved.sum()} of {both.sum()} hit pixels moved (allowed {allowed}); worst "
        f"|a - b| = {np.abs(a - b)[moved].max():.3g} against a bound of "
        f"{np.broadcast_to(bound, a.shape)[moved].min():.3g} or more")
