"""The volume inside a Blender scene: where the scene's opaque surfaces stop the rays
(occluders.py) and how the volume goes over the scene's own render (composite.py)."""
