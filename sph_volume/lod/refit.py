"""Refit a particle Hierarchy to the next time step instead of building it again.

When particle ids persist between steps (SPlisHSPlasH, Phantom, GADGET and SWIFT all carry
them, or keep the order), the octree of step k can serve step k + 1: the same nodes, the
same items, and every rep merges the *same* members as before, recomputed from their new
positions and attributes bottom-up. What a refit skips is all of the build's sorting:
Morton keys, the sort, the top-down node split, the bin grouping.

What stays exact: a rep is computed from its members with the build's own merging rule
(hierarchy.py's module docstring), so each rep's mass, SPH volume m / rho and field
integrals are the sums over its members, and a selection still represents every original
exactly once. Bounds are recomputed from the new items as the build computes them, so
culling stays conservative. What degrades: members that drift apart stay merged, and the
merge decisions (which items count as smaller than their bin) are the old step's. A
refit of an unchanged step is bit for bit the build (tests/sph_volume/lod/test_hierarchy_refit.py).
Rebuild when particles have moved far relative to the bins (``drift`` measures it), and
always when the set of ids changes.

It needs the previous build's membership (``build(..., keep_membership=True)``), which a
refit keeps for the next one.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .hierarchy import _F, _H, _M, _NM, _RHO, _X, Hierarchy, merge_groups


def new_order(previous_order, previous_ids, ids):
    """Index in the new input of each previous original (in the previous Morton order).

    Raises ValueError when the two steps do not hold the same set of ids."""
    previous_ids = np.asarray(previous_ids)
    ids = np.asarray(ids)
    if len(ids) != len(previous_ids):
        raise ValueError(f"{len(previous_ids)} particles before, {len(ids)} now: rebuild")
    sorter = np.argsort(ids, kind="stable")
    ranked = ids[sorter]
    if len(ids) > 1 and not np.all(ranked[1:] != ranked[:-1]):
        raise ValueError("particle ids are not unique: cannot follow particles")
    pos = np.minimum(np.searchsorted(ranked, previous_ids), len(ids) - 1)
    found = sorter[pos]
    if not np.array_equal(ids[found], previous_ids):
        raise ValueError("the particle ids differ from the previous step's: rebuild")
    return found[np.asarray(previous_order)]


def _gather_originals(particles, order, field_names, ncol):
    n = len(order)
    rec = np.empty((n, ncol))
    rec[:, _X] = particles.positions[order]
    rec[:, _H] = particles.smoothing_length[order]
    rec[:, _M] = particles.mass[order]
    rec[:, _RHO] = particles.density[order]
    rec[:, _NM] = 1.0
    for i, name in enumerate(field_names):
        rec[:, _F + i] = particles.fields[name][order]
    return rec


def _merge_groups(r, lv, support, hfact, weighting):
    """Rows merged per group of a plan level, with hierarchy.merge_groups, the build's own
    (so that an unchanged step refits to the very bits of the build)."""
    m_s = r[:, _M]
    return merge_groups(r, lv["gstart"], lv["gsize"], m_s, m_s / r[:, _RHO], weighting, hfact,
                        lv["b"], support)


def _node_boxes(x, rad, offsets):
    """Per run of rows starting at ``offsets``: (box of the centres widened by the largest
    support radius), as the build computes node bounds."""
    rmax = np.maximum.reduceat(rad, offsets)
    return (np.minimum.reduceat(x, offsets, axis=0) - rmax[:, None],
            np.maximum.reduceat(x, offsets, axis=0) + rmax[:, None])


class RefitPlan:
    """What a refit does on one octree, worked out once and reused for every step of a
    chain (the chain shares the octree): per level, the rows that merge into each rep and
    the reps that were passed up whole. The decisions are those of the build."""

    def __init__(self, h: Hierarchy):
        if h.feeds is None:
            raise ValueError("the previous hierarchy has no membership: build it with "
                             "keep_membership=True")
        self.feeds = h.feeds
        support = float(h.settings.support)
        by_target = np.argsort(h.feeds, kind="stable")     # runs: cheap for timsort
        by_target = by_target[h.feeds[by_target] >= 0]
        targets = h.feeds[by_target]
        ls = h.level_start
        self.levels = []
        for d in range(h.depth, -1, -1):
            nodes = slice(ls[d], ls[d + 1])
            t0, t1 = int(h.rep_start[nodes][0]), int(h.rep_end[nodes][-1])
            a, z = np.searchsorted(targets, [t0, t1])
            rows, tg = by_target[a:z], targets[a:z]
            first = np.r_[True, tg[1:] != tg[:-1]]
            gstart = np.flatnonzero(first)
            gsize = np.diff(np.append(gstart, len(rows)))
            b = h.size / 2.0 ** (d + h.settings.bin_level)
            # an item as large as its bin was passed up whole by the build
            whole = (gsize == 1) & (support * h.records[rows[gstart], _H] >= b)
            merged = np.repeat(~whole, gsize)
            self.levels.append(dict(
                b=b, whole_src=rows[gstart[whole]], whole_dst=tg[gstart[whole]],
                rows=rows[merged], dst=tg[gstart[~whole]],
                gstart=np.flatnonzero(first[merged]), gsize=gsize[~whole]))


_plan_cache = [None]     # the plan of the last octree refit (a chain refits one octree)


def plan_for(h: Hierarchy) -> RefitPlan:
    """The RefitPlan of ``h``'s octree: the last one made, while it is for the same octree
    (the same ``feeds`` array), else a new one that replaces it."""
    plan = _plan_cache[0]
    if plan is None or plan.feeds is not h.feeds:
        plan = _plan_cache[0] = RefitPlan(h)
    return plan


def refit(previous: Hierarchy, particles, previous_ids, ids, plan=None) -> Hierarchy:
    """The hierarchy of ``particles`` (the next step) on ``previous``'s octree.

    ``previous_ids[i]`` is the id of input particle i of the previous step and ``ids`` the
    ids of ``particles``; the two must hold the same set of ids (else ValueError).
    ``plan``: a RefitPlan of this octree (by default made once and kept)."""
    plan = plan or plan_for(previous)
    if tuple(particles.fields) != tuple(previous.field_names):
        raise ValueError(f"fields {tuple(particles.fields)} differ from the previous step's "
                         f"{previous.field_names}: rebuild")
    st = previous.settings
    support = float(st.support)
    n = previous.n_original
    order = new_order(previous.order, previous_ids, ids)
    records = np.empty_like(previous.records)
    records[:n] = _gather_originals(particles, order, previous.field_names,
                                    records.shape[1])
    for lv in plan.levels:          # deepest first: a level's feeders are refit already
        whole = records[lv["whole_src"]]
        whole[:, _H] = np.maximum(whole[:, _H], lv["b"] / support)   # (a no-op as built)
        records[lv["whole_dst"]] = whole
        if len(lv["dst"]):
            records[lv["dst"]] = _merge_groups(records[lv["rows"]], lv, support,
                                               previous.hfact, st.field_weighting)
    bound_lo, bound_hi = _bounds(previous, records, support)
    return replace(previous, records=records, order=order, bound_lo=bound_lo,
                   bound_hi=bound_hi, source=particles.source,
                   attributes=dict(particles.attributes))


def _bounds(h, records, support):
    """Node bounds of the refit items, bottom-up, as hierarchy.build computes them."""
    k = h.n_nodes
    lo = np.empty((k, 3))
    hi = np.empty((k, 3))
    x, rad = records[:, _X], support * records[:, _H]
    # the reps: one run of rows per node, the nodes of a level in row order
    ls = h.level_start
    for d in range(h.depth + 1):
        nodes = np.arange(ls[d], ls[d + 1])
        r0, r1 = h.rep_start[nodes[0]], h.rep_end[nodes[-1]]
        lo[nodes], hi[nodes] = _node_boxes(x[r0:r1], rad[r0:r1], h.rep_start[nodes] - r0)
    # a leaf's originals: the leaves' ranges, in Morton order, tile the originals
    leaves = np.flatnonzero(h.child_count == 0)
    leaves = leaves[np.argsort(h.orig_start[leaves])]
    olo, ohi = _node_boxes(x[:h.n_original], rad[:h.n_original], h.orig_start[leaves])
    lo[leaves] = np.minimum(lo[leaves], olo)
    hi[leaves] = np.maximum(hi[leaves], ohi)
    # children folded into parents, deepest level first
    for d in range(h.depth - 1, -1, -1):
        nodes = np.arange(ls[d], ls[d + 1])
        inner = nodes[h.child_count[nodes] > 0]
        if len(inner) == 0:
            continue
        c0 = ls[d + 1]
        off = h.child_start[inner] - c0
        lo[inner] = np.minimum(lo[inner], np.minimum.reduceat(lo[c0:ls[d + 2]], off, axis=0))
        hi[inner] = np.maximum(hi[inner], np.maximum.reduceat(hi[c0:ls[d + 2]], off, axis=0))
    return lo, hi


def drift(previous: Hierarchy, refitted: Hierarchy):
    """How far the refit's leaves have spread: the median, over leaves, of the ratio of
    the leaf's bound box volume now to before (1 = as compact as when built). A cheap
    signal for when to build afresh. Both must share one octree (``refitted`` a refit of
    ``previous``, or of a refit of it)."""
    if not np.array_equal(previous.child_count, refitted.child_count):
        raise ValueError("drift compares two fits of one octree")
    leaves = np.flatnonzero(previous.child_count == 0)
    before = np.prod(previous.bound_hi[leaves] - previous.bound_lo[leaves], axis=1)
    now = np.prod(refitted.bound_hi[leaves] - refitted.bound_lo[leaves], axis=1)
    ok = before > 0
    return float(np.median(now[ok] / before[ok])) if ok.any() else 1.0
