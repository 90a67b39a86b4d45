"""Colour bars of the datasets that ask for one: over the 3D viewport (a POST_PIXEL draw
handler), as an RGBA layer of the rendered EXR and over the PNG preview. The layout and
pixels come from sph_volume.views (colour_bar, units), the drawing from
gpu_shaders/overlay; this module only finds the dataset's transfer function, units and
time."""
import bpy
import numpy as np

from ..gpu_shaders.overlay.colour_bar import draw_colour_bar, render_colour_bar, text_width
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.views.colour_bar import bar_pixels, colour_bar_layout, over, place_right
from ..sph_volume.views.units import field_units, time_label
from . import slice_plane
from .api import render_settings
from .datasets import file_particles
from .handlers import DrawHandler

FONT_SIZE = 12
#: The bar's overlay is this fraction of the image's height (at least MIN_HEIGHT pixels).
HEIGHT_FRACTION = 0.6
MIN_HEIGHT = 100


def colour_bar(obj, transfer, height, field=None, kind="value", frame=None):
    """(layout, bar pixels) of ``obj``'s colour bar for ``transfer``, ``height`` pixels tall:
    the field's name and units (cgs where the file gives its units) and the step's time."""
    attributes = file_particles(obj, frame).attributes
    units = field_units(attributes, field or obj.sph_volume.field, kind)
    layout = colour_bar_layout(transfer, int(height), units.label, time_label(attributes),
                               units.factor or 1.0, FONT_SIZE, measure=text_width(FONT_SIZE))
    return layout, bar_pixels(transfer, layout)


def overlay_height(image_height):
    return min(int(image_height), max(MIN_HEIGHT, int(HEIGHT_FRACTION * image_height)))


def colour_bar_image(bars, width, height):
    """The bars [(layout, pixels)] drawn and placed from the right of a (height, width)
    image: (height, width, 4) float32 premultiplied RGBA, rows top-down."""
    return place_right([render_colour_bar(*bar) for bar in bars], width, height)


def render_layers(result, width, height, frame=None):
    """{"exr": {channel: (H, W)}, "png": (H, W, 4) or None} of a render's colour bars: one
    RGBA layer ColourBar.<dataset> per dataset with "In the EXR", and every bar with "In
    the PNG Preview" placed over the preview."""
    channels, png = {}, []
    for dataset in result.datasets:
        obj = bpy.data.objects.get(dataset.name)
        if obj is None or not (obj.sph_volume.colour_bar_exr or obj.sph_volume.colour_bar_png):
            continue
        bar = colour_bar(obj, dataset.transfer, overlay_height(height),
                         dataset.settings.field, frame=frame)
        if obj.sph_volume.colour_bar_exr:
            layer = colour_bar_image([bar], width, height)
            channels.update({f"ColourBar.{obj.name}.{c}": np.ascontiguousarray(layer[..., i])
                             for i, c in enumerate("RGBA")})
        if obj.sph_volume.colour_bar_png:
            png.append(bar)
    return {"exr": channels, "png": colour_bar_image(png, width, height) if png else None}


def preview_rgba(rgba, layer):
    """The render's premultiplied RGBA with the colour-bar layer over it (None: as it is)."""
    return rgba if layer is None else over(layer, rgba)


# -- the viewport --------------------------------------------------------------------------

_bars = {}   # object name -> (key, (layout, pixels))


def _viewport_bar(obj, scene, height):
    from .viewport import _property_values
    key = (_property_values(obj.sph_volume), scene.frame_current, height,
           obj.sph_volume.filepath)
    entry = _bars.get(obj.name)
    if entry is None or entry[0] != key:
        particles = file_particles(obj, scene.frame_current)
        transfer = render_settings(obj, particles).transfer
        entry = _bars[obj.name] = (key, colour_bar(obj, transfer, height,
                                                   frame=scene.frame_current))
    return entry[1]


def _plane_bar(plane, scene, height):
    """The bar of the map a slice plane shows (None before its first map)."""
    entry = slice_plane.shown.get(plane.name)
    if entry is None:
        return None
    key = ("plane", entry[0], height)
    cached = _bars.get(plane.name)
    if cached is None or cached[0] != key:
        _, tf, field, kind = entry
        cached = _bars[plane.name] = (key, colour_bar(
            slice_plane.linked_dataset(plane), tf, height, field, kind, scene.frame_current))
    return cached[1]


def _wanted(scene, height):
    """(name, make the bar) of what asks for a bar: datasets, then slice planes."""
    for obj in scene.objects:
        if not obj.visible_get():
            continue
        if obj.sph_volume.is_dataset and obj.sph_volume.colour_bar:
            yield obj.name, lambda obj=obj: _viewport_bar(obj, scene, height)
        slice_settings = getattr(obj, "sph_volume_slice", None)
        if slice_settings is not None and slice_settings.dataset is not None \
                and slice_settings.colour_bar:
            yield obj.name, lambda obj=obj: _plane_bar(obj, scene, height)


def draw_viewport_bars(scene, width, height):
    """Every visible dataset and slice plane of ``scene`` with Colour Bar on, drawn into
    the bound framebuffer (width x height, pixel matrices), side by side from the right
    edge and centred in height; returns [(name, offset)] of what was drawn."""
    right, drawn = width - 4, []
    for name, make in _wanted(scene, overlay_height(height)):
        try:
            bar = make()
        except (SPHVolumeError, OSError, ValueError):
            continue    # the panel shows what is wrong; an overlay never raises into the UI
        if bar is None:
            continue
        layout, pixels = bar
        right -= layout.width
        offset = (right, (height - layout.height) // 2)
        draw_colour_bar(layout, pixels, offset, (width, height))
        drawn.append((name, offset))
        right -= 4
    return drawn


def draw_callback():
    """POST_PIXEL: the colour bars over this viewport region."""
    context = bpy.context
    if context.scene is not None and context.region is not None:
        draw_viewport_bars(context.scene, context.region.width, context.region.height)


#: the draw callback in every 3D viewport, while the add-on is registered
drawing = DrawHandler(draw_callback, "POST_PIXEL")


def register():
    drawing.add()


def unregister():
    drawing.remove()
    _bars.clear()


CLASSES = ()
