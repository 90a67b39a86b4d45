"""Render passes of the SPH Volume engine reach the compositor and a multilayer EXR on both
Blender 4.5 and 5.x: Combined, Depth, Transmittance and a Column Density per dataset
(operators/pass_output.py writes them through a File Output node; 5.x's own multilayer
EXR of a still holds only the composited image)."""
import glob
import os

import numpy as np

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution

from sph_volume_render.operators.api import render_dataset
from sph_volume_render.operators.pass_output import add_pass_output
from sph_volume_render.operators.render_engine import column_density_pass
from sph_volume_render.sph_volume.write.exr import read_exr

W, H = 40, 30


def layer(exr, name, channels):
    """Channels of pass ``name`` in a multilayer EXR (4.5 and 5.x name layers differently:
    'ViewLayer.Depth.V', 'Depth.V', ...)."""
    found = {k.rsplit(".", 1)[-1]: v for k, v in exr.items()
             if k.rsplit(".", 1)[0].split(".")[-1] == name}
    return np.stack([found[c] for c in channels], axis=-1)


def test_every_pass_reaches_a_multilayer_exr(registered, cloud_file, tmp_path):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    obj = scene.objects[0]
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
    first, second = scene.objects[:2]
    first.sph_volume.field, second.sph_volume.field = "density", "density"
    second.location = (0.6, 0.0, 0.0)
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -5.0, 1.5), (0.0, 0.2, 0.0))
    scene.sph_volume.column_density_pass = True
    render_to_exr(str(tmp_path / "f.exr"), scene, png=False)
    exr = read_exr(tmp_path / "f.exr")
    direct, _ = render_dataset(scene, column_density=True)
    names = [layer.name for layer in direct.layers]
    assert sorted(names) == sorted([first.name, second.name])
    for name, expected in zip(names, direct.column_density):
        assert expected.max() > 0
        assert np.array_equal(exr[f"ColumnDensity.{name}"], expected.astype(np.float32))
    # the second cloud is moved: the two columns differ
    assert np.abs(direct.column_density[0] - direct.column_density[1]).max() > 0.1 * \
        direct.column_density[0].max()
