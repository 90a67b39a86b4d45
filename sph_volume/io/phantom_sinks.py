"""Phantom sink particles (``types="sinks"``): point masses read as a dataset of their own.

Phantom keeps sinks apart from the SPH particles (HDF5 group ``sinks/``: ``xyz``, ``m``,
``h``, ``hsoft``, ``maccreted``, ``spinxyz``, ``tlast``, ..., ``vxyz``; native binary:
the second array block, tags ``x y z m h hsoft maccreted spinx spiny spinz tlast ...``
and ``vx vy vz``). ``h`` there is the sink's accretion radius, ``hsoft`` the softening
length of its gravity (0: unsoftened).

A sink has no SPH smoothing length, so the size it is drawn with is chosen here:

* ``hsoft > 0``: h = hsoft. Phantom softens a sink's gravity with the kernel of that
  length (support 2 hsoft), i.e. its mass is spread exactly as an SPH particle with our
  support-2h h = hsoft.
* else ``h_acc > 0``: h = h_acc / 2, so the kernel's support ends at the accretion
  radius, inside which Phantom takes gas onto the sink.
* neither: an error (nothing to size the sink by).

Sinks without mass are merged ones (Phantom flags a sink swallowed by another with
m = -1): dropped and counted in ``attributes["n_dead_sinks"]``. Density is Phantom's
closure rho = m (hfact / h)^3. Fields: ``h_acc``, ``hsoft``, ``vx vy vz speed``,
``spinx spiny spinz``, ``maccreted``, ``tlast`` and whatever else the file stores per sink.
Sinks are not mixed with SPH particle types in one read: they are point masses whose
mass dwarfs the gas around them.
"""
from __future__ import annotations

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from ._common import make_particles, require_finite

SINK_NAMES = ("sinks", "sink")


def wants_sinks(path, types):
    """True when ``types`` asks for the sinks; an error when sinks are mixed with
    SPH particle types."""
    items = [types] if isinstance(types, (str, int, np.integer)) else list(types)
    sinks = [t for t in items if isinstance(t, str) and t.lower() in SINK_NAMES]
    if sinks and len(sinks) != len(items):
        raise ReaderError(path, f"types {list(items)!r}: sinks are read on their own "
                                "(types='sinks'): they are point masses, not SPH particles",
                          field="itype")
    return bool(sinks)


def build_sink_particles(path, *, fmt, columns, hfact, label, attrs, fields=None):
    """Particles of the sinks. ``columns`` {name: (M,) array} with ``x y z m h`` (h the
    accretion radius as Phantom stores it) and optional ``hsoft``, ``vx vy vz`` and other
    per-sink values; ``label`` how the file names the sinks (for messages); ``attrs`` the
    header attributes; ``fields`` the names of the extra columns to keep (None: all)."""
    m = columns.get("m")
    if m is None or len(m) == 0:
        raise ReaderError(path, f"no sink particles in the file (header nptmass = "
                                f"{attrs.get('nptmass', 0)})", field=label)
    for c in ("x", "y", "z", "m", "h"):
        if c not in columns:
            raise ReaderError(path, "required sink value missing", field=f"{label} {c}")
        if len(columns[c]) != len(m):
            raise ReaderError(path, f"expected {len(m)} values (one per sink), got "
                                    f"{len(columns[c])}", field=f"{label} {c}")
        require_finite(path, f"{label} {c}", columns[c])
    alive = np.asarray(m, np.float64) > 0
    if not alive.any():
        raise ReaderError(path, "every sink is merged (m <= 0): nothing to read",
                          field=f"{label} m")
    col = {k: np.asarray(v, np.float64)[alive] for k, v in columns.items()
           if len(v) == len(m)}
    hacc = col.pop("h")
    hsoft = col.get("hsoft", np.zeros_like(hacc))
    h = np.where(hsoft > 0, hsoft, 0.5 * hacc)
    if (h <= 0).any():
        i = int(np.flatnonzero(h <= 0)[0])
        raise ReaderError(path, f"sink {i} has neither an accretion radius nor a softening "
                                f"length (h = {hacc[i]!r}, hsoft = {hsoft[i]!r}): no size "
                                "to draw it with", field=f"{label} h")
    mass = col.pop("m")
    xyz = np.column_stack([col.pop(c) for c in ("x", "y", "z")])
    out = {"h_acc": hacc}
    out.update((k, v) for k, v in col.items() if fields is None or k in fields)
    if all(c in col for c in ("vx", "vy", "vz")):
        out["speed"] = np.sqrt(col["vx"] ** 2 + col["vy"] ** 2 + col["vz"] ** 2)
    n_soft = int(np.count_nonzero(hsoft > 0))
    attrs = dict(attrs, format=fmt, code="Phantom", h_convention="support_2h",
                 types=["sinks"], n_sinks=len(h), n_dead_sinks=int(np.count_nonzero(~alive)),
                 h_from=f"sinks: softening length hsoft ({n_soft}), else accretion radius "
                        f"/ 2 ({len(h) - n_soft})",
                 mass_from=f"{label} m", density_from="m (hfact/h)^3")
    return make_particles(path, xyz, h, mass, density_from_h(mass, h, hfact), out, attrs,
                          names={"positions": f"{label} x, y, z",
                                 "smoothing_length": f"{label} h/hsoft",
                                 "mass": f"{label} m"})
