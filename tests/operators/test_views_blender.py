"""Colour bars, slice planes and 1D cuts in Blender: the bar drawn with gpu + blf into an
offscreen and into the render's EXR and PNG, read back to the values it stands for; the
slice plane's EXR against cross_section / projection with the plane mapped back into the
file's space by the test's own matrices; the CSV cut against a brute-force float64 sum.

Small on purpose (llvmpipe / lavapipe on 2 shared cores): 2000 particles, maps <= 48x64."""
import math
import zlib

import numpy as np
import pytest

from tests.blender_scene import add_camera, bpy, empty_scene, imported, set_resolution
from tests.sph_volume.views.test_colour_bar import (FLOAT32_HALF_ULP, brute_cut,
                                                    invert_colours, position_bound,
                                                    position_rounding)

from sph_volume_render.gpu_shaders.overlay.colour_bar import (draw_colour_bar,
                                                              render_colour_bar, text_width)
from sph_volume_render.gpu_shaders.device.textures import draw_into_offscreen
from sph_volume_render.operators import api, overlay, slice_plane
from sph_volume_render.operators.datasets import file_particles
from sph_volume_render.sph_volume.transfer import TransferFunction
from sph_volume_render.sph_volume.views import cross_section, projection
from sph_volume_render.sph_volume.views.colour_bar import (bar_pixels, colour_bar_layout,
                                                          row_positions, tick_rows)
from sph_volume_render.sph_volume.write.exr import read_exr

#: An 8-bit sRGB channel is off its colour by half a step, 0.5/255, in sRGB; in linear
#: light by at most that times the largest slope of the sRGB decoding, d lin / d srgb =
#: 2.4/1.055 ((s + 0.055)/1.055)^1.4 <= 2.275 at s = 1.
SRGB8_LINEAR_ERROR = 0.5 / 255 * 2.4 / 1.055


def check_ticks_read_back(tf, layout, rgb, colour_error):
    """At each tick's row the colour inverts to the tick's value: within the colour's own
    error (``colour_error`` per channel, position_bound) plus half a row (the row's centre
    stands for the row)."""
    t = invert_colours(tf.lut, rgb)
    half_row = 0.5 / layout.bar_rows
    bound = position_bound(tf.lut, colour_error)
    errors = []
    for tick, row in zip(layout.ticks, tick_rows(layout)):
        assert abs(t[row] - row_positions(layout)[row]) <= bound
        errors.append(abs(t[row] - float(tf.position(tick.code_value))))
        assert errors[-1] <= half_row + bound + position_rounding(tf)
    return max(errors)


def test_colour_bar_offscreen_holds_the_transfer_functions_colours():
    tf = TransferFunction.preset("fire", 1e-10, 1e20, "log")
    layout = colour_bar_layout(tf, 260, "density [g cm^-3]", "t = 3.2 Myr",
                               measure=text_width(12))
    assert [t.label for t in layout.ticks][:2] == ["1e-10", "1e-5"]
    pixels = bar_pixels(tf, layout)
    image = render_colour_bar(layout, pixels)
    assert image.shape == (layout.height, layout.width, 4)
    x0, y0, x1, y1 = layout.bar
    # texelFetch into RGBA32F with blending off: the same float32 values, bit for bit
    assert np.array_equal(image[y0:y1, x0:x1], pixels)
    check_ticks_read_back(tf, layout, image[y0:y1, x0, :3], FLOAT32_HALF_ULP)
    right = image[:, x1:]          # marks and labels drawn, opaque white somewhere
    assert (right[..., 3] > 0.99).sum() > 50 and right[..., :3].max() == pytest.approx(1.0)
    for y in (math.floor(t.y) for t in layout.ticks):   # each mark, a pixel right of the bar
        assert np.all(image[min(y, y1 - 1), x1:x1 + layout.tick_length, 3] == 1.0)
    assert image[1, -2, 3] == pytest.approx(0.5)     # the panel behind, premultiplied


def test_colour_bar_drawn_at_an_offset_as_the_viewport_handler_does():
    tf = TransferFunction.preset("ocean", -3.0, 7.0, "linear")
    layout = colour_bar_layout(tf, 150, "u (code units)", measure=text_width(12))
    pixels = bar_pixels(tf, layout)
    w, h, ox, oy = 300, 200, 170, 23
    image, _ = draw_into_offscreen(w, h, lambda: draw_colour_bar(layout, pixels, (ox, oy),
                                                                  (w, h)))
    x0, y0, x1, y1 = layout.bar
    assert np.array_equal(image[oy + y0:oy + y1, ox + x0:ox + x1], pixels)
    assert image[:oy, :, 3].max() == 0 and image[:, :ox, 3].max() == 0   # nothing outside


def test_viewport_bars_of_the_datasets_that_ask(registered, cloud_file):
    """What the POST_PIXEL handler draws (Blender never calls it in background mode): the
    bars of the datasets and slice planes with Colour Bar on, from the right edge, at their
    pixels."""
    scene = empty_scene()
    scene, first = imported(cloud_file)
    scene, second = imported(cloud_file)
    second.sph_volume.colour_bar = True
    second.sph_volume.colormap = "ocean"
    plane = slice_plane.add_slice_plane(bpy.context, first, mode="projection")
    plane.sph_volume_slice.resolution = 16
    plane.sph_volume_slice.colour_bar = True
    slice_plane.update_slice(plane, force=True)
    w, h = 500, 240
    image, drawn = draw_into_offscreen(w, h, lambda: overlay.draw_viewport_bars(scene, w, h))
    assert [name for name, _ in drawn] == [second.name, plane.name]   # not the first
    tf = api.render_settings(second, file_particles(second)).transfer
    layout, pixels = overlay.colour_bar(second, tf, overlay.overlay_height(h))
    (ox, oy) = drawn[0][1]
    assert ox + layout.width == w - 4 and oy == (h - layout.height) // 2
    x0, y0, x1, y1 = layout.bar
    assert np.array_equal(image[oy + y0:oy + y1, ox + x0:ox + x1], pixels)
    # the plane's: the colours of its projection, fitted to the columns, in their units
    values, _, particles = slice_plane.slice_map(plane)
    tf = slice_plane.map_transfer(plane, values, "density", particles)
    plane_layout, plane_pixels = overlay.colour_bar(first, tf, overlay.overlay_height(h),
                                                    "density", "column")
    assert plane_layout.title == "column density (code units)"
    (px, py) = drawn[1][1]
    assert px + plane_layout.width == ox - 4
    x0, y0, x1, y1 = plane_layout.bar
    assert np.array_equal(image[py + y0:py + y1, px + x0:px + x1], plane_pixels)
    assert image[:, :px, 3].max() == 0


def decode_png(path):
    """RGBA8 rows top-down of a PNG as sph_volume.write.png writes it (filter 0 rows)."""
    data = open(path, "rb").read()
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    pos, idat = 8, b""
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        if data[pos + 4:pos + 8] == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 4 * w)
    assert np.all(raw[:, 0] == 0)
    return raw[:, 1:].reshape(h, w, 4)


def srgb_to_linear(s):
    s = np.asarray(s, np.float64)
    return np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4)


def check_bar_layer(obj, layer, width, height):
    """``layer`` (bottom-up RGBA) holds ``obj``'s colour bar at the right edge, its bar the
    transfer function's own colours; returns (transfer, layout, left, bottom)."""
    tf = api.render_settings(obj, file_particles(obj)).transfer
    layout, pixels = overlay.colour_bar(obj, tf, overlay.overlay_height(height))
    assert layout.title == "density (code units)"
    left = width - 4 - layout.width
    bottom = height - (height - layout.height) // 2 - layout.height
    x0, y0, x1, y1 = layout.bar
    bar = layer[bottom + y0:bottom + y1, left + x0:left + x1]
    assert np.array_equal(bar, pixels)   # float32 EXR: the offscreen's values, unchanged
    check_ticks_read_back(tf, layout, bar[:, 0, :3], FLOAT32_HALF_ULP)   # 9.8e-9 / 3.4e-8
    assert layer[..., 3].sum() > 0 and np.all(layer[:, :left, 3] == 0)
    return tf, layout, left, bottom


def test_f12_has_a_colour_bar_pass(registered, cloud_file, tmp_path):
    """The engine's F12 render carries the bar as its own RGBA pass, written through the
    compositor's File Output (operators/pass_output.py) on 4.5 and 5.x alike."""
    from tests.operators.test_render_passes import layer as exr_layer
    from sph_volume_render.operators.pass_output import add_pass_output
    from sph_volume_render.operators.render_engine import colour_bar_pass
    scene = empty_scene()
    scene, obj = imported(cloud_file)
    set_resolution(scene, 160, 120)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    scene.render.engine = "SPH_VOLUME"
    obj.sph_volume.colour_bar_exr = True
    add_pass_output(scene, tmp_path, "passes_")
    scene.render.filepath = str(tmp_path / "still.png")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    exr = read_exr(sorted(tmp_path.glob("passes_*.exr"))[-1])
    check_bar_layer(obj, exr_layer(exr, colour_bar_pass(obj.name), "RGBA")[::-1], 160, 120)


def test_render_writes_the_colour_bar_layer_and_the_preview(registered, cloud_file, tmp_path):
    scene = empty_scene()
    scene, obj = imported(cloud_file)
    set_resolution(scene, 160, 120)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    obj.sph_volume.colour_bar_exr = obj.sph_volume.colour_bar_png = True
    out = api.render_to_exr(str(tmp_path / "f.exr"), scene, obj, png=True)
    exr = read_exr(out["exr"])
    layer = np.stack([exr[f"ColourBar.{obj.name}.{c}"] for c in "RGBA"], -1)[::-1]
    tf, layout, left, bottom = check_bar_layer(obj, layer, 160, 120)
    x0, y0, x1, y1 = layout.bar
    png = decode_png(out["png"])[::-1]   # bottom-up, as the layout
    bar8 = png[bottom + y0:bottom + y1, left + x0, :3] / 255.0
    assert np.all(png[bottom + y0:bottom + y1, left + x0, 3] == 255)
    # measured: rows 1.3e-3 of the range off their t (bound 2.6e-3), ticks 4.9e-3 (bound
    # half a row, 8.6e-3, plus 2.6e-3)
    error = check_ticks_read_back(tf, layout, srgb_to_linear(bar8), SRGB8_LINEAR_ERROR)
    assert error > 0   # (8-bit: not exact)


def moved_dataset(cloud_file):
    """A dataset rotated, scaled uniformly and moved: world and file space differ."""
    from mathutils import Euler
    scene = empty_scene()
    scene, obj = imported(cloud_file)
    obj.rotation_euler = Euler((0.4, -0.3, 0.9))
    obj.scale = tuple(1.7 * v for v in obj.scale)
    obj.location = (3.0, -1.0, 0.5)
    bpy.context.view_layer.update()
    return scene, obj


def to_file(obj):
    """World -> file coordinates from the object's matrices (the test's own inverse)."""
    m0 = np.array(obj.sph_volume.import_matrix, dtype=np.float64).reshape(4, 4)
    inverse = np.linalg.inv(np.array(obj.matrix_world, dtype=np.float64) @ np.linalg.inv(m0))
    return lambda p, w=1.0: (inverse @ np.append(np.asarray(p, np.float64), w))[:3]


@pytest.mark.parametrize("mode, shape", [("cross_section", (36, 48)),
                                         ("projection", (100, 256))])
def test_slice_plane_exr_is_the_map_of_the_plane_in_file_space(registered, cloud_file,
                                                                tmp_path, mode, shape):
    scene, obj = moved_dataset(cloud_file)
    with bpy.context.temp_override(active_object=obj, object=obj):
        assert bpy.ops.sph_volume.add_slice_plane(mode=mode) == {"FINISHED"}
    plane = next(o for o in scene.objects if o.sph_volume_slice.dataset == obj)
    plane.rotation_euler = (0.5, 0.2, -0.7)
    plane.scale = (plane.scale[0] * 0.8, plane.scale[1] * 0.6, 1.0)
    bpy.context.view_layer.update()
    out = api.render_slice_to_exr(plane, tmp_path / "slice.exr", shape=shape)
    assert out["field"] == "density"
    assert out["colour_bar"] is (shape[0] >= overlay.MIN_HEIGHT)   # 36 rows: no room
    exr = read_exr(out["exr"])
    got = exr["density"][::-1]
    m = np.array(plane.matrix_world, dtype=np.float64)
    f = to_file(obj)
    u, v = f(2 * m[:3, 0], 0.0), f(2 * m[:3, 1], 0.0)
    v = v - (v @ u) / (u @ u) * u   # float32 matrices: orthogonal to ~1e-7 only
    origin = f(m[:3, :3] @ (-1.0, -1.0, 0.0) + m[:3, 3])
    args = (file_particles(obj), origin, u, v, shape, "density")
    ref = cross_section(*args) if mode == "cross_section" else projection(*args)
    assert ref.max() > 0 and (ref > 0).mean() > 0.2   # the plane cuts the data
    # float32 rounding of the same float64 map: the two inverses of the object's motion
    # differ by ~1e-16, which may move a value across a float32 rounding boundary; bound
    # 1 ulp. Measured: every pixel equal to float32(ref), both modes, bpy 4.5 and 5.3
    assert np.all(np.abs(got - ref) <= 2.0 ** -23 * np.abs(ref) + 1e-300)
    if out["colour_bar"]:   # the projection's own colours (fitted to the columns) and units
        tf = slice_plane.map_transfer(plane, ref, "density", file_particles(obj))
        # fitted to the columns, but not down to the kernels' last tails at the edges
        assert tf.vmax / tf.vmin <= 10.0 ** slice_plane.MAP_DECADES * (1 + 1e-12)
        assert tf.vmax <= ref.max()
        layout, pixels = overlay.colour_bar(obj, tf, overlay.overlay_height(shape[0]),
                                            "density", "column")
        assert layout.title == "column density (code units)"
        layer = np.stack([exr[f"ColourBar.{c}"] for c in "RGBA"], -1)[::-1]
        left = shape[1] - 4 - layout.width
        x0, y0, x1, y1 = layout.bar
        assert left + x0 >= 0
        assert np.array_equal(layer[y0:y1, left + x0:left + x1], pixels)


def test_slice_of_a_sheared_dataset_is_made_in_world_space(registered, cloud_file, tmp_path):
    """A non-uniform scale is no similarity: the particles move to the world (as the
    renders do) and the plane stays there."""
    from sph_volume_render.operators.datasets import dataset_particles
    scene = empty_scene()
    scene, obj = imported(cloud_file)
    obj.scale = (obj.scale[0] * 2.0, obj.scale[1], obj.scale[2])
    bpy.context.view_layer.update()
    plane = slice_plane.add_slice_plane(bpy.context, obj)
    plane.rotation_euler = (0.3, -0.4, 0.0)
    bpy.context.view_layer.update()
    got = read_exr(api.render_slice_to_exr(plane, tmp_path / "s.exr", (30, 40))["exr"])
    m = np.array(plane.matrix_world, dtype=np.float64)
    u, v = 2 * m[:3, 0], 2 * m[:3, 1]
    v = v - (v @ u) / (u @ u) * u
    ref = cross_section(dataset_particles(obj), m[:3, :3] @ (-1.0, -1.0, 0.0) + m[:3, 3],
                        u, v, (30, 40))
    assert ref.max() > 0
    assert np.all(np.abs(got["density"][::-1] - ref) <= 2.0 ** -23 * np.abs(ref) + 1e-300)


def test_phantom_colour_bar_shows_cgs_units_and_time(registered):
    from tests.shared_data import shared_data
    empty_scene()
    scene, obj = imported(shared_data("phantom/adiabatic_00000.h5"))
    tf = api.render_settings(obj, file_particles(obj)).transfer
    layout, _ = overlay.colour_bar(obj, tf, 200)
    assert layout.title == "density [g cm^-3]" and layout.time == "t = 0 s"


def test_slice_texture_follows_the_plane_and_the_frame_and_is_cached(registered, cloud_file,
                                                                      monkeypatch):
    monkeypatch.setattr(slice_plane, "MIN_INTERVAL", 0.0)
    scene, obj = moved_dataset(cloud_file)
    plane = slice_plane.add_slice_plane(bpy.context, obj)
    plane.sph_volume_slice.resolution = 24
    count = slice_plane.computed["count"]
    slice_plane.on_depsgraph_update(scene)
    assert slice_plane.computed["count"] == count + 1
    image = plane.active_material.node_tree.nodes["Image Texture"].image
    assert tuple(image.size) == (24, 24)
    first = np.array(image.pixels[:])
    slice_plane.on_depsgraph_update(scene)                 # nothing moved: cached
    assert slice_plane.computed["count"] == count + 1
    rest = tuple(plane.rotation_euler)
    plane.rotation_euler.x += 0.2            # moved: depsgraph_update_post makes it again
    bpy.context.view_layer.update()
    assert slice_plane.computed["count"] == count + 2
    assert not np.array_equal(np.array(image.pixels[:]), first)
    slice_plane.on_depsgraph_update(scene)   # and only once
    assert slice_plane.computed["count"] == count + 2
    plane.rotation_euler = rest              # back where it was (exactly: not x - 0.2)
    bpy.context.view_layer.update()
    assert slice_plane.computed["count"] == count + 3
    np.testing.assert_array_equal(np.array(image.pixels[:]), first)
    count += 2
    plane.keyframe_insert("location", frame=1)
    plane.location.z += 0.3 * obj.scale[2]
    plane.keyframe_insert("location", frame=10)
    scene.frame_set(10)                                    # frame_change_post
    assert slice_plane.computed["count"] == count + 2
    assert not np.array_equal(np.array(image.pixels[:]), first)
    scene.frame_set(1)
    assert slice_plane.computed["count"] == count + 3
    np.testing.assert_array_equal(np.array(image.pixels[:]), first)
    values, _, particles = slice_plane.slice_map(plane)
    tf = slice_plane.map_transfer(plane, values, "density", particles)
    colours = tf.lookup(tf.normalise(values))[..., :3].astype(np.float32)
    np.testing.assert_array_equal(first.reshape(24, 24, 4)[..., :3], colours)  # rows bottom-up


def test_slice_updates_during_a_drag_are_throttled_to_a_timer(registered, cloud_file,
                                                               monkeypatch):
    monkeypatch.setattr(slice_plane, "MIN_INTERVAL", 3600.0)   # every update "too soon"
    scene, obj = moved_dataset(cloud_file)
    plane = slice_plane.add_slice_plane(bpy.context, obj)
    plane.sph_volume_slice.resolution = 8
    slice_plane._last["time"] = -1e9
    count = slice_plane.computed["count"]
    slice_plane.update_all(scene)                 # the first: at once
    assert slice_plane.computed["count"] == count + 1
    plane.location.x += 0.1
    bpy.context.view_layer.update()               # too soon: left to the timer
    assert slice_plane.computed["count"] == count + 1
    assert bpy.app.timers.is_registered(slice_plane._deferred)
    slice_plane._deferred()                       # (timers never run in background mode)
    assert slice_plane.computed["count"] == count + 2
    bpy.app.timers.unregister(slice_plane._deferred)


def test_cut_to_csv_is_the_sph_sum_at_the_samples(registered, cloud_file, tmp_path):
    scene, obj = moved_dataset(cloud_file)
    centre = np.array(obj.matrix_world, dtype=np.float64)[:3, 3]
    start, end = centre - (1.0, 0.5, 0.2), centre + (1.2, 0.4, 0.1)
    path = api.cut_to_csv(obj, start, end, 41, tmp_path / "cut.csv", fields=("density",))
    with open(path) as f:
        assert f.readline().strip() == "distance,x,y,z,density"
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    s = np.linspace(0.0, 1.0, 41)
    np.testing.assert_allclose(table[:, 1:4], start + s[:, None] * (end - start), rtol=0,
                               atol=1e-14 * np.abs(end).max())
    np.testing.assert_allclose(table[:, 0], s * np.linalg.norm(end - start), rtol=1e-15)
    f = to_file(obj)
    points = np.array([f(p) for p in table[:, 1:4]])
    ref = brute_cut(file_particles(obj), points, "density")
    assert ref.max() > 0 and (ref > 0).sum() > 10
    # float64 sums in two orders and two world->file inverses: measured 6.6e-16
    assert np.abs(table[:, 4] - ref).max() <= 1e-12 * ref.max()
    from sph_volume_render.sph_volume.errors import SPHVolumeError
    with pytest.raises(SPHVolumeError, match="start"):
        api.cut_to_csv(obj, (0, 0), end, 5, tmp_path / "x.csv")
    with pytest.raises(ValueError, match="samples"):
        api.cut_to_csv(obj, start, end, 1, tmp_path / "x.csv")
    camera = add_camera(scene, (0.0, -5.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(SPHVolumeError, match="obj"):
        api.cut_to_csv(camera, start, end, 5, tmp_path / "x.csv")
    with pytest.raises(SPHVolumeError, match="plane"):   # not linked to a dataset
        api.render_slice_to_exr(camera, tmp_path / "x.exr")
