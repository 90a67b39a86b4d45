"""Write images: the renderer's EXR files (exr.py) and 8-bit PNG previews (png.py)."""
