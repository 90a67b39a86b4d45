"""Vectorised fixed-radius neighbour search for particles whose radii span many decades.

Particles are split into classes of support radius R in [2^c, 2^(c+1)); each class gets a
uniform hash grid whose cell is the largest R in it, so a query point meets all
particles that can reach it in its own cell and the 26 around it (whichever of the two sets
is smaller is the one hashed). Cells are hashed to int64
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


class _CellIndex:
    """Points hashed into a uniform grid of cubic cells, sorted by hash, one entry per cell."""

    def __init__(self, pos, origin, cell):
        self.origin, self.cell = origin, cell
        cells = _cells(pos, origin, cell)
        keys = _hash(cells)
        self.order = np.argsort(keys, kind="stable")
        keys, cells = keys[self.order], cells[self.order]
        self.ukeys, self.ustart, self.ucount = np.unique(keys, return_index=True,
                                                         return_counts=True)
        self.ucell = cells[self.ustart]
        self.cells = cells
        # two occupied cells sharing a hash: then every candidate's own cell is checked
        owner = np.repeat(np.arange(len(self.ukeys)), self.ucount)
        self.clash = bool(np.any(cells != self.ucell[owner]))

    def mean_occupancy(self):
        return len(self.order) / len(self.ukeys)

    def candidates(self, lookup_cells):
        """(lookup index, indexed point index) for every indexed point in the 27 cells
        around each lookup cell."""
        for off in _OFFSETS:
            target = lookup_cells + off
            tk = _hash(target)
            u = np.minimum(np.searchsorted(self.ukeys, tk), len(self.ukeys) - 1)
            found = self.ukeys[u] == tk
            if not self.clash:   # a hash hit on an unoccupied cell is a collision: drop it
                found &= np.all(self.ucell[u] == target, axis=1)
            counts = np.where(found, self.ucount[u], 0)
            total = int(counts.sum())
            if total == 0:
                continue
            li = np.repeat(np.arange(len(lookup_cells)), counts)
            si = np.repeat(self.ustart[u] - np.cumsum(counts) + counts, counts) + np.arange(total)
            if self.clash:
                same = np.all(self.cells[si] == target[li], axis=1)
                li, si = li[same], si[same]
            yield li, self.order[si]


def pairs_within(centres, radius, points, max_pairs=4_000_000):
    """Yield (point index, centre index, distance) arrays for every |point - centre| < radius.

    Per radius class the smaller side is hashed and the other side looks up its 27 cells,
    so a fine grid of query points around few particles costs what the particles need.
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
        lo = centres[members].min(axis=0) - cell
        hi = centres[members].max(axis=0) + cell
        near = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
        if len(near) == 0:
            continue
        hash_points = len(near) > len(members)
        if hash_points:
            index, lookup_pos = _CellIndex(points[near], origin, cell), centres[members]
        else:
            index, lookup_pos = _CellIndex(centres[members], origin, cell), points[near]
        lookup_cells = _cells(lookup_pos, origin, cell)
        step = max(1, int(max_pairs // (27 * index.mean_occupancy())))
        for s in range(0, len(lookup_pos), step):
            for li, si in index.candidates(lookup_cells[s:s + step]):
                li = li + s
                qi, ci = (near[si], members[li]) if hash_points else (near[li], members[si])
                diff = points[qi] - centres[ci]
                d2 = np.einsum("ij,ij->i", diff, diff)
                hit = d2 < radius[ci] ** 2
                yield qi[hit], ci[hit], np.sqrt(d2[hit])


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
