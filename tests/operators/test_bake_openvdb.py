"""Bake to OpenVDB in Blender (operators/bake.py): the files, where the voxels land, what
Blender loads, resuming a series, and a write that fails half-way."""
import os

import numpy as np
import pytest

from tests.gpu_helpers import bpy
from tests.blender_scene import empty_scene, imported

from sph_volume_render.operators import bake
from sph_volume_render.operators.bake import bake_openvdb, openvdb_module
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.particles import Particles


def one_particle_file(path, position, h=0.05):
    """A dataset of one dense particle at ``position`` and a faint one far off (so the
    import's box is not degenerate)."""
    p = Particles(np.array([position, [position[0] + 1.0, position[1], position[2]]]),
                  np.array([h, h]), np.array([1.0, 1e-6]), np.array([10.0, 10.0]), {})
    write_npz(path, p)
    return path


def peak_index(path):
    """Index (i, j, k) of the brightest voxel of the file's density grid."""
    vdb = openvdb_module()
    grids, _ = vdb.readAll(path)
    grid = next(g for g in grids if g.name == "density")
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    values = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
    grid.copyToArray(values, ijk=(i0, j0, k0))
    return np.array(np.unravel_index(np.argmax(values), values.shape)) + (i0, j0, k0)


def test_a_particle_lands_in_the_voxel_blender_reports(registered, tmp_path):
    """The dataset object moved and scaled after import: the bake is in world space, and
    the brightest voxel is the one holding the particle, by OpenVDB's transform and by the
    grid matrix Blender reads (VolumeGrid.matrix_object)."""
    empty_scene()
    scene, obj = imported(one_particle_file(tmp_path / "one.npz", [0.313, -0.171, 0.523]))
    obj.location.x += 2.0
    obj.scale *= 1.5        # about the Empty's origin, the data's centre
    bpy.context.view_layer.update()
    from sph_volume_render.operators.datasets import dataset_particles
    where = dataset_particles(obj).positions[0]
    out = bake_openvdb(str(tmp_path / "one.vdb"), obj, scene, voxel_size=0.02)
    assert out["written"] == [str(tmp_path / "one.vdb")]
    volume = out["volume"]
    grid = volume.data.grids["density"]
    assert grid.data_type == "FLOAT"
    # where this Blender reads a voxel's value (the Cycles test measures it), in world
    bpy.context.view_layer.update()
    index = np.r_[peak_index(out["files"][0]) + bake.blender_cell_offset(), 1.0]
    centre = np.array(volume.matrix_world) @ np.array(grid.matrix_object) @ index
    assert np.allclose(np.array(grid.matrix_object), np.diag([0.02, 0.02, 0.02, 1.0]))
    assert np.all(np.abs(centre[:3] - where) <= 0.5 * 0.02 + 1e-9)
    # on the world's lattice: the particle's voxel is the one whose centre is nearest
    assert np.allclose(centre[:3] / 0.02, np.round(where / 0.02), atol=1e-6)


def test_blender_loads_every_grid_with_its_name_and_type(registered, tmp_path):
    """A file with velocities gives a float grid per field asked for and a vec3 velocity;
    bpy reads the names and types written."""
    empty_scene()
    rng = np.random.default_rng(3)
    n = 200
    p = Particles(rng.normal(0, 0.3, (n, 3)), np.full(n, 0.08), np.ones(n), np.full(n, 5.0),
                  {"vx": rng.normal(size=n), "vy": rng.normal(size=n),
                   "vz": rng.normal(size=n), "temperature": rng.uniform(1, 2, n)})
    write_npz(tmp_path / "v.npz", p)
    scene, obj = imported(tmp_path / "v.npz")
    out = bake_openvdb(str(tmp_path / "v.vdb"), obj, scene, voxel_size=0.05,
                       fields=("density", "temperature"))
    grids = {g.name: g.data_type for g in out["volume"].data.grids}
    assert grids == {"density": "FLOAT", "temperature": "FLOAT", "velocity": "VECTOR_FLOAT"}


def series(tmp_path, steps=3):
    rng = np.random.default_rng(5)
    for i in range(steps):
        n = 100
        p = Particles(rng.normal(0, 0.2, (n, 3)) + 0.1 * i, np.full(n, 0.06), np.ones(n),
                      np.full(n, 5.0), {})
        write_npz(tmp_path / f"step_{i:03d}.npz", p)
    return tmp_path / "step_000.npz"


def test_a_series_bakes_one_file_per_step_and_resumes(registered, tmp_path):
    """Three steps, two frames each: one file per step (links for the held frames), the
    Volume object a sequence over the dataset's frames; deleting a step's file and baking
    again writes that file alone, the others keep their modification times."""
    empty_scene()
    first = series(tmp_path)
    assert bpy.ops.sph_volume.import_file(filepath=str(first), series=True,
                                          frames_per_step=2) == {"FINISHED"}
    scene = bpy.context.scene
    obj = [o for o in scene.objects if o.sph_volume.is_dataset][-1]
    out = bake_openvdb(str(tmp_path / "vdb" / "fluid.vdb"), obj, scene, voxel_size=0.05)
    start = obj.sph_volume.start_frame
    assert out["files"] == [str(tmp_path / "vdb" / f"fluid_{start + 2 * i:04d}.vdb")
                            for i in range(3)]
    held = tmp_path / "vdb" / f"fluid_{start + 1:04d}.vdb"
    assert held.exists() and os.path.samefile(held, out["files"][0])
    volume = out["volume"].data
    assert volume.is_sequence and volume.frame_start == start and volume.frame_duration == 5
    assert volume.sequence_mode == "EXTEND"   # the last step holds, as the dataset does
    scene.frame_set(start + 3)          # step 1's second frame: its linked file
    shown = out["volume"].evaluated_get(bpy.context.evaluated_depsgraph_get()).data.grids
    assert os.path.samefile(bpy.path.abspath(shown.frame_filepath), out["files"][1])
    mtimes = {f: os.stat(f).st_mtime_ns for f in out["files"]}
    os.remove(out["files"][1])
    again = bake_openvdb(str(tmp_path / "vdb" / "fluid.vdb"), obj, scene, voxel_size=0.05)
    assert again["written"] == [out["files"][1]]
    for f in (out["files"][0], out["files"][2]):
        assert os.stat(f).st_mtime_ns == mtimes[f]


def test_a_write_that_fails_half_way_leaves_no_file(registered, tmp_path, monkeypatch):
    """openvdb.write writes half the file, then fails: no file at the frame's path and no
    temporary one beside it; the next bake writes it whole."""
    empty_scene()
    scene, obj = imported(one_particle_file(tmp_path / "one.npz", [0.0, 0.0, 0.0]))
    vdb = openvdb_module()
    real_write = vdb.write

    class HalfWritten:
        write = None

        def __getattr__(self, name):
            return getattr(vdb, name)

    def fail_half_way(path, grids):
        real_write(path, grids=grids)
        with open(path, "r+b") as fh:
            fh.truncate(os.path.getsize(path) // 2)
        raise OSError("disk full")

    broken = HalfWritten()
    broken.write = fail_half_way
    monkeypatch.setattr(bake, "openvdb_module", lambda: broken)
    target = tmp_path / "out" / "one.vdb"
    with pytest.raises(OSError, match="disk full"):
        bake_openvdb(str(target), obj, scene, voxel_size=0.05)
    assert not target.exists() and os.listdir(target.parent) == []
    monkeypatch.undo()
    out = bake_openvdb(str(target), obj, scene, voxel_size=0.05)
    assert out["written"] == [str(target)]
    assert vdb.readAll(str(target))[0][0].activeVoxelCount() > 0


def test_the_panel_button_bakes_and_the_estimate_names_the_voxels(registered, tmp_path):
    """The operator (background: at once) writes the scene's OpenVDB path and shows the
    Volume object; the panel's line names the box the bake makes at that voxel size."""
    from sph_volume_render.operators.panels import bake_estimate
    empty_scene()
    scene, obj = imported(one_particle_file(tmp_path / "one.npz", [0.0, 0.0, 0.0]))
    scene.sph_volume.vdb_output = str(tmp_path / "panel.vdb")
    scene.sph_volume.vdb_voxel_size = 0.05
    bpy.context.view_layer.objects.active = obj

    class Context:
        pass
    context = Context()
    context.scene, context.object = scene, obj
    line = bake_estimate(context)
    assert bpy.ops.sph_volume.bake_openvdb() == {"FINISHED"}
    assert (tmp_path / "panel.vdb").exists()
    grid = openvdb_module().readAll(str(tmp_path / "panel.vdb"))[0][0]
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    shape = [int(v) for v in line.split(": ")[1].split(" voxels")[0].split(" x ")]
    assert all(a <= s for a, s in zip((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), shape))
    assert "of 0.05" in line
    assert any(o.get(bake.SOURCE_KEY) == obj.name for o in scene.objects)


def test_the_sparse_file_keeps_a_faint_halos_mass(registered, tmp_path):
    """A bright core and a wide halo of faint particles: the voxels the file leaves
    inactive hold at most 1e-5 of the mass (a plain cut at 1e-6 of the peak dropped
    0.3% of a cloud's, bench_bake); measured against the grid before writing."""
    from sph_volume_render.gpu_shaders.bake import voxel_averages
    rng = np.random.default_rng(8)
    core = rng.normal(0, 0.05, (200, 3))
    halo = rng.normal(0, 1.5, (3000, 3))
    positions = np.vstack([core, halo])
    h = np.r_[np.full(200, 0.02), np.full(3000, 0.4)]
    mass = np.r_[np.full(200, 1.0), np.full(3000, 0.02)]
    rho = np.r_[np.full(200, 1e4), np.full(3000, 1e-2)]
    empty_scene()
    write_npz(tmp_path / "halo.npz", Particles(positions, h, mass, rho, {}))
    scene, obj = imported(tmp_path / "halo.npz")
    out = bake_openvdb(str(tmp_path / "halo.vdb"), obj, scene, voxel_size=0.05)
    grid = openvdb_module().readAll(out["files"][0])[0][0]
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    kept = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
    grid.copyToArray(kept, ijk=(i0, j0, k0))
    from sph_volume_render.operators.bake import bake_box
    from sph_volume_render.operators.datasets import dataset_particles
    particles = dataset_particles(obj)
    dense = voxel_averages(particles, bake_box(particles, "cubic_spline", 0.05))
    assert abs(kept.astype(np.float64).sum() / dense.astype(np.float64).sum() - 1) <= 1e-5
    assert grid.activeVoxelCount() < dense.size     # still sparse


def test_the_render_script_bakes_headless_and_resumes(tmp_path):
    """tools/example_render_script.py --bake, as a farm task runs it (the bpy module in its
    own process): one file per step; a second run writes none."""
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    for i in range(2):
        p = Particles(np.random.default_rng(i).normal(0, 0.2, (100, 3)), np.full(100, 0.06),
                      np.ones(100), np.full(100, 5.0), {})
        write_npz(tmp_path / f"s_{i:03d}.npz", p)
    cmd = [sys.executable, str(root / "tools" / "example_render_script.py"), "--data",
           str(tmp_path / "s_000.npz"), "--series", "--bake", str(tmp_path / "b.vdb"),
           "--voxel-size", "0.05"]
    # its own Blender user folder, as a farm node has: not the one this process's bpy holds
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    runs = [subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=root,
                           env=env) for _ in range(2)]
    assert runs[0].returncode == 0, runs[0].stderr[-2000:]
    assert "2 written, 0 skipped" in runs[0].stdout
    assert "0 written, 2 skipped" in runs[1].stdout
    assert sorted(f.name for f in tmp_path.glob("b_*.vdb")) == ["b_0001.vdb", "b_0002.vdb"]
