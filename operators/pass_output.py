"""Every pass of the SPH Volume render into one multilayer EXR per frame, through the
compositor (Blender 5.x writes only the composited image into a render's own multilayer
EXR, so Depth, Transmittance and Column Density need a File Output node there; 4.5 gets the
same node for one way of working in both)."""
import os

import bpy

from .scene_composite import LAYERS_NODE, compositor_tree

PASS_OUTPUT_NODE = "SPH Volume Passes"


def file_output_node(tree, directory, name, sockets, node_name=None):
    """A File Output node writing ``sockets`` {label: output socket} into one 32-bit
    multilayer EXR per frame, ``directory``/``name``<frame>.exr."""
    out = tree.nodes.get(node_name) if node_name else None
    if out is not None:
        tree.nodes.remove(out)
    out = tree.nodes.new("CompositorNodeOutputFile")
    if node_name:
        out.name = out.label = node_name
    if hasattr(out, "file_output_items"):                   # Blender 5.x
        out.directory, out.file_name = os.path.join(str(directory), ""), name
        out.format.media_type = "MULTI_LAYER_IMAGE"
        out.format.color_depth = "32"
        for label, socket in sockets.items():
            out.file_output_items.new("RGBA" if socket.type == "RGBA" else "FLOAT", label)
            tree.links.new(socket, out.inputs[label])
    else:                                                   # 4.5
        out.base_path = os.path.join(str(directory), name)
        out.format.file_format = "OPEN_EXR_MULTILAYER"
        out.format.color_depth = "32"
        out.layer_slots.clear()
        for label, socket in sockets.items():
            out.layer_slots.new(label)
            tree.links.new(socket, out.inputs[label])
    return out


def volume_layers_node(scene, tree):
    """The Render Layers node that carries the volume's passes: the companion's when the
    volume is composited over the scene, else one of the scene itself (SPH Volume engine)."""
    node = tree.nodes.get(LAYERS_NODE)
    if node is not None:
        return node
    for node in tree.nodes:
        if node.bl_idname == "CompositorNodeRLayers" and node.scene in (None, scene):
            return node
    node = tree.nodes.new("CompositorNodeRLayers")
    node.scene = scene
    return node


def add_pass_output(scene, directory, name="sph_passes_"):
    """Write Combined, Depth, Transmittance and each Column Density of the volume to
    ``directory``/``name``<frame>.exr on every render; returns the node."""
    tree = compositor_tree(scene)
    layers = volume_layers_node(scene, tree)
    sockets = {s.name: s for s in layers.outputs if s.enabled and s.name not in ("Alpha",)}
    if "Image" in sockets:
        sockets["Combined"] = sockets.pop("Image")
    return file_output_node(tree, bpy.path.abspath(str(directory)), name, sockets,
                            node_name=PASS_OUTPUT_NODE)
