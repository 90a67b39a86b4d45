"""The import dialog's reader options in headless bpy (issue 12 items 1, 6, 7, 9): what it
reads, where the data lands, one read per file version, and one-line error reports."""
import numpy as np
import pytest

from tests.shared_data import shared_data
from tests.blender_scene import bpy, empty_scene

from sph_volume_render.sph_volume.io import read

BGEO = "splishsplash/dam_break_frame_9_6859_particles.bgeo"


def import_one(**kw):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(**kw) == {"FINISHED"}
    return scene.objects[0]


def test_radius_typed_in_the_dialog_and_the_estimate_shown(registered):
    from sph_volume_render.operators.datasets import file_particles
    path = str(shared_data(BGEO))
    obj = import_one(filepath=path, particle_radius=0.015, rest_density=998.0)
    p = file_particles(obj)
    np.testing.assert_array_equal(p.smoothing_length, 0.03)
    np.testing.assert_allclose(p.mass, 998.0 * 0.03 ** 3, rtol=1e-12)
    assert "particle_radius" in obj.sph_volume.import_info
    info = import_one(filepath=path).sph_volume.import_info
    assert "estimated from the stored density" in info and "0.8 rest_density" in info, info


def test_import_then_render_reads_the_file_once(registered, monkeypatch):
    from sph_volume_render.operators import datasets
    datasets.clear_cache()
    calls = []
    real = datasets.read
    monkeypatch.setattr(datasets, "read", lambda *a, **k: calls.append(a) or real(*a, **k))
    obj = import_one(filepath=str(shared_data(BGEO)))
    datasets.file_particles(obj)          # what a render asks for
    datasets.dataset_particles(obj)
    assert len(calls) == 1, calls


def test_up_axis_and_unit_scale_place_the_data(registered):
    from sph_volume_render.operators.datasets import dataset_particles
    path = str(shared_data(BGEO))
    ref = read(path)
    obj = import_one(filepath=path, up_axis="Y", unit_scale=2.0)
    w = dataset_particles(obj)
    # Y-up to Z-up: (x, y, z) -> (x, -z, y); float32 object matrices: 1e-6 relative
    want = 2.0 * np.column_stack([ref.positions[:, 0], -ref.positions[:, 2],
                                  ref.positions[:, 1]])
    np.testing.assert_allclose(w.positions, want, rtol=0, atol=1e-5)
    np.testing.assert_allclose(w.smoothing_length, 2.0 * ref.smoothing_length, rtol=1e-6)


def test_particle_types_in_the_dialog(registered, tmp_path):
    from tests.sph_volume.io.test_readers import write_phantom
    it = np.where(np.arange(40) < 30, 1, 7)
    write_phantom(tmp_path / "d.h5", n=40, itype=it)
    assert import_one(filepath=str(tmp_path / "d.h5"), particle_types="dust") \
        .sph_volume.n_particles == 10
    assert import_one(filepath=str(tmp_path / "d.h5"), particle_types="all") \
        .sph_volume.n_particles == 40


def test_a_bad_file_is_one_short_line(registered, tmp_path):
    bad = tmp_path / "bad.vtk"
    bad.write_bytes(b"# vtk DataFile Version 3.0\n" + bytes(range(256)) * 64)
    empty_scene()
    with pytest.raises(RuntimeError) as e:
        bpy.ops.sph_volume.import_file(filepath=str(bad))
    msg = str(e.value).strip().splitlines()[-1]
    assert "bad.vtk" in msg and len(msg) <= 320 and msg.isprintable(), msg


def test_a_file_gone_after_import_is_a_named_error_not_errno(registered, tmp_path):
    from sph_volume_render.operators import datasets
    from sph_volume_render.sph_volume.errors import ReaderError
    src = tmp_path / "gone.npz"
    np.savez(src, positions=np.random.default_rng(0).random((20, 3)),
             smoothing_length=np.full(20, 0.1), mass=np.ones(20))
    obj = import_one(filepath=str(src))
    datasets.clear_cache()
    src.unlink()
    with pytest.raises(ReaderError) as e:
        datasets.file_particles(obj)
    assert "gone.npz" in str(e.value) and "Errno" not in str(e.value)


def test_sinks_import_from_the_dialog_and_the_api(registered, tmp_path):
    """Issue 12: sinks importable from Blender, as their own dataset (h from their size)."""
    from sph_volume_render.operators.api import import_dataset
    from sph_volume_render.operators.datasets import file_particles
    from sph_volume_render.sph_volume.io import write_phantom_binary
    rng = np.random.default_rng(2)
    sinks = np.array([[0, 0, 0, 1.0, 0.4, 0.0], [1, 1, 1, 0.5, 0.2, 0.05]])
    path = write_phantom_binary(tmp_path / "binary_00003", rng.normal(size=(30, 3)),
                                np.full(30, 0.1), massoftype=1e-6, sinks=sinks)
    obj = import_one(filepath=str(path), particle_types="sinks")
    s = obj.sph_volume
    assert s.n_particles == 2 and "h_acc" in s.fields.split(",")
    assert "sinks: softening length hsoft (1)" in s.import_info, s.import_info
    np.testing.assert_allclose(file_particles(obj).smoothing_length, [0.2, 0.05])
    empty_scene()
    api = import_dataset(str(path), options={"types": "sinks"})
    np.testing.assert_allclose(file_particles(api).mass, [1.0, 0.5])
    gas = import_one(filepath=str(path), particle_types="gas")
    assert gas.sph_volume.n_particles == 30


def test_an_import_detects_the_format_once(registered, monkeypatch):
    """Review finding: the dialog's options and the read each sniffed the file."""
    from sph_volume_render.operators import datasets, import_ops
    from sph_volume_render.sph_volume import io as sio
    calls, real = [], sio.sniff

    def counting(path):
        calls.append(path)
        return real(path)
    monkeypatch.setattr(import_ops, "sniff", counting)
    monkeypatch.setattr(datasets, "sniff", counting)
    monkeypatch.setattr(sio, "sniff", counting)
    datasets.clear_cache()
    import_one(filepath=str(shared_data(BGEO)))
    assert len(calls) == 1, calls
