"""The baked volume lit by Blender (issue 31): the Volume object and the material that
operators/bake.py and operators/volume_material.py make from a dataset, in Cycles and
EEVEE with a sun, its material against the dataset's transfer function, and the Volume to
Mesh surface (operators/bake_ops.py) against the exact SPH field.

A ball of particles: every expectation comes from the particles (the exact SPH sum of
sph_volume.reference.field_at), the transfer function and the scene's geometry, not from
the bake."""
import numpy as np
import pytest

from tests.blender_scene import add_camera, bpy, empty_scene, imported, set_resolution

from sph_volume_render.operators.bake import bake_openvdb, openvdb_module
from sph_volume_render.operators.volume_material import CLEAR, baked_transfer
from sph_volume_render.sph_volume.io.npz import write_npz
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference import field_at
from sph_volume_render.sph_volume.write.exr import read_exr

W, H = 48, 36
RADIUS = 1.0           # the balls' radius, centred at the origin
H_RANDOM = 0.12        # smoothing length of the random ball (about 2.4 voxels of 0.05)


# -- datasets ------------------------------------------------------------------------------

def random_ball(path, n=3000, seed=4):
    """n particles uniform in the ball, m / rho = the ball's volume per particle; each
    particle's density is the SPH sum at it (so the file's values are the field's)."""
    rng = np.random.default_rng(seed)
    r = RADIUS * rng.uniform(0, 1, n) ** (1 / 3)
    d = rng.normal(size=(n, 3))
    pos = d / np.linalg.norm(d, axis=1)[:, None] * r[:, None]
    mass = np.full(n, 4 / 3 * np.pi * RADIUS ** 3 / n)
    h = np.full(n, H_RANDOM)
    rho = field_at(Particles(pos, h, mass, np.ones(n), {}), "density", pos)[:, 0]
    p = Particles(pos, h, mass, rho, {})
    write_npz(path, p)
    return p


LATTICE = 0.08                 # spacing of the lattice ball
H_LATTICE = 1.5 * LATTICE      # its smoothing length: a smooth interior (density 1)


def lattice_ball(path):
    """A cubic lattice cut to the ball, mass = spacing^3 (interior density 1): a surface
    without the random ball's noise, so each vertex can be held to the field along its
    own direction."""
    g = np.arange(-RADIUS, RADIUS + 1e-9, LATTICE)
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pos = pos[np.linalg.norm(pos, axis=1) <= RADIUS]
    n = len(pos)
    p = Particles(pos, np.full(n, H_LATTICE), np.full(n, LATTICE ** 3), np.ones(n), {})
    write_npz(path, p)
    return p


def opaque_settings(obj):
    """A range and opacity length that make the ball's inside (density about 1) the top of
    the table: A = 0.9 per 0.2, sigma = 11.5 per unit length."""
    s = obj.sph_volume
    s.auto_range = False
    s.range_min, s.range_max = 1e-2, 1.0
    s.unit_length = 0.2


def optical_depth(particles, tf, start, direction, length, step=0.01):
    """The exact optical depth along a segment: sigma(v) = -ln(1 - A(v)) / unit_length of
    the transfer function, on the exact SPH density."""
    s = np.arange(0.0, length, step) + 0.5 * step
    v = field_at(particles, "density", start + s[:, None] * direction)[:, 0]
    a = tf.lookup(tf.normalise(v))[:, 3]
    return float(np.sum(-np.log(np.maximum(1.0 - a, CLEAR)) / tf.unit_length) * step)


# -- scene --------------------------------------------------------------------------------

def add_sun(scene, travel, energy=3.0):
    """A sun whose light travels along ``travel`` (a sharp one: angle 0)."""
    from mathutils import Vector
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy, sun.angle = energy, 0.0
    obj = bpy.data.objects.new("sun", sun)
    obj.rotation_euler = Vector(tuple(travel)).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(obj)
    return obj


def add_ground(scene, z, half=6.0):
    mesh = bpy.data.meshes.new("ground")
    mesh.from_pydata([(-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)],
                     [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new("ground", mesh)
    scene.collection.objects.link(obj)
    return obj


WORLD = 0.05


def dim_world(scene, level=WORLD):
    world = bpy.data.worlds.new("dim")
    world.color = (level,) * 3
    if world.node_tree is not None:   # Blender 5: a world is node-based from the start
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (level, level, level, 1.0)
        background.inputs["Strength"].default_value = 1.0
    scene.world = world


def render_red(scene, path):
    """The render as linear floats (Standard view), its red channel, rows top-down."""
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(path)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return np.asarray(read_exr(str(path))["R"], np.float64)


def pixel_rays(scene, cam):
    """(origin, (H, W, 3) unit directions) of the rays through the pixel centres, rows
    top-down as the EXR holds them."""
    frame = [np.array(v[:]) for v in cam.data.view_frame(scene=scene)]
    xs, ys, z = [v[0] for v in frame], [v[1] for v in frame], frame[0][2]
    x = min(xs) + (np.arange(W) + 0.5) / W * (max(xs) - min(xs))
    y = max(ys) - (np.arange(H) + 0.5) / H * (max(ys) - min(ys))
    local = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.full((1, 1), z)), -1)
    m = np.array(cam.matrix_world.normalized())
    d = local @ m[:3, :3].T
    return m[:3, 3], d / np.linalg.norm(d, axis=-1, keepdims=True)


def pixel_of(scene, cam, point):
    """(row from the top, column) of a world point, by Blender's own projection."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    x, y, _ = world_to_camera_view(scene, cam, Vector(tuple(point)))
    return int((1.0 - y) * H), int(x * W)


# -- 1, 2: shadows ------------------------------------------------------------------------

GROUND = -1.8
SUN = np.array([1.0, 0.3, -0.8]) / np.linalg.norm([1.0, 0.3, -0.8])   # light's travel


def shadow_scene(tmp_path):
    """The opaque random ball over a ground plane, a sun from above-left, a camera that
    sees the shadow apart from the ball. Returns (scene, dataset, volume, camera,
    particles)."""
    scene = empty_scene()
    particles = random_ball(tmp_path / "ball.npz")
    scene, obj = imported(tmp_path / "ball.npz")
    opaque_settings(obj)
    out = bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=0.05)
    add_ground(scene, GROUND)
    add_sun(scene, SUN)
    dim_world(scene)
    set_resolution(scene, W, H)
    centre = SUN * (GROUND / SUN[2])      # the ball's centre along the light, on the plane
    cam = add_camera(scene, (centre[0] + 1.0, centre[1] - 6.0, 4.0), tuple(0.6 * centre),
                     lens=35.0)
    return scene, obj, out["volume"], cam, particles


def ground_classes(scene, cam):
    """Boolean (H, W) masks of the ground's pixels: ``shadow`` where the plane point is
    within half the ball's radius of the light's line through the ball's centre (beyond
    it), ``lit`` where it is over 1.8 radii from that line; both where the camera's ray
    to the point passes over 1.5 radii from the ball (its soft edge reaches 1.24) and the
    point is well inside the plane."""
    origin, d = pixel_rays(scene, cam)
    t = (GROUND - origin[2]) / d[..., 2]
    hit = origin + t[..., None] * d
    along = hit @ SUN
    off = np.linalg.norm(hit - along[..., None] * SUN, axis=-1)   # from the light's line
    nearest = np.clip(-(origin @ d.reshape(-1, 3).T).reshape(H, W), 0.0, t)
    clear = np.linalg.norm(origin + nearest[..., None] * d, axis=-1) > 1.5 * RADIUS
    inside = (t > 0) & (np.abs(hit[..., :2]) < 5.5).all(-1) & clear
    return inside & (off < 0.5 * RADIUS) & (along > 0), inside & (off > 1.8 * RADIUS)


def test_the_baked_volume_shadows_the_ground_in_cycles(registered, tmp_path):
    """Cycles (CPU, 16 samples, no denoising) renders the bake with its own material over a
    ground plane under a sun: the plane where the ball's shadow falls (the ball's centre
    projected along the light, 0.5 radius about it) is dark, and with the Volume object
    hidden it is as bright as the plane far from the shadow.

    Measured (Blender 4.5 and 5.3): optical depth through the centre 17.8 (the exact
    field and table; precondition > 5). With the volume, shadow / lit = 0.075-0.078
    (0.038 against 0.49-0.50: the world's light is what is left): bound 0.25. Volume
    hidden: shadow / lit = 0.996-1.000: bound 0.9-1.1; the lit pixels with and without
    the volume within 0.05%: bound 2%. Mutation: the material's density unlinked (0):
    0.995 with the volume, fails."""
    scene, obj, volume, cam, particles = shadow_scene(tmp_path)
    tf = baked_transfer(obj)
    tau = optical_depth(particles, tf, -1.4 * RADIUS * SUN, SUN, 2.8 * RADIUS)
    assert tau > 5.0, tau                    # clearly opaque: transmittance under 1%
    shadow, lit = ground_classes(scene, cam)
    assert shadow.sum() >= 10 and lit.sum() >= 100, (shadow.sum(), lit.sum())
    centre = SUN * (GROUND / SUN[2])
    assert shadow[pixel_of(scene, cam, centre)]     # the rays agree with Blender's view

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = False
    if hasattr(scene.cycles, "volume_biased"):   # Blender 5: ray marching
        scene.cycles.volume_biased = True
    seen = render_red(scene, tmp_path / "with.exr")
    volume.hide_render = True
    bare = render_red(scene, tmp_path / "without.exr")

    ratio = seen[shadow].mean() / seen[lit].mean()
    bare_ratio = bare[shadow].mean() / bare[lit].mean()
    assert ratio < 0.25, (ratio, seen[shadow].mean(), seen[lit].mean())
    assert 0.9 < bare_ratio < 1.1, (bare_ratio, bare[shadow].mean(), bare[lit].mean())
    assert abs(seen[lit].mean() / bare[lit].mean() - 1.0) < 0.02


def eevee_engine():
    """EEVEE's identifier here: BLENDER_EEVEE_NEXT in 4.2-4.5, BLENDER_EEVEE from 5.0."""
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    return next(e for e in ("BLENDER_EEVEE_NEXT", "BLENDER_EEVEE") if e in items)


SIDE_SUN = np.array([-1.0, 0.0, -0.3]) / np.linalg.norm([-1.0, 0.0, -0.3])   # from +x


def test_eevee_lights_and_self_shadows_the_baked_volume(registered, tmp_path):
    """EEVEE renders the bake headless here (llvmpipe, about 5 s). Its volumes cast no
    shadows onto surfaces (Blender's manual, EEVEE limitations: "Volumetric shadowing only
    work in volumetrics. They won't cast shadows onto solid objects in the scene"; the
    scene of the Cycles test in EEVEE: shadow / lit = 0.996 in 4.5 and 5.3), so this holds
    EEVEE to the shadow it does make, the volume's own: a sun from the side (+x) of the
    opaque ball, a camera in front; the half of the ball facing the sun is lit, the far
    half lies in the ball's shadow (scene.eevee.use_volumetric_shadows).

    Measured (48 x 36, froxel tiles of 2 pixels, 16 slices, 8 shadow samples; 4.5 and 5.3
    alike): facing half 0.176, far half 0.013 (ratio 0.076): bound ratio < 0.3, and the
    facing half > 0.05 (the world is black: that light is the sun's, scattered).
    Mutations: volumetric shadows off, both halves 0.236 (ratio 1.0), fails; the
    material's density 0, both 0, fails."""
    scene = empty_scene()
    random_ball(tmp_path / "ball.npz")
    scene, obj = imported(tmp_path / "ball.npz")
    opaque_settings(obj)
    bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=0.05)
    add_sun(scene, SIDE_SUN)
    dim_world(scene, 0.0)
    set_resolution(scene, W, H)
    cam = add_camera(scene, (0.0, -6.0, 0.5), (0.0, 0.0, 0.0))
    scene.render.engine = eevee_engine()
    e = scene.eevee
    e.taa_render_samples = 1
    e.use_volumetric_shadows = True
    e.volumetric_tile_size = "2"
    e.volumetric_samples = 16
    e.volumetric_shadow_samples = 8
    e.volumetric_start, e.volumetric_end = 3.0, 9.0    # the ball: 4.7 to 7.3 away
    try:
        image = render_red(scene, tmp_path / "eevee.exr")
    except RuntimeError as exc:          # no GPU context for EEVEE on this machine
        pytest.skip(f"EEVEE cannot render headless here: {exc}")

    origin, d = pixel_rays(scene, cam)
    b = d @ origin
    inner = 0.8 * RADIUS                 # well inside the soft edge (1 +- 2h): opaque
    disc = b * b - (origin @ origin - inner ** 2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    normal = (origin + t[..., None] * d) / inner
    facing = normal @ -SIDE_SUN
    hit = disc > 0
    near, far = hit & (facing > 0.4), hit & (facing < -0.4)
    assert near.sum() >= 20 and far.sum() >= 20, (near.sum(), far.sum())
    lit, dark = image[near].mean(), image[far].mean()
    assert lit > 0.05, lit
    assert dark / lit < 0.3, (dark, lit)


# -- 3: the material ----------------------------------------------------------------------

def socket_value(socket, v):
    """What ``socket`` (an input) carries for the attribute value v: its link's output,
    evaluated from the node's settings, else its own value. Knows the nodes the material
    is made of; any other fails."""
    if not socket.is_linked:
        return socket.default_value
    link = socket.links[0]
    node, out = link.from_node, link.from_socket.identifier
    kind = node.bl_idname
    if kind == "ShaderNodeAttribute":
        assert out == "Fac"           # (its identifier; named Factor from Blender 5)
        return v
    if kind == "ShaderNodeMath":
        assert not node.use_clamp
        a, b = (float(socket_value(node.inputs[i], v)) for i in (0, 1))
        if node.operation == "LOGARITHM":   # Blender's safe log: 0 off its domain
            return float(np.log(a) / np.log(b)) if a > 0 and b > 0 and b != 1 else 0.0
        return {"MAXIMUM": max(a, b), "SUBTRACT": a - b, "MULTIPLY": a * b}[node.operation]
    if kind == "ShaderNodeMapRange":
        assert node.data_type == "FLOAT" and node.interpolation_type == "LINEAR"
        x, a, b, c, d = (float(socket_value(node.inputs[k], v)) for k in
                         ("Value", "From Min", "From Max", "To Min", "To Max"))
        y = c + (x - a) / (b - a) * (d - c)
        return float(np.clip(y, min(c, d), max(c, d))) if node.clamp else y
    if kind == "ShaderNodeValToRGB":
        rgba = node.color_ramp.evaluate(float(socket_value(node.inputs[0], v)))
        return tuple(rgba) if out == "Color" else float(rgba[3])
    raise AssertionError(f"unexpected node {kind} in the material")


def material_nodes(material):
    tree = material.node_tree
    shader = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    output = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert output.inputs["Volume"].links[0].from_node == shader
    assert shader.inputs["Density Attribute"].default_value == ""
    kinds = {n.bl_idname: n for n in tree.nodes}
    return shader, kinds["ShaderNodeMapRange"], kinds["ShaderNodeValToRGB"], kinds


def voxel_values(path, name="density"):
    """The file's values of a grid: quantiles of its active voxels, the background (0) and
    one far over the top."""
    grids, _ = openvdb_module().readAll(path)
    grid = next(g for g in grids if g.name == name)
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    values = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
    grid.copyToArray(values, ijk=(i0, j0, k0))
    positive = values[values > 0].astype(np.float64)
    picks = np.quantile(positive, [0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99])
    return np.r_[0.0, picks, 10.0 * positive.max()]


def material_errors(material, tf, values):
    """Max |colour - table| and max |sigma - table's| x unit_length (the optical depth of
    a unit path) over ``values``, the material evaluated node by node."""
    shader = material_nodes(material)[0]
    colour, depth = 0.0, 0.0
    for v in values:
        expected = tf.lookup(tf.normalise(v))
        sigma = -np.log(max(1.0 - expected[3], CLEAR)) / tf.unit_length
        got_rgb = np.array(socket_value(shader.inputs["Color"], v))[:3]
        got_sigma = float(socket_value(shader.inputs["Density"], v))
        colour = max(colour, float(np.abs(got_rgb - expected[:3]).max()))
        depth = max(depth, abs(got_sigma - sigma) * tf.unit_length)
    return colour, depth


def test_the_material_follows_the_transfer_function(registered, tmp_path):
    """The bake's material, node by node, at field values of the baked file (and at 0 and
    over the top, clamped): colour and extinction -ln(1 - A) / unit_length as the
    dataset's transfer function gives them; the Map Range at log10 of the range's ends
    and the last Multiply at -1 / unit_length. A new colour map and linear scaling,
    re-baked: the same material rebuilt, linear, with the new table.

    Measured (4.5 and 5.3 alike): the Color Ramp against the table over t in [0, 1]:
    colour within 0.0215 (fire: its 32 even stops cut the map's kinks at t = 1/3, 2/3),
    0.024 (ocean: blue's sqrt(t) at 0), opacity 6.9e-4: bound 0.06. At the file's values,
    colour within 0.0115 (fire), 4.7e-4 (ocean): bounds 0.06, 5e-3; the optical depth of
    a unit path within 5.7e-4, 3.8e-4: bound 3e-3. Mutations: From Max + 0.05 (colour
    0.155, depth 0.175) and the extinction 2% high (depth 0.046) fail."""
    scene = empty_scene()
    random_ball(tmp_path / "ball.npz")
    scene, obj = imported(tmp_path / "ball.npz")
    out = bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=0.05)
    material = out["volume"].data.materials[0]
    tf = baked_transfer(obj)
    assert tf.scaling == "log" and obj.sph_volume.colormap == "fire"
    shader, scaled, ramp, kinds = material_nodes(material)
    attribute = kinds["ShaderNodeAttribute"]
    assert attribute.attribute_name == obj.sph_volume.field == "density"
    assert np.isclose(scaled.inputs["From Min"].default_value, np.log10(tf.vmin), rtol=1e-6)
    assert np.isclose(scaled.inputs["From Max"].default_value, np.log10(tf.vmax), rtol=1e-6)
    assert scaled.clamp
    multiply = shader.inputs["Density"].links[0].from_node
    assert multiply.operation == "MULTIPLY"
    assert np.isclose(multiply.inputs[1].default_value, -1.0 / tf.unit_length, rtol=1e-6)
    t = np.linspace(0.0, 1.0, 301)
    ramp_rgba = np.array([ramp.color_ramp.evaluate(float(x)) for x in t])
    assert np.abs(ramp_rgba - tf.lookup(t)).max() < 0.06
    values = voxel_values(out["files"][0])
    assert values[1] < tf.vmax and values[-2] > tf.vmin     # the file spans the table
    colour, depth = material_errors(material, tf, values)
    assert colour < 0.06 and depth < 3e-3, (colour, depth)

    s = obj.sph_volume
    s.colormap, s.scaling = "ocean", "linear"
    materials = len(bpy.data.materials)
    again = bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=0.05,
                         skip_existing=False)
    assert again["written"] == out["files"] and again["volume"] == out["volume"]
    assert again["volume"].data.materials[0] == material and \
        len(bpy.data.materials) == materials
    linear = baked_transfer(obj)
    assert linear.scaling == "linear"
    shader, scaled, ramp, kinds = material_nodes(material)
    assert scaled.inputs["Value"].links[0].from_node.bl_idname == "ShaderNodeAttribute"
    assert np.isclose(scaled.inputs["From Min"].default_value, linear.vmin, rtol=1e-6)
    assert np.isclose(scaled.inputs["From Max"].default_value, linear.vmax, rtol=1e-6)
    ramp_rgba = np.array([ramp.color_ramp.evaluate(float(x)) for x in t])
    assert np.abs(ramp_rgba - linear.lookup(t)).max() < 0.06
    assert np.abs(ramp_rgba - tf.lookup(t)).max() > 0.3     # not the fire table still
    colour, depth = material_errors(material, linear, values)
    assert colour < 5e-3 and depth < 3e-3, (colour, depth)


# -- 4: the surface mesh ------------------------------------------------------------------

def crossing_radius(particles, directions, iso, scale=1.0, iterations=30):
    """The radius along each unit direction where the exact SPH density (of the file,
    at world points / scale) falls through ``iso``, by bisection between 0.5 and
    1 + 2h (inside: density about 1; beyond the support: 0)."""
    lo = np.full(len(directions), 0.5 * RADIUS)
    hi = np.full(len(directions), RADIUS + 2 * H_LATTICE)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        inside = field_at(particles, "density", directions * mid[:, None])[:, 0] > iso
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return 0.5 * (lo + hi) * scale


def surface_vertices(obj):
    """World positions of the evaluated surface mesh's vertices."""
    surface = bpy.data.objects[f"{obj.name} surface"]
    evaluated = surface.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        co = np.array([v.co[:] for v in mesh.vertices], np.float64).reshape(-1, 3)
    finally:
        evaluated.to_mesh_clear()
    m = np.array(surface.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def radial_errors(particles, vertices, iso, scale=1.0, count=400, seed=0):
    """(|vertex| - crossing radius along its direction) for ``count`` vertices."""
    rng = np.random.default_rng(seed)
    pick = vertices[rng.choice(len(vertices), min(count, len(vertices)), replace=False)]
    r = np.linalg.norm(pick, axis=1)
    return r - crossing_radius(particles, pick / r[:, None], iso, scale)


VOXEL = 0.04


def test_the_surface_mesh_lies_on_the_iso_surface(registered, tmp_path):
    """Surface Mesh from Bake (Volume to Mesh on the baked density) at iso 0.5 of the
    lattice ball, voxels of 0.04: every vertex (400 drawn) lies at the radius where the
    exact SPH density along its own direction crosses 0.5, and all vertices in the band of
    those radii over 400 random directions. A new iso value (0.25) moves the same object's
    surface out to that crossing; no iso value: the range's geometric middle.

    Measured (4.5 and 5.3 alike; the volume object's half-voxel shift in 4.5 included,
    no offset shows): |vertex - crossing| up to 0.038 voxel (RMS 0.015) at 0.5, 0.047 at
    0.25 (1.19 voxels further out): bound 0.15 voxel; radii 0.9603-1.0050 against
    crossings 0.9606-1.0063: bound half a voxel either side. Mutation: the threshold 10%
    off (0.55 for 0.5) puts the vertices 0.23 voxel in (max 0.28), fails."""
    scene = empty_scene()
    particles = lattice_ball(tmp_path / "ball.npz")
    scene, obj = imported(tmp_path / "ball.npz")
    bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=VOXEL)
    bpy.context.view_layer.objects.active = obj
    obj.sph_volume.iso_values[0] = 0.5
    assert bpy.ops.sph_volume.volume_to_mesh() == {"FINISHED"}
    surface = bpy.data.objects[f"{obj.name} surface"]
    modifier = surface.modifiers["Volume to Mesh"]
    assert modifier.grid_name == "density" and np.isclose(modifier.threshold, 0.5)
    vertices = surface_vertices(obj)
    assert len(vertices) > 1000
    err = radial_errors(particles, vertices, 0.5)
    assert np.abs(err).max() < 0.15 * VOXEL, np.abs(err).max() / VOXEL
    rng = np.random.default_rng(1)
    d = rng.normal(size=(400, 3))
    band = crossing_radius(particles, d / np.linalg.norm(d, axis=1)[:, None], 0.5)
    r = np.linalg.norm(vertices, axis=1)
    assert band.min() - 0.5 * VOXEL < r.min() and r.max() < band.max() + 0.5 * VOXEL, \
        (r.min(), r.max(), band.min(), band.max())

    obj.sph_volume.iso_values[0] = 0.25
    objects = len(bpy.data.objects)
    assert bpy.ops.sph_volume.volume_to_mesh() == {"FINISHED"}
    assert len(bpy.data.objects) == objects and np.isclose(modifier.threshold, 0.25)
    outer = surface_vertices(obj)
    assert np.linalg.norm(outer, axis=1).mean() > r.mean() + 0.5 * VOXEL
    err = radial_errors(particles, outer, 0.25)
    assert np.abs(err).max() < 0.15 * VOXEL, np.abs(err).max() / VOXEL

    obj.sph_volume.iso_values[0] = 0.0
    assert bpy.ops.sph_volume.volume_to_mesh() == {"FINISHED"}
    tf = baked_transfer(obj)
    assert np.isclose(modifier.threshold, np.sqrt(tf.vmin * tf.vmax), rtol=1e-6)


def test_the_surface_mesh_of_a_scaled_dataset_is_at_its_iso_value(registered, tmp_path):
    """KNOWN BUG (fails on purpose): the dataset object scaled by 2 after import. The iso
    values are in the file's units, as the SPH Volume engine takes them (it renders the
    file's particles in their own space, api.render_dataset) and as the bake's material
    takes the panel's density range (volume_material.baked_transfer divides it by
    scale^3). The bake holds the world density (file density / 8), but
    bake_ops.volume_surface sets the modifier's threshold to the iso value unconverted:
    at 0.5 over a grid whose peak is 0.125 the mesh is empty (measured: 0 vertices). The
    surface should be the file's iso-0.5 surface scaled by 2: with the threshold set to
    0.5 / 8 by hand this test passes (vertices within 0.038 voxel, 4.5 and 5.3)."""
    scene = empty_scene()
    particles = lattice_ball(tmp_path / "ball.npz")
    scene, obj = imported(tmp_path / "ball.npz")
    obj.scale *= 2.0                  # about the Empty's origin, the ball's centre
    bpy.context.view_layer.update()
    bake_openvdb(str(tmp_path / "ball.vdb"), obj, scene, voxel_size=2 * VOXEL)
    bpy.context.view_layer.objects.active = obj
    obj.sph_volume.iso_values[0] = 0.5
    assert bpy.ops.sph_volume.volume_to_mesh() == {"FINISHED"}
    vertices = surface_vertices(obj)
    assert len(vertices) > 1000, f"{len(vertices)} vertices: the threshold was " \
        f"{bpy.data.objects[obj.name + ' surface'].modifiers[0].threshold:g} on world density"
    err = radial_errors(particles, vertices, 0.5, scale=2.0)
    assert np.abs(err).max() < 0.15 * 2 * VOXEL, np.abs(err).max() / (2 * VOXEL)
