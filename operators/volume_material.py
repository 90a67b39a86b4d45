"""The Principled Volume material of a baked dataset: its transfer function as nodes.

The field (the grid named after it) is scaled like the transfer function scales it
(log10 or linear over [vmin, vmax], clamped: a Map Range), looked up in a Color Ramp that
holds the table's colours and opacities, and the opacity A of a path of ``unit_length``
becomes the extinction coefficient Cycles and EEVEE want, sigma = -ln(1 - A) / unit_length.
The colour is the volume's scattering colour: the scene's lights light it."""
from __future__ import annotations

import bpy
import numpy as np

from ..sph_volume.write.cascades import grid_name
from .datasets import dataset_particles

#: Stops of the Color Ramp taken from the transfer function's table (Blender allows 32).
RAMP_STOPS = 32
#: Opacity taken as 1 - this at most (keeps -ln(1 - A) finite).
CLEAR = 1e-6


def baked_transfer(obj: bpy.types.Object):
    """The dataset's transfer function in world units (as the bake's values are)."""
    from .api import render_settings, world_scale
    particles = dataset_particles(obj)
    tf = render_settings(obj, particles).transfer
    s = obj.sph_volume
    scale = world_scale(obj)
    if s.unit_length > 0:       # given in the file's units
        tf.unit_length = s.unit_length * scale
    if not s.auto_range and s.field == "density":   # a density range given in file units
        tf.vmin, tf.vmax = tf.vmin / scale ** 3, tf.vmax / scale ** 3
    return tf


def _node(tree, kind, location, **inputs):
    node = tree.nodes.new(kind)
    node.location = location
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def _math(tree, operation, location, value=None, second=None):
    node = tree.nodes.new("ShaderNodeMath")
    node.operation = operation
    node.location = location
    if value is not None:
        node.inputs[0].default_value = value
    if second is not None:
        node.inputs[1].default_value = second
    return node


def _ramp(tree, tf, location):
    """A Color Ramp of RAMP_STOPS stops sampled from the table (RGB, A)."""
    node = tree.nodes.new("ShaderNodeValToRGB")
    node.location = location
    elements = node.color_ramp.elements
    t = np.linspace(0.0, 1.0, RAMP_STOPS)
    rows = np.array([np.interp(t, np.linspace(0, 1, len(tf.lut)), tf.lut[:, c])
                     for c in range(4)]).T
    while len(elements) < RAMP_STOPS:
        elements.new(0.5)
    for element, position, rgba in zip(elements, t, rows):
        element.position = float(position)
        element.color = tuple(float(v) for v in rgba)
    return node


def field_sum(tree, field: str, cascades: int, location):
    """The socket of ``field`` summed over the cascades' grids (field, field_1, ...: each
    is 0 outside its own voxels, so the sum is the one field at every point)."""
    value = None
    for k in range(cascades):
        attribute = tree.nodes.new("ShaderNodeAttribute")
        attribute.attribute_name = grid_name(field, k)
        attribute.location = (location[0] - 200, location[1] - 180 * k)
        if value is None:
            value = attribute.outputs["Fac"]
            continue
        add = _math(tree, "ADD", (location[0], location[1] - 180 * k))
        tree.links.new(value, add.inputs[0])
        tree.links.new(attribute.outputs["Fac"], add.inputs[1])
        value = add.outputs[0]
    return value


def volume_material(obj: bpy.types.Object, scene: bpy.types.Scene,
                    name: str, cascades: int = 1) -> bpy.types.Material:
    """A material (made or rebuilt) named after the Volume object, from ``obj``'s transfer
    function and field (summed over ``cascades`` grids)."""
    tf = baked_transfer(obj)
    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):   # (always node-based from Blender 5)
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    links = tree.links
    value = field_sum(tree, obj.sph_volume.field, cascades, (-1000, 0))
    lo, hi = tf.vmin, tf.vmax
    if tf.scaling == "log":
        positive = _math(tree, "MAXIMUM", (-820, 0), second=1e-30)
        links.new(value, positive.inputs[0])
        log = _math(tree, "LOGARITHM", (-640, 0), second=10.0)
        links.new(positive.outputs[0], log.inputs[0])
        value, lo, hi = log.outputs[0], np.log10(lo), np.log10(hi)
    scaled = _node(tree, "ShaderNodeMapRange", (-460, 0))
    scaled.inputs["From Min"].default_value = float(lo)
    scaled.inputs["From Max"].default_value = float(hi)
    scaled.clamp = True
    links.new(value, scaled.inputs["Value"])
    ramp = _ramp(tree, tf, (-280, 0))
    links.new(scaled.outputs["Result"], ramp.inputs["Fac"])
    clear = _math(tree, "SUBTRACT", (0, -200), value=1.0)           # 1 - A
    links.new(ramp.outputs["Alpha"], clear.inputs[1])
    floor = _math(tree, "MAXIMUM", (160, -200), second=CLEAR)
    links.new(clear.outputs[0], floor.inputs[0])
    ln = _math(tree, "LOGARITHM", (320, -200), second=float(np.e))
    links.new(floor.outputs[0], ln.inputs[0])
    sigma = _math(tree, "MULTIPLY", (480, -200), second=-1.0 / tf.unit_length)
    links.new(ln.outputs[0], sigma.inputs[0])
    shader = tree.nodes.new("ShaderNodeVolumePrincipled")
    shader.location = (660, 0)
    shader.inputs["Density Attribute"].default_value = ""   # the density comes in below
    links.new(ramp.outputs["Color"], shader.inputs["Color"])
    links.new(sigma.outputs[0], shader.inputs["Density"])
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.location = (900, 0)
    links.new(shader.outputs[0], output.inputs["Volume"])
    return material
