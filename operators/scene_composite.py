"""The volume over the scene's own render (Cycles, EEVEE, Workbench): the user keeps their
engine and presses F12 or Render Animation as usual.

How: a companion scene renders the volume with the SPH Volume engine. Its background set is
the user's scene, so its depsgraph holds the same objects at the same frame; the engine
rasterises those surfaces into a depth image and stops the volume's rays there, so what is
inside or behind the fluid is attenuated by exactly the part in front of it. The user's
compositor gets a Render Layers node of the companion and an Alpha Over (premultiplied)
that puts the volume over whatever fed the output before. Blender renders scenes that a
compositor's Render Layers node names, each with its own engine, every frame.

Why not a render handler: Render Result pixels cannot be read or written from Python, so a
handler could only rewrite files after the fact (no F12 image). Why not an engine that
calls Cycles: one engine cannot run another inside its render()."""
import bpy

ENGINE = "SPH_VOLUME"
LAYERS_NODE = "SPH Volume Layers"
OVER_NODE = "SPH Volume Over"


def companion_name(scene):
    return f"{scene.name} (SPH Volume)"


def composite_source(scene):
    """The scene whose datasets and camera a render of ``scene`` shows (itself, or the
    user's scene when ``scene`` is a companion)."""
    source = scene.sph_volume.composite_source
    return source if source is not None else scene


def is_companion(scene):
    return scene.sph_volume.composite_source is not None


def sync_companion(scene):
    """Give the companion the scene's camera, resolution and frame range (before each render:
    a camera switched or a resolution changed since the set-up must not misalign the two)."""
    companion = scene.sph_volume.composite_scene
    if companion is None:
        return
    src, dst = scene.render, companion.render
    for name in ("resolution_x", "resolution_y", "resolution_percentage", "pixel_aspect_x",
                 "pixel_aspect_y", "fps", "fps_base"):
        if getattr(dst, name) != getattr(src, name):
            setattr(dst, name, getattr(src, name))
    if companion.camera != scene.camera:
        companion.camera = scene.camera
    for name in ("frame_start", "frame_end", "frame_step"):
        if getattr(companion, name) != getattr(scene, name):
            setattr(companion, name, getattr(scene, name))
    dst.film_transparent = True


def enable_composite(scene):
    """Set up (or repair) the companion scene and the compositor nodes; returns the companion."""
    if is_companion(scene):
        raise ValueError(f"scene '{scene.name}' is itself the volume of "
                         f"'{scene.sph_volume.composite_source.name}'")
    companion = scene.sph_volume.composite_scene
    if companion is None:
        companion = bpy.data.scenes.new(companion_name(scene))
        scene.sph_volume.composite_scene = companion
    companion.render.engine = ENGINE
    companion.background_set = scene
    companion.sph_volume.composite_source = scene
    companion.view_layers[0].use_pass_z = True
    sync_companion(scene)
    wire_compositor(scene, companion)
    return companion


def disable_composite(scene):
    """Remove the compositor nodes (restoring the link they interrupted) and the companion."""
    tree = compositor_tree(scene, create=False)
    if tree is not None:
        over = tree.nodes.get(OVER_NODE)
        if over is not None:
            feed = _linked_from(over_inputs(over)[0])
            target = [link.to_socket for link in tree.links if link.from_node == over]
            for socket in target:
                if feed is not None:
                    tree.links.new(feed, socket)
            tree.nodes.remove(over)
        layers = tree.nodes.get(LAYERS_NODE)
        if layers is not None:
            tree.nodes.remove(layers)
    companion = scene.sph_volume.composite_scene
    scene.sph_volume.composite_scene = None
    if companion is not None:
        bpy.data.scenes.remove(companion)


# -- the compositor, 4.5 (scene.node_tree) and 5.x (a compositing node group) ---------------

def compositor_tree(scene, create=True):
    if hasattr(scene, "compositing_node_group"):      # Blender 5.0+
        tree = scene.compositing_node_group
        if tree is None and create:
            tree = bpy.data.node_groups.new(f"{scene.name} Compositing", "CompositorNodeTree")
            tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
            scene.compositing_node_group = tree
        return tree
    if not scene.use_nodes:
        if not create:
            return None
        scene.use_nodes = True          # Blender adds Render Layers -> Composite
    return scene.node_tree


def output_socket(tree):
    """The socket whose input becomes the final image."""
    for node in tree.nodes:
        if node.type == "COMPOSITE" or node.bl_idname == "NodeGroupOutput":
            if node.inputs:
                return node.inputs[0]
    node = tree.nodes.new("CompositorNodeComposite" if hasattr(bpy.types, "CompositorNodeComposite")
                          else "NodeGroupOutput")
    return node.inputs[0]


def over_inputs(node):
    """(background, foreground) inputs of an Alpha Over node in either Blender."""
    if "Background" in node.inputs:
        return node.inputs["Background"], node.inputs["Foreground"]
    return node.inputs[1], node.inputs[2]


def _linked_from(socket):
    return socket.links[0].from_socket if socket.is_linked else None


def wire_compositor(scene, companion):
    tree = compositor_tree(scene)
    out = output_socket(tree)
    layers = tree.nodes.get(LAYERS_NODE) or tree.nodes.new("CompositorNodeRLayers")
    layers.name = layers.label = LAYERS_NODE
    layers.scene = companion
    over = tree.nodes.get(OVER_NODE)
    if over is None:
        feed = _linked_from(out)
        if feed is None:       # nothing fed the output: the scene's own render does
            own = tree.nodes.new("CompositorNodeRLayers")
            own.scene = scene
            feed = own.outputs["Image"]
        over = tree.nodes.new("CompositorNodeAlphaOver")
        over.name = over.label = OVER_NODE
        tree.links.new(feed, over_inputs(over)[0])
        tree.links.new(over.outputs[0], out)
    background, foreground = over_inputs(over)
    # premultiplied: out = volume + (1 - alpha) scene (4.5's default; 5.x's Straight Alpha off)
    if "Straight Alpha" in over.inputs:
        over.inputs["Straight Alpha"].default_value = False
    elif hasattr(over, "use_premultiply"):
        over.use_premultiply = False
        over.premul = 0.0
    tree.links.new(layers.outputs["Image"], foreground)
    layers.location = (over.location.x - 300, over.location.y - 250)
