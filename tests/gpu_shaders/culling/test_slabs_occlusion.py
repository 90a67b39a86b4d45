import numpy as np
import pytest

from sph_volume.frustum.perspective_grid import PerspectiveGrid
from gpu_shaders.culling.occlusion import occluded, opacity_mipmap, screen_circles
from gpu_shaders.slabs import SlabLayout, SlabPairs


def test_slab_layout_covers_every_slice_once():
    lay = SlabLayout(res_z=103, slab_slices=10, overlap=1)
    cores = [lay.core(i) for i in range(lay.n_slabs)]
    assert cores[0] == (0, 10) and cores[-1] == (100, 103) and lay.n_slabs == 11
    covered = np.concatenate([np.arange(*c) for c in cores])
    assert np.array_equal(covered, np.arange(103))
    assert lay.resident(3) == (29, 41) and lay.layer_base(3) == 29 and lay.texture_depth == 12


def test_budget_decides_slab_depth():
    lay = SlabLayout.from_budget(64, 32, 500, budget_bytes=64 * 32 * 8 * 50, overlap=1)
    assert lay.slab_slices == 48 and lay.texture_depth == 50
    tiny = SlabLayout.from_budget(64, 32, 500, budget_bytes=10)      # smaller than one slice
    assert tiny.slab_slices == 1 and tiny.n_slabs == 500


def test_slab_pairs_are_the_pairs_of_resident_slices():
    rng = np.random.default_rng(0)
    pairs = np.column_stack([rng.integers(0, 50, 400), rng.integers(0, 40, 400)]).astype(np.float32)
    lay = SlabLayout(40, 7, overlap=1)
    sp = SlabPairs(pairs)
    total = 0
    for i in range(lay.n_slabs):
        a, b = lay.resident(i)
        got = sp.for_slab(lay, i)
        expect = pairs[(pairs[:, 1] >= a) & (pairs[:, 1] < b)]
        assert sorted(map(tuple, got)) == sorted(map(tuple, expect))
        total += len(got)
    culled = np.zeros(50, bool)
    culled[:25] = True
    assert all((sp.for_slab(lay, i, culled)[:, 0] >= 25).all() for i in range(lay.n_slabs))


def test_slab_pairs_hold_the_last_slices_of_a_16_bit_grid():
    # slices below 2^16 - 1 are kept as 16-bit keys: the last slab's end (2^16 + 2 here)
    # is clipped to 2^16 - 1, past every slice
    pairs = np.array([[0, 65533], [1, 65534], [2, 65534], [3, 3]], np.float32)
    lay = SlabLayout(65538, 6)   # the last slab: slices [65532, 65538)
    sp = SlabPairs(pairs)
    assert sp.slices.dtype == np.uint16
    assert sorted(sp.for_slab(lay, lay.n_slabs - 1)[:, 0]) == [0, 1, 2]
    assert list(sp.particles_from(65534)) == [1, 2] and len(sp.particles_from(65535)) == 0
    # a slice at 2^16 - 1, which a clipped key could not pass: 64-bit keys
    pairs[1:3, 1] = 65535
    sp = SlabPairs(pairs)
    assert sorted(sp.for_slab(lay, lay.n_slabs - 1)[:, 0]) == [0, 1, 2]
    assert list(sp.particles_from(65535)) == [1, 2]
    # no pairs at all (nothing in view): every slab is empty
    none = SlabPairs(np.zeros((0, 2), np.float32))
    assert len(none.for_slab(lay, 3)) == 0 and len(none.particles_from(0)) == 0


@pytest.mark.parametrize("shape", [(1, 1), (5, 7), (33, 17), (64, 64)])
def test_mipmap_texel_is_opaque_iff_all_its_pixels_are(shape):
    rng = np.random.default_rng(1)
    T = np.where(rng.uniform(size=shape) < 0.8, 0.001, 0.9)
    levels = opacity_mipmap(T, 0.01)
    assert levels[-1].shape == (1, 1)
    base = T < 0.01
    for L, lvl in enumerate(levels):
        s = 2 ** L
        for j in range(lvl.shape[0]):
            for i in range(lvl.shape[1]):
                block = base[j * s:(j + 1) * s, i * s:(i + 1) * s]
                assert lvl[j, i] == block.all()


def test_a_particle_is_culled_only_when_all_it_covers_is_opaque():
    T = np.full((40, 60), 0.5)
    T[:, 8:56] = 1e-4                          # an opaque band, 48 pixels wide
    levels = opacity_mipmap(T, 1e-3)
    cx = np.array([30.0, 30.0, 9.0, 30.0, -50.0])
    cy = np.array([20.0, 20.0, 20.0, 20.0, 20.0])
    r = np.array([3.0, 9.5, 2.0, 30.0, 3.0])
    got = occluded(levels, cx, cy, r)
    # inside; inside but its 32-pixel texels reach the clear edge (the rule is conservative);
    # crossing the band's edge; larger than the band; off-screen (nothing to draw)
    assert got.tolist() == [True, False, False, False, True]
    # brute force: culled circles never cover a transparent pixel centre
    rng = np.random.default_rng(3)
    cx, cy, r = rng.uniform(0, 60, 3000), rng.uniform(0, 40, 3000), rng.uniform(0.1, 15, 3000)
    got = occluded(levels, cx, cy, r)
    px, py = np.meshgrid(np.arange(60) + 0.5, np.arange(40) + 0.5)
    clear = T >= 1e-3
    for i in np.flatnonzero(got):
        inside = (px - cx[i]) ** 2 + (py - cy[i]) ** 2 <= r[i] ** 2
        assert not (inside & clear).any()
    assert got.sum() > 100


def test_screen_circle_bounds_the_projected_sphere():
    rng = np.random.default_rng(4)
    view = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-2, 2, 200),
                            rng.uniform(1, 9, 200)])
    R = rng.uniform(0.05, 0.8, 200)
    tx, ty, w, h = 0.5, 0.4, 80, 64
    cx, cy, r = screen_circles(view, R, PerspectiveGrid(w, h, 1, tx, ty, 1.0, 9.0), w, h)
    u = rng.normal(size=(200, 500, 3))
    u *= (R[:, None] / np.linalg.norm(u, axis=2))[..., None]
    p = view[:, None, :] + u
    px = (p[..., 0] / p[..., 2] / tx + 1) * 0.5 * w
    py = (p[..., 1] / p[..., 2] / ty + 1) * 0.5 * h
    dist = np.hypot(px - cx[:, None], py - cy[:, None])
    ok = np.isfinite(r)
    assert np.all(dist[ok] <= r[ok, None] * (1 + 1e-9))


def test_particle_slice_ranges_and_tile_ranges_match_brute_force():
    from gpu_shaders.slabs import particle_slice_ranges, tile_slice_ranges
    rng = np.random.default_rng(2)
    n, w, h, tile = 60, 50, 37, 8
    counts = rng.integers(0, 4, n)                      # some particles have no pairs
    counts[3] = 2
    pid = np.repeat(np.arange(n), counts)
    k = rng.integers(0, 90, len(pid))
    first, last = particle_slice_ranges(np.column_stack([pid, k]).astype(np.float32), n)
    for j in range(n):
        mine = k[pid == j]
        assert (first[j], last[j]) == ((mine.min(), mine.max()) if len(mine) else
                                       (np.iinfo(np.int64).max, -1))
    cx, cy = rng.uniform(-10, w + 10, n), rng.uniform(-10, h + 10, n)
    r = rng.uniform(0, 12, n)
    r[3] = np.inf                                       # reaches the eye plane: everywhere
    got = tile_slice_ranges(cx, cy, r, first, last, w, h, tile, margin=1.5)
    ty, tx = got.shape[:2]
    assert (ty, tx) == (-(-h // tile), -(-w // tile))
    rr = np.minimum(r, 2.0 * (w + h)) + 1.5
    in_image = (cx + rr >= 0) & (cx - rr < w) & (cy + rr >= 0) & (cy - rr < h) & (last >= first)
    for j in range(ty):
        for i in range(tx):   # the tile's pixel area [i t, (i + 1) t) x [j t, (j + 1) t)
            box = ((cx + rr >= i * tile) & (cx - rr < (i + 1) * tile) & (cy + rr >= j * tile)
                   & (cy - rr < (j + 1) * tile)) | _edge(cx, cy, rr, i, j, tx, ty, tile)
            hits = box & in_image
            expect = (first[hits].min(), last[hits].max() + 1) if hits.any() else \
                (np.iinfo(np.int64).max, 0)
            assert tuple(got[j, i]) == expect, (i, j)
            # every circle over the tile is in its range (the box only adds particles)
            near = np.hypot(np.clip(cx, i * tile, (i + 1) * tile) - cx,
                            np.clip(cy, j * tile, (j + 1) * tile) - cy) <= rr
            assert not np.any(near & in_image & ~hits)
    assert (got[..., 0] <= first[3]).all() and (got[..., 1] > last[3]).all()   # everywhere


def _edge(cx, cy, rr, i, j, tx, ty, tile):
    """Boxes beyond the image's last tile row/column count for that tile (clipped)."""
    x_hit = ((cx + rr >= i * tile) & (cx - rr < (i + 1) * tile)) | \
        ((i == tx - 1) & (cx - rr >= tx * tile)) | ((i == 0) & (cx + rr < 0))
    y_hit = ((cy + rr >= j * tile) & (cy - rr < (j + 1) * tile)) | \
        ((j == ty - 1) & (cy - rr >= ty * tile)) | ((j == 0) & (cy + rr < 0))
    return x_hit & y_hit
