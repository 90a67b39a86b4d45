"""Camera cascades (sph_volume/write/cascades.py): nested lattices, a partition of the baked
box, voxels about a pixel at every depth, and the voxel budget."""
import numpy as np

from sph_volume.frustum.camera import Camera
from sph_volume.write.cascades import (DepthRule, cascade_box, cascade_boxes, fit_voxel,
                                       plan_cascades)

V0 = 0.05


LO, HI = np.array([-0.3, -0.2, -0.1]), np.array([0.6, 0.5, 0.7])


def oblique_rule(near=0.15):
    """A camera looking down a diagonal (every axis's term counts) at the box [LO, HI],
    whose nearest corner is at depth ``near`` and its farthest at about 10 x near."""
    forward = np.array([0.5, 0.6, -0.62])
    forward /= np.linalg.norm(forward)
    eye = np.array([LO[0], LO[1], HI[2]]) - near * forward
    return DepthRule(eye, forward, near)


def owners(plan, points):
    """How many cascades own each world point (brute force: the voxel holding it, from
    each cascade's box alone)."""
    count = np.zeros(len(points), int)
    for c in plan:
        index = np.floor((points - c.box.lo) / c.box.voxel).astype(int)
        inside = np.all((index >= 0) & (index < c.box.shape), axis=1)
        i = index[inside]
        count[np.flatnonzero(inside)] += c.owned[i[:, 0], i[:, 1], i[:, 2]]
    return count


def test_every_point_of_the_box_lies_in_exactly_one_cascades_owned_voxels():
    """Every finest voxel's centre of the coarsest cascade's box, and random points: one
    owner each; cascades 0-3 all own some (mutation: a voxel kept when its own level
    reaches its cascade, without its parent's test, gives points owned twice)."""
    lo, hi = LO, HI
    rule = oblique_rule()
    plan = plan_cascades(lo, hi, V0, rule, max_cascades=4)
    assert [c.index for c in plan] == [0, 1, 2, 3]
    outer = cascade_box(lo, hi, V0, 3, np.inf)       # the coarsest cascade's voxels
    assert np.all(outer.lo <= lo) and np.all(outer.hi >= hi)
    axes = [outer.lo[a] + (np.arange(round(outer.shape[a] * 8)) + 0.5) * V0 for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(1)
    points = np.vstack([points, outer.lo + rng.uniform(size=(20000, 3)) * (outer.hi - outer.lo)])
    assert np.all(owners(plan, points) == 1)


def test_the_lattices_nest():
    """A voxel of cascade k + 1 is 2 x 2 x 2 of cascade k: every face of a coarse voxel
    is a face of the finest lattice, (m - 1/2) v_0."""
    plan = plan_cascades(LO, HI, V0, oblique_rule(), 4)
    for c in plan:
        faces = np.concatenate([c.box.lo, c.box.lo + c.box.voxel])
        assert c.box.voxel == V0 * 2 ** c.index
        assert np.allclose(faces / V0 + 0.5, np.round(faces / V0 + 0.5), atol=1e-9)


def test_a_voxel_is_about_a_pixel_at_its_depth():
    """Each owned voxel's size over its nearest point's depth is at most v_0 / near (the
    finest's at near); at least half that, but for the voxels whose parent reaches
    across near x 2^(k+1) (its depth spread: the parent's size x sum |forward|), and for
    cascade 0 (which has nothing finer) and the last (capped)."""
    rule = oblique_rule()
    for c in plan_cascades(LO, HI, V0, rule, 4):
        q = [(c.box.first[a] + np.arange(c.box.shape[a])) * 2 ** c.index for a in range(3)]
        depth = rule.nearest(q, V0, 2 ** c.index)[c.owned]
        ratio = c.box.voxel / np.maximum(depth, rule.near) / (V0 / rule.near)
        assert ratio.max() <= 1 + 1e-12
        if 0 < c.index < 3:
            top = rule.near * 2 ** (c.index + 1)
            spread = 2 * c.box.voxel * np.abs(rule.forward).sum()
            assert ratio.min() > 0.5 * top / (top + spread) - 1e-12


def test_an_orthographic_camera_gets_one_grid_and_a_perspective_one_cascades():
    ortho = Camera.look_at([0, -5, 0], [0, 0, 0], ortho_height=2.0)
    assert DepthRule.of_camera(ortho, 0.01, 100) is None
    assert len(plan_cascades([-1, -1, -1], [1, 1, 1], 0.1, None)) == 1
    camera = Camera.look_at([0, -3, 0], [0, 0, 0], fov_y=np.radians(40.0))
    pixel = float(camera.voxel_width(1.5, 100))          # a pixel at depth 1.5
    rule = DepthRule.of_camera(camera, pixel, 100)
    assert np.isclose(rule.near, 1.5) and np.allclose(rule.forward, [0, 1, 0])
    assert [c.index for c in plan_cascades([-1, -1, -1], [1, 1, 1], pixel, rule)] == [0, 1]


def test_the_budget_coarsens_the_finest_voxels():
    lo, hi, rule = LO, HI, oblique_rule()
    full = sum(b.voxels for _, b in cascade_boxes(lo, hi, V0 / 4, rule))
    voxel = fit_voxel(lo, hi, V0 / 4, rule, budget=full // 10)
    assert voxel > V0 / 4
    assert sum(b.voxels for _, b in cascade_boxes(lo, hi, voxel, rule)) <= full // 10
