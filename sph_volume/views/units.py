"""The field's label with its units, and the snapshot's time, from what the readers keep in
``Particles.attributes`` (pure Python).

Code units come from the file:
* Phantom: ``attributes["units"]`` udist, umass, utime (cgs per code unit);
* GADGET-style HDF5 (GADGET-4, SWIFT, EAGLE): ``UnitLength_in_cm``, ``UnitMass_in_g``,
  ``UnitVelocity_in_cm_per_s`` (time = length / velocity) or ``UnitTime_in_s``, or SWIFT's
  ``Unit length in cgs (U_L)``, ...; values not made physical (``physical=False``) carry
  their declared a and h exponents, shown in the unit ("g cm^-3 a^-3 h^2");
* anything else (GADGET binary, fluid codes): "code units".

A field's unit follows from its dimensions in mass, length and time (``DIMENSIONS``); a
field whose dimensions are not known here is in "code units" too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

#: (mass, length, time) exponents of the fields the readers name.
DIMENSIONS = {
    "density": (1, -3, 0), "mass": (1, 0, 0), "smoothing_length": (0, 1, 0),
    "u": (0, 2, -2), "vx": (0, 1, -1), "vy": (0, 1, -1), "vz": (0, 1, -1),
    "speed": (0, 1, -1), "divv": (0, 0, -1), "alpha": (0, 0, 0), "pressure": (1, -1, -2),
}
#: The GADGET-HDF5 datasets our fields come from (their a/h exponents are kept by name).
_DATASETS = {"density": ("Density", "Densities"), "mass": ("Masses",),
             "smoothing_length": ("SmoothingLength", "SmoothingLengths"),
             "u": ("InternalEnergy", "InternalEnergies"),
             **{k: ("Velocities",) for k in ("vx", "vy", "vz", "speed")}}
_CGS_NAMES = ("g", "cm", "s")
YEAR_S = 3.15576e7   # Julian year


@dataclass(frozen=True)
class FieldUnits:
    """A field's name and unit: ``factor`` x code value = value in ``unit`` (cgs); factor
    None and unit "code units" where the file does not say."""

    name: str
    factor: Optional[float]
    unit: str

    @property
    def label(self):
        """"density [g cm^-3]", "alpha" (dimensionless), "divv (code units)"."""
        if self.factor is None:
            return f"{self.name} (code units)"
        return f"{self.name} [{self.unit}]" if self.unit else self.name


def code_units(attributes):
    """(mass g, length cm, time s) of one code unit, or None when the file gives none."""
    units = attributes.get("units") or {}
    if attributes.get("code") == "Phantom":
        found = [units.get(k) for k in ("umass", "udist", "utime")]
        return tuple(map(float, found)) if all(_positive(v) for v in found) else None
    mass = units.get("UnitMass_in_g", units.get("Unit mass in cgs (U_M)"))
    length = units.get("UnitLength_in_cm", units.get("Unit length in cgs (U_L)"))
    time = units.get("UnitTime_in_s", units.get("Unit time in cgs (U_t)"))
    velocity = units.get("UnitVelocity_in_cm_per_s")
    if time is None and _positive(velocity) and _positive(length):
        time = length / velocity
    found = (mass, length, time)
    return tuple(map(float, found)) if all(_positive(v) for v in found) else None


def _positive(v):
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


def _unit_text(dims):
    parts = []
    for name, e in zip(_CGS_NAMES, dims):
        if e:
            parts.append(name if e == 1 else f"{name}^{_exponent(e)}")
    return " ".join(parts)


def _exponent(e):
    return str(int(e)) if float(e) == int(e) else f"{e:g}"


def _cosmology(attributes, field):
    """" a^x h^y" of a GADGET-HDF5 field left comoving (physical=False), else ""."""
    if attributes.get("format") != "gadget_hdf5" or attributes.get("physical"):
        return ""
    declared = attributes.get("field_units") or {}
    info = next((declared[d] for d in _DATASETS.get(field, (field,)) if d in declared), {})
    return "".join(f" {s}^{_exponent(info[k])}" for s, k in (("a", "a_exp"), ("h", "h_exp"))
                   if info.get(k))


def field_units(attributes, field, kind="value"):
    """The units of ``field`` of particles with these ``attributes``.

    ``kind``: "value" (the field itself: a cross-section, a density-weighted projection)
    or "column" (the field integrated along a length: a projection)."""
    if kind not in ("value", "column"):
        raise ValueError(f"kind must be 'value' or 'column', got {kind!r}")
    if not isinstance(field, str) or not field:
        raise ValueError(f"field must be a field name, got {field!r}")
    name = field if kind == "value" else f"column {field}"
    base = code_units(attributes)
    dims = DIMENSIONS.get(field)
    if base is None or dims is None:
        return FieldUnits(name, None, "code units")
    if kind == "column":
        dims = (dims[0], dims[1] + 1, dims[2])
    factor = math.prod(b ** e for b, e in zip(base, dims))
    return FieldUnits(name, factor, _unit_text(dims) + _cosmology(attributes, field))


def time_label(attributes):
    """"t = 1.2 Myr" (seconds, years, kyr, Myr, Gyr where the unit of time is known),
    "t = 0.5 (code units)", "a = 0.5 (z = 1)" for a cosmological GADGET snapshot; "" when
    the file has no time."""
    z = attributes.get("redshift")
    if "scale_factor" in attributes and isinstance(z, (int, float)) and z != 0:
        return f"a = {attributes['scale_factor']:.4g} (z = {z:.4g})"
    t = attributes.get("time")
    if not isinstance(t, (int, float)) or not math.isfinite(t):
        return ""
    base = code_units(attributes)
    if base is None:
        return f"t = {t:.4g} (code units)"
    seconds = t * base[2]
    for unit, size in (("Gyr", 1e9 * YEAR_S), ("Myr", 1e6 * YEAR_S), ("kyr", 1e3 * YEAR_S),
                       ("yr", YEAR_S)):
        if abs(seconds) >= size:
            return f"t = {seconds / size:.4g} {unit}"
    return f"t = {seconds:.4g} s"
