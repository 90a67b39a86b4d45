"""The baked volume in Cycles against our own renderer (issue 31): an absorption-only
material on the baked density, in front of a white world, transmits exp(-sigma x column)
per pixel, where column is the SPH Volume engine's Column Density pass of the same view.
Cycles shares nothing with the bake but the file: its own ray marching, interpolation and
sampling."""
import numpy as np

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution

from sph_volume_render.operators.api import render_dataset
from sph_volume_render.operators.bake import bake_openvdb
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.write.exr import read_exr

W, H = 48, 36
SIGMA = 0.6      # extinction per unit of column (density x length): optical depths up to ~2


def absorption_material(name, field="density"):
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    attribute = tree.nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = field
    scale = tree.nodes.new("ShaderNodeMath")
    scale.operation = "MULTIPLY"
    scale.inputs[1].default_value = SIGMA
    absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
    absorb.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)   # sigma_a = density
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(attribute.outputs["Fac"], scale.inputs[0])
    tree.links.new(scale.outputs[0], absorb.inputs["Density"])
    tree.links.new(absorb.outputs[0], out.inputs["Volume"])
    return material


def cycles_transmittance(scene, path):
    """Cycles' image of the scene over a white world, linear (Standard view, no filter
    spread), read back as float: the volume's transmittance per pixel."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 64
    scene.cycles.use_denoising = False
    scene.cycles.filter_width = 0.01        # samples at the pixel's centre, as our rays
    if hasattr(scene.cycles, "volume_biased"):   # Blender 5: ray marching, not the noisier
        scene.cycles.volume_biased = True          # unbiased tracking (4% at 1024 samples)
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    world = bpy.data.worlds.new("white")
    world.color = (1.0, 1.0, 1.0)
    if world.node_tree is not None:   # Blender 5: a world is node-based from the start
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        background.inputs["Strength"].default_value = 1.0
    scene.world = world
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(path)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_exr(str(path))["R"]


def blob(path, n=3000, seed=2):
    """A ball of radius 1 filled with particles of h = 0.12 (each about 3 voxels of the
    bake: the voxels resolve the field) and a denser core, density from the kernel sum's
    scale (m / rho = the ball's volume per particle)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0, 1, n) ** (1 / 3) * np.where(rng.uniform(size=n) < 0.3, 0.4, 1.0)
    d = rng.normal(size=(n, 3))
    positions = d / np.linalg.norm(d, axis=1)[:, None] * r[:, None]
    volume = 4 / 3 * np.pi / n
    mass = np.full(n, 1.0 * volume)
    write_npz(path, Particles(positions, np.full(n, 0.12), mass, np.full(n, 1.0), {}))
    return path


def test_cycles_sees_the_bake_as_our_column_density(registered, tmp_path):
    """Measured: |T_cycles - exp(-sigma column)| up to 9.1e-3 (RMS 1.6e-3) over pixels
    with transmittance 0.1-1 (Cycles' 64 samples of ray marching, trilinear voxels of half
    a pixel), in Blender 4.5 and 5.3 alike; bound 3e-2 max, 5e-3 RMS. Blender 4.5 reads a
    voxel's value half a voxel from where OpenVDB (and 5.3) put it: without the Volume
    object's compensation the view is 7.5e-2 / 1.8e-2 off there (1.1e-1 / 2.0e-2 with the
    compensation applied in 5.3)."""
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(blob(tmp_path / "blob.npz"))) == \
        {"FINISHED"}
    obj = [o for o in scene.objects if o.sph_volume.is_dataset][0]
    set_resolution(scene, W, H)
    add_camera(scene, (0.4, -5.0, 1.0), (0.0, 0.0, 0.0))
    direct, _ = render_dataset(scene, obj, column_density=True)
    column = np.asarray(direct.column_density[0], np.float64)
    expected = np.exp(-SIGMA * column)
    assert expected.min() < 0.4                  # the view sees dense and thin parts
    out = bake_openvdb(str(tmp_path / "blob.vdb"), obj, scene, voxel_size=0.04)
    volume = out["volume"]
    volume.data.materials[0] = absorption_material("absorb")
    obj.hide_render = True                       # (the Empty draws nothing in Cycles anyway)
    got = cycles_transmittance(scene, tmp_path / "cycles.exr")
    seen = expected > 0.1
    err = np.abs(got - expected)[seen]
    assert err.max() <= 3e-2 and np.sqrt(np.mean(err ** 2)) <= 5e-3
