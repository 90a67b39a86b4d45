import numpy as np
import pytest

from tests.cpu_expect import brute_force_ray_pairs

from sph_volume.frustum.camera import Camera, fit_near_far
from sph_volume.frustum.perspective_grid import PerspectiveGrid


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
    assert np.isclose(g.s_y(y, z), (y / (z * cam.tan_y) + 1) * (g.res_y / 2), rtol=1e-14)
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


# -- every camera: orthographic, lens shift, clip range ----------------------------------
from sph_volume.frustum.camera import blender_lens, in_frustum  # noqa: E402
from sph_volume.errors import SPHVolumeError  # noqa: E402


def lens_camera(kind, near=0.5, far=50.0, aspect=1.5):
    """A perspective, shifted perspective, orthographic and shifted orthographic camera."""
    lens = {"persp": {}, "shifted": dict(shift_x=0.3, shift_y=-0.2),
            "ortho": dict(ortho_height=6.0), "ortho_shifted": dict(ortho_height=6.0,
                                                                   shift_x=2.5, shift_y=1.0)}
    return Camera.look_at((0, -10, 0), (0, 0, 0), fov_y=np.radians(50), aspect=aspect,
                          near=near, far=far, **lens[kind])


KINDS = ["persp", "shifted", "ortho", "ortho_shifted"]


@pytest.mark.parametrize("kind", KINDS)
def test_grid_columns_are_the_cameras_pixels_and_round_trip(kind):
    cam = lens_camera(kind)
    g = PerspectiveGrid.from_camera(cam, 48, 32)
    rng = np.random.default_rng(1)
    s = rng.uniform([0, 0, 0], [g.res_x, g.res_y, g.res_z], size=(4000, 3))
    v = g.to_view(s)
    assert np.max(np.abs(g.to_grid(v) - s)) < 1e-9
    # the camera's own projection puts grid coordinate s at s / res of its window
    ndc = cam.to_ndc(v)
    assert np.allclose((ndc + 1) / 2 * [g.res_x, g.res_y], s[:, :2], rtol=0, atol=1e-9)


@pytest.mark.parametrize("depth_scale", [1.0, 0.5])
def test_orthographic_voxels_are_cubic_and_slices_linear(depth_scale):
    cam = lens_camera("ortho", near=2.0, far=40.0)
    g = PerspectiveGrid.from_camera(cam, 48, 32, depth_scale=depth_scale)
    pixel = 6.0 / 32                                   # ortho height / res_y, at every depth
    assert np.allclose(g.voxel_width(np.array([2.0, 20.0, 40.0])), pixel, rtol=1e-14)
    thick = np.diff(g.slice_edges())
    assert np.allclose(thick, thick[0], rtol=1e-12)                 # linear spacing
    # cubic (x depth_scale): whole slices from near, the last one reaching past far
    assert np.allclose(thick, pixel * depth_scale, rtol=1e-12)
    assert g.res_z == int(np.ceil(38.0 / (pixel * depth_scale)))
    assert g.near == 2.0 and 40.0 <= g.far < 40.0 + pixel * depth_scale
    assert np.all(g.ray_length_factor(np.arange(48), np.arange(32)[:, None]) == 1.0)
    capped = PerspectiveGrid.from_camera(cam, 48, 32, max_slices=10)
    assert capped.res_z == 10 and np.allclose(np.diff(capped.slice_edges()), 3.8)


@pytest.mark.parametrize("kind", KINDS)
def test_frustum_test_is_the_window_pyramid_or_box(kind):
    """A sphere is in view iff a point of it is inside the window (in front): sampled
    points inside are never missed, and spheres the test rejects have no point inside."""
    cam = lens_camera(kind, near=1e-3, far=1e3)
    rng = np.random.default_rng(2)
    view = np.column_stack([rng.uniform(-15, 15, 3000), rng.uniform(-10, 10, 3000),
                            rng.uniform(-2, 20, 3000)])
    r = rng.uniform(0.05, 2.0, 3000)
    u = rng.normal(size=(3000, 300, 3))
    pts = view[:, None] + u / np.linalg.norm(u, axis=2)[..., None] * r[:, None, None] \
        * rng.uniform(0, 1, (3000, 300, 1)) ** (1 / 3)
    ndc = cam.to_ndc(pts.reshape(-1, 3)).reshape(3000, 300, 2)
    seen = ((np.abs(ndc) <= 1).all(-1) & (pts[..., 2] > 0)).any(1)
    got = in_frustum(cam, view, r)
    assert seen.sum() > 300 and (~got).sum() > 300
    assert np.all(got[seen])
    if kind.startswith("ortho"):    # far outside the box but inside a pinhole's pyramid
        far_out = np.array([[cam.shift_x + cam.tan_x + 3.0, cam.shift_y, 500.0]])
        assert not in_frustum(cam, far_out, np.array([1.0]))[0]


def test_lod_culls_to_the_window_and_keeps_orthographic_bins_constant_with_depth():
    from sph_volume.lod.hierarchy import build
    from sph_volume.lod.select import select
    from tests.sph_volume.lod.test_hierarchy import random_cloud, represented_count

    p = random_cloud(n=20000)
    h = build(p, keep_membership=True)
    c = p.positions.mean(0)
    ortho = Camera.look_at(c + (0.3, -3.0, 0.2), c, ortho_height=0.6, shift_x=0.2, near=0.01,
                           far=10.0)
    shifted = Camera.look_at(c + (0.3, -3.0, 0.2), c, fov_y=np.radians(20), shift_x=0.2,
                             near=0.01, far=10.0)
    for cam in (ortho, shifted):   # every original the window sees, exactly once
        visible = in_frustum(cam, cam.to_view(p.positions), 2 * p.smoothing_length)[h.order]
        count = represented_count(h, select(h, cam, 32, 0.0).index())
        assert count.max() <= 1 and np.all(count[visible] == 1) and visible.sum() > 1000
        assert (~visible).sum() > 1000 and count[~visible].sum() < (~visible).sum()   # culled
    # orthographic: a voxel is ortho_height / 32 wide at every depth, and so is the bin
    # limit (a pinhole's limit grows with depth: 3x as wide at the cloud's depth of ~3)
    assert ortho.voxel_width(np.array([0.1, 100.0]), 32).tolist() == [0.6 / 32] * 2
    sel = select(h, ortho, 32, 1.0)
    bins = h.bin_size(h.level[sel.rep_nodes])
    assert len(bins) and np.all(bins < 0.6 / 32)


@pytest.mark.parametrize("kind", KINDS)
def test_screen_circles_bound_the_projected_sphere(kind):
    from gpu_shaders.culling.occlusion import screen_circles
    cam = lens_camera(kind, near=1e-3, far=1e3)
    g = PerspectiveGrid.from_camera(cam, 40, 32)
    rng = np.random.default_rng(4)
    view = np.column_stack([rng.uniform(-4, 4, 200), rng.uniform(-4, 4, 200),
                            rng.uniform(1, 9, 200)])
    R = rng.uniform(0.05, 0.8, 200)
    w, h = 80, 64
    cx, cy, r = screen_circles(view, R, g, w, h)
    u = rng.normal(size=(200, 500, 3))
    pts = view[:, None, :] + u * (R[:, None] / np.linalg.norm(u, axis=2))[..., None]
    ndc = cam.to_ndc(pts.reshape(-1, 3)).reshape(200, 500, 2)
    px, py = (ndc[..., 0] + 1) * 0.5 * w, (ndc[..., 1] + 1) * 0.5 * h
    dist = np.hypot(px - cx[:, None], py - cy[:, None])
    ok = np.isfinite(r)
    assert ok.sum() > 150 and np.all(dist[ok] <= r[ok, None] * (1 + 1e-9))
    if kind.startswith("ortho"):   # the shadow of a sphere is exactly its radius wide
        assert np.allclose(dist.max(1), r, rtol=1e-2)


@pytest.mark.parametrize("kind", KINDS)
def test_reference_rays_meet_every_support_they_cross(kind):
    from sph_volume.reference.rays import pixel_bounds, pixel_rays, ray_pairs
    cam = lens_camera(kind, near=0.05, far=1e3)
    rng = np.random.default_rng(9)
    view = np.column_stack([rng.uniform(-6, 6, 400), rng.uniform(-4, 4, 400),
                            rng.uniform(-0.5, 8, 400)])
    radius = rng.uniform(0.05, 1.5, 400)
    w, h = 30, 20
    rays = pixel_rays(cam, w, h, (0, 0, w, h))
    # every ray goes through its pixel centre on the window, at any depth
    origin = np.zeros_like(rays.dirs) if rays.origin is None else rays.origin
    for z in (1.0, 7.0):
        ndc = cam.to_ndc(origin + z * rays.dirs).reshape(h, w, 2)
        assert np.allclose(ndc[..., 0], (np.arange(w) + 0.5) / w * 2 - 1, atol=1e-12)
        assert np.allclose(ndc[..., 1], 1 - (np.arange(h)[:, None] + 0.5) / h * 2, atol=1e-12)
    got = ray_pairs(rays, view, radius, pixel_bounds(cam, view, radius, w, h, (0, 0, w, h)),
                    cam.near, cam.far)
    expect = brute_force_ray_pairs(rays, view, radius, cam.near, cam.far)
    assert len(expect) > 500
    assert set(zip(got.particle, got.ray)) == set(map(tuple, expect))


def test_blender_lens_rules():
    """Blender's BKE_camera_params: the fitted side spans sensor / lens (ortho_scale), the
    shift is in units of that span (checked against Blender itself in test_cameras.py)."""
    kw = dict(lens=50.0, ortho_scale=8.0, sensor_width=36.0, sensor_height=24.0,
              shift_x=0.1, shift_y=-0.25)
    wide = blender_lens("ORTHO", sensor_fit="AUTO", width=200, height=100, **kw)
    assert wide["ortho_height"] == 4.0 and (wide["shift_x"], wide["shift_y"]) == (0.8, -2.0)
    tall = blender_lens("ORTHO", sensor_fit="AUTO", width=100, height=200, **kw)
    assert tall["ortho_height"] == 8.0
    vert = blender_lens("PERSP", sensor_fit="VERTICAL", width=200, height=100, **kw)
    assert np.isclose(np.tan(vert["fov_y"] / 2), 12.0 / 50.0)
    assert np.isclose(vert["shift_x"], 0.1 * 24.0 / 50.0)
    with pytest.raises(SPHVolumeError, match="'Pano' is panoramic.*perspective and orthographic"):
        blender_lens("PANO", sensor_fit="AUTO", width=10, height=10, name="Pano", **kw)


@pytest.mark.parametrize("kind", KINDS)
def test_fit_cuts_the_volume_at_the_clip_planes_exactly(kind):
    """A cloud straddling both clip planes: near = clip start, far = clip end exactly, and
    the grid's slices end there (nothing past the clip end is sampled)."""
    cam = lens_camera(kind, near=9.0, far=11.0)     # the cloud spans depths 8 .. 12
    rng = np.random.default_rng(3)
    pos = rng.uniform([-1, -2, -1], [1, 2, 1], size=(500, 3))
    fitted, vis = fit_near_far(cam, pos, np.full(500, 0.2))
    assert (fitted.near, fitted.far) == (9.0, 11.0) and vis.sum() > 200
    g = PerspectiveGrid.from_camera(fitted, 40, 30)
    assert g.slice_edges()[0] == 9.0 and np.isclose(g.slice_edges()[-1], 11.0, rtol=1e-15)
    first, last = g.slice_ranges(np.array([8.9, 11.1, 8.5, 11.5]), np.array([0.2, 0.2, 0.3, 0.3]),
                                 whole_slices=True)
    assert first[0] == 0 and last[1] == g.res_z - 1          # straddling supports kept
    assert last[2] < first[2] and last[3] < first[3]         # wholly outside: none


@pytest.mark.parametrize("kind", KINDS)
def test_whole_slices_stay_inside_the_clip_range(kind):
    """Cubic slices need whole slices: the grid's far edge moves out past the data, or,
    where the clip end cuts the data, its near edge moves in, never past a clip plane."""
    rng = np.random.default_rng(5)
    pos = rng.uniform([-1, -2, -1], [1, 2, 1], size=(500, 3))     # depths 9 .. 11 (+- 0.2)
    for clip, moved in (((1.0, 100.0), "far"), ((1.0, 10.5), "near")):
        cam = lens_camera(kind, near=clip[0], far=clip[1])
        fitted, _ = fit_near_far(cam, pos, np.full(500, 0.2))
        g = PerspectiveGrid.from_camera(fitted, 40, 30)
        assert clip[0] <= g.near and g.far <= clip[1] * (1 + 1e-15)
        if moved == "far":
            assert g.near == fitted.near and g.far > fitted.far
        else:
            assert g.far == fitted.far == clip[1] and g.near < fitted.near
        width = g.voxel_width(g.slice_centres())
        thick = np.diff(g.slice_edges())
        assert np.allclose(thick / width, 1.0, atol=0.01)        # cubic


@pytest.mark.parametrize("kind", KINDS)
def test_a_moved_camera_sees_the_moved_data_in_the_same_pixels(kind):
    """Camera.moved (how a render in the data's own frame maps the camera: x_file =
    R^T (x - t) / s): every point lands on the same window coordinates, depths and the
    clip range shrink by s (the orthographic window and its shift too)."""
    cam, _ = fit_near_far(lens_camera(kind, near=0.5, far=50.0), np.zeros((1, 3)),
                          np.array([1.0]))
    rng = np.random.default_rng(8)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot *= np.sign(np.linalg.det(rot))
    t, s = rng.normal(size=3), 2.5
    moved = cam.moved(rot.T @ (cam.position - t) / s, rot.T @ cam.rotation, s)
    x = rng.uniform(-3, 3, (100, 3))
    x_file = (x - t) @ rot / s
    v, v_file = cam.to_view(x), moved.to_view(x_file)
    assert np.allclose(moved.to_ndc(v_file), cam.to_ndc(v), rtol=0, atol=1e-12)
    assert np.allclose(v_file[:, 2] * s, v[:, 2], rtol=1e-12)
    assert np.allclose(np.array(moved.clip) * s, cam.clip) and np.isclose(moved.far * s, cam.far)



@pytest.mark.parametrize("kind", ["persp", "shifted", "ortho"])
def test_plane_box_holds_every_ray_that_meets_the_support(kind):
    """plane_box's image-plane box (x, y over plane_scale) of spheres between depths z_lo
    and z + r holds the image-plane point of every sampled point of each sphere in that
    depth range (the rays through it), and no face is more than 40% of the box's size
    beyond the samples' extremes (it is the corners of the sphere's box seen from both
    depths, loose by about half the slope where the sphere is: up to 31% here; 600
    directions per sphere). The one-division path and the plain min/max of four
    quotients (taken where some z_lo is not above 0) agree to the bit."""
    grid = PerspectiveGrid.from_camera(lens_camera(kind), 48, 32)
    rng = np.random.default_rng(11)
    n = 2000
    view = np.column_stack([rng.normal(0, 4, (n, 2)), rng.uniform(1.0, 40.0, n)])
    radius = rng.lognormal(-1.0, 1.0, n)
    z_lo = np.maximum(view[:, 2] - radius, 0.5 * view[:, 2])
    lo, hi = grid.plane_box(view, radius, z_lo)

    u = rng.normal(size=(600, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    points = view[:, None, :] + radius[:, None, None] * u
    inside = (points[..., 2] >= z_lo[:, None]) \
        & (points[..., 2] <= (view[:, 2] + radius)[:, None])
    a = points[..., :2] / grid.plane_scale(points[..., 2])[..., None]
    assert np.all(~inside[..., None] | (a >= lo[:, None] - 1e-12) & (a <= hi[:, None] + 1e-12))
    seen = inside.sum(axis=1) > 50
    size = (hi - lo)[seen]
    reach_lo = np.where(inside[..., None], a, np.inf).min(axis=1)[seen]
    reach_hi = np.where(inside[..., None], a, -np.inf).max(axis=1)[seen]
    assert seen.sum() > 1000
    assert np.all(reach_lo - lo[seen] < 0.4 * size) and np.all(hi[seen] - reach_hi < 0.4 * size)

    g_lo = grid.plane_scale(z_lo)[:, None]
    g_hi = grid.plane_scale(view[:, 2] + radius)[:, None]
    below, above = view[:, :2] - radius[:, None], view[:, :2] + radius[:, None]
    assert np.array_equal(lo, np.minimum(below / g_lo, below / g_hi))
    assert np.array_equal(hi, np.maximum(above / g_lo, above / g_hi))
    if not grid.ortho:   # one z_lo below 0 sends all through the general path
        z_any = np.r_[-1.0, z_lo[1:]]
        lo2, hi2 = grid.plane_box(view, radius, z_any)
        assert np.array_equal(lo2[1:], lo[1:]) and np.array_equal(hi2[1:], hi[1:])
