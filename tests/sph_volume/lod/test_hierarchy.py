"""Particle hierarchy (issue 3): Morton keys, octree merging, per-view LOD selection, cache."""
import os

import numpy as np
import pytest

from sph_volume.frustum.camera import Camera, fit_near_far, in_frustum
from sph_volume.lod.hierarchy import (HierarchySettings, build, common_levels, morton_keys,
                                  MORTON_BITS)
from sph_volume.lod.cache import HierarchyCache, load, save
from sph_volume.lod.select import select
from sph_volume.particles import Particles
from sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume.reference import reference_grid

RTOL = 1e-12


# -- data --------------------------------------------------------------------------------
def random_cloud(n=30000, seed=0, clustered=True):
    """Dense random cloud in the unit cube with h from a (rough) local density, two fields."""
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3))
    if clustered:
        k = n // 2
        pos[:k] = 0.5 + 0.08 * rng.normal(size=(k, 3))
    # density from counts in a 16^3 grid, smoothed a little: h adapts to it
    cells = np.clip((pos * 16).astype(int), 0, 15)
    flat = cells[:, 0] * 256 + cells[:, 1] * 16 + cells[:, 2]
    count = np.bincount(flat, minlength=4096).astype(float)
    nd = np.maximum(count[flat], 1.0) * 16 ** 3            # particles per unit volume
    mass = rng.uniform(0.5, 1.5, n) / n
    rho = mass * nd * rng.uniform(0.8, 1.25, n)
    h = rng.uniform(1.0, 1.3, n) * np.cbrt(mass / rho)
    fields = {"temperature": 1.0 + pos[:, 0] + rng.normal(size=n) ** 2,
              "vx": rng.normal(size=n)}
    return Particles(pos, h, mass, rho, fields)


def lattice_cloud(n1=32, seed=1):
    """Jittered lattice of uniform density 1 in the unit cube (smooth SPH field)."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n1) + 0.5) / n1
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.uniform(-0.15, 0.15, pos.shape) / n1
    n = len(pos)
    vol = np.full(n, 1.0 / n)
    return Particles(pos, 1.2 * np.cbrt(vol), vol, np.ones(n),
                     {"T": np.sin(6.0 * pos[:, 0]) + pos[:, 1]})


SETTINGS = [HierarchySettings(),
            HierarchySettings(bin_level=1, max_leaf_size=16),
            HierarchySettings(bin_level=3, max_leaf_size=64),
            HierarchySettings(bin_level=2, max_leaf_size=8, field_weighting="mass"),
            HierarchySettings(bin_level=0, max_leaf_size=32, hfact=1.3)]


@pytest.fixture(scope="module")
def cloud():
    return random_cloud()


@pytest.fixture(scope="module", params=range(len(SETTINGS)), ids=lambda i: f"s{i}")
def built(request, cloud):
    return cloud, build(cloud, SETTINGS[request.param], keep_membership=True)


def range_sum(values, start, end):
    """sum(values[start:end]) for many ranges, each summed directly (no prefix-sum
    cancellation)."""
    a = np.concatenate([values, np.zeros((1,) + values.shape[1:])])
    idx = np.empty(2 * len(start), dtype=np.int64)
    idx[0::2], idx[1::2] = start, end
    return np.add.reduceat(a, idx, axis=0)[0::2]


def rel(a, b, scale=None):
    scale = np.abs(b) if scale is None else scale
    return np.max(np.abs(a - b) / scale)


def represented_count(h, selected_items):
    """For every original: how many of its representatives (itself or a rep it went into,
    and so on up to the root) are in ``selected_items``."""
    mark = np.zeros(h.n_items + 1, dtype=np.int64)   # slot -1 -> the last, always 0
    mark[selected_items] += 1
    cur = np.arange(h.n_original)
    count = mark[cur].copy()
    for _ in range(h.depth + 2):
        cur = np.where(cur >= 0, h.feeds[cur], -1)
        count += mark[cur]
    return count


# -- Morton keys -------------------------------------------------------------------------
def test_morton_keys_match_bit_interleaving():
    rng = np.random.default_rng(5)
    q = rng.integers(0, 1 << MORTON_BITS, size=(200, 3))
    q[0] = (1 << MORTON_BITS) - 1
    keys = morton_keys(q)
    for (x, y, z), k in zip(q, keys):
        ref = 0
        for b in range(MORTON_BITS):
            ref |= ((int(x) >> b) & 1) << (3 * b + 2)
            ref |= ((int(y) >> b) & 1) << (3 * b + 1)
            ref |= ((int(z) >> b) & 1) << (3 * b)
        assert int(k) == ref
    ks = np.sort(keys)
    lv = common_levels(ks)
    for i in range(1, len(ks)):
        shared = 0
        while shared < MORTON_BITS and (int(ks[i]) >> 3 * (MORTON_BITS - shared - 1)) == \
                (int(ks[i - 1]) >> 3 * (MORTON_BITS - shared - 1)):
            shared += 1
        assert lv[i - 1] == shared


# -- build: structure and conservation ---------------------------------------------------
def test_tree_structure(built):
    p, h = built
    n = len(p)
    assert h.orig_start[0] == 0 and h.orig_end[0] == n
    leaves = h.child_count == 0
    # leaves tile the originals exactly once
    order = np.argsort(h.orig_start[leaves])
    s, e = h.orig_start[leaves][order], h.orig_end[leaves][order]
    assert s[0] == 0 and e[-1] == n and np.array_equal(s[1:], e[:-1])
    # children tile their parent
    inner = np.flatnonzero(~leaves)
    first = h.child_start[inner]
    last = first + h.child_count[inner] - 1
    assert np.array_equal(h.orig_start[first], h.orig_start[inner])
    assert np.array_equal(h.orig_end[last], h.orig_end[inner])
    assert np.all(h.parent[h.child_start[inner]] == inner)
    # leaves are small unless at the depth limit
    big = (h.orig_end - h.orig_start > h.settings.max_leaf_size) & leaves
    assert np.all(h.level[big] == h.settings.depth_limit)
    # the originals are the input, permuted
    assert np.array_equal(np.sort(h.order), np.arange(n))
    assert np.array_equal(h.positions[:n], p.positions[h.order])


def test_mass_and_volume_conserved_in_every_node(built):
    p, h = built
    vol = h.mass / h.density
    for values in (h.mass, vol, h.n_members.astype(float)):
        below = range_sum(values[:h.n_original], h.orig_start, h.orig_end)
        rep = range_sum(values, h.rep_start, h.rep_end)
        assert rel(rep, below) < RTOL
    assert np.array_equal(range_sum(h.n_members, h.rep_start, h.rep_end),
                          h.orig_end - h.orig_start)


def test_every_level_cut_conserves_mass_volume_and_field_integrals(built):
    p, h = built
    vol = h.mass / h.density
    total_m, total_v = p.mass.sum(), p.volume.sum()
    for level in range(h.depth + 1):
        cut = h.level_cut(level)
        assert h.n_members[cut].sum() == h.n_original
        assert abs(h.mass[cut].sum() / total_m - 1) < RTOL
        assert abs(vol[cut].sum() / total_v - 1) < RTOL
        for i, name in enumerate(h.field_names):
            a = p.fields[name]
            if h.settings.field_weighting == "volume":   # integral of the SPH field
                exact, got = np.sum(a * p.volume), np.sum(h.fields[cut, i] * vol[cut])
                scale = np.sum(np.abs(a) * p.volume)
            else:                                        # mass-weighted mean
                exact, got = np.sum(a * p.mass), np.sum(h.fields[cut, i] * h.mass[cut])
                scale = np.sum(np.abs(a) * p.mass)
            assert abs(got - exact) / scale < RTOL, (level, name)


def test_each_rep_item_is_the_merge_of_what_feeds_it(built):
    """One step up: m, V, centre of mass and field averages of every rep item."""
    p, h = built
    f = h.feeds
    src = np.flatnonzero(f >= 0)
    dst = f[src]
    n_rep = h.n_items
    vol = h.mass / h.density
    m = np.bincount(dst, h.mass[src], n_rep)
    v = np.bincount(dst, vol[src], n_rep)
    fed = np.bincount(dst, minlength=n_rep) > 0
    assert not fed[:h.n_original].any()
    assert fed[h.n_original:].all()             # every rep item has a source
    r = np.flatnonzero(fed)
    assert rel(h.mass[r], m[r]) < RTOL
    assert rel(vol[r], v[r]) < RTOL
    for ax in range(3):
        com = np.bincount(dst, h.mass[src] * h.positions[src, ax], n_rep)[r] / m[r]
        assert np.max(np.abs(h.positions[r, ax] - com)) < 1e-12
    w = vol if h.settings.field_weighting == "volume" else h.mass
    for i in range(len(h.field_names)):
        avg = np.bincount(dst, w[src] * h.fields[src, i], n_rep)[r] / np.bincount(
            dst, w[src], n_rep)[r]
        scale = np.bincount(dst, w[src] * np.abs(h.fields[src, i]), n_rep)[r] / np.bincount(
            dst, w[src], n_rep)[r]
        assert np.max(np.abs(h.fields[r, i] - avg) / scale) < 1e-12
    # density of a merged item = m / V (= volume-weighted mean density)
    assert rel(h.density[r], m[r] / v[r]) < RTOL


def test_rep_particles_are_no_smaller_than_their_bins(built):
    """Merged particles are grown to the bin size; bigger ones passed up unchanged."""
    p, h = built
    by_start = np.argsort(h.rep_start)            # node reps tile the rep rows
    assert h.rep_start[by_start[0]] == h.n_original and h.rep_end[by_start[-1]] == h.n_items
    assert np.array_equal(h.rep_start[by_start[1:]], h.rep_end[by_start[:-1]])
    node_of_item = np.repeat(by_start, (h.rep_end - h.rep_start)[by_start])
    b = h.bin_size(h.level[node_of_item])
    assert np.all(h.settings.support * h.smoothing_length[h.n_original:] >= b * (1 - 1e-12))
    # items at least as large as the bin are copies of what fed them
    f = h.feeds
    src = np.flatnonzero(f >= 0)
    single = np.bincount(f[src], minlength=h.n_items) == 1
    one = src[single[f[src]]]
    passed = one[h.settings.support * h.smoothing_length[one] >= h.bin_size(
        h.level[node_of_item[f[one] - h.n_original]])]
    assert len(passed)
    for arr in (h.positions, h.smoothing_length, h.mass, h.density, h.fields):
        assert np.array_equal(arr[f[passed]], arr[passed])


def test_build_in_small_chunks_is_identical(cloud, monkeypatch):
    """The level loop works through node-aligned chunks of items; their size must not
    change the result (here: hundreds of chunks per level instead of one)."""
    import sph_volume.lod.hierarchy as hmod
    a = build(cloud, SETTINGS[1], keep_membership=True)
    monkeypatch.setattr(hmod, "_CHUNK", 97)
    monkeypatch.setattr(hmod, "_RESERVE", (0.0,))    # and let the item store grow often
    b = build(cloud, SETTINGS[1], keep_membership=True)
    for name, arr in a.arrays().items():
        assert np.array_equal(getattr(b, name), arr), name


def test_growth_keeps_mass_and_density():
    # a lone small particle far from a dense clump: its bin holds only it
    rng = np.random.default_rng(2)
    pos = np.vstack([0.1 * rng.random((500, 3)), [[0.95, 0.95, 0.95]]])
    h = np.full(501, 0.004)
    p = Particles(pos, h, np.ones(501), np.full(501, 7.0))
    hier = build(p, HierarchySettings(bin_level=1, max_leaf_size=16), keep_membership=True)
    cur, chain = 500, []
    while cur >= 0:
        chain.append(cur)
        cur = hier.feeds[cur]
    for item in chain[1:]:
        assert hier.mass[item] == 1.0 and hier.density[item] == 7.0
        assert np.array_equal(hier.positions[item], pos[500])
    assert hier.smoothing_length[chain[-1]] == pytest.approx(hier.bin_size(0) / 2)


# -- selection ---------------------------------------------------------------------------
def cameras():
    up = (0.0, 0.0, 1.0)
    return [Camera.look_at((0.5, -1.5, 0.6), (0.5, 0.5, 0.5), up, np.radians(40), 1.0, 0.05,
                           10.0),
            Camera.look_at((0.5, 0.5, 0.5), (1.0, 0.8, 0.6), up, np.radians(50), 1.5, 0.01,
                           10.0),
            Camera.look_at((0.3, 0.1, 0.45), (0.6, 0.6, 0.5), up, np.radians(30), 1.0, 0.02,
                           0.6)]


def touches_frustum(camera, p):
    view = camera.to_view(p.positions)
    r = 2.0 * p.smoothing_length
    return in_frustum(camera, view, r) & (view[:, 2] - r < camera.far) & \
        (view[:, 2] + r > camera.near)


@pytest.mark.parametrize("threshold", [0.0, 0.5, 1.0, 3.0, 1e9])
@pytest.mark.parametrize("res", [16, 64])
@pytest.mark.parametrize("cam", range(3))
def test_selection_represents_every_visible_original_exactly_once(built, cam, res, threshold):
    p, h = built
    camera = cameras()[cam]
    sel = select(h, camera, res, threshold)
    items = sel.index()
    assert len(np.unique(items)) == len(items) == sel.n_particles
    count = represented_count(h, items)
    assert count.max() <= 1                                   # nothing counted twice
    visible = touches_frustum(camera, p)[h.order]
    assert np.all(count[visible] == 1)                        # no gap
    assert sel.n_represented == count.sum()
    assert sel.n_represented == h.n_members[items].sum()


def test_selection_mixes_levels(built):
    """The views above do exercise culling, merged reps and full-resolution leaves."""
    p, h = built
    overview = select(h, cameras()[0], 32, 1.0)
    assert len(overview.rep_nodes) and overview.n_particles < 0.8 * overview.n_represented
    inside = select(h, cameras()[2], 16, 1.0)
    assert len(inside.rep_nodes) and len(inside.leaf_nodes) and inside.n_nodes_culled
    assert select(h, cameras()[1], 64, 1.0).n_nodes_culled


def test_threshold_zero_is_the_original_set_exactly(cloud):
    h = build(cloud)
    camera = Camera.look_at((0.5, -3.0, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), np.radians(60),
                            1.0, 0.1, 10.0)
    sel = select(h, camera, 1024, 0.0)
    q = sel.particles()
    src = sel.source_index()
    assert len(q) == len(cloud) and np.array_equal(np.sort(src), np.arange(len(cloud)))
    assert np.array_equal(q.positions, cloud.positions[src])
    for name in ("smoothing_length", "mass", "density", "temperature", "vx"):
        assert np.array_equal(q.scalar(name), cloud.scalar(name)[src])
    assert len(sel.starts) == 1          # one contiguous range of originals


def test_particle_outside_the_frustum_reaching_into_it_is_kept(cloud):
    camera = cameras()[0]
    # a big particle centred just outside the left side plane, support reaching in;
    # another far away whose support does not reach in
    view_in = np.array([[0.0, 0.0, 1.8]])
    edge = camera.to_view(camera.to_world(view_in))
    x_edge = -edge[0, 2] * camera.tan_x
    r = 0.1
    outside = camera.to_world([[x_edge - 0.5 * r / np.cos(np.arctan(camera.tan_x)), 0.0, 1.8]])
    far_away = camera.to_world([[x_edge - 5.0, 0.0, 1.8]])
    pos = np.vstack([cloud.positions, outside, far_away])
    n = len(pos)
    extra = lambda a, v: np.concatenate([a, [v, v]])  # noqa: E731
    p = Particles(pos, extra(cloud.smoothing_length, r / 2), extra(cloud.mass, 1e-5),
                  extra(cloud.density, 1.0),
                  {k: extra(v, 0.0) for k, v in cloud.fields.items()})
    view = camera.to_view(pos[-2:])
    assert not in_frustum(camera, view, np.zeros(2))[0]            # centre outside
    assert in_frustum(camera, view, np.full(2, r))[0]              # support reaches in
    assert not in_frustum(camera, view, np.full(2, r))[1]
    hier = build(p, keep_membership=True)
    sel0 = select(hier, camera, 256, 0.0)
    src = sel0.source_index()
    assert n - 2 in src and n - 1 not in src
    for threshold in (1.0, 4.0):
        count = represented_count(hier, select(hier, camera, 256, threshold).index())
        inv = np.empty(n, dtype=np.int64)
        inv[hier.order] = np.arange(n)
        assert count[inv[n - 2]] == 1 and count[inv[n - 1]] == 0


def test_lod_field_close_to_exact_at_voxel_centres():
    """Threshold 1 on a jittered 40^3 lattice seen from far enough that the originals are
    smaller than the voxels (64000 -> 4096 particles, merged h = 0.09 = 3 x the originals').
    Errors are relative to the channel's maximum, measured values in brackets.

    Inside the cloud (0.15 from its faces): the merged particles sit on a 3-bin lattice with
    the same h / spacing (1.2) as the originals, so their field is as good an SPH estimate
    as the original sum is: on this jittered lattice the exact SPH density itself strays up
    to 0.14 from the true density 1. Max error <= 0.2 [0.13-0.14], RMS <= 0.08 [0.05-0.06],
    LOD density within RMS 0.06 of 1 [0.031; the exact SPH sum: 0.041].

    At the cloud's edge the merged supports (2h = 0.18) smear the faces three times wider
    than the originals' (0.06). Across one face of a uniform half-space the two profiles
    (the kernel's 1D projection, integrated) differ by up to 0.25; along an edge of the cube,
    the product of two such profiles, by 0.41. That is the max error anywhere [0.41, at an
    edge]; we allow 0.45. (At a corner the difference would reach 0.53, but only within
    0.03 of the corner, and the voxels here are 0.07 wide.) RMS over the grid <= 0.2
    [0.14-0.15]. A selection that loses or doubles particles breaks the inside bounds."""
    p = lattice_cloud(40)
    hier = build(p)
    cam = Camera.look_at((0.5, -2.5, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), np.radians(50), 1.0,
                         0.01, 100.0)
    cam, _ = fit_near_far(cam, p.positions, 2 * p.smoothing_length)
    grid = PerspectiveGrid.from_camera(cam, 32, 32)
    sel = select(hier, cam, 32, 1.0)
    q = sel.particles()
    assert len(q) < len(p) / 4 and sel.n_represented == len(p)
    world = cam.to_world(grid.voxel_centres().reshape(-1, 3)).reshape(grid.shape + (3,))
    inner = np.all((world > 0.15) & (world < 0.85), axis=-1)
    assert inner.sum() > 100
    for field in ("density", "T"):
        ex = reference_grid(p, field, cam, grid)
        lod = reference_grid(q, field, cam, grid)
        for c in range(2):
            e, l = ex[..., c], lod[..., c]
            peak = np.abs(e).max()
            assert np.sqrt(np.mean((l - e) ** 2) / np.mean(e ** 2)) <= 0.2
            assert np.abs(l - e).max() / peak <= 0.45
            assert np.abs(l - e)[inner].max() / peak <= 0.2
            assert np.sqrt(np.mean((l - e)[inner] ** 2) / np.mean(e[inner] ** 2)) <= 0.08
        if field == "density":
            assert np.sqrt(np.mean((lod[..., 0][inner] - 1.0) ** 2)) <= 0.06


# -- cache -------------------------------------------------------------------------------
def test_save_load_memory_mapped_roundtrip(tmp_path, cloud):
    h = build(cloud, keep_membership=True)
    save(h, tmp_path / "entry")
    g = load(tmp_path / "entry")
    assert isinstance(g.positions, np.memmap)
    for name, arr in h.arrays().items():
        assert np.array_equal(np.asarray(getattr(g, name)), arr), name
    assert g.settings == h.settings and g.field_names == h.field_names
    cam = cameras()[1]
    a, b = select(h, cam, 128, 1.0), select(g, cam, 128, 1.0)
    assert np.array_equal(a.index(), b.index())
    qa, qb = a.particles(), b.particles()
    assert np.array_equal(qa.positions, qb.positions)
    assert np.array_equal(qa.fields["vx"], qb.fields["vx"])


def test_cache_rebuilds_only_when_content_or_settings_change(tmp_path, cloud):
    src = tmp_path / "snap_000.bin"
    src.write_bytes(b"time step zero")
    cache = HierarchyCache(tmp_path / "cache")
    loads = []

    def loader():
        loads.append(1)
        return cloud

    s = HierarchySettings()
    h1, built1 = cache.get_or_build(src, s, load_particles=loader)
    assert built1 and isinstance(h1.positions, np.memmap)
    h2, built2 = cache.get_or_build(src, s, load_particles=loader)
    assert not built2 and len(loads) == 1
    assert np.array_equal(h1.rep_start, h2.rep_start)
    # other settings: a second entry; the first stays valid
    h3, built3 = cache.get_or_build(src, HierarchySettings(bin_level=1), load_particles=loader,
                                    keep_old=True)
    assert built3 and h3.settings.bin_level == 1
    assert not cache.get_or_build(src, s, load_particles=loader)[1]
    # another time step of the same file is its own entry
    assert cache.get_or_build(src, s, time_step=3, load_particles=loader)[1]
    # new content (stat changes too): rebuilt, and the stale entry is removed
    st = src.stat()
    src.write_bytes(b"time step zero, rewritten")
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 10 ** 9))
    _, built5 = cache.get_or_build(src, s, load_particles=loader)
    assert built5 and cache.builds == 4
    entries = [d for d in (tmp_path / "cache").iterdir() if d.is_dir()]
    assert len(entries) == 2            # new content (t=None) and the t=3 entry
    # the same content under a new path/stat is found by its digest
    copy = tmp_path / "copy.bin"
    copy.write_bytes(src.read_bytes())
    assert cache.digest(copy) == cache.digest(src)
    assert cache.get(src, s) is not None
