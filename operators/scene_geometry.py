"""The scene's renderable surfaces as world triangles, from an evaluated depsgraph.

What stops the volume's rays when it is composited over the scene's own render: every
object with geometry that the camera sees in a render (not hidden for render, visible to
camera rays), except the SPH datasets themselves. Instances (collection instances,
geometry nodes instances) come in through the depsgraph's object instances. Surfaces count
as opaque; a glass or volume material stops the rays all the same (documented)."""
import numpy as np

MESH_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT"}   # what to_mesh() can triangulate


def casts_on_camera(obj):
    """Whether a (evaluated) object shows in a render from the camera."""
    original = obj.original
    if original.hide_render or getattr(original, "visible_camera", True) is False:
        return False
    return not original.sph_volume.is_dataset


def mesh_triangles(obj, matrix_world):
    """(M, 3, 3) float64 world triangles of an evaluated object's mesh."""
    mesh = obj.to_mesh()
    try:
        mesh.calc_loop_triangles()
        n_vertices, n_triangles = len(mesh.vertices), len(mesh.loop_triangles)
        if n_triangles == 0:
            return np.zeros((0, 3, 3))
        co = np.empty(n_vertices * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        corners = np.empty(n_triangles * 3, np.int32)
        mesh.loop_triangles.foreach_get("vertices", corners)
    finally:
        obj.to_mesh_clear()
    m = np.array(matrix_world, np.float64)
    world = co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return world[corners].reshape(-1, 3, 3)


def scene_triangles(depsgraph):
    """(M, 3, 3) float64 world triangles of everything that hides what is behind it."""
    parts = []
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type not in MESH_TYPES or not casts_on_camera(obj):
            continue
        parts.append(mesh_triangles(obj, instance.matrix_world))
    return np.concatenate(parts) if parts else np.zeros((0, 3, 3))
