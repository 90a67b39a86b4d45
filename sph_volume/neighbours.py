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
    weights = (weights.reshape(len(centres), -1) if weights.size
               else weights.reshape(len(centres), 1))
    h = np.broadcast_to(np.asarray(h, dtype=np.float64), (len(centres),))
    out = np.zeros((len(points), weights.shape[1]))
    for qi, pid, d in pairs_within(centres, kernel.support * h, points):
        w = kernel(d, h[pid])
        for c in range(weights.shape[1]):
            out[:, c] += np.bincount(qi, weights=w * weights[pid, c], minlength=len(points))
    return out[:, 0] if squeeze else out


# -- k nearest neighbours -----------------------------------------------------------------

def knn_distances(points, k):
    """(N, k) distances from each point to its k nearest *other* points, ascending.

    pykdtree's k-d tree where installed (bundled with the extension): its cost follows the
    points, not their bounding box, so one particle a million units away costs nothing.
    Else a NumPy search over hashed cells that grows each point's radius until it holds k
    neighbours (also independent of the bounding box, only slower).
    """
    x = np.ascontiguousarray(points, dtype=np.float64)
    n = len(x)
    k = int(k)
    if not 1 <= k < n:
        raise ValueError(f"need 1 <= k < number of points ({n}), got k = {k}")
    return _kdtree_query(x, x, k + 1)[:, 1:]


def _kdtree_query(data, queries, k):
    """(len(queries), k) distances from each query to its k nearest data points (a query
    that is itself a data point finds itself first, at distance 0)."""
    data = np.ascontiguousarray(data, dtype=np.float64)
    queries = np.ascontiguousarray(queries, dtype=np.float64)
    try:
        from pykdtree.kdtree import KDTree
    except ImportError:
        return _knn_numpy(data, queries, k)
    # few queries against many points (the radius estimate's sample): the build is the
    # cost, and leaves of 128 halve it (same distances; pykdtree's default is 16)
    leaf = 128 if 16 * len(queries) < len(data) else 16
    d, _ = KDTree(data, leafsize=leaf).query(queries, k=k)
    return np.asarray(d, dtype=np.float64).reshape(len(queries), k)


def _start_radius(x, k):
    """A radius that holds about k points in the bulk: from the box of the central 50% of
    the points on each axis (quantiles, so outliers do not inflate it), divided by 4 so
    dense regions are resolved before any candidate list grows large."""
    q1, q3 = np.percentile(x, [25, 75], axis=0)
    extent = q3 - q1
    scale = max(float(extent.max()), 1e-300)
    vol = float(np.prod(np.maximum(extent, 1e-6 * scale)))
    return 0.25 * (3.0 * vol * (k + 1) / (4.0 * np.pi * 0.125 * len(x))) ** (1.0 / 3.0)


def knn_distances_numpy(x, k):
    """NumPy-only :func:`knn_distances` (the fallback without pykdtree)."""
    return _knn_numpy(x, x, k + 1)[:, 1:]


def _knn_numpy(x, queries, k, max_rounds=200):
    """NumPy-only :func:`_kdtree_query`: each round finds, for the queries still without k
    data points, every data point within r (hashed cells of size r, so empty space costs
    nothing), then doubles r for those still short."""
    n = len(x)
    out = np.full((len(queries), k), np.nan)
    todo = np.arange(len(queries))
    r = _start_radius(x, k)
    for _ in range(max_rounds):
        qs, ds = [], []
        for qi, _, d in pairs_within(x, np.full(n, r), queries[todo]):
            qs.append(qi)
            ds.append(d)
        q = np.concatenate(qs) if qs else np.zeros(0, np.int64)
        d = np.concatenate(ds) if ds else np.zeros(0)
        counts = np.bincount(q, minlength=len(todo))
        ok = counts >= k
        if ok.any():
            order = np.lexsort((d, q))
            q, d = q[order], d[order]
            start = np.concatenate([[0], np.cumsum(counts)[:-1]])
            sel = np.flatnonzero(ok)
            out[todo[sel]] = d[start[sel][:, None] + np.arange(k)]
        todo = todo[~ok]
        if len(todo) == 0:
            return out
        r *= 2.0
    raise ValueError("k-nearest-neighbour search did not converge (coordinates spanning "
                     "more than 2^200?)")
