"""The render engine (F12, Render Animation), EXR animations that survive interruption, the
frame handler, the animation operator and clean (un)registration, in headless bpy.

Small on purpose (llvmpipe on 2 shared cores): images <= 48x36, <= 2000 particles."""
import errno
import os

import numpy as np
import pytest

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution

import sph_volume_render as ext
from sph_volume_render.operators import api
from sph_volume_render.operators.api import frame_path, render_animation, render_dataset
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.write.exr import read_exr
from sph_volume_render.sph_volume.io.npz import write_npz

W, H = 40, 30


@pytest.fixture(scope="module")
def series_dir(tmp_path_factory):
    """Three steps of 300, 600 and 900 particles (different images and counts)."""
    folder = tmp_path_factory.mktemp("engine_series")
    for i, n in enumerate((300, 600, 900)):
        write_npz(folder / f"snap_{i:04d}.npz", clustered_cloud(n=n, seed=20 + i))
    return folder


def _scene_with(path, **import_args):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(path), **import_args) == {"FINISHED"}
    obj = scene.objects[0]
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5          # fairly opaque: clear images to compare
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    return scene, obj


def _exr_output(scene, filepath):
    scene.render.engine = "SPH_VOLUME"
    s = scene.render.image_settings
    s.file_format, s.color_depth, s.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(filepath)


def _rgba(channels):
    return np.stack([channels[c] for c in "RGBA"], axis=-1)


def test_f12_equals_the_direct_render_rows_the_right_way_up(registered, cloud_file, tmp_path):
    scene, obj = _scene_with(cloud_file)
    _exr_output(scene, tmp_path / "still.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    stored = _rgba(read_exr(tmp_path / "still.exr"))    # what Blender kept, top-down
    direct, _ = render_dataset(scene, obj)
    expected = direct.image.rgba
    assert expected[..., 3].max() > 0.1
    # the image is not symmetric top to bottom, so a flipped rect would not pass
    assert np.abs(expected - expected[::-1]).max() > 0.05
    assert np.array_equal(stored, expected)


def test_render_animation_in_blender_shows_the_step_of_each_frame(registered, series_dir,
                                                                 tmp_path):
    scene, obj = _scene_with(series_dir / "snap_0000.npz", series=True, start_frame=1)
    scene.frame_start, scene.frame_end = 1, 3
    _exr_output(scene, tmp_path / "anim_####")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    images = []
    for frame in (1, 2, 3):
        stored = _rgba(read_exr(tmp_path / f"anim_{frame:04d}.exr"))
        direct, _ = render_dataset(scene, obj, frame)
        assert direct.resampled is not None
        assert np.array_equal(stored, direct.image.rgba), frame
        images.append(stored)
    assert np.abs(images[0] - images[1]).max() > 1e-3 and np.abs(images[1] - images[2]).max() > 1e-3


def test_frame_handler_loads_the_step_mapped_to_the_frame(registered, series_dir, tmp_path):
    scene, obj = _scene_with(series_dir / "snap_0000.npz", series=True, start_frame=10,
                             frames_per_step=2.0)
    s = obj.sph_volume
    for frame, step, n in ((10, 0, 300), (13, 1, 600), (14, 2, 900), (1, 0, 300), (50, 2, 900)):
        scene.frame_set(frame)
        assert (s.current_step, s.n_particles, s.step_error) == (step, n, ""), frame


def test_frame_handler_shows_the_held_step_of_a_missing_one(registered, tmp_path):
    for i in (0, 1, 3):
        write_npz(tmp_path / f"gap_{i:02d}.npz", clustered_cloud(n=50 + 10 * i, seed=i))
    scene, obj = _scene_with(tmp_path / "gap_00.npz", series=True)
    scene.frame_set(3)            # step 2: gap_02.npz is missing, its frames hold step 1
    s = obj.sph_volume
    assert (s.current_step, s.n_particles, s.step_error) == (2, 60, "")
    scene.frame_set(4)
    assert (s.current_step, s.n_particles, s.step_error) == (3, 80, "")


def test_frame_path_patterns(tmp_path):
    assert frame_path(str(tmp_path / "cloud_####.exr"), 7) == str(tmp_path / "cloud_0007.exr")
    assert frame_path(str(tmp_path / "a#b_##"), 123) == str(tmp_path / "a#b_123")
    assert frame_path(str(tmp_path), 42) == str(tmp_path / "frame_0042.exr")


class _WriteCutOff:
    """OpenEXR.File whose write of a file named ``name*`` stops half-way: it writes the
    file, cuts it to half its bytes and raises ENOSPC (a disk that fills up). Reading and
    the other files go through as they are."""

    real = None
    name = ""
    cut = []

    def __init__(self, *args, **kwargs):
        self._file = self.real(*args, **kwargs)

    def __enter__(self):
        self._file.__enter__()
        return self

    def __exit__(self, *exc):
        return self._file.__exit__(*exc)

    def __getattr__(self, attr):
        return getattr(self._file, attr)

    def write(self, path):
        self._file.write(path)
        if os.path.basename(str(path)).startswith(self.name):
            size = os.path.getsize(path)
            os.truncate(path, size // 2)
            self.cut.append((str(path), size))
            raise OSError(errno.ENOSPC, "No space left on device", str(path))


def test_interrupted_animation_keeps_finished_frames_and_rerun_skips_them(
        registered, series_dir, tmp_path, monkeypatch):
    """Frame 3's EXR write fails half-way through the file: frames 1 and 2 stay whole, no
    partial file of frame 3 stays (under its name or a temporary one), and a re-run renders
    frames 3 and 4 only, leaving 1 and 2 as they were."""
    import OpenEXR
    scene, obj = _scene_with(series_dir / "snap_0000.npz", series=True)
    folder = tmp_path / "out"
    pattern = str(folder / "f_####.exr")
    real = api.render_dataset
    rendered = []

    def counted(*args, **kwargs):
        rendered.append(args[2])
        return real(*args, **kwargs)

    monkeypatch.setattr(api, "render_dataset", counted)
    cut_off = type("CutOff", (_WriteCutOff,), {"real": OpenEXR.File, "name": "f_0003",
                                               "cut": []})
    monkeypatch.setattr(OpenEXR, "File", cut_off)
    scene.frame_set(1)
    with pytest.raises(OSError, match="No space left"):
        render_animation(pattern, scene, obj, 1, 4)
    # the fault happened: frame 3's file was half written when the write failed
    assert rendered == [1, 2, 3] and len(cut_off.cut) == 1
    assert os.path.dirname(cut_off.cut[0][0]) == str(folder)
    assert scene.frame_current == 1                      # the frame is restored
    done = sorted(os.listdir(folder))
    assert done == ["f_0001.exr", "f_0002.exr"]          # no partial file of frame 3
    first = {f: read_exr(folder / f) for f in done}
    for name, ch in first.items():
        assert set("RGBAZT") <= set(ch) and ch["A"].shape == (H, W)
    mtimes = {f: os.stat(folder / f).st_mtime_ns for f in done}

    monkeypatch.setattr(OpenEXR, "File", cut_off.real)   # the disk has room again
    rendered.clear()
    out = render_animation(pattern, scene, obj, 1, 4)
    assert rendered == [3, 4]
    assert [os.path.basename(p) for p in out["skipped"]] == ["f_0001.exr", "f_0002.exr"]
    assert {f: os.stat(folder / f).st_mtime_ns for f in done} == mtimes
    assert sorted(os.listdir(folder)) == [f"f_{f:04d}.exr" for f in (1, 2, 3, 4)]
    # each written frame is that frame's step (frame 3 -> step 2, 900 particles)
    monkeypatch.setattr(api, "render_dataset", real)
    ch = read_exr(folder / "f_0003.exr")
    direct, _ = real(scene, obj, 3)
    assert np.array_equal(_rgba(ch), direct.image.rgba)
    assert np.array_equal(ch["T"], direct.image.transmittance)
    assert np.array_equal(ch["Z"], direct.image.depth) and (ch["Z"] < 1e9).any()


def test_animation_operator_runs_and_stops_between_frames(registered, series_dir, tmp_path):
    scene, obj = _scene_with(series_dir / "snap_0000.npz", series=True)
    scene.frame_start, scene.frame_end = 1, 2
    scene.sph_volume.animation_output = str(tmp_path / "op" / "x_###.exr")
    assert bpy.ops.sph_volume.render_animation() == {"FINISHED"}
    assert sorted(os.listdir(tmp_path / "op")) == ["x_001.exr", "x_002.exr"]
    # background mode: INVOKE runs the blocking path too; everything exists, so it skips
    assert bpy.ops.sph_volume.render_animation("INVOKE_DEFAULT") == {"FINISHED"}
    calls = []
    out = render_animation(str(tmp_path / "stop"), scene, obj, 1, 3,
                           should_stop=lambda: calls.append(1) or True)
    assert len(out["written"]) == 1 and out["stopped"] and len(calls) == 1


def test_animation_operator_error_is_a_report(registered, cloud_file, tmp_path):
    empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.sph_volume.render_animation(filepath=str(tmp_path), frame_start=1, frame_end=1)
    assert not list(tmp_path.iterdir())


def test_engine_without_dataset_reports_instead_of_raising(registered, tmp_path):
    scene = empty_scene()
    set_resolution(scene, 8, 6)
    add_camera(scene, (0.0, -5.0, 0.0), (0.0, 0.0, 0.0))
    _exr_output(scene, tmp_path / "none.exr")
    # the engine's ERROR report (what a user sees in the status bar), not a traceback
    with pytest.raises(RuntimeError, match="no SPH dataset"):
        bpy.ops.render.render(write_still=True)


def _engine_available(engine="SPH_VOLUME"):
    scene = bpy.context.scene
    old = scene.render.engine
    try:
        scene.render.engine = engine
    except TypeError:
        return False
    scene.render.engine = old
    return True


def test_register_unregister_leaves_nothing_behind():
    from sph_volume_render.operators import handlers, render_engine, viewport
    before_frame = list(bpy.app.handlers.frame_change_post)
    empty_scene()
    assert not _engine_available()
    lens = bpy.types.DATA_PT_lens
    for _ in range(2):
        ext.register()
        assert _engine_available() and viewport.drawing.handle is not None
        assert handlers.on_frame_change in bpy.app.handlers.frame_change_post
        assert "SPH_VOLUME" in lens.COMPAT_ENGINES
        assert hasattr(bpy.types, "SPH_VOLUME_OT_render_animation")
        ext.unregister()
        assert not _engine_available() and viewport.drawing.handle is None
        assert list(bpy.app.handlers.frame_change_post) == before_frame
        assert "SPH_VOLUME" not in lens.COMPAT_ENGINES
        assert not hasattr(bpy.types, "SPH_VOLUME_OT_render_animation")
        assert not hasattr(bpy.types, render_engine.SPHVolumeRenderEngine.__name__)
        assert not viewport._caches and not bpy.app.timers.is_registered(viewport._tag_viewports)


def test_example_script_renders_a_series_and_resumes(tmp_path):
    """tools/example_render_script.py with the bpy module, as a farm would run it."""
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    for i, n in enumerate((200, 400)):
        write_npz(tmp_path / f"snap_{i:04d}.npz", clustered_cloud(n=n, seed=40 + i))
    cmd = [sys.executable, str(root / "tools" / "example_render_script.py"), "--data",
           str(tmp_path / "snap_0000.npz"), "--series", "--resolution", "32", "24",
           "--out", str(tmp_path / "frames" / "f_####.exr")]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "2 written, 0 skipped" in first.stdout
    assert sorted(os.listdir(tmp_path / "frames")) == ["f_0001.exr", "f_0002.exr"]
    assert read_exr(tmp_path / "frames" / "f_0002.exr")["A"].shape == (24, 32)
    again = subprocess.run(cmd + ["--frames", "1", "3"], capture_output=True, text=True,
                           timeout=300, env=env)
    assert again.returncode == 0 and "1 written, 2 skipped" in again.stdout


def _depth_through_the_compositor(scene, folder):
    """Blender 5.x writes only the composited image into a still's multilayer EXR; a pass
    reaches a file through the compositor: Render Layers' Depth into a File Output node."""
    tree = bpy.data.node_groups.new("depth", "CompositorNodeTree")
    scene.compositing_node_group = tree
    layers = tree.nodes.new("CompositorNodeRLayers")
    out = tree.nodes.new("CompositorNodeOutputFile")
    out.directory, out.file_name = str(folder) + os.sep, "depth"
    out.format.color_depth = "32"
    out.file_output_items.new("FLOAT", "Depth")
    tree.links.new(layers.outputs["Depth"], out.inputs["Depth"])
    return folder / "depth.exr", "Depth.V"


def test_depth_pass_holds_z_when_the_view_layer_asks(registered, cloud_file, tmp_path):
    scene, obj = _scene_with(cloud_file)
    _exr_output(scene, tmp_path / "layers.exr")
    bpy.context.view_layer.use_pass_z = True
    if bpy.app.version >= (5, 0, 0):
        path, channel = _depth_through_the_compositor(scene, tmp_path / "compositor")
    else:   # 4.5: the multilayer EXR of the still holds every pass
        s = scene.render.image_settings
        s.file_format, s.color_depth = "OPEN_EXR_MULTILAYER", "32"
        path, channel = tmp_path / "layers.exr", "ViewLayer.Depth.Z"
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    depth = read_exr(path)[channel]
    direct, _ = render_dataset(scene, obj)
    expected = direct.image.depth
    # the scene has both background (1e10) and volume depths (T < 1/2 on 80 of the 1200
    # pixels), not symmetric top to bottom: a missing pass, a pass of zeros or flipped rows
    # cannot pass
    assert (expected < 1e9).sum() > 40 and (expected >= 1e9).any()
    assert np.abs(expected - expected[::-1]).max() > 0.1
    assert np.array_equal(depth, expected)
