"""Per-view level-of-detail selection in a particle Hierarchy (Fraedrich et al. 2010).

The octree is walked top-down, one whole level per step (arrays of node indices, no
per-node Python recursion):

1. culling: a node is dropped when its bound box (which holds the full support of every
   original and merged particle below it) lies entirely outside one of the four side
   planes of the view pyramid (a box for an orthographic camera), or entirely before the
   camera's near or beyond its far plane. A particle outside the frustum whose support
   reaches into it therefore keeps its node, and its node's items are emitted whole.
2. level of detail: with z the nearest depth of the node's bound box (at least
   camera.near), the voxel of the perspective grid there is w(z) = 2 z tan(fov_y/2) / res_y
   wide (camera.voxel_width: the same at every depth for an orthographic camera). The
   node's rep is used when bin_size / w(z) < threshold; otherwise its children are
   visited, and a leaf that is still too coarse emits its original particles.
   threshold = 1 is the paper's rule (merged particles no smaller than a voxel);
   threshold = 0 never uses a rep: the result is the original particles, exactly.

Every node's rep stands for all originals below it exactly once and the selected nodes
are disjoint subtrees, so every original particle that can touch the frustum is
represented by exactly one selected item.

The result is a Selection: item ranges into the hierarchy's arrays (cheap), which become
item indices (``index()``) or the particle arrays to resample as a Particles object
(``particles()``), the type every renderer stage takes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..frustum.camera import side_planes
from ..rows import take_rows
from .hierarchy import _range_index


@dataclass
class Selection:
    """The items of a Hierarchy one view selects (see the module docstring), as item
    ranges, with the selected nodes and the walk's counts."""

    hierarchy: object
    starts: np.ndarray          # item ranges [starts, starts + counts), sorted, coalesced
    counts: np.ndarray
    rep_nodes: np.ndarray       # nodes whose merged rep was taken
    leaf_nodes: np.ndarray      # leaves taken at full resolution
    n_nodes_visited: int        # nodes tested (culled ones included)
    n_nodes_culled: int
    threshold: float
    res_y: int

    @property
    def n_particles(self):
        """Items to resample."""
        return int(self.counts.sum())

    @property
    def n_represented(self):
        """Original particles that the selected items stand for."""
        h = self.hierarchy
        return int((h.orig_end[self.rep_nodes] - h.orig_start[self.rep_nodes]).sum()
                   + (h.orig_end[self.leaf_nodes] - h.orig_start[self.leaf_nodes]).sum())

    @property
    def n_full_resolution(self):
        """Items that are original particles (from leaves at full resolution)."""
        h = self.hierarchy
        return int((h.orig_end[self.leaf_nodes] - h.orig_start[self.leaf_nodes]).sum())

    def index(self):
        """Indices of the selected items in the hierarchy's arrays (originals < n_original)."""
        return _range_index(self.starts, self.counts)

    def particles(self, index=None):
        """The particle arrays to resample, as a Particles object."""
        return self.hierarchy.items(self.index() if index is None else index)

    def spheres(self):
        """(centres (N, 3), smoothing lengths (N,)) of the selected items."""
        return self.hierarchy.spheres(self.index())

    def source_index(self, index=None):
        """For each selected item, its index in the input particles; -1 for merged items."""
        idx = self.index() if index is None else index
        h = self.hierarchy
        out = np.full(len(idx), -1, dtype=np.int64)
        orig = idx < h.n_original
        out[orig] = np.asarray(h.order)[idx[orig]]
        return out

    def counts_report(self):
        """The selection's counts (items, originals represented, nodes) as a dict."""
        return dict(resampled=self.n_particles, represented=self.n_represented,
                    full_resolution=self.n_full_resolution,
                    rep_nodes=len(self.rep_nodes), leaf_nodes=len(self.leaf_nodes),
                    nodes_visited=self.n_nodes_visited, nodes_culled=self.n_nodes_culled)


def frustum_planes(camera):
    """World-space side planes: outward unit normals (4, 3) and offsets (4,), a point p
    being inside where n . (p - eye) <= offset (camera.side_planes, turned to world axes)."""
    normals, offsets = side_planes(camera)
    rot = camera.rotation
    return normals @ np.stack([rot[:, 0], rot[:, 1], -rot[:, 2]]), offsets


def _cull_and_depth(camera, planes, lo, hi):
    """(visible mask, nearest depth) of boxes [lo, hi] (M, 3)."""
    c = 0.5 * (lo + hi) - camera.position
    e = 0.5 * (hi - lo)
    fwd = -camera.rotation[:, 2]
    dc = c @ fwd
    de = e @ np.abs(fwd)
    zmin, zmax = dc - de, dc + de
    visible = (zmax > camera.near) & (zmin < camera.far)
    normals, offsets = planes
    dist = c @ normals.T - e @ np.abs(normals).T - offsets   # smallest over the box
    visible &= np.all(dist < 0.0, axis=1)
    return visible, zmin


def select(hierarchy, camera, res_y, threshold=1.0):
    """Items of ``hierarchy`` to resample for ``camera`` and a grid res_y voxels high.

    threshold: largest bin size, in voxels of the perspective grid at the node's nearest
    depth, at which a node's merged rep is used (1 = the paper's rule; 0 = full
    resolution, the original particles exactly; larger = fewer, coarser particles).
    Returns a Selection."""
    h = hierarchy
    threshold = float(threshold)
    planes = frustum_planes(camera)
    # the rep is used when bin < threshold * w(z_near), w = camera.voxel_width
    bins = h.bin_size(np.arange(h.depth + 1))
    child_start, child_count = np.asarray(h.child_start), np.asarray(h.child_count)
    bound_lo, bound_hi, level = h.bound_lo, h.bound_hi, h.level
    frontier = np.zeros(1, dtype=np.int64)
    reps, leaves = [], []
    visited = culled = 0
    while len(frontier):
        visited += len(frontier)
        vis, zmin = _cull_and_depth(camera, planes, take_rows(bound_lo, frontier),
                                     take_rows(bound_hi, frontier))
        culled += int(len(frontier) - vis.sum())
        frontier, zmin = frontier[vis], zmin[vis]
        if threshold > 0.0:
            z = np.maximum(zmin, camera.near)
            use = bins[level[frontier]] < threshold * camera.voxel_width(z, res_y)
            reps.append(frontier[use])
            frontier = frontier[~use]
        cc = child_count[frontier]
        leaf = cc == 0
        leaves.append(frontier[leaf])
        frontier = _range_index(child_start[frontier[~leaf]], cc[~leaf])
    rep_nodes = np.concatenate(reps) if reps else np.zeros(0, dtype=np.int64)
    leaf_nodes = np.concatenate(leaves) if leaves else np.zeros(0, dtype=np.int64)
    starts = np.concatenate([h.rep_start[rep_nodes], h.orig_start[leaf_nodes]])
    ends = np.concatenate([h.rep_end[rep_nodes], h.orig_end[leaf_nodes]])
    order = np.argsort(starts)
    starts, ends = starts[order], ends[order]
    if len(starts):   # coalesce touching ranges
        new = np.ones(len(starts), bool)
        new[1:] = starts[1:] != ends[:-1]
        first = np.flatnonzero(new)
        last = np.append(first[1:], len(starts)) - 1
        starts, ends = starts[first], ends[last]
    return Selection(h, starts.astype(np.int64), (ends - starts).astype(np.int64), rep_nodes,
                     leaf_nodes, visited, culled, threshold, int(res_y))


class Selections:
    """One dataset's LOD selections for one view, by threshold, each made once: the
    frame's work budget (sph_volume.plan.frame_budget) tries several and the render takes one.
    The hierarchy is built only when a threshold above 0 is asked for: ``hierarchy`` is
    a Hierarchy, a function that loads one (a cache), or None (built here)."""

    def __init__(self, particles, camera, res_y, hierarchy=None):
        self.particles, self.camera, self.res_y = particles, camera, int(res_y)
        self._hierarchy, self._made = hierarchy, {}

    def selection(self, threshold):
        """The Selection at ``threshold`` (> 0) voxels, made once."""
        threshold = float(threshold)
        if threshold not in self._made:
            if self._hierarchy is None:
                from .hierarchy import build
                self._hierarchy = build(self.particles)
            elif callable(self._hierarchy):
                self._hierarchy = self._hierarchy()
            self._made[threshold] = select(self._hierarchy, self.camera, self.res_y, threshold)
        return self._made[threshold]

    def spheres(self, threshold):
        """(centres, smoothing lengths) of the items at ``threshold``: what the budget's
        estimate needs, without gathering every field."""
        if threshold <= 0 or len(self.particles) == 0:
            return self.particles.positions, self.particles.smoothing_length
        return self.selection(threshold).spheres()

    def at(self, threshold):
        """(Particles to resample, selection counts) at ``threshold`` voxels; threshold 0
        (or no particles) gives the particles themselves."""
        if threshold <= 0 or len(self.particles) == 0:
            n = len(self.particles)
            return self.particles, {"resampled": n, "represented": n, "threshold": 0.0}
        selection = self.selection(threshold)
        return selection.particles(), dict(selection.counts_report(), threshold=float(threshold))
