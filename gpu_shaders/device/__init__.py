"""The GPU device: a context under background Blender (context.py), what this backend
really does, found by drawing (capabilities.py), and array <-> texture helpers (textures.py)."""
