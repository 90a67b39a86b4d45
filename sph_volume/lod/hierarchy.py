"""Multi-resolution particle hierarchy (Fraedrich, Auer, Westermann 2010, section 4).

An octree over the particles. Every node splits its cube into (2^n)^3 bins (n =
``HierarchySettings.bin_level``), so the bins of a node at level d are exactly the octree
cells of level d + n. Every node, leaves included, holds a *representation* ("rep") of all
the original particles below it, built bottom-up from its children's reps (a leaf: from its
own originals):

* an item whose support radius R = 2h is smaller than the bin size b is merged with the
  other such items of its bin; an item with R >= b passes up unchanged;
* a merged particle keeps everything an SPH sum integrates (see "Merging rule").

Leaves additionally hold their original particles (full resolution); lod.select picks per
view, node by node, either a node's rep or its children (originals at a leaf).

Merging rule (a bin's small items j -> one particle)
----------------------------------------------------
mass      m   = sum m_j                                  (mass conserved exactly)
volume    V   = sum V_j,  V_j = m_j / rho_j              (SPH volume element conserved)
density   rho = m / V     (= the volume-weighted mean of rho_j, so density obeys the same
                           rule as every other field)
position  x   = sum m_j x_j / m                          (centre of mass; volume-weighted
                                                          centre if m = 0)
fields    A   = sum A_j V_j / V   (field_weighting="volume", the default)
              = sum A_j m_j / m   (field_weighting="mass")
h         h   = eta V^(1/3), eta = HierarchySettings.hfact, by default estimated from the
                input as the geometric mean of h_j / V_j^(1/3) (a bin holding one small item
                keeps its h). This is the h that gives volume V with the data's own
                h-volume relation (Phantom's hfact: rho = m (hfact/h)^3 <=> h = hfact V^(1/3)),
                so merged particles have about as many neighbours as the input had. The
                sphere of volume V would give R = (3V / 4 pi)^(1/3) = 0.62 V^(1/3), i.e.
                h = 0.31 V^(1/3): about one neighbour instead of ~50, a field of separate
                blobs.
growth    if 2h < b after that, h = b / 2 (the support is grown to the bin size). m and rho
          (hence V) are kept, so mass, volume and the integral of every field are still
          conserved; what changes is the *rendered* density field sum m_j W(r, h_j): the
          same mass is spread over a larger sphere, so its peak drops by (h_old/h_new)^3 and
          the particle's rho attribute is no longer the "kernel density" m (eta/h)^3 (it is
          larger by (h/(eta V^(1/3)))^3). That is the point of the rule: a particle must not
          fall between the voxels of the coarse level.

Why volume weighting for fields: the SPH field is A(r) = sum_j A_j V_j W(r - r_j, h_j)
and W integrates to 1, so  integral A dr = sum_j A_j V_j.  A_merged V_merged = sum A_j V_j
keeps that integral (and the Shepard weight channel sum V_j W) exactly, for the merged
particle's own value as well as for the rendered field. The paper's "averaged according to
the particles' mass contribution" is this rule when the "mass contribution" is read as the
SPH weight m_j / rho_j; it is the plain mass-weighted mean (sum A_j m_j / m) when the merged
particles have the same density, which is nearly so for the neighbours a bin holds. The
plain mass-weighted mean (which keeps sum A_j m_j, the mass-weighted average of A over the
particles) is available as field_weighting="mass"; then the field integral is not exact.

Storage
-------
All items live in one (N + R, 7 + F) float64 array ``records``, one row per item
(x y z h m rho n_members fields...; ``positions``, ``mass``, ... are views of its columns):
first the N originals in Morton order (``order[i]`` = index in the input), then the reps,
level by level from the deepest up (the order they are built in, written in place), each
node's rep contiguous, the nodes of a level in node order. Nodes are stored level by
level (root = 0), children of a node contiguous. Everything is plain NumPy arrays, saved
and memory-mapped by hierarchy_cache.py.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

from ..particles import Particles
from ..rows import take_rows

#: Bits per axis of the Morton keys (3 x 21 = 63 bits in a uint64).
MORTON_BITS = 21
_CHUNK = 1 << 20            # items per step of the level loop (node-aligned)
_RESERVE = (2.6, 1.6)       # item rows reserved per original (tried in turn); grown if short
#: Bump when the layout or the merging rule changes: old caches are then rebuilt.
FORMAT_VERSION = 1

_U = np.uint64
# columns of the item records: x y z h m rho n_members fields...
_X, _H, _M, _RHO, _NM, _F = slice(0, 3), 3, 4, 5, 6, 7


@dataclass(frozen=True)
class HierarchySettings:
    """Build settings; every field is part of the cache key."""

    bin_level: int = 2            # n: each node has (2^n)^3 bins
    max_leaf_size: int = 256      # a node with more particles is split (unless max depth)
    max_depth: int = 19           # deepest node level (capped at MORTON_BITS - bin_level)
    hfact: Optional[float] = None  # eta in h = eta V^(1/3); None: estimated from the input
    field_weighting: str = "volume"  # "volume" (field integrals exact) or "mass"
    support: float = 2.0          # support radius in units of h (2: the kernels here)

    def __post_init__(self):
        if not 0 <= self.bin_level <= 6:
            raise ValueError(f"bin_level must be in 0..6, got {self.bin_level}")
        if self.max_leaf_size < 1:
            raise ValueError("max_leaf_size must be >= 1")
        if self.field_weighting not in ("volume", "mass"):
            raise ValueError(f"field_weighting must be 'volume' or 'mass', "
                             f"got {self.field_weighting!r}")

    @property
    def depth_limit(self):
        """The deepest node level a build may reach: max_depth, capped at
        MORTON_BITS - bin_level."""
        return int(min(self.max_depth, MORTON_BITS - self.bin_level))

    def as_dict(self):
        """The settings as a dict with the FORMAT_VERSION added (the cache key's part)."""
        d = asdict(self)
        d["format_version"] = FORMAT_VERSION
        return d


# -- Morton keys -------------------------------------------------------------------------
_SPREAD = ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
           (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249))


def _spread3(v):
    """The low 21 bits of v (uint64) moved to every third bit (in place on a copy)."""
    v = v.astype(_U)
    v &= _U(0x1FFFFF)
    t = np.empty_like(v)
    for shift, mask in _SPREAD:
        np.left_shift(v, _U(shift), out=t)
        v |= t
        v &= _U(mask)
    return v


def quantise(positions, lo, size):
    """Integer cell (0 .. 2^21-1 per axis) of each position in the root cube."""
    scale = float(1 << MORTON_BITS) / size
    q = positions - lo
    q *= scale
    np.maximum(q, 0.0, out=q)
    np.minimum(q, float((1 << MORTON_BITS) - 1), out=q)
    return q.astype(np.int64)          # truncation = floor, q >= 0


def morton_keys(q):
    """63-bit Morton keys of integer cells q (N, 3); x is the most significant axis."""
    k = _spread3(q[:, 0])
    k <<= _U(1)
    k |= _spread3(q[:, 1])
    k <<= _U(1)
    k |= _spread3(q[:, 2])
    return k


def _bit_length(x):
    """Exact bit length of uint64 values (0 for 0), via frexp of two exact 32-bit halves."""
    hi = (x >> _U(32)).astype(np.float64)
    lo = (x & _U(0xFFFFFFFF)).astype(np.float64)
    return np.where(hi > 0, 32 + np.frexp(hi)[1], np.frexp(lo)[1]).astype(np.int64)


def common_levels(keys):
    """For sorted keys, the number of octree levels keys[i-1] and keys[i] share (i >= 1)."""
    x = keys[1:] ^ keys[:-1]
    return np.where(x == 0, MORTON_BITS, (3 * MORTON_BITS - _bit_length(x)) // 3)


def _range_index(starts, counts):
    """Concatenation of arange(s, s + c) for every (s, c), without a Python loop."""
    counts = np.asarray(counts, dtype=np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.cumsum(counts) - counts
    return np.repeat(np.asarray(starts, dtype=np.int64) - offsets, counts) + np.arange(total)


# -- the hierarchy -----------------------------------------------------------------------
@dataclass
class Hierarchy:
    """The octree and every item (originals, then reps). See the module docstring."""

    settings: HierarchySettings
    lo: np.ndarray                 # (3,) corner of the root cube
    size: float                    # edge of the root cube
    hfact: float                   # eta actually used
    n_original: int
    field_names: tuple
    # items (N originals in Morton order, then reps), one row each:
    # x y z h m rho n_members field_0 ... field_{F-1}; see the views positions ... below
    records: np.ndarray            # (N + R, 7 + F) float64
    order: np.ndarray              # (N,) input index of original i
    # nodes, level by level
    level: np.ndarray              # (K,) int8
    parent: np.ndarray             # (K,) int64, -1 at the root
    child_start: np.ndarray        # (K,) first child (global node index)
    child_count: np.ndarray        # (K,) 0 for a leaf
    orig_start: np.ndarray         # (K,) originals of the subtree: [orig_start, orig_end)
    orig_end: np.ndarray
    rep_start: np.ndarray          # (K,) the node's rep: items [rep_start, rep_end)
    rep_end: np.ndarray
    bound_lo: np.ndarray           # (K, 3) box holding the support of everything below
    bound_hi: np.ndarray
    level_start: np.ndarray        # (D + 2,) nodes of level d: [level_start[d], level_start[d+1])
    feeds: Optional[np.ndarray] = None  # (N + R,) item -> rep item it is part of (-1 at root)
    source: Optional[str] = None
    attributes: Optional[dict] = None

    # -- views of the item records -------------------------------------------------------
    @property
    def positions(self):
        """(N + R, 3) positions of every item."""
        return self.records[:, _X]

    @property
    def smoothing_length(self):
        """(N + R,) smoothing lengths of every item."""
        return self.records[:, _H]

    @property
    def mass(self):
        """(N + R,) masses of every item."""
        return self.records[:, _M]

    @property
    def density(self):
        """(N + R,) densities of every item."""
        return self.records[:, _RHO]

    @property
    def n_members(self):
        """Originals each item stands for (1 for an original)."""
        return self.records[:, _NM].astype(np.int64)

    @property
    def fields(self):
        """(N + R, F): column i is field_names[i]."""
        return self.records[:, _F:]

    # -- derived ------------------------------------------------------------------------
    @property
    def n_items(self):
        """Number of items: originals plus reps."""
        return self.records.shape[0]

    @property
    def n_nodes(self):
        """Number of octree nodes."""
        return self.level.shape[0]

    @property
    def depth(self):
        """The deepest node level (0: the root alone)."""
        return len(self.level_start) - 2

    def bin_size(self, level):
        """Edge of a bin of a node at ``level`` (the merging scale of its rep)."""
        return self.size / 2.0 ** (np.asarray(level, dtype=np.float64) + self.settings.bin_level)

    def is_leaf(self):
        """(K,) bool: True for the nodes without children."""
        return self.child_count == 0

    def items(self, index):
        """Particles holding the items ``index`` (original and/or merged)."""
        index = np.asarray(index)
        m = len(index)
        pos = np.empty((m, 3))
        cols = [np.empty(m) for _ in range(3 + len(self.field_names))]
        which = [_H, _M, _RHO] + [_F + i for i in range(len(self.field_names))]
        for c, rec in self._record_chunks(index):
            pos[c:c + len(rec)] = rec[:, _X]
            for out, j in zip(cols, which):
                out[c:c + len(rec)] = rec[:, j]
        fields = dict(zip(self.field_names, cols[3:]))
        return Particles(pos, cols[0], cols[1], cols[2], fields,
                         source=self.source, attributes=dict(self.attributes or {}))

    def spheres(self, index):
        """(centres, smoothing lengths) of the items ``index``: two columns of ``items``."""
        index = np.asarray(index)
        centres, h = np.empty((len(index), 3)), np.empty(len(index))
        for c, rec in self._record_chunks(index):
            centres[c:c + len(rec)] = rec[:, _X]
            h[c:c + len(rec)] = rec[:, _H]
        return centres, h

    def _record_chunks(self, index, step=1 << 18):
        """(start, records of index[start:start + step]) in turn: row gathers in chunks
        small enough for malloc to recycle."""
        for c in range(0, len(index), step):
            yield c, take_rows(self.records, index[c:c + step])

    def originals(self):
        """All original particles, in Morton order (``order`` maps back to the input)."""
        return self.items(np.arange(self.n_original))

    def level_cut(self, level):
        """Item indices of the cut at ``level``: the reps of its nodes plus the originals of
        the leaves above it; every original is represented exactly once."""
        lv = np.asarray(self.level)
        rep_nodes = np.flatnonzero(lv == level)
        leaf_nodes = np.flatnonzero((lv < level) & (np.asarray(self.child_count) == 0))
        return np.concatenate([
            _range_index(self.orig_start[leaf_nodes],
                         self.orig_end[leaf_nodes] - self.orig_start[leaf_nodes]),
            _range_index(self.rep_start[rep_nodes],
                         self.rep_end[rep_nodes] - self.rep_start[rep_nodes])])

    def arrays(self):
        """Name -> array of everything stored (for hierarchy_cache)."""
        out = {k: getattr(self, k) for k in _ARRAYS}
        if self.feeds is not None:
            out["feeds"] = self.feeds
        return out


_ARRAYS = ("lo", "records",
           "order", "level", "parent", "child_start", "child_count", "orig_start", "orig_end",
           "rep_start", "rep_end", "bound_lo", "bound_hi", "level_start")


def estimate_hfact(particles, max_sample=1_000_000):
    """Geometric mean of h / V^(1/3) over particles with V > 0 (1.2 when there are none);
    from an evenly strided sample of at most ``max_sample`` particles."""
    step = max(1, len(particles) // max_sample)
    m, rho = particles.mass[::step], particles.density[::step]
    h = particles.smoothing_length[::step]
    v = m / rho
    ok = v > 0
    if not ok.any():
        return 1.2
    return float(np.exp(np.mean(np.log(h[ok]) - np.log(v[ok]) / 3.0)))


def _build_tree(keys, max_leaf, depth_limit):
    """Top-down node ranges over Morton-sorted keys, level by level.

    Returns per-level lists of (start, end, parent index within the previous level)."""
    n = len(keys)
    lcp = common_levels(keys) if n > 1 else np.zeros(0, dtype=np.int64)
    # boundaries grouped by the level at which they split (radix sort of small ints)
    by_level = np.argsort(lcp.astype(np.uint8), kind="stable")
    group_end = np.cumsum(np.bincount(lcp, minlength=MORTON_BITS + 1))
    starts, ends, parents = [np.array([0])], [np.array([n])], [np.array([-1])]
    d = 0
    while True:
        s, e = starts[-1], ends[-1]
        split = (e - s > max_leaf) if d < depth_limit else np.zeros(len(s), bool)
        if not split.any():
            break
        lo_g = group_end[d - 1] if d > 0 else 0
        cut = by_level[lo_g:group_end[d]] + 1        # keys[cut-1], keys[cut] split at d+1
        owner = np.searchsorted(s, cut, side="right") - 1
        keep = (owner >= 0)
        keep[keep] &= cut[keep] < e[owner[keep]]
        keep[keep] &= split[owner[keep]]
        sp = np.flatnonzero(split)
        cs = np.sort(np.concatenate([s[sp], cut[keep]]))
        par = sp[np.searchsorted(s[sp], cs, side="right") - 1]
        ce = np.empty_like(cs)
        ce[:-1] = cs[1:]
        last = np.ones(len(cs), bool)
        last[:-1] = par[1:] != par[:-1]
        ce[last] = e[par[last]]
        starts.append(cs)
        ends.append(ce)
        parents.append(par)
        d += 1
    return starts, ends, parents




class _Records:
    """The growing (rows, cols) float64 store of all items; rows are handed out in order.

    Capacity is reserved up front (untouched pages cost no memory) and grown by copying
    if a build needs more, so the levels are written in place instead of concatenated."""

    def __init__(self, rows, cols=None, dtype=np.float64):
        self.used = 0
        self.buf = None
        self.tail = () if cols is None else (cols,)
        for cap in (int(rows * f) + 1024 for f in _RESERVE):
            try:
                self.buf = np.empty((cap,) + self.tail, dtype=dtype)
                break
            except MemoryError:
                continue
        if self.buf is None:
            self.buf = np.empty((rows + 1024,) + self.tail, dtype=dtype)

    def take(self, count):
        """(start, view) of the next ``count`` rows."""
        if self.used + count > len(self.buf):
            grown = np.empty((max(int(len(self.buf) * 1.5), self.used + count),) + self.tail,
                             dtype=self.buf.dtype)
            grown[:self.used] = self.buf[:self.used]
            self.buf = grown
        start = self.used
        self.used += count
        return start, self.buf[start:self.used]

    def rows(self, start, count):
        return self.buf[start:start + count]


def _merge_level(rec, key, item_node, b, shift, support, hfact, weighting, store, keystore):
    """Merge items of one level (records sorted by node, then by bin) into new rows of
    ``store`` (their keys into ``keystore``, row for row).
    Returns (first row, row count, slot of every input item, new-slot mask)."""
    m_items = len(rec)
    small = support * rec[:, _H] < b
    sidx = np.flatnonzero(small)
    new_slot = ~small
    if len(sidx):
        bk = key[sidx] >> shift
        sn = item_node[sidx]
        first = np.ones(len(sidx), bool)
        first[1:] = (bk[1:] != bk[:-1]) | (sn[1:] != sn[:-1])
        gstart = np.flatnonzero(first)
        new_slot[sidx[gstart]] = True
    slot = np.cumsum(new_slot) - 1
    n_out = int(slot[-1]) + 1 if m_items else 0
    big = np.flatnonzero(~small)
    out_start, out = store.take(n_out)
    _, out_key = keystore.take(n_out)
    sb = slot[big]
    out[sb] = rec[big]
    out_key[sb] = key[big]
    if len(sidx):
        group = np.cumsum(first) - 1
        g0 = sidx[gstart]                          # first item of each group
        gs = slot[g0]
        slot[sidx] = gs[group]
        gsize = np.diff(np.append(gstart, len(sidx)))
        r = rec[sidx]
        m_s = r[:, _M]
        v_s = m_s / r[:, _RHO]
        g = merge_groups(r, gstart, gsize, m_s, v_s, weighting, hfact, b, support)
        out[gs] = g
        out_key[gs] = key[g0]
    return out_start, n_out, slot, new_slot


def build(particles, settings=None, keep_membership=False):
    """Build the Hierarchy of ``particles`` (a Particles). Vectorised per octree level.

    keep_membership: also store ``feeds`` (item -> the rep item it was merged into or passed
    up to), which lets tests check that every original is represented exactly once."""
    settings = settings or HierarchySettings()
    n = len(particles)
    if n == 0:
        raise ValueError("cannot build a hierarchy of zero particles")
    support = float(settings.support)
    nbin = int(settings.bin_level)
    hfact = float(settings.hfact) if settings.hfact is not None else estimate_hfact(particles)
    field_names = tuple(particles.fields)
    nf = len(field_names)
    ncol = _F + nf

    pos_in = particles.positions
    lo = pos_in.min(axis=0)
    extent = float(np.max(pos_in.max(axis=0) - lo))
    size = extent * (1.0 + 1e-9) if extent > 0 else 1.0
    size = max(size, np.abs(lo).max() * 1e-12 + 1e-300)
    # in chunks: small temporaries are recycled by malloc instead of page-faulted afresh
    # (fresh pages are expensive), here and in the level loop below
    raw = np.empty(n, dtype=_U)
    for c in range(0, n, _CHUNK):
        raw[c:c + _CHUNK] = morton_keys(quantise(pos_in[c:c + _CHUNK], lo, size))
    order = np.argsort(raw)
    keystore = _Records(n, dtype=_U)      # Morton key of every item row (build only)
    _, keys = keystore.take(n)
    np.take(raw, order, out=keys)
    del raw

    starts, ends, parents = _build_tree(keys, settings.max_leaf_size, settings.depth_limit)
    depth = len(starts) - 1
    counts = [len(s) for s in starts]
    level_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    # originals in Morton order, gathered in chunks
    store = _Records(n, ncol)
    _, orec = store.take(n)
    cols = [(_H, particles.smoothing_length), (_M, particles.mass),
            (_RHO, particles.density)] + [(_F + i, particles.fields[name])
                                          for i, name in enumerate(field_names)]
    for c in range(0, n, _CHUNK):
        idx = order[c:c + _CHUNK]
        orec[c:c + _CHUNK, _X] = pos_in[idx]
        for j, arr in cols:
            orec[c:c + _CHUNK, j] = arr[idx]
    orec[:, _NM] = 1.0

    level_off = [None] * (depth + 1)     # first row of each level's reps
    node_lo = [None] * (depth + 1)
    node_hi = [None] * (depth + 1)
    rep_count = [None] * (depth + 1)
    feeds_child = [None] * (depth + 1)   # for level d+1 rep items: level-local slot at d
    feeds_orig = np.full(n, -1, dtype=np.int64) if keep_membership else None
    feeds_orig_level = np.full(n, -1, dtype=np.int64) if keep_membership else None

    for d in range(depth, -1, -1):
        s, e = starts[d], ends[d]
        k = len(s)
        b = size / 2.0 ** (d + nbin)
        shift = _U(3 * max(MORTON_BITS - d - nbin, 0))
        is_inner = np.zeros(k, bool)
        n_items_node = e - s
        if d < depth:                    # children reps of the inner nodes (level d+1)
            is_inner[parents[d + 1]] = True
            child_reps = np.bincount(parents[d + 1], weights=rep_count[d + 1],
                                     minlength=k).astype(np.int64)
            n_items_node = np.where(is_inner, child_reps, e - s)
            prev_first = level_off[d + 1] + np.cumsum(child_reps) - child_reps  # per node
        node_cum = np.cumsum(n_items_node)
        cuts = np.unique(np.searchsorted(node_cum, np.arange(_CHUNK, node_cum[-1], _CHUNK),
                                         side="left") + 1)
        bounds_k = np.concatenate([[0], cuts[cuts < k], [k]])
        blo = np.empty((k, 3))
        bhi = np.empty((k, 3))
        rc = np.zeros(k, dtype=np.int64)
        level_first = store.used
        fc = [] if (keep_membership and d < depth) else None
        for k0, k1 in zip(bounds_k[:-1], bounds_k[1:]):
            nodes = np.arange(k0, k1)
            inner_c = is_inner[k0:k1]
            leaf = nodes[~inner_c]
            leaf_counts = e[leaf] - s[leaf]
            oidx = _range_index(s[leaf], leaf_counts)
            cnt = n_items_node[k0:k1]
            item_node = np.repeat(nodes, cnt)
            if not inner_c.any():                        # only leaves: their originals
                rec, key = store.rows(0, n)[oidx], keys[oidx]
                dest_o = np.arange(len(oidx))
                p0 = p1 = 0
            else:
                inn = nodes[inner_c]
                p0 = int(prev_first[inn[0]])
                p1 = int(prev_first[inn[-1]] + n_items_node[inn[-1]])
                if len(leaf) == 0:                       # only inner: one run of prev rows
                    rec, key = store.rows(p0, p1 - p0), keystore.rows(p0, p1 - p0)
                    dest_o = np.zeros(0, dtype=np.int64)
                else:
                    off = np.cumsum(cnt) - cnt
                    dest_o = _range_index(off[~inner_c], leaf_counts)
                    dest_p = _range_index(off[inner_c], cnt[inner_c])
                    rec = np.empty((int(cnt.sum()), ncol))
                    key = np.empty(len(rec), dtype=_U)
                    rec[dest_o], key[dest_o] = store.rows(0, n)[oidx], keys[oidx]
                    rec[dest_p] = store.rows(p0, p1 - p0)
                    key[dest_p] = keystore.rows(p0, p1 - p0)
            out_start, n_out, slot, new_slot = _merge_level(
                rec, key, item_node, b, shift, support, hfact, settings.field_weighting,
                store, keystore)
            keys = keystore.rows(0, n)                   # (the stores may have grown)
            out = store.rows(out_start, n_out)
            out_node = item_node[new_slot]
            rcc = np.bincount(out_node - k0, minlength=k1 - k0)
            rc[k0:k1] = rcc
            if keep_membership:
                local = slot + (out_start - level_first)
                if len(oidx):
                    feeds_orig[oidx] = local[dest_o]
                    feeds_orig_level[oidx] = d
                if fc is not None and p1 > p0:
                    if len(leaf) == 0:
                        fc.append(local)
                    else:
                        fc.append(local[dest_p])
            # bounds: box of the centres widened by the largest support, over the node's
            # rep (and a leaf's originals); children are folded in after the level
            rep_off = np.cumsum(rcc) - rcc
            rmax = support * np.maximum.reduceat(out[:, _H], rep_off)
            blo[k0:k1] = np.minimum.reduceat(out[:, _X], rep_off, axis=0) - rmax[:, None]
            bhi[k0:k1] = np.maximum.reduceat(out[:, _X], rep_off, axis=0) + rmax[:, None]
            if len(leaf):
                lr = rec[dest_o]
                loff = np.cumsum(leaf_counts) - leaf_counts
                ro = support * np.maximum.reduceat(lr[:, _H], loff)[:, None]
                blo[leaf] = np.minimum(blo[leaf], np.minimum.reduceat(lr[:, _X], loff, axis=0) - ro)
                bhi[leaf] = np.maximum(bhi[leaf], np.maximum.reduceat(lr[:, _X], loff, axis=0) + ro)
            rec = key = out = None
        if d < depth:
            inner = np.flatnonzero(is_inner)
            coff = np.searchsorted(parents[d + 1], inner)
            blo[inner] = np.minimum(blo[inner], np.minimum.reduceat(node_lo[d + 1], coff, axis=0))
            bhi[inner] = np.maximum(bhi[inner], np.maximum.reduceat(node_hi[d + 1], coff, axis=0))
            if fc is not None:
                feeds_child[d + 1] = np.concatenate(fc) if fc else np.zeros(0, np.int64)
        node_lo[d], node_hi[d] = blo, bhi
        level_off[d] = level_first
        rep_count[d] = rc
    del keystore, keys

    # -- assemble -------------------------------------------------------------------------
    total = store.used
    records = store.buf[:total]      # a view: the unused reserve is never touched
    level = np.concatenate([np.full(c, d, dtype=np.int8) for d, c in enumerate(counts)])
    parent = np.concatenate([np.array([-1])] + [parents[d] + level_start[d - 1]
                                                for d in range(1, depth + 1)]).astype(np.int64)
    child_count = np.bincount(parent[1:], minlength=len(level)).astype(np.int64)
    child_start = np.zeros(len(level), dtype=np.int64)
    has = child_count > 0
    # children are contiguous and in parent order: first child = 1 + children before
    child_start[has] = 1 + (np.cumsum(child_count) - child_count)[has]
    orig_start = np.concatenate(starts).astype(np.int64)
    orig_end = np.concatenate(ends).astype(np.int64)
    rep_start = np.concatenate([level_off[d] + np.cumsum(rep_count[d]) - rep_count[d]
                                for d in range(depth + 1)]).astype(np.int64)
    rep_end = rep_start + np.concatenate(rep_count).astype(np.int64)
    bound_lo = np.concatenate(node_lo)
    bound_hi = np.concatenate(node_hi)

    feeds = None
    if keep_membership:
        feeds = np.full(total, -1, dtype=np.int64)
        lo_arr = np.array(level_off, dtype=np.int64)
        feeds[:n] = lo_arr[feeds_orig_level] + feeds_orig
        for d in range(1, depth + 1):
            feeds[level_off[d]:level_off[d] + len(feeds_child[d])] = (level_off[d - 1]
                                                                      + feeds_child[d])

    return Hierarchy(settings=settings, lo=lo, size=float(size), hfact=hfact, n_original=n,
                     field_names=field_names, records=records, order=order,
                     level=level, parent=parent, child_start=child_start,
                     child_count=child_count, orig_start=orig_start, orig_end=orig_end,
                     rep_start=rep_start, rep_end=rep_end, bound_lo=bound_lo,
                     bound_hi=bound_hi, level_start=level_start, feeds=feeds,
                     source=particles.source, attributes=dict(particles.attributes))


def merge_groups(r, gstart, gsize, m_s, v_s, weighting, hfact, b, support):
    """One merged record per group of consecutive records ``r`` (groups start at ``gstart``,
    ``gsize`` long; ``m_s``, ``v_s`` their masses and volumes): mass and volume summed,
    position the centre of mass, density mass / volume, fields weighted by ``weighting``,
    h from the summed volume (a lone item keeps its own), grown to the bin size ``b``.
    Used by the build and by the refit across time steps (hierarchy_refit.py)."""
    m_g = np.add.reduceat(m_s, gstart)
    v_g = np.add.reduceat(v_s, gstart)
    # centre of mass, relative to the group's first item (keeps precision)
    x_ref = r[gstart, _X]
    dx = r[:, _X] - np.repeat(x_ref, gsize, axis=0)
    has_m = m_g > 0
    w_pos = np.where(np.repeat(has_m, gsize), m_s, v_s)
    w_sum = np.where(has_m, m_g, v_g)
    ok = w_sum > 0
    com = x_ref + np.add.reduceat(dx * w_pos[:, None], gstart) / np.where(ok, w_sum, 1.0)[:, None]
    if not ok.all():                            # all members weightless: plain mean
        plain = x_ref + np.add.reduceat(dx, gstart) / gsize[:, None]
        com[~ok] = plain[~ok]
    g = np.empty((len(gstart), r.shape[1]))
    g[:, _X] = com
    g[:, _M] = m_g
    okv = v_g > 0
    g[:, _RHO] = m_g / np.where(okv, v_g, 1.0)
    if not okv.all():
        g[~okv, _RHO] = (np.add.reduceat(r[:, _RHO], gstart) / gsize)[~okv]
    g[:, _NM] = np.add.reduceat(r[:, _NM], gstart)
    if r.shape[1] > _F:
        wf, wf_sum = (v_s, v_g) if weighting == "volume" else (m_s, m_g)
        okf = wf_sum > 0
        g[:, _F:] = np.add.reduceat(r[:, _F:] * wf[:, None], gstart) / np.where(
            okf, wf_sum, 1.0)[:, None]
        if not okf.all():
            g[~okf, _F:] = (np.add.reduceat(r[:, _F:], gstart) / gsize[:, None])[~okf]
    h_g = hfact * np.cbrt(v_g)
    single = gsize == 1                         # a lone small item keeps its own h
    h_g[single] = r[gstart[single], _H]
    g[:, _H] = np.maximum(h_g, b / support)     # grown to the bin size
    return g
