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
All items live in one set of arrays: first the N originals in Morton order
(``order[i]`` = index in the input), then the reps of all nodes, level 0 first, each node's
rep contiguous and in node order. Nodes are stored level by level (root = 0), children of a
node contiguous. Everything is plain NumPy arrays, saved and memory-mapped by
hierarchy_cache.py.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Dict, Optional

import numpy as np

from .particles import Particles

#: Bits per axis of the Morton keys (3 x 21 = 63 bits in a uint64).
MORTON_BITS = 21
#: Bump when the layout or the merging rule changes: old caches are then rebuilt.
FORMAT_VERSION = 1

_U = np.uint64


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
        return int(min(self.max_depth, MORTON_BITS - self.bin_level))

    def as_dict(self):
        d = asdict(self)
        d["format_version"] = FORMAT_VERSION
        return d


# -- Morton keys -------------------------------------------------------------------------
def _spread3(v):
    """The low 21 bits of v (uint64) moved to every third bit."""
    v = v.astype(_U) & _U(0x1FFFFF)
    v = (v | (v << _U(32))) & _U(0x1F00000000FFFF)
    v = (v | (v << _U(16))) & _U(0x1F0000FF0000FF)
    v = (v | (v << _U(8))) & _U(0x100F00F00F00F00F)
    v = (v | (v << _U(4))) & _U(0x10C30C30C30C30C3)
    v = (v | (v << _U(2))) & _U(0x1249249249249249)
    return v


def quantise(positions, lo, size):
    """Integer cell (0 .. 2^21-1 per axis) of each position in the root cube."""
    scale = float(1 << MORTON_BITS) / size
    q = np.floor((positions - lo) * scale)
    return np.clip(q, 0, (1 << MORTON_BITS) - 1).astype(np.int64)


def morton_keys(q):
    """63-bit Morton keys of integer cells q (N, 3); x is the most significant axis."""
    return (_spread3(q[:, 0]) << _U(2)) | (_spread3(q[:, 1]) << _U(1)) | _spread3(q[:, 2])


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
    # items (N originals in Morton order, then reps)
    positions: np.ndarray          # (N + R, 3)
    smoothing_length: np.ndarray   # (N + R,)
    mass: np.ndarray
    density: np.ndarray
    fields: np.ndarray             # (N + R, F)
    n_members: np.ndarray          # (N + R,) originals each item stands for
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

    # -- derived ------------------------------------------------------------------------
    @property
    def n_items(self):
        return self.positions.shape[0]

    @property
    def n_nodes(self):
        return self.level.shape[0]

    @property
    def depth(self):
        return len(self.level_start) - 2

    def bin_size(self, level):
        """Edge of a bin of a node at ``level`` (the merging scale of its rep)."""
        return self.size / 2.0 ** (np.asarray(level, dtype=np.float64) + self.settings.bin_level)

    def is_leaf(self):
        return self.child_count == 0

    def items(self, index):
        """Particles holding the items ``index`` (original and/or merged)."""
        index = np.asarray(index)
        fields = {name: self.fields[index, i] for i, name in enumerate(self.field_names)}
        return Particles(self.positions[index], self.smoothing_length[index],
                         self.mass[index], self.density[index], fields,
                         source=self.source, attributes=dict(self.attributes or {}))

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


_ARRAYS = ("lo", "positions", "smoothing_length", "mass", "density", "fields", "n_members",
           "order", "level", "parent", "child_start", "child_count", "orig_start", "orig_end",
           "rep_start", "rep_end", "bound_lo", "bound_hi", "level_start")


def estimate_hfact(particles):
    """Geometric mean of h / V^(1/3) over particles with V > 0 (1.2 when there are none)."""
    v = particles.volume
    ok = v > 0
    if not ok.any():
        return 1.2
    return float(np.exp(np.mean(np.log(particles.smoothing_length[ok]) - np.log(v[ok]) / 3.0)))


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

    pos_in = particles.positions
    lo = pos_in.min(axis=0)
    extent = float(np.max(pos_in.max(axis=0) - lo))
    size = extent * (1.0 + 1e-9) if extent > 0 else 1.0
    size = max(size, np.abs(lo).max() * 1e-12 + 1e-300)
    keys = morton_keys(quantise(pos_in, lo, size))
    order = np.argsort(keys, kind="stable")
    keys = keys[order]

    starts, ends, parents = _build_tree(keys, settings.max_leaf_size, settings.depth_limit)
    depth = len(starts) - 1
    counts = [len(s) for s in starts]
    level_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    # originals in Morton order
    o_pos = pos_in[order]
    o_h = particles.smoothing_length[order]
    o_m = particles.mass[order]
    o_rho = particles.density[order]
    o_f = (np.column_stack([particles.fields[k][order] for k in field_names]) if nf
           else np.zeros((n, 0)))

    # per level (deepest first) results
    reps = [None] * (depth + 1)
    node_lo = [None] * (depth + 1)
    node_hi = [None] * (depth + 1)
    rep_count = [None] * (depth + 1)
    feeds_child = [None] * (depth + 1)   # for level d+1 rep items: local slot at level d
    feeds_orig = np.full(n, -1, dtype=np.int64) if keep_membership else None
    feeds_orig_level = np.full(n, -1, dtype=np.int64) if keep_membership else None

    prev = None           # rep items of level d+1 (dict of arrays), in node order
    prev_node = None      # level-local node of each prev item
    for d in range(depth, -1, -1):
        s, e = starts[d], ends[d]
        k = len(s)
        is_inner = np.zeros(k, bool)
        if d < depth:
            is_inner[np.unique(parents[d + 1])] = True
        leaf = np.flatnonzero(~is_inner)
        leaf_counts = e[leaf] - s[leaf]
        oidx = _range_index(s[leaf], leaf_counts)
        # number of items per node, and where each source lands
        n_items_node = np.zeros(k, dtype=np.int64)
        n_items_node[leaf] = leaf_counts
        if prev is not None:
            n_items_node += np.bincount(parents[d + 1][prev_node], minlength=k)
        node_off = np.cumsum(n_items_node) - n_items_node
        m_items = int(n_items_node.sum())
        item_node = np.repeat(np.arange(k), n_items_node)
        dest_o = _range_index(node_off[leaf], leaf_counts)
        src = {}
        src["pos"] = np.empty((m_items, 3))
        src["h"] = np.empty(m_items)
        src["m"] = np.empty(m_items)
        src["rho"] = np.empty(m_items)
        src["f"] = np.empty((m_items, nf))
        src["key"] = np.empty(m_items, dtype=np.uint64)
        src["nm"] = np.empty(m_items, dtype=np.int64)
        src["pos"][dest_o] = o_pos[oidx]
        src["h"][dest_o] = o_h[oidx]
        src["m"][dest_o] = o_m[oidx]
        src["rho"][dest_o] = o_rho[oidx]
        src["f"][dest_o] = o_f[oidx]
        src["key"][dest_o] = keys[oidx]
        src["nm"][dest_o] = 1
        if prev is not None:
            par = parents[d + 1][prev_node]
            # items of an inner node: its children's reps in order (children are in order)
            per_parent = np.bincount(par, minlength=k)
            within = np.arange(len(par)) - (np.cumsum(per_parent) - per_parent)[par]
            dest_p = node_off[par] + within
            for key in src:
                src[key][dest_p] = prev[key]
        else:
            dest_p = None

        # -- merge ------------------------------------------------------------------------
        b = size / 2.0 ** (d + nbin)
        shift = _U(3 * max(MORTON_BITS - d - nbin, 0))
        small = support * src["h"] < b
        binkey = src["key"] >> shift
        sidx = np.flatnonzero(small)
        new_slot = ~small
        if len(sidx):
            bk = binkey[sidx]
            sn = item_node[sidx]
            first = np.ones(len(sidx), bool)
            first[1:] = (bk[1:] != bk[:-1]) | (sn[1:] != sn[:-1])
            gstart = np.flatnonzero(first)
            new_slot[sidx[gstart]] = True
        slot = np.cumsum(new_slot) - 1
        n_out = int(slot[-1]) + 1 if m_items else 0
        if len(sidx):
            group = np.cumsum(first) - 1
            gslot = slot[sidx[gstart]]
            slot[sidx] = gslot[group]
        out = {"pos": np.empty((n_out, 3)), "h": np.empty(n_out), "m": np.empty(n_out),
               "rho": np.empty(n_out), "f": np.empty((n_out, nf)),
               "key": np.empty(n_out, dtype=np.uint64), "nm": np.empty(n_out, dtype=np.int64)}
        big = np.flatnonzero(~small)
        for key in out:
            out[key][slot[big]] = src[key][big]
        if len(sidx):
            gsize = np.diff(np.append(gstart, len(sidx)))
            m_s = src["m"][sidx]
            v_s = m_s / src["rho"][sidx]
            m_g = np.add.reduceat(m_s, gstart)
            v_g = np.add.reduceat(v_s, gstart)
            x_s = src["pos"][sidx]
            x_ref = x_s[gstart]
            dx = x_s - np.repeat(x_ref, gsize, axis=0)
            has_m = m_g > 0
            w_pos = np.where(np.repeat(has_m, gsize), m_s, v_s)
            w_sum = np.where(has_m, m_g, v_g)
            w_sum_safe = np.where(w_sum > 0, w_sum, 1.0)
            com = x_ref + np.add.reduceat(dx * w_pos[:, None], gstart) / w_sum_safe[:, None]
            com = np.where((w_sum > 0)[:, None], com,
                           x_ref + np.add.reduceat(dx, gstart) / gsize[:, None])
            rho_s = src["rho"][sidx]
            rho_mean = np.add.reduceat(rho_s, gstart) / gsize
            rho_g = np.where(v_g > 0, m_g / np.where(v_g > 0, v_g, 1.0), rho_mean)
            if nf:
                f_s = src["f"][sidx]
                if settings.field_weighting == "volume":
                    wf, wf_sum = v_s, v_g
                else:
                    wf, wf_sum = m_s, m_g
                ok = wf_sum > 0
                f_g = np.add.reduceat(f_s * wf[:, None], gstart) / np.where(ok, wf_sum, 1.0)[:, None]
                f_plain = np.add.reduceat(f_s, gstart) / gsize[:, None]
                f_g = np.where(ok[:, None], f_g, f_plain)
            else:
                f_g = np.zeros((len(gstart), 0))
            h_g = hfact * np.cbrt(v_g)
            single = gsize == 1
            h_g[single] = src["h"][sidx[gstart[single]]]
            h_g = np.maximum(h_g, b / support)          # grow to the bin size
            gs = slot[sidx[gstart]]
            out["pos"][gs] = com
            out["h"][gs] = h_g
            out["m"][gs] = m_g
            out["rho"][gs] = rho_g
            out["f"][gs] = f_g
            out["key"][gs] = src["key"][sidx[gstart]]
            out["nm"][gs] = np.add.reduceat(src["nm"][sidx], gstart)

        out_node = item_node[np.flatnonzero(new_slot)] if m_items else np.zeros(0, np.int64)
        rep_count[d] = np.bincount(out_node, minlength=k)
        if keep_membership:
            if len(oidx):
                feeds_orig[oidx] = slot[dest_o]
                feeds_orig_level[oidx] = d
            if dest_p is not None:
                feeds_child[d + 1] = slot[dest_p]

        # -- bounds: own rep supports, leaf originals, children ----------------------------
        r_out = support * out["h"]
        rep_off = np.cumsum(rep_count[d]) - rep_count[d]
        blo = np.minimum.reduceat(out["pos"] - r_out[:, None], rep_off, axis=0)
        bhi = np.maximum.reduceat(out["pos"] + r_out[:, None], rep_off, axis=0)
        if len(leaf):
            ro = support * o_h[oidx]
            loff = np.cumsum(leaf_counts) - leaf_counts
            blo[leaf] = np.minimum(blo[leaf], np.minimum.reduceat(
                o_pos[oidx] - ro[:, None], loff, axis=0))
            bhi[leaf] = np.maximum(bhi[leaf], np.maximum.reduceat(
                o_pos[oidx] + ro[:, None], loff, axis=0))
        if d < depth:
            par = parents[d + 1]
            inner = np.flatnonzero(is_inner)
            coff = np.searchsorted(par, inner)
            blo[inner] = np.minimum(blo[inner], np.minimum.reduceat(node_lo[d + 1], coff, axis=0))
            bhi[inner] = np.maximum(bhi[inner], np.maximum.reduceat(node_hi[d + 1], coff, axis=0))
        node_lo[d], node_hi[d] = blo, bhi
        reps[d] = out
        prev, prev_node = out, out_node
        src = None

    # -- assemble -------------------------------------------------------------------------
    rep_level_count = np.array([len(reps[d]["h"]) for d in range(depth + 1)], dtype=np.int64)
    rep_level_off = n + np.concatenate([[0], np.cumsum(rep_level_count)])
    total = int(rep_level_off[-1])
    positions = np.concatenate([o_pos] + [reps[d]["pos"] for d in range(depth + 1)])
    h_all = np.concatenate([o_h] + [reps[d]["h"] for d in range(depth + 1)])
    m_all = np.concatenate([o_m] + [reps[d]["m"] for d in range(depth + 1)])
    rho_all = np.concatenate([o_rho] + [reps[d]["rho"] for d in range(depth + 1)])
    f_all = np.concatenate([o_f] + [reps[d]["f"] for d in range(depth + 1)])
    nm_all = np.concatenate([np.ones(n, dtype=np.int64)] + [reps[d]["nm"] for d in range(depth + 1)])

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
    rc = np.concatenate(rep_count).astype(np.int64)
    rep_start = n + np.cumsum(rc) - rc
    rep_end = rep_start + rc
    bound_lo = np.concatenate(node_lo)
    bound_hi = np.concatenate(node_hi)

    feeds = None
    if keep_membership:
        feeds = np.full(total, -1, dtype=np.int64)
        feeds[:n] = rep_level_off[feeds_orig_level] + feeds_orig
        for d in range(1, depth + 1):
            feeds[rep_level_off[d]:rep_level_off[d + 1]] = rep_level_off[d - 1] + feeds_child[d]

    return Hierarchy(settings=settings, lo=lo, size=float(size), hfact=hfact, n_original=n,
                     field_names=field_names, positions=positions, smoothing_length=h_all,
                     mass=m_all, density=rho_all, fields=f_all, n_members=nm_all, order=order,
                     level=level, parent=parent, child_start=child_start,
                     child_count=child_count, orig_start=orig_start, orig_end=orig_end,
                     rep_start=rep_start, rep_end=rep_end, bound_lo=bound_lo,
                     bound_hi=bound_hi, level_start=level_start, feeds=feeds,
                     source=particles.source, attributes=dict(particles.attributes))
