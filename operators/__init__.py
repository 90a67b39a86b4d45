"""The Blender layer: properties, import and render operators, the render engine, the frame
handler, the viewport preview, the panel. Thin by design: every decision is made in
sph_volume/ or gpu_shaders/; these modules translate.

Each module lists its classes in CLASSES; a module with more to hook up (handlers, draw
handlers, panels of other engines) also has register() / unregister()."""
import bpy

from . import (bake_ops, frame_cost, framing, handlers, import_ops, overlay, panels,
               properties, quality, render_engine, render_ops, slice_plane, slice_vectors,
               viewport)

_MODULES = (properties, import_ops, render_ops, bake_ops, framing, frame_cost, quality,
            render_engine, handlers, viewport, overlay, slice_plane, slice_vectors, panels)


def register():
    for module in _MODULES:
        for cls in module.CLASSES:
            bpy.utils.register_class(cls)
    properties.register_properties()
    for menu, func in import_ops.MENUS:
        menu.append(func)
    for module in _MODULES:
        if hasattr(module, "register"):
            module.register()


def unregister():
    for module in reversed(_MODULES):
        if hasattr(module, "unregister"):
            module.unregister()
    for menu, func in import_ops.MENUS:
        menu.remove(func)
    properties.unregister_properties()
    for module in reversed(_MODULES):
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
    from .datasets import clear_cache
    clear_cache()
