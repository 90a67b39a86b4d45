"""Vectorised fixed-radius neighbour search for particles whose radii span many decades.

Particles are split into classes of support radius R in [2^c, 2^(c+1)); each class gets a
uniform hash grid whose cell is the largest R in it, so a query point meets all
particles that can reach it in its own cell and the 26 around it. Cells are hashed to int64
(wrapping arithmetic); a looked-up cell must match the occupied cell's true coordinates (or,
if two occupied cells ever share a hash, every candidate's), so a hash collision can never
count a particle twice. No Python loop runs per particle or per query point.
"""
from __future__ import annotations

import numpy as np

_P = np.array([73856093, 19349663, 83492791], dtype=np.int64)
_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)],
                    dtype=np.int64)


def _hash(cells):
    with np.errstate(over="ignore"):
        return (cells * _P).sum(axis=-1)


def _cells(points, origin, cell):
    return np.floor((points - origin) / cell).astype(np.int64)


def pairs_within(centres, radius, points, max_pairs=4_000_000):
    """Yield (point index, centre index, distance) arrays for every |point - centre| < radius.

    Work is chunked so no more than about ``max_pairs`` candidate pairs live at once.
    """
    centres = np.asarray(centres, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(centres),))
    if len(centres) == 0 or len(points) == 0:
        return
    origin = centres.min(axis=0)
    cls = np.floor(np.log2(radius)).astype(np.int64)
    for c in np.unique(cls):
        members = np.flatnonzero(cls == c)
        cell = float(radius[members].max())   # >= every radius in the class
        pcell = _cells(centres[members], origin, cell)
        keys = _hash(pcell)
        order = np.argsort(keys, kind="stable")
        keys, members, pcell = keys[order], members[order], pcell[order]
        # occupied cells: one entry per distinct hash, with its particle range
        ukeys, ustart, ucount = np.unique(keys, return_index=True, return_counts=True)
        ucell = pcell[ustart]
        # two occupied cells sharing a hash: fall back to checking every candidate's cell
        clash = bool(np.any(np.any(pcell != ucell[np.repeat(np.arange(len(ukeys)), ucount)],
                                   axis=1)))
        lo = centres[members].min(axis=0) - cell
        hi = centres[members].max(axis=0) + cell
        near = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
        if len(near) == 0:
            continue
        qcell_all = _cells(points[near], origin, cell)
        r2 = radius[members] ** 2
        per_query = max(1, 27 * len(members) // len(ukeys))
        step = max(1, max_pairs // per_query)
        for s in range(0, len(near), step):
            q = near[s:s + step]
            qpos = points[q]
            qcell = qcell_all[s:s + step]
            for off in _OFFSETS:
                target = qcell + off
                tk = _hash(target)
                u = np.minimum(np.searchsorted(ukeys, tk), len(ukeys) - 1)
                found = ukeys[u] == tk
                if not clash:   # a hash hit on an unoccupied cell is a collision: drop it
                    found &= np.all(ucell[u] == target, axis=1)
                counts = np.where(found, ucount[u], 0)
                total = int(counts.sum())
                if total == 0:
                    continue
                qi = np.repeat(np.arange(len(q)), counts)
                ci = np.repeat(ustart[u] - np.cumsum(counts) + counts, counts) + np.arange(total)
                if clash:
                    same = np.all(pcell[ci] == target[qi], axis=1)
                    qi, ci = qi[same], ci[same]
                diff = qpos[qi] - centres[members[ci]]
                d2 = np.einsum("ij,ij->i", diff, diff)
                hit = d2 < r2[ci]
                yield q[qi[hit]], members[ci[hit]], np.sqrt(d2[hit])


def sph_sum(centres, h, weights, points, kernel):
    """sum_j weights[j, c] W(|p - r_j|, h_j) at each point: shape (P, C), float64."""
    weights = np.asarray(weights, dtype=np.float64)
    squeeze = weights.ndim == 1
    weights = weights.reshape(len(centres), -1) if weights.size else weights.reshape(len(centres), 1)
    h = np.broadcast_to(np.asarray(h, dtype=np.float64), (len(centres),))
    out = np.zeros((len(points), weights.shape[1]))
    for qi, pid, d in pairs_within(centres, kernel.support * h, points):
        w = kernel(d, h[pid])
        for c in range(weights.shape[1]):
            out[:, c] += np.bincount(qi, weights=w * weights[pid, c], minlength=len(points))
    return out[:, 0] if squeeze else out
