"""The continuous reference image: emission and absorption integrated along each pixel-centre
ray through the exact float64 SPH field, with steps of its own (no render grid at all).

The model is the one the GPU discretises (raycast_frag.glsl, reference.raycast_grid): a
field value v maps through the transfer function to an emitted colour c(v) and an opacity
A(v) per ``unit_length`` L, i.e. an extinction kappa = -ln(1 - A) / L. Along the ray

    T(t) = exp(-int_0^t kappa dt'),   colour = int T kappa c dt,   alpha = 1 - T(end),

which is what the GPU's alpha = 1 - (1 - A)^(ds / L) per slice composites to as its slices
get thin. Here each step (sph_volume.reference.samples) adds tau = kappa ds of optical depth
at its midpoint and colour T (1 - e^-tau) c, so a step of constant field is exact and the
error is the midpoint rule's: O(step^2), or about O(step^4) where the integrand is smooth
and vanishes smoothly at the supports' ends, where the steps begin (Euler-Maclaurin).
``continuous_image`` halves the step until the estimated error is below a tolerance and
reports the convergence.

Several datasets (``continuous_datasets``) share the rays and the steps (placed from all their
supports), each with its own field, kernel and transfer function; within a step their
media mix: tau = sum tau_d, colour += T (1 - e^-tau) sum(tau_d c_d) / tau. A stop depth per
pixel ends the ray there (a step is cut at it, as the supports' ends cut them); the column
density of a dataset is the midpoint sum of its field times the step lengths, up to the
stop or the far plane, never terminated.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field, replace

import numpy as np

from ..kernels import get_kernel
from ..datasets import check_datasets, moved, moved_settings, stop_depths
from . import BACKGROUND_DEPTH, DEPTH_TRANSMITTANCE, Image, particle_weights, shepard
from .rays import pixel_bounds, pixel_rays, ray_pairs
from .samples import cost, field_at_samples, place_samples

#: optical depth beyond which a step is opaque (e^-50 ~ 2e-22); keeps inf out of the sums
TAU_OPAQUE = 50.0
#: kernel evaluations (and candidate pairs) held in memory at once
WORK_BUDGET = 3_000_000


def composite(values, samples, n_rays, tf, terminate=0.0):
    """Front-to-back emission-absorption of the samples of each ray, in optical depth.

    Returns colour (n_rays, 3), transmittance (n_rays,) and the depth-less ray distance at
    which T first falls below DEPTH_TRANSMITTANCE (inf where it never does). Rays stop, as
    on the GPU, once T < ``terminate``: later samples add nothing."""
    return composite_mixed([values], [tf], samples, n_rays, terminate)


def _medium(values, tf, ds):
    """Per sample: extinction kappa, optical depth (capped) and emitted colour."""
    rgba = tf.lookup(tf.normalise(values))
    with np.errstate(divide="ignore"):
        kappa = -np.log1p(-np.minimum(rgba[:, 3], 1.0)) / tf.unit_length
    return kappa, np.minimum(kappa * ds, TAU_OPAQUE), rgba[:, :3]


def composite_mixed(values, tfs, samples, n_rays, terminate=0.0):
    """``composite`` of several media on the same samples (one value array and transfer
    function each): optical depths add, colours are weighted by them."""
    kappa, tau, rgb = _medium(values[0], tfs[0], samples.ds)
    if len(values) > 1:
        emitted = tau[:, None] * rgb
        for v, tf in zip(values[1:], tfs[1:]):
            k, t, c = _medium(v, tf, samples.ds)
            kappa, tau, emitted = kappa + k, tau + t, emitted + t[:, None] * c
        with np.errstate(divide="ignore", invalid="ignore"):
            rgb = np.where(tau[:, None] > 0, emitted / tau[:, None], 0.0)
        tau = np.minimum(tau, TAU_OPAQUE)
    # exclusive running sum per ray: samples are grouped by ray, so subtract each ray's
    # start; the rounding this costs is 2^-52 of the chunk's total optical depth
    run = np.cumsum(tau) - tau
    start = np.searchsorted(samples.ray, np.arange(n_rays))
    run -= np.concatenate([run, [0.0]])[start][samples.ray]
    t_before = np.exp(-run)
    live = t_before >= terminate
    gain = np.where(live, t_before * -np.expm1(-tau), 0.0)
    colour = np.stack([np.bincount(samples.ray, weights=gain * rgb[:, c], minlength=n_rays)
                       for c in range(3)], axis=1)
    trans = np.exp(-np.bincount(samples.ray, weights=np.where(live, tau, 0.0), minlength=n_rays))
    return colour, trans, _half_depth(samples, t_before, tau, kappa, live, n_rays)


def _half_depth(samples, t_before, tau, kappa, live, n_rays):
    """Ray distance where T crosses DEPTH_TRANSMITTANCE, exact within the step."""
    out = np.full(n_rays, np.inf)
    cross = np.flatnonzero(live & (t_before * np.exp(-tau) < DEPTH_TRANSMITTANCE))
    rays, first = np.unique(samples.ray[cross], return_index=True)
    s = cross[first]
    with np.errstate(divide="ignore", invalid="ignore"):
        into = np.where(kappa[s] > 0, np.log(t_before[s] / DEPTH_TRANSMITTANCE) / kappa[s], 0.0)
    out[rays] = samples.t[s] - 0.5 * samples.ds[s] + np.minimum(into, samples.ds[s])
    return out


def _bands(bounds, window, budget):
    """Row bands of ``window`` holding about ``budget`` candidate (ray, particle) pairs each."""
    x0, y0, x1, y1 = window
    c_lo, c_hi, r_lo, r_hi = bounds
    nx = np.maximum(c_hi - c_lo + 1, 0)
    ok = (nx > 0) & (r_hi >= r_lo)
    per_row = np.zeros(y1 - y0 + 1)
    np.add.at(per_row, r_lo[ok] - y0, nx[ok])
    np.add.at(per_row, r_hi[ok] - y0 + 1, -nx[ok])
    load = np.cumsum(np.cumsum(per_row)[:-1])
    cuts = np.searchsorted(load, np.arange(1, int(load[-1] // budget) + 1) * budget)
    edges = np.unique(np.concatenate([[0], np.maximum(cuts, 1), [y1 - y0]]))
    return [(y0 + a, y0 + b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


@dataclass
class Scene:
    """What one image needs, in view space: every dataset's particles one after the other
    (``owner`` says whose), with their weights (field, and kernel weight where a dataset
    normalises), kernel and Shepard switch per dataset."""

    view: np.ndarray
    h: np.ndarray
    radius: np.ndarray
    weights: np.ndarray
    kernels: list
    camera: object
    normalise: list
    owner: np.ndarray
    stop: np.ndarray = None      # (H, W) top-down view depth where rays end, or None

    @property
    def n_datasets(self):
        """Number of datasets in the scene (one kernel each)."""
        return len(self.kernels)


def _scene(particles, field, camera, kernel, normalise, stop=None):
    return _datasets_scene([(particles, field, kernel, normalise)], camera, stop)


def _datasets_scene(datasets, camera, stop=None):
    """Scene of (particles, field, kernel, normalise) per dataset, all in camera's space."""
    kernels = [get_kernel(k) if isinstance(k, str) else k for _, _, k, _ in datasets]
    columns = 2 if any(n for *_, n in datasets) else 1   # the kernel-weight column is
    weights = [particle_weights(p, f)[:, :columns] for p, f, _, _ in datasets]   # Shepard's
    h = [np.asarray(p.smoothing_length, dtype=np.float64) for p, *_ in datasets]
    return Scene(np.concatenate([camera.to_view(p.positions) for p, *_ in datasets]),
                 np.concatenate(h), np.concatenate([k.support * x for k, x in zip(kernels, h)]),
                 np.concatenate(weights), kernels, camera, [bool(n) for *_, n in datasets],
                 np.repeat(np.arange(len(datasets)), [len(x) for x in h]), stop)


def _ray_ends(sc, rays, pairs, r0):
    """Far ray distance of each ray of a band starting at image row r0 (the camera's far
    plane, or the stop depth before it), and the pairs clipped to it."""
    far = np.full(len(rays.length), sc.camera.far)
    if sc.stop is not None:
        x0, _, x1, _ = rays.window
        rows, cols = rays.shape
        far = np.minimum(far, sc.stop[r0:r0 + rows, x0:x1].ravel())
    t_far = np.maximum(far, sc.camera.near) * rays.length
    hi = np.minimum(pairs.hi, t_far[pairs.ray])
    keep = pairs.lo < hi
    clipped = type(pairs)(pairs.ray[keep], pairs.particle[keep], pairs.t_mid[keep],
                          pairs.b2[keep], pairs.lo[keep], hi[keep])
    return t_far, clipped


def _dataset_values(sc, sub, smp):
    """Each dataset's field at the samples: its own pairs, kernel and normalisation."""
    own = sc.owner[sub.particle]
    out = []
    for d in range(sc.n_datasets):
        mask = own == d if sc.n_datasets > 1 else slice(None)
        pairs = type(sub)(*(x[mask] for x in (sub.ray, sub.particle, sub.t_mid, sub.b2,
                                              sub.lo, sub.hi)))
        samples = type(smp)(smp.ray, smp.t, smp.ds, smp.pair_first[mask], smp.pair_count[mask])
        sums = field_at_samples(pairs, samples, sc.h, sc.weights, sc.kernels[d], WORK_BUDGET)
        out.append(_field(sums, sc.normalise[d]))
    return out


def _render_rays(sc, rays, pairs, tfs, samples_per_h, terminate, t_far):
    """Colour, transmittance, depth and column densities (datasets, rays) of ``rays`` (all
    of them), in chunks of whole rays."""
    n = len(rays.length)
    colour, trans, dist = np.zeros((n, 3)), np.ones(n), np.full(n, np.inf)
    columns = np.zeros((sc.n_datasets, n))
    load = np.cumsum(cost(pairs, sc.h, n, samples_per_h))
    bounds = (np.searchsorted(load, np.arange(WORK_BUDGET, load[-1] + WORK_BUDGET, WORK_BUDGET))
              if n else [])
    edges = np.unique(np.concatenate([[0], np.minimum(np.asarray(bounds, int) + 1, n), [n]]))
    for a, b in zip(edges[:-1], edges[1:]):
        p0, p1 = np.searchsorted(pairs.ray, [a, b])
        sub = type(pairs)(pairs.ray[p0:p1] - a, *(x[p0:p1] for x in (
            pairs.particle, pairs.t_mid, pairs.b2, pairs.lo, pairs.hi)))
        smp = place_samples(sub, sc.h, b - a, sc.camera.near * rays.length[a:b], t_far[a:b],
                            samples_per_h)
        values = _dataset_values(sc, sub, smp)
        colour[a:b], trans[a:b], dist[a:b] = composite_mixed(values, tfs, smp, b - a, terminate)
        for d, v in enumerate(values):
            columns[d, a:b] = np.bincount(smp.ray, weights=v * smp.ds, minlength=b - a)
    return colour, trans, dist, columns


def _field(sums, normalise):
    return shepard(sums) if normalise else sums[:, 0]


def render_level(sc, tf, width, height, window, samples_per_h, terminate=0.0):
    """One continuous image of ``window`` at a fixed step (h_min / samples_per_h); ``tf``
    one transfer function per dataset of the scene (or one for a single dataset)."""
    return _level(sc, tf, width, height, window, samples_per_h, terminate)[0]


def _level(sc, tfs, width, height, window, samples_per_h, terminate=0.0):
    """(Image, column densities (datasets, rows, columns)) of ``window`` at one step."""
    tfs = list(tfs) if isinstance(tfs, (list, tuple)) else [tfs]
    x0, y0, x1, y1 = window
    bounds = pixel_bounds(sc.camera, sc.view, sc.radius, width, height, window)
    rgba = np.zeros((y1 - y0, x1 - x0, 4))
    depth = np.full((y1 - y0, x1 - x0), BACKGROUND_DEPTH)
    columns = np.zeros((sc.n_datasets, y1 - y0, x1 - x0))
    for r0, r1 in _bands(bounds, window, WORK_BUDGET):
        rays = pixel_rays(sc.camera, width, height, (x0, r0, x1, r1))
        pairs = ray_pairs(rays, sc.view, sc.radius, bounds, sc.camera.near, sc.camera.far)
        t_far, pairs = _ray_ends(sc, rays, pairs, r0)
        colour, trans, dist, col = _render_rays(sc, rays, pairs, tfs, samples_per_h,
                                                terminate, t_far)
        shape = rays.shape
        rgba[r0 - y0:r1 - y0] = np.concatenate([colour, (1.0 - trans)[:, None]],
                                               1).reshape(shape + (4,))
        z = np.where(np.isfinite(dist), dist / rays.length, BACKGROUND_DEPTH)
        depth[r0 - y0:r1 - y0] = z.reshape(shape)
        columns[:, r0 - y0:r1 - y0] = col.reshape((-1,) + shape)
    return Image(rgba, depth, 1.0 - rgba[..., 3]), columns


@dataclass
class Convergence:
    """How the image changed as the step was halved (max over pixels and RGBA)."""

    samples_per_h: list = dc_field(default_factory=list)   # per level
    change: list = dc_field(default_factory=list)          # max |I_k - I_(k-1)|, from level 1
    order: list = dc_field(default_factory=list)           # log2 of successive change ratios
    error_estimate: float = np.inf   # of the returned image: change / (2^p - 1), p in [1, 2]
    converged: bool = False
    seconds: float = 0.0

    def summary(self):
        """One line: the levels' samples per h, the changes, the orders, the error estimate,
        whether it converged and the time taken."""
        steps = ", ".join(f"{s:g}" for s in self.samples_per_h)
        ch = ", ".join(f"{c:.1e}" for c in self.change)
        od = ", ".join(f"{p:.2f}" for p in self.order)
        return (f"samples per h_min {steps}; max change {ch}; order {od}; error estimate "
                f"{self.error_estimate:.1e} ({'converged' if self.converged else 'NOT converged'}, "
                f"{self.seconds:.1f} s)")


def _estimate(conv):
    """Richardson-style error of the finest level: its change over 2^p - 1, with the order p
    the smaller of the last two measured, bounded to [1, 2] (the midpoint rule's order is 2;
    a smaller measured order gives a larger, safer estimate; one measurement gives p = 1)."""
    p = 1.0
    if len(conv.order) >= 2 and np.all(np.isfinite(conv.order[-2:])):
        p = float(np.clip(min(conv.order[-2:]), 1.0, 2.0))
    return conv.change[-1] / (2.0 ** p - 1.0)


def continuous_image(particles, field, camera, tf, width, height, window=None,
                     kernel="cubic_spline", normalise=False, terminate_transmittance=0.0,
                     tol=1e-5, start_samples_per_h=2.0, max_levels=7, supersample=1):
    """The converged continuous image of ``window`` = (x0, y0, x1, y1) (default: all).

    Pixels are the rays through their centres; ``supersample`` = n > 1 averages n x n rays
    at the centres of each pixel's sub-pixels instead (a box filter: the pixel's area, as a
    footprint that averages over pixels sees it; depth = the nearest sub-ray's).

    ``camera`` gives the rays and clips them to [near, far] depth, as Blender's clip start
    and end do; pass the camera of the render to compare with. Returns (Image, Convergence):
    the image of the finest level, top-down rows, RGBA premultiplied, depth = view depth
    where T first falls below 1/2; the step halves (at least 4 levels, so the order is
    measured twice) until the error estimate is <= ``tol`` (absolute, RGBA in [0, 1]) or
    ``max_levels`` levels are done."""
    sc = _scene(particles, field, camera, kernel, normalise)
    image, _, conv = _converge(sc, [tf], width, height, window, terminate_transmittance, tol,
                               start_samples_per_h, max_levels, supersample, False)
    return image, conv


def continuous_datasets(layers, camera, width, height, stop_depth=None, column_density=False,
                      window=None, terminate_transmittance=None, tol=1e-5,
                      start_samples_per_h=2.0, max_levels=7, supersample=1):
    """The continuous image of several datasets (sph_volume.datasets.Dataset, each with its
    settings' transfer function set) mixed along the same rays; what render_datasets draws.

    ``stop_depth`` (height, width) top-down: view depth where each ray ends (inf or >= 1e9:
    none). ``column_density``: also each dataset's field x length along the ray (common
    space units), and the convergence then watches it too (relative to its peak).
    Termination defaults to the first layer's setting. Returns (Image, column densities
    (datasets, rows, columns) or None, Convergence)."""
    check_datasets(layers)
    datasets, tfs = [], []
    for layer in layers:
        settings = layer.settings
        if settings is None or settings.transfer is None:
            raise ValueError(f"layer {layer.name!r}: give the transfer function the render used")
        if settings.mode != "dvr":
            raise ValueError("the continuous reference integrates DVR only")
        settings, tf = moved_settings(settings, settings.transfer, layer.to_world)
        datasets.append((moved(layer.particles, layer.settings.field, layer.to_world),
                         settings.field, settings.kernel, settings.normalise))
        tfs.append(tf)
    if terminate_transmittance is None:
        terminate_transmittance = layers[0].settings.terminate_transmittance
    sc = _datasets_scene(datasets, camera, stop_depths(stop_depth, width, height))
    image, columns, conv = _converge(sc, tfs, width, height, window, terminate_transmittance,
                                     tol, start_samples_per_h, max_levels, supersample,
                                     column_density)
    return image, columns if column_density else None, conv


def _change(finer, image, fine_cols, cols, with_columns):
    change = float(np.abs(finer.rgba - image.rgba).max())
    if with_columns:   # relative to each dataset's peak column
        for a, b in zip(fine_cols, cols):
            peak = np.abs(a).max()
            change = max(change, float(np.abs(a - b).max() / peak) if peak > 0 else 0.0)
    return change


def _converge(sc, tfs, width, height, window, terminate, tol, start_samples_per_h,
              max_levels, supersample, with_columns):
    """Halve the step until the estimated error is below ``tol``: (image, columns, conv)."""
    import time

    t0 = time.perf_counter()
    window = tuple(int(v) for v in (window or (0, 0, width, height)))
    conv, image, columns, sph = Convergence(), None, None, float(start_samples_per_h)
    for _ in range(max_levels):
        finer, fine_cols = _supersampled(sc, tfs, width, height, window, sph, terminate,
                                         int(supersample))
        conv.samples_per_h.append(sph)
        if image is not None:
            conv.change.append(_change(finer, image, fine_cols, columns, with_columns))
            if len(conv.change) > 1:
                with np.errstate(divide="ignore", invalid="ignore"):
                    conv.order.append(float(np.log2(conv.change[-2] / conv.change[-1])))
            conv.error_estimate = _estimate(conv)
        image, columns, sph = finer, fine_cols, 2.0 * sph
        if conv.error_estimate <= tol and len(conv.change) >= 3:
            conv.converged = True
            break
    conv.seconds = time.perf_counter() - t0
    return image, columns, conv


def _supersampled(sc, tfs, width, height, window, samples_per_h, terminate, n):
    if n == 1:
        return _level(sc, tfs, width, height, window, samples_per_h, terminate)
    fine_sc = sc if sc.stop is None else replace(
        sc, stop=np.repeat(np.repeat(sc.stop, n, axis=0), n, axis=1))
    fine, cols = _level(fine_sc, tfs, width * n, height * n, tuple(v * n for v in window),
                        samples_per_h, terminate)
    h, w = fine.rgba.shape[0] // n, fine.rgba.shape[1] // n
    rgba = fine.rgba.reshape(h, n, w, n, 4).mean(axis=(1, 3))
    depth = fine.depth.reshape(h, n, w, n).min(axis=(1, 3))
    cols = cols.reshape(-1, h, n, w, n).mean(axis=(2, 4))
    return Image(rgba, depth, 1.0 - rgba[..., 3]), cols


def continuous_like(particles, settings, camera, width, height, window=None, **kw):
    """continuous_image for what a render with ``settings`` (a RenderSettings with its
    transfer function set) shows: same field, kernel, Shepard normalisation and ray
    termination. Pass the render's camera (RenderResult.camera: its fitted near/far)."""
    if settings.transfer is None:
        raise ValueError("settings.transfer is None: give the transfer function the render used")
    if settings.mode != "dvr":
        raise ValueError("the continuous reference integrates DVR only")
    return continuous_image(particles, settings.field, camera, settings.transfer, width, height,
                            window, kernel=settings.kernel, normalise=settings.normalise,
                            terminate_transmittance=settings.terminate_transmittance, **kw)
