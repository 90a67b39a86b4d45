"""Vectors on slice planes (operators/slice_vectors.py): the EXR's Vectors layer against
arrows() of the same plane mapped into file space by the test's own inverse; arrow
directions in world space against an independent SPH sum of the field, moved to the world;
the viewport's world points on the plane; the cache; a file without vectors.

Small on purpose (2000 particles, maps <= 40x64): seconds on llvmpipe / lavapipe."""
import numpy as np
import pytest

from tests import panel_layout
from tests.blender_scene import bpy, empty_scene, imported
from tests.operators.test_views_blender import decode_png, moved_dataset, to_file
from tests.sph_volume.views.test_vectors import ref_slice_vector

from sph_volume_render.operators import api, slice_plane, slice_vectors
from sph_volume_render.operators.datasets import file_particles, object_motion
from sph_volume_render.sph_volume.errors import SPHVolumeError
from sph_volume_render.sph_volume.views import arrows
from sph_volume_render.sph_volume.write.exr import read_exr
from sph_volume_render.sph_volume.write.png import to_srgb8

WIDTH = 1.5
COLOUR = (0.2, 0.9, 0.4, 1.0)


@pytest.fixture(scope="module")
def flow_file(tmp_path_factory):
    """The shared cloud with a velocity: a rotation about z plus a shear, so that arrows
    turn across the plane and have every length."""
    from sph_volume import Particles
    from sph_volume.demo import clustered_cloud
    from sph_volume.io.npz import write_npz
    from tests.blender_scene import CLOUD_PARTICLES
    p = clustered_cloud(n=CLOUD_PARTICLES, seed=9)
    x, y, z = (p.positions - p.positions.mean(0)).T
    fields = dict(p.fields, vx=-y + 0.3 * z, vy=x, vz=0.5 * x * y)
    path = tmp_path_factory.mktemp("flow") / "flow.npz"
    write_npz(path, Particles(p.positions, p.smoothing_length, p.mass, p.density, fields))
    return path


def vector_plane(path, kind="arrows", spacing=8.0):
    """A slice plane, rotated and scaled unequally, of a rotated, scaled, moved dataset."""
    scene, obj = moved_dataset(path)
    plane = slice_plane.add_slice_plane(bpy.context, obj)
    plane.rotation_euler = (0.5, 0.2, -0.7)
    plane.scale = (plane.scale[0] * 0.8, plane.scale[1] * 0.6, 1.0)
    s = plane.sph_volume_slice
    s.vectors, s.vector_spacing, s.vector_width = kind, spacing, WIDTH
    s.vector_colour = COLOUR
    bpy.context.view_layer.update()
    return scene, obj, plane


def file_plane(obj, plane):
    """The plane's corner and sides in file space, by the test's own inverse."""
    m = np.array(plane.matrix_world, dtype=np.float64)
    f = to_file(obj)
    u, v = f(2 * m[:3, 0], 0.0), f(2 * m[:3, 1], 0.0)
    return f(m[:3, :3] @ (-1.0, -1.0, 0.0) + m[:3, 3]), u, v - (v @ u) / (u @ u) * u


def distance_to_segments(shape, segments):
    """(rows, cols) distance from each pixel centre to the nearest segment [(a, b)]."""
    rows, cols = shape
    y, x = np.mgrid[0:rows, 0:cols] + 0.5
    best = np.full(shape, np.inf)
    for a, b in segments:
        d = b - a
        t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / max(d @ d, 1e-300), 0, 1)
        best = np.minimum(best, np.hypot(x - a[0] - t * d[0], y - a[1] - t * d[1]))
    return best


def test_exr_vector_layer_inks_the_arrows_of_the_plane_in_file_space(registered, flow_file,
                                                                      tmp_path):
    scene, obj, plane = vector_plane(flow_file)
    shape = (40, 64)
    out = api.render_slice_to_exr(plane, tmp_path / "v.exr", shape=shape, png=True)
    exr = read_exr(out["exr"])
    alpha = exr["Vectors.A"][::-1]            # rows bottom-up: pixel y = map row
    rgb = np.stack([exr[f"Vectors.{c}"] for c in "RGB"], -1)[::-1]
    ref = arrows(file_particles(obj), *file_plane(obj, plane), shape, "velocity",
                 spacing_px=8.0)
    lines = ref.polylines(slice_vectors.HEAD)
    assert out["vectors"] == len(lines) and len(lines) >= 40
    segments = [(line[k], line[k + 1]) for line in lines for k in range(len(line) - 1)]
    # along every shaft, the pixel under each point is inked: its centre is at most
    # sqrt(2)/2 from the line, so draw_segments gives it 1.25 - 0.71 >= 0.5
    for base, tip in zip(ref.base_px, ref.tip_px):
        for t in np.linspace(0.0, 1.0, 9):
            x, y = base + t * (tip - base)
            assert alpha[int(y), int(x)] >= 0.5
    # nothing farther than the line's half width plus the one-pixel ramp (the two planes
    # differ by float32 matrix noise, ~1e-5 px)
    far = distance_to_segments(shape, segments) > WIDTH / 2 + 0.5 + 1e-3
    assert far.mean() > 0.5 and alpha[far].max() == 0.0
    ink = alpha > 0   # premultiplied: the colour times its coverage
    np.testing.assert_allclose(rgb[ink], np.outer(alpha[ink], COLOUR[:3]), rtol=1e-6)
    layout = draw_panel(plane)                     # the panel's vectors block, enabled
    assert layout.children[0].enabled and layout.children[1].enabled and layout.labels == []
    png = decode_png(out["png"])[::-1]         # no colour bar on 40 rows: vectors over the map
    full = alpha == 1.0
    assert full.sum() > 50
    assert np.all(png[full] == to_srgb8(np.array(COLOUR, np.float32)))


def test_arrow_directions_in_world_are_the_planes_transform_of_the_field(registered,
                                                                         flow_file):
    scene, obj, plane = vector_plane(flow_file)
    shape = (20, 40)   # the plane's aspect is 0.75: pixels 1.5 times taller than wide
    lines, got_shape = slice_vectors.plane_vectors(plane, shape)
    assert got_shape == shape
    world = slice_vectors.world_lines(plane, lines, shape)
    shafts = [w for w in world if len(w) == 2]
    assert len(shafts) >= 8
    tails = np.array([w[0] for w in shafts])
    to_f = to_file(obj)
    p = file_particles(obj)
    field = ref_slice_vector(p, [to_f(t) for t in tails])    # brute Shepard sum, file space
    field_world = field @ object_motion(obj)[:3, :3].T        # velocities move as vectors
    m = np.array(plane.matrix_world, dtype=np.float64)
    normal = np.cross(m[:3, 0], m[:3, 1])
    normal /= np.linalg.norm(normal)
    in_plane = field_world - np.outer(field_world @ normal, normal)
    drawn = np.array([w[1] - w[0] for w in shafts])
    assert np.abs(drawn @ normal).max() <= 1e-6 * np.abs(drawn).max()   # in the plane
    cos = (drawn * in_plane).sum(1) / np.linalg.norm(drawn, axis=1) / np.linalg.norm(
        in_plane, axis=1)
    # the same float64 field through two inverses of the float32 matrices: measured
    # 1 - cos <= 1.1e-14 (bpy 4.5 and 5.3); bound 1e-13
    assert np.all(1.0 - cos <= 1e-13)
    ratio = np.linalg.norm(drawn, axis=1) / np.linalg.norm(in_plane, axis=1)
    # one scale: lengths follow the field (measured spread 1.9e-7, the float32 matrices'
    # noise in the sides' lengths; bound 1e-6)
    assert np.ptp(ratio) <= 1e-6 * ratio.mean()


def test_viewport_lines_lie_on_the_plane_and_are_cached(registered, flow_file, monkeypatch):
    monkeypatch.setattr(slice_plane, "MIN_INTERVAL", 0.0)
    scene, obj, plane = vector_plane(flow_file, "streamlines", spacing=6.0)
    plane.sph_volume_slice.resolution = 48
    slice_plane.on_depsgraph_update(scene)       # the map and its streamlines, once
    count = slice_vectors.computed["count"]
    m = np.array(plane.matrix_world, dtype=np.float64)
    normal = np.cross(m[:3, 0], m[:3, 1])
    normal /= np.linalg.norm(normal)
    lift = slice_vectors.LIFT * np.linalg.norm(m[:3, 0])
    inverse = np.linalg.inv(m)
    for side in (1.0, -1.0):
        eye = m[:3, 3] + side * 5.0 * normal
        (name, world, colour, width), = slice_vectors.viewport_lines(scene, eye)
        assert name == plane.name and width == WIDTH
        assert colour == pytest.approx(COLOUR)
        points = np.concatenate(world)
        assert len(world) >= 5 and len(points) > 200
        height = (points - m[:3, 3]) @ normal        # toward the viewer, by the lift
        # float64 arithmetic on the plane's matrix: measured 1.5e-13 of the lift
        np.testing.assert_allclose(height, side * lift, rtol=0, atol=1e-12 * lift)
        local = (points - side * lift * normal) @ inverse[:3, :3].T + inverse[:3, 3]
        assert np.abs(local[:, :2]).max() <= 1.0 + 1e-6   # on the plane's square
    assert slice_vectors.computed["count"] == count      # redraws trace nothing
    plane.sph_volume_slice.vector_colour = (1.0, 0.0, 0.0, 1.0)   # a recolour neither
    slice_plane.on_depsgraph_update(scene)
    assert slice_vectors.computed["count"] == count
    plane.location.x += 0.05                            # a move does
    bpy.context.view_layer.update()
    assert slice_vectors.computed["count"] == count + 1


def test_a_file_without_vectors_says_so(registered, cloud_file, tmp_path, monkeypatch):
    monkeypatch.setattr(slice_plane, "MIN_INTERVAL", 0.0)
    empty_scene()
    scene, obj = imported(cloud_file)              # density and temperature only
    plane = slice_plane.add_slice_plane(bpy.context, obj)
    plane.sph_volume_slice.resolution = 16
    layout = draw_panel(plane)                     # nothing to choose, and why
    assert layout.children[0].props == ["vectors"] and layout.children[0].enabled is False
    assert layout.children[1].enabled is False
    assert layout.labels == [(slice_vectors.vector_status(plane)[1], "INFO")]
    plane.sph_volume_slice.vectors = "arrows"
    maps = slice_plane.computed["count"]
    slice_plane.on_depsgraph_update(scene)         # the map is made, the vectors are not
    assert slice_plane.computed["count"] == maps + 1
    assert "vectors available: none" in slice_vectors.errors[plane.name]
    assert slice_vectors.vector_status(plane) == (
        [], "No vector field in this file (no vx/vy/vz, Bx/By/Bz or <name>_x/_y/_z)")
    assert slice_vectors.viewport_lines(scene) == []
    with pytest.raises(SPHVolumeError, match="vector_field: 'velocity' is not a vector .* "
                                             "vectors available: none"):
        api.render_slice_to_exr(plane, tmp_path / "x.exr", (16, 16))
    layout = draw_panel(plane)                     # on (set before): it can be turned off
    assert layout.children[0].enabled is True and layout.children[1].enabled is False


def draw_panel(plane):
    """The plane's SPH Slice panel's vectors block, under its column(): children[0] (the
    Vectors row) and children[1] (the rest)."""
    return panel_layout.draw(slice_plane.SPHVOLUME_PT_slice, object=plane).children[0]


def draw_viewport(scene, plane, shape, depth):
    """What the POST_VIEW handler draws, into an offscreen of the map's size, with the view
    matrix the plane's inverse and a projection of its square [-1, 1]^2 onto the offscreen
    (map pixel (x, y) is offscreen pixel (x, y)); depth cleared to ``depth``."""
    from mathutils import Matrix
    from sph_volume_render.gpu_shaders.device.textures import draw_into_offscreen
    rows, cols = shape
    m = np.array(plane.matrix_world, dtype=np.float64)
    projection = np.diag([1.0, 1.0, -0.1, 1.0])   # local z (the lift) into the depth range
    eye = m[:3, 3] + 3.0 * m[:3, 2]
    image, drawn = draw_into_offscreen(
        cols, rows, lambda: slice_vectors.draw_viewport_vectors(scene, eye),
        Matrix(np.linalg.inv(m).tolist()), Matrix(projection.tolist()), depth=depth)
    return drawn, image   # rows bottom-up, as the map's


def check_drawn_lines(scene, plane):
    """The handler's offscreen holds the plane's arrows: the pixels on the middle half of
    each shaft 4 px or longer inked (the GPU's line ends and sub-pixel segments are its
    own), and nothing past a line's edge's ramp, as gpu_shaders' own test bounds them."""
    lines, shape = slice_vectors.plane_vectors(plane)
    drawn, image = draw_viewport(scene, plane, shape, depth=1.0)
    assert drawn == [plane.name]
    alpha = image[..., 3]
    shafts = [line for line in lines if len(line) == 2 and np.linalg.norm(line[1] - line[0]) >= 4]
    on = np.zeros(shape, bool)
    y, x = np.mgrid[0:shape[0], 0:shape[1]] + 0.5
    for a, b in shafts:
        t = ((x - a[0]) * (b - a)[0] + (y - a[1]) * (b - a)[1]) / ((b - a) @ (b - a))
        on |= (distance_to_segments(shape, [(a, b)]) <= 0.25) & (t > 0.25) & (t < 0.75)
    assert len(shafts) >= 10 and alpha[on].min() >= 0.5   # measured 1.0 on 75 pixels
    segments = [(line[k], line[k + 1]) for line in lines for k in range(len(line) - 1)]
    assert alpha[distance_to_segments(shape, segments) >= WIDTH / 2 + 0.75].max() == 0.0
    return shape


def test_viewport_handler_draws_the_arrows_on_the_plane_depth_tested(registered, flow_file):
    scene, obj, plane = vector_plane(flow_file)
    plane.sph_volume_slice.resolution = 64
    bpy.context.view_layer.update()
    shape = check_drawn_lines(scene, plane)
    assert shape == (48, 64)
    plane.sph_volume_slice.vector_spacing = 7.0    # new arrows: the batch is made again
    check_drawn_lines(scene, plane)
    # depth-tested: a scene in front of the plane everywhere hides every line
    _, hidden = draw_viewport(scene, plane, shape, depth=0.0)
    assert hidden[..., 3].max() == 0.0
