"""The Blender layer in headless bpy: register cycles, import, render operator, script API."""
import numpy as np
import pytest

from tests.blender_scene import CLOUD_PARTICLES, add_camera, bpy, empty_scene, set_resolution

import sph_volume_render as ext
from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.operators.api import camera_from_scene, render_settings
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.write.exr import read_exr
from sph_volume_render.sph_volume.io.npz import write_npz


def our_classes():
    """Every type of ours Blender knows (operators show up as SPH_VOLUME_OT_*)."""
    return {name for name in dir(bpy.types)
            if name.startswith(("SPHVOLUME_", "SPH_VOLUME_", "SPHVolume"))}


def all_classes():
    from sph_volume_render import operators
    return [cls for module in operators._MODULES for cls in module.CLASSES]


def handler_counts():
    return {name: len(getattr(bpy.app.handlers, name)) for name in dir(bpy.app.handlers)
            if not name.startswith("_") and isinstance(getattr(bpy.app.handlers, name), list)}


def import_menu_funcs():
    return list(getattr(bpy.types.TOPBAR_MT_file_import.draw, "_draw_funcs", []))


def test_register_unregister_register_leaves_nothing_behind():
    before_classes, before_handlers = our_classes(), handler_counts()
    before_menu = len(import_menu_funcs())
    ext.register()
    assert {"SPH_VOLUME_OT_import_file", "SPH_VOLUME_OT_render_exr",
            "SPHVOLUME_PT_dataset"} <= our_classes()
    assert all(cls.is_registered for cls in all_classes())
    assert hasattr(bpy.types.Object, "sph_volume") and len(import_menu_funcs()) == before_menu + 1
    ext.unregister()
    assert our_classes() == before_classes and handler_counts() == before_handlers
    assert not any(cls.is_registered for cls in all_classes())
    assert not hasattr(bpy.types.Object, "sph_volume") and len(import_menu_funcs()) == before_menu
    ext.register()
    ext.unregister()
    assert our_classes() == before_classes and len(import_menu_funcs()) == before_menu


def test_import_creates_one_object_and_a_bad_file_creates_none(registered, cloud_file, tmp_path):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    objs = list(scene.objects)
    assert len(objs) == 1 and objs[0].type == "EMPTY"
    s = objs[0].sph_volume
    assert (s.is_dataset and s.n_particles == CLOUD_PARTICLES
            and "temperature" in s.fields.split(","))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(cloud_file.read_bytes()[:500])     # truncated
    with pytest.raises(RuntimeError, match="bad.npz"):  # the operator's ERROR report
        bpy.ops.sph_volume.import_file(filepath=str(bad))
    assert len(scene.objects) == 1 and len(bpy.data.objects) == 1


@pytest.mark.parametrize("size,roll,fit", [((64, 40), 0.0, "AUTO"), ((40, 64), 0.0, "AUTO"),
                                           ((64, 40), 0.7, "VERTICAL")])
def test_blender_camera_maps_to_our_camera(registered, size, roll, fit):
    """The four corners of Blender's own camera frame (camera.data.view_frame, in the
    camera's local axes, x right and y up) land on the four corners of our image: a mirror,
    a roll, a wrong up vector or a wrong sensor fit moves at least one of them."""
    from mathutils import Matrix
    width, height = size
    scene = empty_scene()
    set_resolution(scene, width, height)
    cam = add_camera(scene, (1.0, -6.0, 2.0), (0.0, 0.0, 0.0), lens=35.0)
    cam.data.sensor_fit = fit
    cam.matrix_world = cam.matrix_world @ Matrix.Rotation(roll, 4, "Z")   # roll about the axis
    bpy.context.view_layer.update()
    ours = camera_from_scene(scene, width, height)
    world = np.array(cam.matrix_world)
    frame = np.array([tuple(c) for c in cam.data.view_frame(scene=scene)])   # local, z < 0
    assert len(frame) == 4 and np.all(frame[:, 2] < 0)
    v = ours.to_view(frame @ world[:3, :3].T + world[:3, 3])
    # pixel coordinates in our image (x from the left, y from the top, 0 .. width/height)
    px = (v[:, 0] / v[:, 2] / ours.tan_x + 1) * width / 2
    py = (1 - v[:, 1] / v[:, 2] / ours.tan_y) * height / 2
    want_x = np.where(frame[:, 0] > 0, width, 0)
    want_y = np.where(frame[:, 1] > 0, 0, height)
    assert sorted(zip(want_x, want_y)) == [(0, 0), (0, height), (width, 0), (width, height)]
    # mathutils matrices are float32 (2^-24 ~ 6e-8 relative): measured corner error 3.3e-6
    # pixel (5e-8 of the image width); we allow 3e-5 pixel
    assert np.abs(px - want_x).max() < 3e-5 and np.abs(py - want_y).max() < 3e-5
    assert np.all(v[:, 2] > 0)
    # a point on the camera's view axis lands at the image centre, in front
    axis = world[:3, 2]
    c = ours.to_view(np.array([world[:3, 3]]) - 5 * axis)
    assert np.allclose(c[0, :2], 0, atol=1e-5) and np.isclose(c[0, 2], 5)


def test_render_operator_writes_the_direct_render(registered, cloud_file, tmp_path):
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    obj = scene.objects[0]
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5     # opaque enough that Z (T = 1/2) is set somewhere
    set_resolution(scene, 40, 30)
    add_camera(scene, (0.5, -5.0, 1.0), (0.0, 0.0, 0.0))
    out = tmp_path / "frame.exr"
    assert bpy.ops.sph_volume.render_exr(filepath=str(out)) == {"FINISHED"}
    ch = read_exr(out)
    from sph_volume_render.operators.datasets import dataset_particles
    particles = dataset_particles(obj)
    direct = render(particles, camera_from_scene(scene, 40, 30), 40, 30,
                    render_settings(obj, particles))
    for i, c in enumerate("RGBA"):
        assert np.array_equal(ch[c], direct.image.rgba[..., i])
    assert np.array_equal(ch["T"], direct.image.transmittance)
    assert np.array_equal(ch["Z"], direct.image.depth)
    assert (ch["Z"] < 1e9).any() and (ch["Z"] >= 1e9).any()   # volume and background depths
    assert ch["A"].max() > 0.1 and out.with_suffix(".png").exists()


def test_moving_the_object_moves_the_data(registered, cloud_file):
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    obj = scene.objects[0]
    from sph_volume_render.operators.datasets import dataset_particles
    before = dataset_particles(obj).positions.copy()
    obj.location.x += 2.0
    bpy.context.view_layer.update()
    after = dataset_particles(obj).positions
    assert np.allclose(after - before, [2.0, 0, 0], atol=1e-5)


def test_render_without_camera_is_a_report_not_a_crash(registered, cloud_file):
    empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.sph_volume.render_exr(filepath="/tmp/never.exr")


def test_series_import_maps_steps_to_frames(registered, tmp_path):
    from sph_volume_render.operators.datasets import dataset_particles
    for i, n in enumerate((100, 200, 300)):
        write_npz(tmp_path / f"snap_{i:04d}.npz", clustered_cloud(n=n, seed=i))
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(tmp_path / "snap_0001.npz"), series=True,
                                          start_frame=10, frames_per_step=2.0) == {"FINISHED"}
    obj = scene.objects[0]
    assert obj.sph_volume.n_steps == 3 and obj.sph_volume.series.endswith("snap_####.npz")
    counts = {f: len(dataset_particles(obj, f)) for f in (1, 10, 11, 12, 14, 99)}
    assert counts == {1: 100, 10: 100, 11: 100, 12: 200, 14: 300, 99: 300}
    scene.frame_set(12)
    assert len(dataset_particles(obj)) == 200


def test_series_with_a_missing_step_holds_the_last_existing_step(registered, tmp_path):
    """A gap in the numbers (0, 1, 3) is a missing step: its frames show the step before it
    (sph_volume.io.series), and the import says so."""
    from sph_volume_render.operators.datasets import dataset_particles
    for i in (0, 1, 3):
        write_npz(tmp_path / f"s_{i:02d}.npz", clustered_cloud(n=50, seed=i))
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(tmp_path / "s_00.npz"), series=True)
    obj = scene.objects[0]
    assert obj.sph_volume.n_steps == 4 and obj.sph_volume.n_missing == 1
    assert "warning" in obj.sph_volume.import_info and "no file" in obj.sph_volume.import_info
    held, before, after = (dataset_particles(obj, f).positions for f in (3, 2, 4))
    assert np.array_equal(held, before) and not np.array_equal(held, after)


def test_a_moved_object_renders_like_moved_particles(registered, cloud_file):
    """Rendering maps the camera into the file's frame; that must equal moving the data.
    The same shaders; the two views differ by float64 rounding, and by the float32
    matrix_world being a similarity only to float32 rounding (the file-space camera uses
    its rotation part R = M / s, the world particles M itself). Measured 4.7e-7 in RGBA
    (bpy 4.5 and 5.3 on llvmpipe; 4.5e-7 on lavapipe); bound 4e-6. (The mapped camera
    1e-5 off along its x fails it at 2.1e-5, which the 1e-4 before let pass.)"""
    from sph_volume_render.operators.api import render_dataset
    from sph_volume_render.operators.datasets import dataset_particles
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    obj = scene.objects[0]
    obj.sph_volume.field = "density"
    obj.sph_volume.lod_threshold = 0.0
    obj.location = (obj.location.x + 0.7, obj.location.y - 0.2, obj.location.z + 0.4)
    obj.rotation_euler = (0.3, -0.2, 0.9)
    obj.scale = [2.0 * v for v in obj.scale]
    set_resolution(scene, 32, 24)
    add_camera(scene, (1.0, -9.0, 2.0), (0.7, -0.2, 0.4))
    bpy.context.view_layer.update()
    mapped, _ = render_dataset(scene, obj)
    world = dataset_particles(obj)
    direct = render(world, camera_from_scene(scene, 32, 24), 32, 24, render_settings(obj, world))
    assert mapped.image.rgba[..., 3].max() > 0.05
    err = np.abs(mapped.image.rgba - direct.image.rgba).max()
    assert err <= 4e-6, err


def test_hierarchy_is_cached_on_disk_per_file_content(registered, cloud_file, monkeypatch,
                                                      tmp_path):
    """A fresh cache folder: the first session builds the hierarchy exactly once and stores
    one entry for this file's content; the next session (memory caches gone) builds
    nothing and loads that entry. Every route to a build is counted (the cache's own, the
    dataset layer's and the LOD selection's fallback), so a bypassed cache or a skipped LOD
    fails."""
    import json

    from sph_volume_render.operators import datasets
    from sph_volume_render.operators.api import render_dataset
    from sph_volume_render.sph_volume.lod import cache as hierarchy_cache, hierarchy
    folder = tmp_path / "hierarchies"
    monkeypatch.setattr(datasets, "hierarchy_cache_dir", lambda: str(folder))
    builds = []
    real_build = hierarchy.build

    def counting_build(*a, **k):
        builds.append(1)
        return real_build(*a, **k)

    for module, name in ((hierarchy, "build"), (hierarchy_cache._h, "build"),
                         (datasets, "build_hierarchy")):
        monkeypatch.setattr(module, name, counting_build)
    loads = []
    real_load = hierarchy_cache.load
    monkeypatch.setattr(hierarchy_cache, "load", lambda *a, **k: loads.append(a[0]) or
                        real_load(*a, **k))
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    scene.objects[0].sph_volume.lod_threshold = 1.0
    scene.objects[0].sph_volume.pair_budget_millions = 0.0   # no budget: always merged
    set_resolution(scene, 16, 12)
    add_camera(scene, (0.5, -5.0, 1.0), (0.0, 0.0, 0.0))
    results = []
    for session in range(2):
        datasets.clear_cache()           # a new session: memory caches gone, disk cache kept
        datasets._hierarchies.clear()
        result, _ = render_dataset(scene)
        results.append(result)
        assert len(builds) == 1, (session, len(builds))    # built in session 0 only
        entries = [m.parent for m in folder.glob("*/meta.json")]
        assert len(entries) == 1
        meta = json.loads((entries[0] / "meta.json").read_text())
        assert meta["source_path"] == str(cloud_file.resolve())
        assert meta["n_original"] == CLOUD_PARTICLES
        assert entries[0].name.endswith(meta["key"])
    assert len(loads) == 2 and all(p == entries[0] for p in loads)   # each session read it
    # at 16x12 the far particles merge: the LOD really used the hierarchy
    for result in results:
        assert result.lod["resampled"] < result.lod["represented"] == CLOUD_PARTICLES
    assert np.array_equal(results[0].image.rgba, results[1].image.rgba)


def test_panel_settings_reach_the_renderer(registered, cloud_file):
    from sph_volume_render.operators.datasets import dataset_particles
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    obj = scene.objects[0]
    s = obj.sph_volume
    s.mode, s.iso_values, s.memory_budget_mb, s.normalise = ("hybrid", (2.0, 0.0, 5.0, 0.0),
                                                             8.0, True)
    s.occlusion_transmittance, s.min_footprint_voxels, s.lod_threshold = 0.01, 0.5, 2.0
    rs = render_settings(obj, dataset_particles(obj))
    assert (rs.mode, list(rs.iso_values), rs.memory_budget_mb, rs.normalise) == \
        ("hybrid", [2.0, 5.0], 8.0, True)
    assert (rs.occlusion_transmittance, rs.min_footprint_voxels, rs.lod_threshold) == \
        (pytest.approx(0.01), 0.5, 2.0)
    assert s.footprint == rs.footprint == "average"   # the property's default is the core's
    assert s.preintegrate == rs.preintegrate is True
    assert rs.pair_budget == pytest.approx(2e6) and rs.depth_scale == 0.0
    s.preintegrate, s.pair_budget_millions = False, 0.5
    rs = render_settings(obj, dataset_particles(obj))
    assert rs.preintegrate is False and rs.pair_budget == pytest.approx(5e5)
    s.footprint = "point"
    assert render_settings(obj, dataset_particles(obj)).footprint == "point"
    s.iso_values = (0.0, 0.0, 0.0, 0.0)
    from sph_volume_render.sph_volume.errors import SPHVolumeError
    with pytest.raises(SPHVolumeError, match="iso value"):
        render_settings(obj, dataset_particles(obj))


def test_the_panel_names_what_the_last_frame_drew(registered, cloud_file):
    """After a render the dataset's panel line gives the frame's pairs, slices and the LOD
    the pair budget chose: none under the budget; over a budget no LOD can meet, merged at
    LOD Threshold and said to be over it."""
    from sph_volume_render.operators.api import render_dataset
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    obj = scene.objects[0]
    set_resolution(scene, 16, 12)
    add_camera(scene, (0.5, -5.0, 1.0), (0.0, 0.0, 0.0))
    result, _ = render_dataset(scene)
    line = obj.sph_volume.last_frame
    assert f"{result.stats['pairs'] / 1e6:.2f}M pairs, {result.grid.res_z} slices" in line
    assert "LOD off" in line and "over" not in line and result.lod["resampled"] == CLOUD_PARTICLES
    obj.sph_volume.pair_budget_millions = 1e-6   # one pair
    result, _ = render_dataset(scene)
    line = obj.sph_volume.last_frame
    assert "LOD 1, " not in line and "LOD 1 (over the pair budget)" in line
    assert result.lod["resampled"] < CLOUD_PARTICLES
