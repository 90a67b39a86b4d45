"""Reader options from the import dialog's few choices, and a summary of what was inferred.

The dialog offers one set of choices for every format (particle types, fields, particle
radius, rest density, smoothing-length convention); each format takes only the options
its reader has (``Format.options``). The smoothing-length choice is spelled
``hsml_convention`` by the GADGET binary reader and ``h_convention`` elsewhere.
"""
from __future__ import annotations

from ..errors import printable_line

#: particle types the dialog offers (Phantom's names; GADGET-style readers take type numbers);
#: "sinks" reads Phantom's sink particles on their own, "all" every SPH particle type
PARTICLE_TYPES = ("gas", "dust", "sinks", "boundary", "star", "darkmatter", "all")


def reader_options(fmt, types=None, fields=None, particle_radius=None, rest_density=None,
                   h_convention=None):
    """The keyword options of ``fmt`` (a :class:`sph_volume.io.Format`) for these choices;
    None or empty means "the reader's default" and is left out."""
    wanted = {}
    if types:
        wanted["types"] = types
    if fields:
        wanted["fields"] = [f.strip() for f in fields.split(",") if f.strip()] \
            if isinstance(fields, str) else list(fields)
    if particle_radius:
        wanted["particle_radius"] = float(particle_radius)
    if rest_density:
        wanted["rest_density"] = float(rest_density)
    if h_convention:
        key = "hsml_convention" if "hsml_convention" in fmt.options else "h_convention"
        wanted[key] = h_convention
    return {k: v for k, v in wanted.items() if k in fmt.options}


#: attributes that say how h, mass and density were obtained, in the order shown
_INFERRED = ("h_from", "h_convention_check", "h_conversion", "mass_from", "mass_ignored",
             "density_from")


def inferred_summary(particles, limit=300):
    """Lines (each printable, at most ``limit`` characters) saying what a reader chose or
    inferred, then its warnings: for the dataset panel."""
    a = particles.attributes
    lines = [f"{k.replace('_', ' ')}: {a[k]}" for k in _INFERRED if a.get(k)]
    lines += [f"warning: {w}" for w in a.get("warnings", [])]
    return [printable_line(s, limit) for s in lines]


