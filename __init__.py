"""SPH Volume: volume rendering of SPH particle data in Blender (Fraedrich et al. 2010).

The extension root. sph_volume/ is the pure-NumPy core, gpu_shaders/ the GLSL passes and
their drivers, operators/ everything that touches bpy. Importing this package imports
no bpy; register() loads the Blender layer.
"""


def register():
    from . import operators
    operators.register()


def unregister():
    from . import operators
    operators.unregister()
