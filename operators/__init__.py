"""The Blender layer: properties, import and render operators, the panel. Thin by design:
every decision is made in sph_volume/ or gpu_shaders/; these modules translate."""
import bpy

from . import import_ops, panels, properties, render_ops

_MODULES = (properties, import_ops, render_ops, panels)


def register():
    for module in _MODULES:
        for cls in module.CLASSES:
            bpy.utils.register_class(cls)
    properties.register_properties()
    for menu, func in import_ops.MENUS:
        menu.append(func)


def unregister():
    for menu, func in import_ops.MENUS:
        menu.remove(func)
    properties.unregister_properties()
    for module in reversed(_MODULES):
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
    from .datasets import clear_cache
    clear_cache()
