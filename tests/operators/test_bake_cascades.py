"""Camera cascades of an OpenVDB bake (issue 31 item 2; operators/bake.py with
sph_volume/write/cascades.py): what Blender loads, the mass, the voxel values against the
exact cell averages, and Cycles against our Column Density pass.

A ball seen from close by, so that its depths span over 4x (three cascades): the view's
expectations come from the particles (the kernel's exact cell averages, their mass, our
own column pass), not from the bake."""
import numpy as np

from tests.blender_scene import add_camera, bpy, empty_scene, imported, set_resolution
from tests.gpu_shaders.test_bake import cell_averages
from tests.operators.test_bake_cycles import (SIGMA, W, H, absorption_material, blob,
                                              cycles_transmittance)

from sph_volume_render.operators import bake
from sph_volume_render.operators.api import render_dataset
from sph_volume_render.operators.bake import bake_openvdb, openvdb_module
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.write.cascades import DepthRule, grid_name, plan_cascades

EYE = (0.3, -1.55, 0.4)      # 1.6 from the ball's centre: its depths from ~0.4 to ~2.8


def read_grids(path):
    """{name: (grid, first index, values over its active bounding box)} of a file."""
    out = {}
    for grid in openvdb_module().readAll(path)[0]:
        (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
        if grid.activeVoxelCount() == 0:
            out[grid.name] = (grid, np.zeros(3, int), np.zeros((0, 0, 0), np.float32))
            continue
        values = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
        grid.copyToArray(values, ijk=(i0, j0, k0))
        out[grid.name] = (grid, np.array([i0, j0, k0]), values)
    return out


def close_ball(tmp_path, n=1500):
    """The blob of test_bake_cycles (h = 0.12), the camera at EYE looking at its centre."""
    scene = empty_scene()
    scene, obj = imported(blob(tmp_path / "blob.npz", n=n))
    set_resolution(scene, W, H)
    add_camera(scene, EYE, (0.0, 0.0, 0.0), lens=12.0)    # a wide lens: all of it in view
    return scene, obj


def test_blender_loads_every_cascade_with_its_transform_and_the_mass_is_kept(
        registered, tmp_path):
    """No voxel size: cascades of v_0, 2 v_0, 4 v_0, ... (v_0 a pixel at the nearest
    support; four here, the last owning a corner); Blender loads density, density_1, ...
    as floats, each placed (Volume object and grid matrix, at this Blender's cell offset)
    on the shared lattice; no two cascades' active voxels overlap; all voxels x their
    volumes hold the particles' mass (measured 1.1e-4 relative; bound 1e-3, the issue's).
    Mutation: Blender 4.5's cell offset made up by the Volume object alone
    (grid_translation = box.shift) moves cascade k by half of v_k - v_0: fails there."""
    scene, obj = close_ball(tmp_path)
    out = bake_openvdb(str(tmp_path / "c.vdb"), obj, scene)
    info = out["cascades"]
    v0 = out["voxel_size"]
    count = len(info)
    assert count >= 3
    assert [c["grid"] for c in info] == ["density"] + [f"density_{k}" for k in range(1, count)]
    assert np.allclose([c["voxel_size"] for c in info], v0 * 2.0 ** np.arange(count))
    volume = out["volume"]
    bpy.context.view_layer.update()
    loaded = {g.name: g for g in volume.data.grids}
    assert {n: g.data_type for n, g in loaded.items()} == {c["grid"]: "FLOAT" for c in info}
    for k, c in enumerate(info):
        v = c["voxel_size"]
        grid = loaded[c["grid"]]
        m = np.array(volume.matrix_world) @ np.array(grid.matrix_object)
        n = np.array([3.0, -2.0, 5.0])
        # index n is the cube [n v - v0 / 2, (n + 1) v - v0 / 2) of the shared lattice
        where = m @ np.r_[n + bake.blender_cell_offset(), 1.0]
        assert np.allclose(where[:3], (n + 0.5) * v - 0.5 * v0, atol=1e-9 * v), (k, where)
        assert np.allclose(m[:3, :3], np.eye(3) * v)
    grids = read_grids(out["files"][0])
    fine = {}                 # active voxels as (cascade, finest-lattice corner)
    for k, c in enumerate(info):
        _, first, values = grids[c["grid"]]
        active = np.argwhere(values != 0) + first
        fine[k] = active * 2 ** k
    for j in range(count):    # a finer voxel inside a coarser active one: overlap
        for k in range(j + 1, count):
            parents = {tuple(p) for p in fine[j] // 2 ** k * 2 ** k}
            assert not parents & {tuple(p) for p in fine[k]}, (j, k)
    mass = sum(grids[c["grid"]][2].astype(np.float64).sum() * c["voxel_size"] ** 3
               for c in info)
    from sph_volume_render.operators.datasets import dataset_particles
    total = dataset_particles(obj).mass.sum()
    assert abs(mass / total - 1) <= 1e-3
    # the panel's estimate counts every cascade's box (and the MiB of their floats)
    boxes, mib = bake.estimate(obj, scene)
    baked = [int(np.prod(c["shape"])) for c in info]
    assert [b.voxels for b in boxes][:count] == baked and len(boxes) >= count
    assert mib == sum(b.voxels for b in boxes) * 4 / 2 ** 20
    from types import SimpleNamespace
    from sph_volume_render.operators.panels import bake_estimate
    line = bake_estimate(SimpleNamespace(scene=scene, object=obj))
    assert line.startswith(f"Bake: {len(boxes)} cascades, ") and f"{mib:,.0f} MiB" in line


def few_particles():
    """Five particles across the depths of the oblique view below, h of 1.5-4 finest
    voxels, some straddling two cascades."""
    positions = np.array([[0.05, 0.1, 0.02], [0.2, 0.25, 0.1], [0.35, 0.45, -0.05],
                          [0.5, 0.6, 0.05], [0.3, 0.2, 0.3]])
    h = np.array([0.03, 0.04, 0.06, 0.08, 0.05])
    mass = np.array([1.0, 2.0, 1.5, 3.0, 0.5])
    return Particles(positions, h, mass, np.ones(5), {})


def test_each_cascade_holds_the_exact_cell_averages_in_its_own_voxels(registered):
    """Each cascade's voxels (v_0 = 0.02, 0.04, 0.08) against the float64 cell averages of
    the exact SPH sum (tests/gpu_shaders/test_bake's Gauss-Legendre reference, per
    particle): the bake's own error at these h / voxel (0.4-4: up to 5.5e-2 of a
    particle's peak, there) where it owns, 0 elsewhere. Measured: 3.8e-2, 2.6e-2, 2.7e-2
    of each cascade's peak at most (4.5 and 5.3); bound 6e-2. Mutation: the owned mask
    not applied (a cascade's values everywhere in its box): the zeros fail here, the
    overlap above and Cycles below (0.34: counted twice)."""
    p = few_particles()
    forward = np.array([0.6, 0.7, -0.2]) / np.linalg.norm([0.6, 0.7, -0.2])
    rule = DepthRule(np.zeros(3) - 0.2 * forward, forward, 0.2)
    lo, hi = p.bounds(2.0)
    plan = plan_cascades(lo, hi, 0.02, rule)
    assert [c.index for c in plan] == [0, 1, 2]
    grids, boxes = bake.cascade_grids(p, plan, ("density",), "cubic_spline", False)
    for c in plan:
        got = grids[grid_name("density", c.index)].astype(np.float64)
        ref = sum(cell_averages("cubic_spline", p.positions[i], p.smoothing_length[i],
                                p.mass[i], c.box, 8) for i in range(len(p)))
        assert np.all(got[~c.owned] == 0.0)
        err = np.abs(got - ref)[c.owned].max() / ref[c.owned].max()
        assert err <= 6e-2, (c.index, err)


def cycles_error(scene, obj, tmp_path, expected, name, **bake_args):
    """|Cycles' transmittance - expected| over the pixels where expected > 0.1, of a
    bake under the absorption-only material summing its cascades."""
    out = bake_openvdb(str(tmp_path / f"{name}.vdb"), obj, scene, **bake_args)
    count = len(out["cascades"])
    material = absorption_material(name)
    from sph_volume_render.operators.volume_material import field_sum
    tree = material.node_tree
    scale = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeMath")
    tree.links.new(field_sum(tree, "density", count, (-600, 0)), scale.inputs[0])
    out["volume"].data.materials[0] = material
    got = cycles_transmittance(scene, tmp_path / f"{name}.exr")
    return np.abs(got - expected)[expected > 0.1], out


def test_cycles_sees_the_cascades_as_our_column_density(registered, tmp_path):
    """As tests/operators/test_bake_cycles.py's one-grid bake, from close by: cascades of
    half a pixel at each depth (the one-grid test's voxels are half a pixel; v_0 = half
    the pixel at the nearest support), four of them, under the absorption-only material
    summing density, density_1, ... Measured |T_cycles - exp(-sigma column)| over pixels
    with transmittance 0.1-1: 8.6e-3 max, 1.3e-3 RMS in Blender 4.5, 9.7e-3 / 1.3e-3 in
    5.3 (the one-grid test's 9.1e-3 / 1.6e-3), so the one-grid test's bounds, 3e-2 /
    5e-3. The default, a pixel at each depth, gives 3.7e-2 / 4.6e-3 (the voxels' own
    resolution: second order, halving them quarters it); one grid of the default's
    finest voxels over the whole box 4.6e-3 / 9.1e-4 (0.92M voxels against the
    cascades' 0.65M in their boxes, 0.31M owned; 5.3). Mutations: the material reads
    density alone (0.86 max); Blender 4.5's offset made up by the Volume object alone
    (5.6e-2)."""
    scene, obj = close_ball(tmp_path)
    direct, _ = render_dataset(scene, obj, column_density=True)
    expected = np.exp(-SIGMA * np.asarray(direct.column_density[0], np.float64))
    assert expected.min() < 0.4
    from sph_volume_render.operators.datasets import dataset_particles
    pixel = bake.scene_view(scene, dataset_particles(obj), "cubic_spline")[2]
    obj.hide_render = True
    err, out = cycles_error(scene, obj, tmp_path, expected, "blob", voxel_size=0.5 * pixel,
                            cascades=True)
    assert len(out["cascades"]) >= 3
    assert err.max() <= 3e-2 and np.sqrt(np.mean(err ** 2)) <= 5e-3, \
        (err.max(), np.sqrt(np.mean(err ** 2)))
