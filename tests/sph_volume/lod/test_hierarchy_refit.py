"""Refitting a hierarchy to the next time step (sph_volume/lod/refit.py, issue 16)."""
import numpy as np
import pytest

from sph_volume.frustum.camera import Camera
from sph_volume.lod.hierarchy import HierarchySettings, build
from sph_volume.lod.refit import drift, refit
from sph_volume.lod.select import select
from sph_volume.particles import Particles
from tests.sph_volume.lod.test_hierarchy import random_cloud

RTOL = 1e-12
SETTINGS = [HierarchySettings(bin_level=1, max_leaf_size=16),
            HierarchySettings(bin_level=2, max_leaf_size=8, field_weighting="mass")]


def shuffled(p, perm):
    """``p`` in another order (a reader may return the next step's particles in any order)."""
    return Particles(p.positions[perm], p.smoothing_length[perm], p.mass[perm],
                     p.density[perm], {k: v[perm] for k, v in p.fields.items()})


def next_step(p, seed):
    """Every particle moved (a swirl, plus noise) with new h, density and fields; shuffled."""
    rng = np.random.default_rng(seed)
    x = p.positions - 0.5
    angle = 0.4 * np.exp(-4.0 * (x ** 2).sum(1))
    c, s = np.cos(angle), np.sin(angle)
    moved = np.stack([c * x[:, 0] - s * x[:, 1], s * x[:, 0] + c * x[:, 1], x[:, 2]], 1)
    moved += 0.5 + 0.01 * rng.normal(size=moved.shape)
    n = len(p)
    q = Particles(moved, p.smoothing_length * rng.uniform(0.9, 1.1, n),
                  p.mass * rng.uniform(0.95, 1.05, n), p.density * rng.uniform(0.8, 1.2, n),
                  {k: v + rng.normal(size=n) for k, v in p.fields.items()})
    perm = rng.permutation(n)
    return shuffled(q, perm), perm


@pytest.fixture(scope="module")
def cloud():
    return random_cloud(n=6000, seed=3)


@pytest.fixture(scope="module", params=range(len(SETTINGS)), ids=lambda i: f"s{i}")
def steps(request, cloud):
    """(step 0, its hierarchy, step 1, its ids, the refit hierarchy)."""
    ids0 = np.arange(len(cloud)) + 1000
    h0 = build(cloud, SETTINGS[request.param], keep_membership=True)
    p1, perm = next_step(cloud, seed=request.param)
    ids1 = ids0[perm]
    return cloud, h0, p1, ids1, refit(h0, p1, ids0, ids1)


def test_refit_of_an_unchanged_step_is_the_build_bit_for_bit(cloud):
    ids = np.arange(len(cloud))
    for settings in SETTINGS:
        h = build(cloud, settings, keep_membership=True)
        perm = np.random.default_rng(5).permutation(len(cloud))
        again = refit(h, shuffled(cloud, perm), ids, ids[perm])
        assert np.array_equal(again.records, h.records)
        assert np.array_equal(again.bound_lo, h.bound_lo)
        assert np.array_equal(again.bound_hi, h.bound_hi)
        assert np.array_equal(perm[again.order], h.order)     # the same particles


def members(h):
    """For every item, the originals it stands for: (item of each (item, original) pair,
    original) by following the membership chain up from every original."""
    n = h.n_original
    item, orig = [np.arange(n)], [np.arange(n)]
    cur, who = np.arange(n), np.arange(n)
    while len(cur):
        cur = h.feeds[cur]
        keep = cur >= 0
        cur, who = cur[keep], who[keep]
        item.append(cur)
        orig.append(who)
    return np.concatenate(item), np.concatenate(orig)


def test_every_rep_holds_the_new_mass_volume_and_field_integral_of_its_members(steps):
    _, _, p1, _, h = steps
    item, orig = members(h)
    m, v = h.mass, h.mass / h.density
    for got, per_original in [(m, m[:h.n_original]), (v, v[:h.n_original])] + [
            (v * h.fields[:, i] if h.settings.field_weighting == "volume" else
             m * h.fields[:, i], (v if h.settings.field_weighting == "volume" else m)
             [:h.n_original] * h.fields[:h.n_original, i]) for i in range(len(h.field_names))]:
        want = np.bincount(item, weights=per_original[orig], minlength=h.n_items)
        assert np.allclose(got, want, rtol=RTOL, atol=0), "a rep lost or gained some"
    assert np.array_equal(h.n_members, np.bincount(item, minlength=h.n_items))
    # and the originals are the new step's particles
    assert np.array_equal(h.positions[:h.n_original], p1.positions[h.order])
    assert np.isclose(m[:h.n_original].sum(), p1.mass.sum(), rtol=RTOL)


@pytest.mark.parametrize("threshold", [0.0, 1.0, 4.0, 1e9])
def test_selected_particles_keep_the_total_mass_and_volume(steps, threshold):
    _, _, p1, _, h = steps
    camera = Camera.look_at((0.5, -3.0, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), np.radians(60),
                            1.0, 0.1, 10.0)                  # the whole step in view
    q = select(h, camera, 64, threshold).particles()
    assert np.isclose(q.mass.sum(), p1.mass.sum(), rtol=RTOL, atol=0)
    assert np.isclose((q.mass / q.density).sum(), (p1.mass / p1.density).sum(),
                      rtol=RTOL, atol=0)
    if threshold == 0.0:                                     # exactly the new particles
        assert len(q) == len(p1)
        assert np.array_equal(np.sort(q.positions, axis=0), np.sort(p1.positions, axis=0))
    if threshold == 1e9:
        assert len(q) < len(p1) / 4                          # reps were used


def test_bounds_hold_the_support_of_everything_below(steps):
    _, h0, _, _, h = steps
    lo, hi = h.bound_lo, h.bound_hi
    rad = 2.0 * h.smoothing_length
    x = h.positions
    eps = 1e-12
    for k in range(h.n_nodes):
        r = slice(h.rep_start[k], h.rep_end[k])
        assert (np.all(x[r] - rad[r, None] >= lo[k] - eps)
                and np.all(x[r] + rad[r, None] <= hi[k] + eps))
        o = slice(h.orig_start[k], h.orig_end[k])            # every original of the subtree
        assert (np.all(x[o] - rad[o, None] >= lo[k] - eps)
                and np.all(x[o] + rad[o, None] <= hi[k] + eps))
        c = slice(h.child_start[k], h.child_start[k] + h.child_count[k])
        assert np.all(lo[c] >= lo[k]) and np.all(hi[c] <= hi[k])
    assert drift(h0, h) > 1.0             # the particles did move apart from their leaves
    assert drift(h0, h0) == 1.0


def test_a_refit_can_be_refit_again(steps):
    _, _, p1, ids1, h1 = steps
    p2, perm = next_step(p1, seed=11)
    h2 = refit(h1, p2, ids1, ids1[perm])
    assert np.isclose(h2.mass[h2.rep_start[0]:h2.rep_end[0]].sum(), p2.mass.sum(), rtol=RTOL)
    assert np.array_equal(h2.positions[:h2.n_original], p2.positions[h2.order])


def test_refit_refuses_what_it_cannot_follow(cloud):
    ids = np.arange(len(cloud))
    h = build(cloud, SETTINGS[0], keep_membership=True)
    with pytest.raises(ValueError, match="ids differ"):
        refit(h, cloud, ids, ids + 1)
    with pytest.raises(ValueError, match="not unique"):
        refit(h, cloud, ids, np.where(ids == 1, 0, ids))
    with pytest.raises(ValueError, match="membership"):
        refit(build(cloud, SETTINGS[0]), cloud, ids, ids)
    fewer = shuffled(cloud, np.arange(len(cloud) - 1))
    with pytest.raises(ValueError, match="rebuild"):
        refit(h, fewer, ids, ids[:-1])
