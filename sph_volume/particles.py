"""The particle container every reader returns and every renderer stage consumes.

Convention: ``smoothing_length`` is h in the *support 2h* convention (the M4 cubic
spline reaches zero at r = 2h, see kernels.py). Readers convert each code's own
convention to this one; nothing downstream ever sees another.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from .errors import ParticleDataError

#: Names under which the three SPH base quantities are also offered as fields.
BASE_FIELDS = ("density", "mass", "smoothing_length")


def _first_bad(mask):
    return int(np.flatnonzero(mask)[0])


@dataclass
class Particles:
    """N SPH particles: positions (N, 3) float64, h, m, rho (N,) float64, named scalar fields."""

    positions: np.ndarray
    smoothing_length: np.ndarray
    mass: np.ndarray
    density: np.ndarray
    fields: Dict[str, np.ndarray] = field(default_factory=dict)
    source: Optional[str] = None  # file name, used in error messages
    attributes: Dict[str, object] = field(default_factory=dict)  # time, units, code, ...

    def __post_init__(self):
        n = None
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise ParticleDataError(
                f"field 'positions' must have shape (N, 3), got {self.positions.shape}",
                field="positions", source=self.source)
        n = self.positions.shape[0]

        def column(name, values):
            arr = np.asarray(values, dtype=np.float64)
            if arr.ndim == 0:  # a constant, e.g. Phantom's mass per type
                arr = np.full(n, float(arr))
            arr = np.ascontiguousarray(arr)
            if arr.shape != (n,):
                raise ParticleDataError(
                    f"field '{name}' must have shape ({n},), got {arr.shape}",
                    field=name, source=self.source)
            return arr

        self.smoothing_length = column("smoothing_length", self.smoothing_length)
        self.mass = column("mass", self.mass)
        self.density = column("density", self.density)
        self.fields = {name: column(name, v) for name, v in self.fields.items()}
        self.validate()

    def __len__(self):
        return self.positions.shape[0]

    def validate(self):
        """Raise ParticleDataError naming the field, the first bad index and its value."""
        checks = [("positions", self.positions, None)]
        checks += [("smoothing_length", self.smoothing_length, "> 0"),
                   ("mass", self.mass, ">= 0"),
                   ("density", self.density, "> 0")]
        checks += [(name, v, None) for name, v in self.fields.items()]
        for name, arr, rule in checks:
            bad = ~np.isfinite(arr)
            if bad.any():
                flat = _first_bad(bad.reshape(len(arr), -1).any(axis=1))
                raise ParticleDataError(
                    f"field '{name}' has a non-finite value at index {flat}: {arr[flat]}",
                    field=name, index=flat, value=arr[flat], source=self.source)
            if rule == "> 0":
                bad = arr <= 0
            elif rule == ">= 0":
                bad = arr < 0
            else:
                continue
            if bad.any():
                i = _first_bad(bad)
                raise ParticleDataError(
                    f"field '{name}' must be {rule}; index {i} holds {arr[i]!r}",
                    field=name, index=i, value=arr[i], source=self.source)

    # -- derived quantities -------------------------------------------------------------
    @property
    def volume(self):
        """SPH volume element m / rho of each particle."""
        return self.mass / self.density

    def field_names(self):
        """Every scalar that can be rendered: the base quantities, then the named fields."""
        return list(BASE_FIELDS) + [n for n in self.fields if n not in BASE_FIELDS]

    def scalar(self, name):
        """The per-particle values of field ``name`` (base quantity or named field)."""
        if name == "density":
            return self.density
        if name == "mass":
            return self.mass
        if name == "smoothing_length":
            return self.smoothing_length
        try:
            return self.fields[name]
        except KeyError:
            raise ParticleDataError(
                f"no field '{name}'; available: {', '.join(self.field_names())}",
                field=name, source=self.source) from None

    def bounds(self, support_radius_factor=2.0):
        """Axis-aligned box (lo, hi) that holds every particle's full support."""
        r = support_radius_factor * self.smoothing_length[:, None]
        return (self.positions - r).min(axis=0), (self.positions + r).max(axis=0)

    def subset(self, index):
        """A new Particles holding only the particles selected by ``index``."""
        return Particles(self.positions[index], self.smoothing_length[index],
                         self.mass[index], self.density[index],
                         {k: v[index] for k, v in self.fields.items()},
                         source=self.source, attributes=dict(self.attributes))


def density_from_h(mass, h, hfact):
    """Phantom's closure rho = m (hfact / h)^3 (h in the support-2h convention)."""
    return np.asarray(mass, dtype=np.float64) * (hfact / np.asarray(h, dtype=np.float64)) ** 3
