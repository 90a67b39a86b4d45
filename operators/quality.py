"""The panel's Quality presets: every knob that trades speed for accuracy set at once
(sph_volume.settings.QUALITY_PRESETS says what each preset is and what it was measured to
cost and buy), and which preset a dataset's knobs are now."""
from __future__ import annotations

from typing import Optional

import bpy

from ..sph_volume.settings import QUALITY_KNOBS, QUALITY_PRESETS, matching_preset, quality_knobs
from .properties import PAIR_BUDGET_UNIT

#: RenderSettings' knob -> (the panel property, the setting's value per unit of the
#: property's); the other knobs are properties of the same name and unit.
_PANEL = {"pair_budget": ("pair_budget_millions", PAIR_BUDGET_UNIT)}


def apply_preset(obj: bpy.types.Object, preset: str) -> None:
    """Set every QUALITY_KNOBS property of dataset ``obj`` as ``preset`` has it."""
    s = obj.sph_volume
    for knob, value in quality_knobs(preset).items():
        name, unit = _PANEL.get(knob, (knob, None))
        setattr(s, name, value if unit is None else value / unit)


def current_preset(obj: bpy.types.Object) -> Optional[str]:
    """The preset dataset ``obj``'s knobs match, or None (a mix of the user's own)."""
    knobs = {}
    for knob in QUALITY_KNOBS:
        name, unit = _PANEL.get(knob, (knob, None))
        value = getattr(obj.sph_volume, name)
        knobs[knob] = value if unit is None else value * unit
    return matching_preset(knobs)


class SPHVOLUME_OT_quality_preset(bpy.types.Operator):
    """Set every speed and accuracy knob of this dataset for a quality preset"""
    bl_idname = "sph_volume.quality_preset"
    bl_label = "Quality Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: bpy.props.EnumProperty(name="Preset", items=[
        (name, label, tooltip) for name, (label, tooltip, _) in QUALITY_PRESETS.items()])

    @classmethod
    def description(cls, context, properties):
        return QUALITY_PRESETS[properties.preset][1]

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.sph_volume.is_dataset

    def execute(self, context):
        apply_preset(context.object, self.preset)
        return {"FINISHED"}


CLASSES = (SPHVOLUME_OT_quality_preset,)
