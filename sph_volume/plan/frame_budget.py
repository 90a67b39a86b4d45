"""How much detail a frame gets: its slice depth and its level of detail, from a work budget.

A frame's cost on the GPU follows its particle-slice pairs (each particle is drawn once in
every slice its support reaches). Two knobs trade them for accuracy:

- thinner slices (depth_scale < 1) sample small kernels better along the ray, at about
  1 / depth_scale the pairs of every particle larger than a slice;
- level of detail (LOD) merges particles smaller than ``threshold`` voxels into their
  octree node's representative: fewer particles, the detail below a voxel smoothed.

``choose_detail`` spends the budget in that order of value: first the slices the small
particles in view ask for (``needed_depth_scale``), as thin as the budget allows; if even
cubic voxels do not fit, the smallest LOD threshold of the ladder that brings the frame
under it, found by bisection (the merges of the smallest particles, which change the image
least, come first). A frame
under the budget is never merged. Estimates are cheap (no grid, no splat plan): one pass
over the particles per candidate.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from ..frustum.camera import fit_near_far
from ..kernels import get_kernel
from ..datasets import camera_in_dataset
from ..lod.select import Selections
from ..settings import RenderSettings

#: The automatic depth scale puts this many slices across the support radius of the small
#: particles in view (2 per h: on the SPlisHSPlasH frame at h = 0.5 voxel, 1 per h left
#: 1.6e-2 of the peak in the worst pixel against the continuous reference, 2 per h 1.4e-3).
SLICES_PER_SUPPORT = 4.0
#: Thinnest automatic slices, as a fraction of cubic voxels.
MIN_DEPTH_SCALE = 0.25
#: "Small" particles: this quantile of support / voxel width over the particles in view,
#: so that a few strays do not set the grid of millions. (Weighting them by their area
#: in the image instead left the smallest particles of a 600-particle frame under-sampled:
#: 3.3e-3 RMS against 1.1e-3; where thin slices cost, the budget thickens them.)
SMALL_QUANTILE = 0.05
#: LOD thresholds (voxels) tried, finest first, when cubic voxels are over the budget: a
#: factor sqrt(2) apart, so that a frame a little over the budget at one threshold is not
#: merged at twice it.
LOD_LADDER = tuple(round(2.0 ** (k / 2), 2) for k in range(-4, 9))   # 0.25, 0.35, ... 16
#: Particles an estimate looks at: more are thinned to every k-th (their sums scaled by
#: k), so that a frame of millions is planned in a fraction of its drawing time. The
#: estimate is a sum over particles: a 1/k sample's relative error falls as the square
#: root of its size, far below what the budget's choice between settings can resolve.
ESTIMATE_SAMPLE = 1 << 18


@dataclass(frozen=True)
class Detail:
    """The frame's choice: slice depth over voxel width, LOD threshold (0 = every
    particle) and the estimated particle-slice pairs with them."""

    depth_scale: float
    lod_threshold: float
    estimated_pairs: float
    over_budget: bool = False   # even the coarsest allowed LOD did not fit


def slices_spanned(camera, positions, support_radii, res_y, depth_scale, depth=None):
    """Slice thicknesses each support spans in depth (float), before any grid is fitted:
    its depth extent over the slice thickness there (log-spaced slices are z x step
    thick, so a pinhole's count is ln((z + r) / (z - r)) / step). ``depth``: the centres'
    view depths, where the caller has them."""
    z = camera.to_view(positions)[:, 2] if depth is None else depth
    r = np.asarray(support_radii, np.float64)
    width_per_depth = 2.0 * camera.tan_y / float(res_y) * depth_scale
    if camera.is_ortho:
        return 2.0 * r / width_per_depth
    lo = np.maximum(z - r, camera.near)
    hi = np.maximum(z + r, lo)
    return np.log(hi / lo) / width_per_depth


def estimate_pairs(camera, positions, support_radii, res_y, depth_scale, whole_slices=True):
    """Expected particle-slice pairs: a support L slices deep cuts L slice centres (point
    sampling) and overlaps L + 1 slices (voxel averaging) on average over its phase."""
    span = slices_spanned(camera, positions, support_radii, res_y, depth_scale)
    return float(span.sum() + (len(span) if whole_slices else 0.0))


def needed_depth_scale(camera, depth, support_radii, res_y):
    """The depth scale the small particles in view (view depths, support radii) ask for:
    SLICES_PER_SUPPORT slices across the support at the SMALL_QUANTILE of the supports in
    voxels, in [MIN_DEPTH_SCALE, 1] (never coarser than the paper's cubic voxels)."""
    if len(depth) == 0:
        return 1.0
    width = camera.voxel_width(np.maximum(depth, camera.near), res_y)
    voxels = np.asarray(support_radii, np.float64) / width
    small = float(np.quantile(voxels, SMALL_QUANTILE))
    return float(np.clip(small / SLICES_PER_SUPPORT, MIN_DEPTH_SCALE, 1.0))


@dataclass
class Candidate:
    """One dataset's particles for the budget: the unmerged ones in its own space, its
    camera there, kernel support, footprint, and ``merged(threshold)`` giving (positions,
    support radii) of its LOD selection (None: LOD not allowed for it)."""

    camera: object
    positions: np.ndarray
    support_radii: np.ndarray
    whole_slices: bool
    lod_max: float = 0.0
    merged: Optional[Callable] = None
    _unmerged: Optional[tuple] = field(default=None, repr=False)   # in_view(0), made once

    def in_view(self, threshold=0.0):
        """Fitted camera, view depths and support radii of the particles in view, merged
        at ``threshold`` (up to lod_max) when LOD is allowed, and the number of particles
        each stands for (over ESTIMATE_SAMPLE particles, every k-th is looked at). The
        unmerged ones' are kept: every estimate of the frame starts from them."""
        merge = threshold > 0 and self.merged is not None
        if not merge and self._unmerged is not None:
            return self._unmerged
        positions, radii = self.merged(min(threshold, self.lod_max)) if merge \
            else (self.positions, self.support_radii)
        stride = max(1, -(-len(positions) // ESTIMATE_SAMPLE))
        positions, radii = positions[::stride], radii[::stride]
        view = self.camera.to_view(positions)
        cam, visible = fit_near_far(self.camera, positions, radii, view=view)
        found = cam, view[visible, 2], radii[visible], float(stride)
        if not merge:
            self._unmerged = found
        return found

    def work(self, res_y, threshold=0.0):
        """(slices spanned at cubic voxels, pairs independent of the slices) of the
        particles in view, merged at ``threshold`` when LOD is allowed: the frame's pairs
        at depth scale d are span / d + fixed."""
        cam, depth, radii, each = self.in_view(threshold)
        span = slices_spanned(cam, None, radii, res_y, 1.0, depth=depth)
        return each * float(span.sum()), each * float(len(span) if self.whole_slices else 0)


def _frame_work(candidates, res_y, threshold=0.0):
    work = [c.work(res_y, threshold) for c in candidates]
    return sum(w[0] for w in work), sum(w[1] for w in work)


def choose_detail(candidates, res_y, budget_pairs, depth_scale=0.0):
    """The frame's Detail. ``depth_scale`` > 0 is the user's fixed choice (kept); 0 is
    automatic. ``budget_pairs`` <= 0: no budget (the thinnest needed slices, and every
    dataset merged at its own lod_max as a fixed threshold)."""
    auto = depth_scale <= 0
    if auto:
        views = [c.in_view() for c in candidates]
        depth_scale = min((needed_depth_scale(cam, z, r, res_y) for cam, z, r, _ in views
                           if len(z)), default=1.0)
    if budget_pairs <= 0:
        lod = max((c.lod_max for c in candidates), default=0.0)
        return Detail(depth_scale, lod, float("nan"))
    span, fixed = _frame_work(candidates, res_y)
    if auto and span > 0 and budget_pairs > fixed:
        depth_scale = min(max(depth_scale, span / (budget_pairs - fixed)), 1.0)
    elif auto:
        depth_scale = 1.0
    total = span / depth_scale + fixed
    if total <= budget_pairs:
        return Detail(depth_scale, 0.0, total)
    return _merged_detail(candidates, res_y, budget_pairs, depth_scale, total)


def _merged_detail(candidates, res_y, budget_pairs, depth_scale, total):
    """The smallest LOD threshold (up to each dataset's lod_max) that fits the budget."""
    lod_max = max((c.lod_max for c in candidates if c.merged is not None), default=0.0)
    if lod_max <= 0:
        return Detail(depth_scale, 0.0, total, over_budget=True)
    def pairs_at(threshold):
        span, fixed = _frame_work(candidates, res_y, threshold)
        return span / depth_scale + fixed

    coarsest = pairs_at(lod_max)   # first: a frame far over the budget needs no ladder
    if coarsest > budget_pairs:
        return Detail(depth_scale, lod_max, coarsest, over_budget=True)
    # the pairs fall as the threshold grows: bisect the ladder for the finest that fits
    # (each estimate walks the octree at its threshold, the finer the longer)
    ladder = [t for t in LOD_LADDER if t < lod_max] + [lod_max]
    fits, best = len(ladder) - 1, coarsest
    too_fine = -1
    while fits - too_fine > 1:
        middle = (fits + too_fine + 1) // 2   # (rounded to the coarser: cheaper)
        total = pairs_at(ladder[middle])
        if total <= budget_pairs:
            fits, best = middle, total
        else:
            too_fine = middle
    return Detail(depth_scale, ladder[fits], best)


def frame_detail(layers, camera, grid_res_y):
    """(Detail, per-layer Selections) of a frame of ``layers`` (sph_volume.datasets.Dataset):
    its slice depth and LOD threshold from the first layer's pair_budget and depth_scale,
    with each dataset's LOD selections (made in its own space) kept for its render."""
    frame = layers[0].settings or RenderSettings()
    candidates, selections = [], []
    for layer in layers:
        settings = layer.settings or RenderSettings()
        own = camera_in_dataset(camera, layer.to_world)
        p = layer.particles
        chosen = Selections(p, own, grid_res_y, layer.hierarchy)
        support = get_kernel(settings.kernel).support

        def merged(threshold, chosen=chosen, support=support):
            centres, h = chosen.spheres(threshold)
            return centres, support * h

        candidates.append(Candidate(own, p.positions, support * p.smoothing_length,
                                    settings.footprint != "point", settings.lod_threshold,
                                    merged if settings.lod_threshold > 0 else None))
        selections.append(chosen)
    detail = choose_detail(candidates, grid_res_y, frame.pair_budget, frame.depth_scale)
    return detail, selections
