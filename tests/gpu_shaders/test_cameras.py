"""Every camera a scene has, on the GPU and in Blender: orthographic cameras, lens shift,
the clip range, and panoramic cameras refused.

GPU images are compared with the continuous reference (sph_volume.reference.continuous:
the exact float64 field integrated along each pixel-centre ray, no render grid), as in
tests/gpu_shaders/test_gpu_true_error.py: RGB error over the reference's RGB peak, RMS and max. The
perspective camera is the baseline: every other camera must do as well as it does on the
same cloud (bounds = the baseline's measured error times about 2, numbers in each test).
"""
import numpy as np
import pytest

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution
from tests.gpu_helpers import linear_extinction_table, reference_errors

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.operators.api import camera_from_scene
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.errors import SPHVolumeError
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

W, H = 48, 36
DIST = 4.0
FOV = np.radians(45.0)
POINT_EXACT = dict(EXACT, footprint="point")   # (geometry against pixel-centre rays)


@pytest.fixture(scope="module")
def cloud():
    p = clustered_cloud(n=1500, seed=4)
    tf = TransferFunction.preset("fire", float(np.quantile(p.density, 0.05)),
                                 float(p.density.max()), "log", 0.3)
    return p, tf


def lens(kind):
    """Camera keywords: a pinhole, a shifted pinhole, an orthographic camera framing the
    same cloud, and a shifted orthographic one."""
    ortho = dict(ortho_height=2.0 * DIST * np.tan(FOV / 2))
    return {"persp": {}, "shifted": dict(shift_x=0.12, shift_y=-0.08), "ortho": ortho,
            "ortho_shifted": dict(ortho, shift_x=0.5, shift_y=0.3)}[kind]


def camera(kind, near=1e-3, far=1e3):
    return Camera.look_at((0.3, -DIST, 0.8), (0.0, 0.0, 0.0), fov_y=FOV, aspect=W / H,
                          near=near, far=far, **lens(kind))


def errors(particles, cam, settings, window=None):
    """(RMS, max) of the GPU image against the continuous reference, over its RGB peak; and
    the render and the reference."""
    return reference_errors(particles, cam, settings, W, H, window)


@pytest.mark.parametrize("kind", ["persp", "shifted", "ortho", "ortho_shifted"])
def test_every_camera_renders_like_the_continuous_reference(cloud, kind):
    """Exact mode, half-deep slices, point sampling. Measured (llvmpipe, 48 x 36): persp
    3.8e-4 RMS / 2.0e-2 max, shifted 1.0e-4 / 4.2e-3, ortho 4.0e-4 / 1.9e-2, ortho shifted
    3.0e-4 / 1.3e-2: bounds twice the perspective baseline. (The camera's geometry against
    pixel-centre rays: the default footprint draws the cloud's sub-pixel particles as
    pixel masses, the box-filtered picture these rays do not see; test_gpu_true_error
    measures that trade.)"""
    p, tf = cloud
    settings = RenderSettings(transfer=tf, **dict(POINT_EXACT, depth_scale=0.5))
    rms, worst, res, _ = errors(p, camera(kind), settings)
    assert rms <= 8e-4 and worst <= 4e-2, (rms, worst)
    assert res.grid.ortho == kind.startswith("ortho")


@pytest.mark.parametrize("kind", ["shifted", "ortho_shifted"])
def test_voxel_averaging_is_exact_for_every_camera_under_a_linear_transfer_function(
        cloud, kind):
    """Extinction and colour linear in the field: a slice's optical depth is linear in the
    field, so the voxel-averaged footprint's ray rules (the kernel averaged along each
    pixel's ray through the slice) are exact, and any error in the rays' geometry shows.
    One ray per pixel at every size ("area" would average across pixels under 2 px,
    which the pixel-centre reference does not see), and kernels
    3x wider than the cloud's, so that no particle is under a pixel (those are drawn as
    mass shares). Measured on the central window (the
    reference is slow): RMS 1.2e-6 (shifted), 2.0e-6 (ortho shifted), max 1.1e-5, 5.5e-5;
    on the whole image, at a 4x longer unit length, the same 1.1-1.3e-6 RMS and 5-7e-5 max
    for the plain and shifted perspective and orthographic cameras alike, where point
    sampling is off by 9e-5 / 4.6e-3 (persp) and 3.7e-4 / 2.3e-2 (ortho): bounds about
    twice the worst."""
    p, _ = cloud
    wide = type(p)(p.positions, 3.0 * p.smoothing_length, p.mass, p.density, p.fields)
    linear = TransferFunction(linear_extinction_table(), 0.0, 3.0 * float(p.density.max()),
                              "linear", 0.0005)
    settings = RenderSettings(transfer=linear, footprint="average", **EXACT)
    rms, worst, res, _ = errors(wide, camera(kind), settings, window=(12, 9, 36, 27))
    assert not res.plan.mass_share.any()   # one ray per pixel
    assert rms <= 5e-6 and worst <= 1.2e-4, (rms, worst)


@pytest.mark.parametrize("kind", ["persp", "ortho_shifted"])
def test_the_default_settings_hold_for_every_camera(cloud, kind):
    """LOD, occlusion culling and ray termination on (their bins, circles and frustum are
    the orthographic ones), through 35 (ortho) and 79 (persp) slabs so that culling runs
    (this translucent cloud gives it nothing to cull, and the frame fits its pair budget,
    so LOD merges nothing; the orthographic screen circles are tested in
    tests/sph_volume/frustum/test_camera_grid.py). Measured 1.8e-3 RMS / 5.4e-2 max (persp:
    9.7e-4 / 3.0e-2; bpy 4.5 and 5.3 on llvmpipe and lavapipe alike): bounds about twice
    the orthographic one's."""
    p, tf = cloud
    settings = RenderSettings(transfer=tf, memory_budget_mb=0.2)   # slabs, so culling runs
    rms, worst, res, _ = errors(p, camera(kind), settings)
    assert res.stats["slabs"] > 3
    assert rms <= 4e-3 and worst <= 0.12, (rms, worst)


@pytest.mark.parametrize("kind", ["persp", "ortho"])
@pytest.mark.parametrize("footprint", ["point", "average"])
def test_a_shifted_window_is_the_crop_of_a_wider_render(cloud, kind, footprint):
    """A camera shifted by one window width, right, is the right-middle tile of a 3 x 3
    wider render: the same voxels (the whole cloud is inside both windows, so near/far,
    slices and pairs are the same); only the float32 rounding of the pixels' image-plane
    coordinates differs (2^-24 of |a g(z)| ~ 3e-7 here, over h ~ 0.01: 3e-5 of the kernel's
    argument). Measured max RGBA difference 7.7e-6 (point, persp), 1.8e-6 (point, ortho),
    3.4e-6 / 2.1e-6 (average): bound 3e-5."""
    p, tf = cloud
    base = camera(kind)
    wide = Camera.look_at((0.3, -DIST, 0.8), (0, 0, 0), fov_y=2 * np.arctan(3 * base.tan_y),
                          aspect=W / H, near=1e-3, far=1e3,
                          **({"ortho_height": 3 * base.ortho_height} if base.is_ortho else {}))
    shifted = Camera.look_at((0.3, -DIST, 0.8), (0, 0, 0), fov_y=FOV, aspect=W / H, near=1e-3,
                             far=1e3, shift_x=2 * base.tan_x, **lens(kind))
    # the cloud, shrunk and moved to the shifted window's centre: both cameras see all of it
    centre = shifted.to_world([[shifted.shift_x * float(shifted.plane_scale(DIST)), 0.0, DIST]])[0]
    small = type(p)((p.positions - p.positions.mean(0)) * 0.25 + centre,
                    p.smoothing_length * 0.25, p.mass, p.density, p.fields)
    assert np.all(np.abs(shifted.to_ndc(shifted.to_view(small.positions))) < 0.8)
    settings = RenderSettings(transfer=tf, footprint=footprint, **EXACT)
    tile = render(small, shifted, W, H, settings)
    full = render(small, wide, 3 * W, 3 * H, settings)
    assert (tile.grid.res_z, tile.plan.n_pairs) == (full.grid.res_z, full.plan.n_pairs)
    crop = full.image.rgba[H:2 * H, 2 * W:3 * W]
    assert tile.image.rgba[..., 3].max() > 0.3
    assert full.image.rgba[..., 3].sum() == pytest.approx(crop[..., 3].sum(), rel=1e-6)
    assert np.abs(tile.image.rgba - crop).max() <= 3e-5


@pytest.mark.parametrize("kind", ["persp", "ortho"])
def test_clip_planes_cut_the_cloud_like_the_reference(cloud, kind):
    """Clip start and end inside the cloud (as in Cycles: nothing outside them exists).
    Point sampling (see above). Measured 1.3e-4 RMS / 6.4e-3 max (persp), 2.9e-4 /
    1.7e-2 (ortho): bounds about twice the worse; the cut changes the image by more than
    0.2, so the test sees a clip that is ignored or misplaced."""
    p, tf = cloud
    cam = camera(kind, near=DIST - 0.3, far=DIST + 0.4)
    settings = RenderSettings(transfer=tf, **dict(POINT_EXACT, depth_scale=0.5))
    rms, worst, res, ref = errors(p, cam, settings)
    assert (res.camera.near, res.camera.far) == (cam.near, cam.far)
    assert res.grid.near >= cam.near and res.grid.far <= cam.far * (1 + 1e-15)
    assert rms <= 6e-4 and worst <= 3.5e-2, (rms, worst)
    whole = render(p, camera(kind), W, H, settings).image.rgba
    assert np.abs(whole - res.image.rgba).max() > 0.2


@pytest.mark.parametrize("h_pixels", [1e-2, 0.15])
def test_an_orthographic_image_holds_the_mass_of_a_sub_pixel_particle(h_pixels):
    """Particles narrower than 0.2 pixel are drawn as mass shares (sph_volume/plan/footprint.py):
    the columns times the pixels' cross-sections (constant with depth here, and the rays
    are parallel, L = 1) give m / rho. Exact up to float32 sums, as for a pinhole (measured
    3e-7 and 1.6e-6): bound 1e-5, as in tests/gpu_shaders/resample/test_gpu_footprint.py."""
    from tests.footprint_expect import grid_columns
    from sph_volume_render.sph_volume.particles import Particles

    cam = Camera.look_at((0, -5, 0), (0, 0, 0), aspect=W / H, near=1e-3, far=1e3,
                         ortho_height=1.8, shift_x=0.2, shift_y=-0.1)
    pixel = 1.8 / H
    offset = np.array([0.2 + 0.3 * pixel, 0.1, -0.1 - 0.2 * pixel])   # near the window centre
    p = Particles(offset[None], np.array([h_pixels * pixel]), np.array([1.0]), np.array([2.0]),
                  {})
    res = render(p, cam, W, H, RenderSettings(footprint="average", **EXACT), keep_grid=True)
    assert res.plan.mass_share[0] == 1.0
    columns = grid_columns(res.grid, res.read_grid()[..., 1])
    assert (columns > 0).sum() >= 1 and res.grid.ortho
    assert abs(columns.sum() * pixel * pixel / 0.5 - 1.0) <= 1e-5


def test_an_orthographic_iso_surface_is_the_analytic_sphere_and_shaded_by_its_normal():
    """One particle's iso-surface W = W(q h) through a shifted orthographic camera: hit
    points on the sphere r = q h to the linear-refinement bound of
    tests/gpu_shaders/raycast/test_gpu_iso.py (slices one voxel apart: Delta^2 / 8
    max(|w''/w'| / h, 1 / r), plus the float32 grid; measured 0.030 voxel, bound 0.032, a
    derived bound); every ray passing a voxel inside the sphere hits it, none passing a
    voxel outside; and the shading, ambient + (1 - ambient) |n . ray| with parallel rays
    (0, 0, 1), within 0.049 of the analytic normal's (as for a pinhole: normals within 4
    degrees; measured 0.031), so the gradient's voxel widths and depth component are the
    orthographic ones."""
    from sph_volume_render.sph_volume.kernels import get_kernel
    from sph_volume_render.sph_volume.particles import Particles
    from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH

    kernel, voxel, q = get_kernel("cubic_spline"), 0.05, 1.0
    cam = Camera.look_at((0.0, -10.0, 0.0), (0, 0, 0), near=1e-3, far=1e3, aspect=1.0,
                         ortho_height=48 * voxel, shift_x=0.5, shift_y=-0.2)
    centre = np.array([0.8, -0.4, 10.0])               # view space: x, y, depth
    h = 8 * voxel
    p = Particles(cam.to_world(centre[None]), [h], [1.0], [1.0])
    settings = RenderSettings(mode="iso", iso_values=[float(kernel(q * h, h))],
                              iso_colours=[(1, 1, 1, 1)], footprint="point", lod_threshold=0.0,
                              terminate_transmittance=0.0, occlusion_transmittance=0.0)
    res = render(p, cam, 48, 48, settings)
    g = res.grid
    assert g.ortho and np.isclose(g.depth_step, voxel)
    z = res.image.depth[::-1]                          # bottom-up, like the grid
    sx, sy = np.meshgrid(np.arange(48) + 0.5, np.arange(48) + 0.5)
    pts = np.stack([g.x(sx, z), g.y(sy, z), z], -1)
    hit = z < BACKGROUND_DEPTH
    r_iso = q * h
    d = 1e-5
    w1 = (kernel.w(q + d) - kernel.w(q - d)) / (2 * d)
    w2 = (kernel.w(q + d) - 2 * kernel.w(q) + kernel.w(q - d)) / d ** 2
    bound = voxel ** 2 / 8 * max(abs(w2 / w1) / h, 1 / r_iso) + 3e-5 * kernel.w(0.0) / abs(w1) * h
    dist = np.linalg.norm(pts - centre, axis=-1)
    assert hit.sum() > 150 and np.abs(dist - r_iso)[hit].max() <= bound
    b = np.hypot(pts[..., 0] - centre[0], pts[..., 1] - centre[1])   # x, y exact for any z
    assert hit[b < r_iso - voxel].all() and not hit[b > r_iso + voxel].any()
    normal_z = np.abs(pts[..., 2] - centre[2]) / dist
    expected = 0.3 + 0.7 * normal_z
    assert np.abs(res.image.rgba[::-1, :, 0] - expected)[hit].max() < 0.049


# -- Blender: camera_from_scene against Blender's own projection --------------------------
@pytest.mark.parametrize("cam_type,fit,size,shift", [
    ("ORTHO", "AUTO", (64, 40), (0.0, 0.0)), ("ORTHO", "AUTO", (40, 64), (0.2, -0.1)),
    ("ORTHO", "VERTICAL", (64, 40), (0.1, 0.3)), ("ORTHO", "HORIZONTAL", (40, 64), (-0.2, 0.1)),
    ("PERSP", "AUTO", (64, 40), (0.25, -0.15)), ("PERSP", "AUTO", (40, 64), (-0.1, 0.2)),
    ("PERSP", "VERTICAL", (64, 40), (0.3, 0.1)), ("PERSP", "HORIZONTAL", (40, 64), (0.1, 0.4))])
def test_scene_cameras_project_points_where_blender_does(cam_type, fit, size, shift):
    """Points in front of the camera land where bpy_extras' world_to_camera_view (Blender's
    own camera frame, lens shift and sensor fit included) puts them, in the frame's 0..1
    coordinates, with the same depth. mathutils is float32: measured 1.1e-6 (bpy 4.5 and
    5.3), bound 1e-5."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    width, height = size
    scene = empty_scene()
    set_resolution(scene, width, height)
    cam = add_camera(scene, (1.0, -6.0, 2.0), (0.0, 0.0, 0.0), lens=35.0, clip=(0.5, 80.0))
    cam.data.type, cam.data.sensor_fit, cam.data.ortho_scale = cam_type, fit, 5.0
    cam.data.shift_x, cam.data.shift_y = shift
    bpy.context.view_layer.update()
    ours = camera_from_scene(scene, width, height)
    assert ours.is_ortho == (cam_type == "ORTHO") and (ours.near, ours.far) == (0.5, 80.0)
    rng = np.random.default_rng(7)
    points = rng.uniform(-3, 3, (50, 3))
    want = np.array([tuple(world_to_camera_view(scene, cam, Vector(q))) for q in points])
    ndc = ours.to_ndc(ours.to_view(points))
    got = np.column_stack([(ndc + 1) / 2, ours.to_view(points)[:, 2]])
    assert ((want[:, :2] > 0) & (want[:, :2] < 1)).all(1).sum() > 10   # many in the frame
    assert np.abs(got - want).max() < 1e-5, np.abs(got - want).max(0)


def test_a_panoramic_camera_is_refused_by_name():
    scene = empty_scene()
    set_resolution(scene, 32, 32)
    cam = add_camera(scene, (0.0, -5.0, 0.0), (0.0, 0.0, 0.0))
    cam.name = "Dome"
    cam.data.type = "PANO"
    with pytest.raises(SPHVolumeError, match="camera 'Dome' is panoramic; .*perspective and "
                                             "orthographic"):
        camera_from_scene(scene, 32, 32)
