import numpy as np
import pytest

from sph_volume.camera import Camera, fit_near_far
from sph_volume.perspective_grid import PerspectiveGrid


def make_grid(near=0.5, far=50.0, res=(96, 64), fov=50.0, **kw):
    cam = Camera.look_at((0, -10, 0), (0, 0, 0), fov_y=np.radians(fov), aspect=res[0] / res[1],
                         near=near, far=far)
    return cam, PerspectiveGrid.from_camera(cam, *res, **kw)


@pytest.mark.parametrize("near,far", [(0.5, 50.0), (1e-6, 1.0), (1e3, 1e9)])
def test_mapping_round_trips(near, far):
    _, g = make_grid(near, far)
    rng = np.random.default_rng(3)
    s = rng.uniform([0, 0, 0], [g.res_x, g.res_y, g.res_z], size=(5000, 3))
    back = g.to_grid(g.to_view(s))
    assert np.max(np.abs(back - s)) < 1e-9
    v = g.to_view(s)
    assert np.max(np.abs(g.to_view(g.to_grid(v)) - v) / np.abs(v).max(axis=0)) < 1e-12


def test_mapping_matches_the_papers_formulas():
    cam, g = make_grid()
    x, y, z = 0.3, -0.2, 7.0
    k = g.res_x / 2
    assert np.isclose(g.s_x(x, z), (x / (z * cam.tan_x) + 1) * k, rtol=1e-14)
    m = g.res_y / (2 * cam.tan_y) * np.log(g.far / g.near)
    assert np.isclose(g.s_z(z), m * np.log(z / g.near) / np.log(g.far / g.near), rtol=1e-12)
    assert np.isclose(m, g.res_z, rtol=1e-9)  # far was moved to the last slice's edge
    assert g.far >= cam.far


@pytest.mark.parametrize("res_y", [8, 64, 1024])
@pytest.mark.parametrize("near,far", [(0.5, 50.0), (1e-6, 1.0)])
def test_voxels_are_cubic_at_every_depth(res_y, near, far):
    _, g = make_grid(near, far, res=(res_y, res_y))
    edges = g.slice_edges()
    depth = np.diff(edges)
    width = g.voxel_width(np.sqrt(edges[:-1] * edges[1:]))
    ratio = depth / width
    assert np.all(np.abs(ratio - 1) < 0.01), (ratio.min(), ratio.max())


def test_depth_scale_and_max_slices():
    _, g1 = make_grid()
    _, g2 = make_grid(depth_scale=2.0)
    assert abs(g2.res_z - g1.res_z / 2) <= 1
    _, g3 = make_grid(max_slices=10)
    assert g3.res_z == 10 and np.isclose(g3.far, 50.0)


def test_slice_ranges_are_the_slices_whose_centre_plane_cuts_the_support():
    _, g = make_grid()
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.1, 60, 2000)
    radius = rng.uniform(1e-3, 3, 2000)
    first, last = g.slice_ranges(depth, radius)
    centres = g.slice_centres()
    cut = np.abs(centres[None, :] - depth[:, None]) < radius[:, None]
    for i in range(0, 2000, 7):
        hit = np.flatnonzero(cut[i])
        if len(hit):
            assert (first[i], last[i]) == (hit[0], hit[-1])
        else:
            assert last[i] < first[i]


def test_fit_near_far_hugs_the_supports_in_view():
    cam = Camera.look_at((0, -10, 0), (0, 0, 0), fov_y=np.radians(40), near=0.01, far=1e4)
    pos = np.array([[0, 0, 0], [0, 3, 0], [0, -4, 0], [100, 0, 0]], float)  # last: out of view
    r = np.array([1.0, 0.5, 0.25, 1.0])
    fitted, vis = fit_near_far(cam, pos, r)
    assert vis.tolist() == [True, True, True, False]
    assert np.isclose(fitted.near, 6 - 0.25) and np.isclose(fitted.far, 13.5)


def test_fit_keeps_a_particle_outside_the_frustum_whose_support_reaches_in():
    cam = Camera.look_at((0, -10, 0), (0, 0, 0), fov_y=np.radians(40), near=0.01, far=1e4)
    edge = 10 * np.tan(np.radians(20))  # frustum half-width at the target depth
    pos = np.array([[edge + 0.5, 0, 0]])
    assert fit_near_far(cam, pos, np.array([1.0]))[1][0]
    assert not fit_near_far(cam, pos, np.array([0.3]))[1][0]


def test_fit_floors_near_when_the_eye_is_inside_the_data():
    cam = Camera.look_at((0, 0, 0), (0, 1, 0), fov_y=np.radians(40), near=1e-9, far=1e4)
    pos = np.array([[0, 0.0, 0], [0, 5, 0]])
    fitted, _ = fit_near_far(cam, pos, np.array([1.0, 1.0]))
    assert np.isclose(fitted.far, 6.0) and np.isclose(fitted.near, 6e-6)
