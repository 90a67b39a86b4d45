"""The volume composited over a Cycles render: a cube partly inside a particle cloud.

One F12 of the user's scene (engine Cycles) gives the composite; File Output nodes in the
same compositor also write the two renders it was made from (Cycles' colour and Z, the
volume's colour), so each link of the chain is checked on its own:
- the compositor's output is the CPU composite V + (1 - alpha_V) S of the two renders;
- the volume's rays stop at the scene's surfaces: the companion's image equals a direct
  render with the depth our rasteriser gives, and that depth equals Cycles' Z pass away
  from silhouettes (where Cycles averages several surfaces into a pixel);
- the cube inside the cloud is seen through the part in front of it only: the composite
  differs clearly from the full column pasted over the scene;
- and against a reference that shares nothing with the renderer: Cycles' Z pass (checked
  against the cube's faces hit by Blender's own camera rays) stops the continuous
  emission-absorption integral of the exact SPH field (sph_volume.reference.continuous),
  and our volume image is that integral.
Small on purpose (llvmpipe, 2 shared cores): 48x36 pixels, 1500 particles, 2 Cycles samples.
"""
import glob
import os

import numpy as np
import pytest

from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution

from sph_volume_render.gpu_shaders.scene_depth import scene_depth
from sph_volume_render.operators import scene_composite
from sph_volume_render.operators.pass_output import file_output_node, volume_layers_node
from sph_volume_render.operators.api import camera_from_scene, render_dataset, render_settings
from sph_volume_render.gpu_shaders.render import Dataset
from sph_volume_render.operators.scene_geometry import scene_triangles
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.write.exr import read_exr
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.reference import BACKGROUND_DEPTH
from sph_volume_render.sph_volume.reference.continuous import continuous_datasets
from sph_volume_render.sph_volume.reference.rays import pixel_rays
from sph_volume_render.sph_volume.scene.occluders import composite_over

W, H = 48, 36
CUBE_SIZE, CUBE_CENTRE = 0.8, (0.35, 0.1, 0.25)


def ball_particles():
    return clustered_cloud(n=1500, clumps=1, seed=3)


@pytest.fixture(scope="module")
def ball_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("composite") / "ball.npz"
    write_npz(path, ball_particles())
    return path


def cube_in_cloud_scene(path):
    """Cycles scene: the cloud, a cube of side 0.8 with a corner in its middle, a sun."""
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(path)) == {"FINISHED"}
    cloud, = [o for o in scene.objects if o.sph_volume.is_dataset]
    cloud.sph_volume.field = "density"
    cloud.sph_volume.unit_length = 0.3
    bpy.ops.mesh.primitive_cube_add(size=CUBE_SIZE, location=CUBE_CENTRE)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    scene.collection.objects.link(sun)
    sun.rotation_euler = (0.6, 0.2, 0.3)
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 2
    scene.cycles.device = "CPU"
    set_resolution(scene, W, H)
    add_camera(scene, (0.4, -4.0, 0.9), (0.0, 0.0, 0.0), clip=(0.1, 100.0))
    scene.view_layers[0].use_pass_z = True
    return scene, cloud


def camera_rays(scene, width, height):
    """Blender's own pixel-centre rays of the scene camera (Camera.view_frame, no code of
    ours): world origin (3,), world directions (height, width, 3) top-down, and the view
    depth per unit of the ray parameter (height, width)."""
    cam = scene.camera
    right_top, right_bottom, left_bottom, left_top = (np.array(v, np.float64) for v in
                                                      cam.data.view_frame(scene=scene))
    u = ((np.arange(width) + 0.5) / width)[None, :, None]
    v = ((np.arange(height) + 0.5) / height)[:, None, None]
    on_frame = left_top + u * (right_top - left_top) + v * (left_bottom - left_top)
    m = np.array(cam.matrix_world, np.float64)
    return m[:3, 3], on_frame @ m[:3, :3].T, -on_frame[..., 2]


def box_view_depth(scene, width, height, centre, size):
    """View depth of an axis-aligned box's nearest face along each of Blender's rays (slab
    method), BACKGROUND_DEPTH where a ray misses it."""
    origin, dirs, depth_per_s = camera_rays(scene, width, height)
    lo, hi = np.asarray(centre) - size / 2, np.asarray(centre) + size / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - origin) / dirs, (hi - origin) / dirs
    enter, leave = np.minimum(a, b).max(-1), np.maximum(a, b).min(-1)
    return np.where((enter < leave) & (enter > 0), enter * depth_per_s, BACKGROUND_DEPTH)


def read_layers(folder, name):
    path = sorted(glob.glob(os.path.join(str(folder), name + "*.exr")))[-1]
    return read_exr(path)


def away_from_edges(mask):
    """Pixels of ``mask`` whose 3x3 neighbours are all in it (Cycles' Z at a silhouette
    pixel is one of the surfaces its samples hit; ours is the one at the centre)."""
    inner = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return inner


def channels_of(exr, label, names):
    found = [k for k in exr if k.split(".")[-2:-1] == [label] or k.startswith(label + ".")]
    pick = {k.split(".")[-1]: exr[k] for k in found}
    return np.stack([pick[c] for c in names], axis=-1)


@pytest.fixture(scope="module")
def extension():
    """The extension registered for this module's tests (one F12 is shared between them)."""
    import sph_volume_render as ext
    ext.register()
    yield
    ext.unregister()


@pytest.fixture(scope="module")
def composite_render(extension, ball_file, tmp_path_factory):
    """(scene, cloud, composite RGBA, Cycles RGBA, Cycles Z, volume RGBA) of one F12."""
    folder = tmp_path_factory.mktemp("composite_out")
    scene, cloud = cube_in_cloud_scene(ball_file)
    companion = scene_composite.enable_composite(scene)
    tree = scene_composite.compositor_tree(scene)
    own = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeRLayers"
               and n.scene == scene)
    volume = tree.nodes[scene_composite.LAYERS_NODE]
    file_output_node(tree, folder, "passes", {"Scene": own.outputs["Image"],
                                         "SceneZ": own.outputs["Depth"],
                                         "Volume": volume.outputs["Image"]})
    s = scene.render.image_settings
    s.file_format, s.color_depth, s.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(folder / "composite.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    stored = read_exr(folder / "composite.exr")
    composite = np.stack([stored[c] for c in "RGBA"], axis=-1)
    passes = read_layers(folder, "passes")
    return (scene, cloud, companion, composite, channels_of(passes, "Scene", "RGBA"),
            channels_of(passes, "SceneZ", "V")[..., 0], channels_of(passes, "Volume", "RGBA"))


def test_the_compositor_puts_the_volume_over_the_scene_premultiplied(composite_render):
    scene, cloud, companion, composite, colour, z, volume = composite_render
    assert companion.render.engine == "SPH_VOLUME" and scene.render.engine == "CYCLES"
    # both renders hold something: the cube and the cloud overlap in the image
    assert (z < 1e9).sum() > 100 and volume[..., 3].max() > 0.3
    expected = composite_over(volume, colour)
    assert np.abs(composite - expected).max() < 1e-5      # float32 rounding of one blend


def test_the_volume_stops_at_the_surfaces_of_the_scene(composite_render):
    scene, cloud, companion, composite, colour, z, volume = composite_render
    camera = camera_from_scene(scene, W, H)
    ours = scene_depth(camera, scene_triangles(bpy.context.evaluated_depsgraph_get()), W, H)
    hit = z < 1e9
    # away from silhouettes our depth is Cycles' Z
    inner = away_from_edges(hit)
    assert inner.sum() > 50
    assert np.abs(ours[inner] - z[inner]).max() < 1e-5 * z[inner].max()
    assert np.all(ours[~hit & ~np.roll(hit, 1, 0) & ~np.roll(hit, -1, 0)
                       & ~np.roll(hit, 1, 1) & ~np.roll(hit, -1, 1)] == BACKGROUND_DEPTH)
    direct, _ = render_dataset(scene, cloud, stop_depth=ours)
    assert np.abs(volume - direct.image.rgba).max() < 1e-6


def test_the_cube_inside_shows_through_the_front_part_only(composite_render):
    scene, cloud, companion, composite, colour, z, volume = composite_render
    full, _ = render_dataset(scene, cloud)           # the whole column, no surfaces
    pasted = composite_over(full.image.rgba, colour)
    on_cube = z < 1e9
    # where the cube is, less volume lies in front of it than in the whole column
    assert (full.image.rgba[..., 3][on_cube] - volume[..., 3][on_cube]).max() > 0.1
    assert np.abs(composite - pasted)[on_cube].max() > 0.05
    # where there is no cube the composite is the volume over the background
    assert np.abs(composite - pasted)[~on_cube].max() < 1e-5


def test_the_volume_before_the_cube_is_the_continuous_integral_stopped_at_cycles_z(
        composite_render):
    """The composited volume against the continuous reference (the exact float64 field,
    integrated along each pixel-centre ray by its own steps) stopped at Cycles' Z.

    Cycles' Z is the view depth (distance along the camera axis, what the reference's
    stop_depth takes), not the distance along the ray: away from silhouettes it is the
    depth of the cube's faces hit by Blender's own rays to 2.7e-6 relative (measured;
    float32, bound 1e-5), where the distance along the ray is up to 2.5% longer (taken
    as the stop instead, it puts the reference 7e-3 away on the cube). The reference's
    rays are Blender's (view_frame) to 1.5e-8 rad (its float32 matrices; bound 1e-7).

    RGBA error, max over the channels, measured (llvmpipe, Blender 4.5 and 5.3): 5.3e-5
    on the cube away from its silhouette, 3.0e-4 elsewhere away from it (and the
    composite over Cycles' colour the same); bounds 3e-4 and 1.5e-3, about 5x (the GPU's
    float32 slices, pre-integrated per slice; the reference is converged to 6e-6). The
    cube cuts 0.19 of alpha off the whole column there, and a slice holding the cube's
    surface counted whole instead of cut at it adds up to 4e-3 (a mutation of
    raycast_frag.glsl, measured: 13x the cube's bound). Silhouette pixels are left out:
    Cycles' Z there is the surface one jittered sample hit, the volume's the one at
    the one at the pixel centre."""
    scene, cloud, companion, composite, colour, z, volume = composite_render
    hit = z < 1e9
    analytic = box_view_depth(scene, W, H, CUBE_CENTRE, CUBE_SIZE)
    on_cube, off_cube = away_from_edges(hit), away_from_edges(~hit)
    assert on_cube.sum() > 100 and off_cube.sum() > 1000
    assert np.all(analytic[on_cube] < 1e9) and np.all(analytic[off_cube] == BACKGROUND_DEPTH)
    assert np.abs(z[on_cube] - analytic[on_cube]).max() < 1e-5 * analytic[on_cube].max()

    camera = camera_from_scene(scene, W, H)
    _, blender_dirs, _ = camera_rays(scene, W, H)
    view_dirs = pixel_rays(camera, W, H, (0, 0, W, H)).dirs.reshape(H, W, 3)
    ours = (view_dirs * [1.0, 1.0, -1.0]) @ camera.rotation.T     # (x, y, depth) -> world
    unit = np.linalg.norm
    assert np.abs(ours / unit(ours, axis=-1, keepdims=True)
                  - blender_dirs / unit(blender_dirs, axis=-1, keepdims=True)).max() < 1e-7

    particles = ball_particles()
    layer = Dataset(particles, render_settings(cloud, particles), name=cloud.name)
    stop = np.where(hit, z.astype(np.float64), np.inf)
    ref, _, conv = continuous_datasets([layer], camera, W, H, stop_depth=stop, tol=1e-4)
    assert conv.converged and conv.error_estimate < 2e-5, conv.summary()
    err = np.abs(volume - ref.rgba).max(axis=-1)
    assert err[on_cube].max() < 3e-4, err[on_cube].max()
    assert err[off_cube].max() < 1.5e-3, err[off_cube].max()
    # the stop matters: the whole column differs by far more on the cube
    full, _ = render_dataset(scene, cloud)
    assert np.abs(full.image.rgba - ref.rgba)[on_cube].max() > 0.1
    # and the composite is the reference composited over Cycles' colour the same way
    expected = composite_over(ref.rgba, colour)
    assert np.abs(composite - expected)[on_cube | off_cube].max() < 1.5e-3


def test_render_animation_composites_every_frame(extension, ball_file, tmp_path):
    """Render Animation with the user's engine: each frame is the composite of that frame's
    two renders, and the cube's move between frames shows in the volume (its stop depth)."""
    scene, cloud = cube_in_cloud_scene(ball_file)
    cube = scene.objects["Cube"]
    cube.keyframe_insert("location", frame=1)
    cube.location.x -= 0.5
    cube.keyframe_insert("location", frame=2)
    scene.frame_start, scene.frame_end = 1, 2
    scene_composite.enable_composite(scene)
    tree = scene_composite.compositor_tree(scene)
    own = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeRLayers"
               and n.scene == scene)
    file_output_node(tree, tmp_path, "passes_", {
        "Scene": own.outputs["Image"],
        "Volume": tree.nodes[scene_composite.LAYERS_NODE].outputs["Image"]})
    s = scene.render.image_settings
    s.file_format, s.color_depth, s.color_mode = "OPEN_EXR", "32", "RGBA"
    scene.render.filepath = str(tmp_path / "frame_")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    volumes = []
    for frame in (1, 2):
        stored = read_exr(tmp_path / f"frame_{frame:04d}.exr")
        composite = np.stack([stored[c] for c in "RGBA"], axis=-1)
        passes = read_exr(tmp_path / f"passes_{frame:04d}.exr")
        colour, volume = channels_of(passes, "Scene", "RGBA"), channels_of(passes, "Volume", "RGBA")
        assert np.abs(composite - composite_over(volume, colour)).max() < 1e-5
        volumes.append(volume)
    assert np.abs(volumes[0] - volumes[1]).max() > 0.05


def test_set_up_twice_is_one_set_up_and_removing_it_restores_the_compositor(extension,
                                                                            ball_file):
    scene, _ = cube_in_cloud_scene(ball_file)
    tree = scene_composite.compositor_tree(scene)
    out = scene_composite.output_socket(tree)
    before = out.links[0].from_socket if out.is_linked else None
    first = scene_composite.enable_composite(scene)
    assert scene_composite.enable_composite(scene) == first
    overs = [n for n in tree.nodes if n.bl_idname == "CompositorNodeAlphaOver"]
    assert len(overs) == 1 and out.links[0].from_node == overs[0]
    assert first.background_set == scene and scene_composite.composite_source(first) == scene
    with pytest.raises(ValueError, match="is itself the volume"):
        scene_composite.enable_composite(first)
    name = first.name
    scene_composite.disable_composite(scene)
    assert name not in bpy.data.scenes and scene.sph_volume.composite_scene is None
    assert scene_composite.OVER_NODE not in tree.nodes
    assert scene_composite.LAYERS_NODE not in tree.nodes
    feed = out.links[0].from_socket
    if before is not None:          # 4.5's default tree: Render Layers -> Reroute -> Composite
        assert feed == before
    else:                           # 5.x: a new tree, fed by the scene's own render
        assert feed.node.bl_idname == "CompositorNodeRLayers" and feed.name == "Image"


@pytest.mark.parametrize("lens", ["ortho", "shift"])
def test_the_stop_depth_is_cycles_z_for_every_camera(extension, ball_file, tmp_path, lens):
    """Orthographic and lens-shifted cameras: the rasterised surfaces land where Cycles
    puts them (the same window maths as the volume)."""
    scene, _ = cube_in_cloud_scene(ball_file)
    cam = scene.camera.data
    if lens == "ortho":
        cam.type, cam.ortho_scale = "ORTHO", 2.5
    cam.shift_x, cam.shift_y = 0.12, -0.07
    tree = scene_composite.compositor_tree(scene)
    own = volume_layers_node(scene, tree)     # (no composite here: the scene's own layers)
    file_output_node(tree, tmp_path, "z_", {"Z": own.outputs["Depth"]})
    scene.render.filepath = str(tmp_path / "img.png")
    scene.render.image_settings.file_format = "PNG"
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    z = channels_of(read_layers(tmp_path, "z_"), "Z", "V")[..., 0]
    camera = camera_from_scene(scene, W, H)
    ours = scene_depth(camera, scene_triangles(bpy.context.evaluated_depsgraph_get()), W, H)
    hit = z < 1e9
    inner = away_from_edges(hit)
    assert inner.sum() > 50
    # measured: 1e-7 relative for the shifted pinhole, 3e-5 orthographic (Cycles starts
    # orthographic rays on the clip-start plane, in float32, face by face)
    tolerance = 1e-4 if lens == "ortho" else 1e-5
    assert np.abs(ours[inner] - z[inner]).max() < tolerance * z[inner].max()
    # and not merely the same picture: a window moved by one pixel would not match
    assert (ours < 1e9).sum() == pytest.approx(hit.sum(), rel=0.15)

