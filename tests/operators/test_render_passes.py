"""Render passes of the SPH Volume engine reach the compositor and a multilayer EXR on both
Blender 4.5 and 5.x: Combined, Depth, Transmittance and a Column Density per dataset
(operators/pass_output.py writes them through a File Output node; 5.x's own multilayer
EXR of a still holds only the composited image). The column density composited over a
Cycles scene is checked against the exact line integral of the field up to Cycles' Z."""
import glob
import os

import numpy as np

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution
from tests.operators.test_scene_composite import away_from_edges

from sph_volume_render.gpu_shaders.render import Dataset
from sph_volume_render.operators import scene_composite
from sph_volume_render.operators.api import camera_from_scene, render_dataset, render_settings
from sph_volume_render.operators.pass_output import add_pass_output, file_output_node
from sph_volume_render.operators.render_engine import column_density_pass
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.reference.continuous import continuous_datasets
from sph_volume_render.sph_volume.write.exr import read_exr

W, H = 40, 30


def datasets(scene):
    """The scene's dataset objects (an import may also add a camera to a scene without one)."""
    return [o for o in scene.objects if o.sph_volume.is_dataset]


def layer(exr, name, channels):
    """Channels of pass ``name`` in a multilayer EXR (4.5 and 5.x name layers differently:
    'ViewLayer.Depth.V', 'Depth.V', ...)."""
    found = {k.rsplit(".", 1)[-1]: v for k, v in exr.items()
             if k.rsplit(".", 1)[0].split(".")[-1] == name}
    return np.stack([found[c] for c in channels], axis=-1)


def test_every_pass_reaches_a_multilayer_exr(registered, cloud_file, tmp_path):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    obj, = datasets(scene)
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    scene.render.engine = "SPH_VOLUME"
    bpy.context.view_layer.use_pass_z = True
    scene.sph_volume.column_density_pass = True
    add_pass_output(scene, tmp_path, "passes_")
    scene.render.filepath = str(tmp_path / "still.png")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    exr = read_exr(sorted(glob.glob(os.path.join(str(tmp_path), "passes_*.exr")))[-1])
    direct, _ = render_dataset(scene, obj, column_density=True)
    image = direct.image
    assert image.rgba[..., 3].max() > 0.1 and (image.depth < 1e9).sum() > 20
    assert np.array_equal(layer(exr, "Combined", "RGBA"), image.rgba)
    depth = layer(exr, "Depth", "V")[..., 0]
    assert np.array_equal(depth, image.depth.astype(np.float32))
    transmittance = layer(exr, "Transmittance", "V")[..., 0]
    assert np.array_equal(transmittance, image.transmittance.astype(np.float32))
    column = layer(exr, column_density_pass(obj.name), "V")[..., 0]
    expected = np.asarray(direct.column_density[0], np.float32)
    assert expected.max() > 0 and np.abs(expected - expected[::-1]).max() > 0.1 * expected.max()
    assert np.array_equal(column, expected)


def test_the_exr_operator_writes_a_column_density_per_dataset(registered, cloud_file, tmp_path):
    from sph_volume_render.operators.api import render_to_exr
    scene = empty_scene()
    for _ in range(2):
        assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    first, second = datasets(scene)
    first.sph_volume.field, second.sph_volume.field = "density", "density"
    second.location = (0.6, 0.0, 0.0)
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    scene.sph_volume.column_density_pass = True
    render_to_exr(str(tmp_path / "f.exr"), scene, png=False)
    exr = read_exr(tmp_path / "f.exr")
    direct, _ = render_dataset(scene, column_density=True)
    names = [layer.name for layer in direct.datasets]
    assert sorted(names) == sorted([first.name, second.name])
    for name, expected in zip(names, direct.column_density):
        assert expected.max() > 0
        assert np.array_equal(exr[f"ColumnDensity.{name}"], expected.astype(np.float32))
    # the second cloud is moved: the two columns differ
    assert np.abs(direct.column_density[0] - direct.column_density[1]).max() > 0.1 * \
        direct.column_density[0].max()


def test_the_column_density_pass_is_the_line_integral_up_to_cycles_z(registered, tmp_path):
    """A tilted plane through the middle of a cloud, the volume composited over Cycles: the
    Column Density pass (the field x length along each pixel's ray, stopped at the plane)
    against the continuous reference's column, the exact float64 field integrated along
    each pixel-centre ray up to Cycles' Z (view depth; see test_scene_composite.py).

    Errors of the column's peak, measured (llvmpipe, Blender 4.5 and 5.3), silhouettes left out
    (Cycles' Z there is the surface one jittered sample hit): 2.9e-7 max where no plane is
    (float32 slices, compensated sums; bound 3e-6); 2.4e-3 max, 3.8e-4 RMS on the plane
    (the slice holding the stop keeps its average over the part in front of it, as in
    tests/gpu_shaders/test_gpu_datasets.py; bounds 1e-2 and 1.5e-3, about 4x). The plane
    cuts up to 0.92 of the peak off the whole column. Mutations of raycast_frag.glsl measured:
    the slice holding the plane counted whole, 0.12 max and 1.6e-2 RMS on the plane; the
    ray's length factor dropped (the slices' thickness along the axis instead of along
    the ray), 4.3e-4 away from it. Particles of a single wide clump (h above half a pixel):
    a voxel average of a sub-pixel particle is not its pixel-centre ray."""
    W, H = 40, 30
    particles = clustered_cloud(n=800, clumps=1, seed=1)
    write_npz(tmp_path / "ball.npz", particles)
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(tmp_path / "ball.npz")) == {"FINISHED"}
    obj, = datasets(scene)
    obj.sph_volume.field = "density"
    obj.sph_volume.unit_length = 0.5
    obj.sph_volume.lod_threshold = 0.0          # the exact field: no merged particles
    bpy.ops.mesh.primitive_plane_add(size=1.6, location=(0.2, 0.45, 0.2),
                                     rotation=(1.2, 0.0, 0.5))
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.device = 1, "CPU"   # (Z needs no more)
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0), clip=(0.1, 100.0))
    scene.view_layers[0].use_pass_z = True
    scene.sph_volume.column_density_pass = True
    scene_composite.enable_composite(scene)
    add_pass_output(scene, tmp_path, "passes_")
    tree = scene_composite.compositor_tree(scene)
    own = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeRLayers"
               and n.scene == scene)
    file_output_node(tree, tmp_path, "z_", {"Z": own.outputs["Depth"]})
    scene.render.filepath = str(tmp_path / "still.png")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}

    def newest(name):
        return read_exr(sorted(glob.glob(os.path.join(str(tmp_path), name + "*.exr")))[-1])
    column = layer(newest("passes_"), column_density_pass(obj.name), "V")[..., 0]
    z = layer(newest("z_"), "Z", "V")[..., 0]
    hit = z < 1e9
    stop = np.where(hit, z.astype(np.float64), np.inf)
    ref_layer = Dataset(particles, render_settings(obj, particles), name=obj.name)
    _, columns, conv = continuous_datasets([ref_layer], camera_from_scene(scene, W, H), W, H,
                                         stop_depth=stop, column_density=True, tol=1e-4)
    assert conv.converged and conv.error_estimate < 2e-5, conv.summary()
    ref = columns[0]
    peak = ref.max()
    on_plane, off_plane = away_from_edges(hit), away_from_edges(~hit)
    assert on_plane.sum() > 100 and off_plane.sum() > 500 and peak > 0
    err = np.abs(column - ref) / peak
    assert err[off_plane].max() < 3e-6, err[off_plane].max()
    assert err[on_plane].max() < 1e-2, err[on_plane].max()
    assert np.sqrt(np.mean(err[on_plane] ** 2)) < 1.5e-3, np.sqrt(np.mean(err[on_plane] ** 2))
    # the stop matters: the whole column is far larger on the plane
    whole, _ = render_dataset(scene, obj, column_density=True)
    assert (whole.column_density[0] - ref)[on_plane].max() > 0.5 * peak   # measured 0.92
