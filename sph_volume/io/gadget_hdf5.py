"""GADGET-style HDF5 snapshots: GADGET-3/4, AREPO, GIZMO, EAGLE and SWIFT.

Layout: ``Header`` attributes (NumPart_ThisFile, MassTable, Time, Redshift, BoxSize,
HubbleParam, ...) and one group per particle type, ``PartType0`` being gas, holding
``Coordinates`` (N,3), ``Masses`` (or the header's MassTable), ``SmoothingLength``
(``SmoothingLengths`` in SWIFT), ``Density`` (``Densities``), ``InternalEnergy``
(``InternalEnergies``), ``Velocities`` and any other per-particle dataset.

Each code's smoothing-length convention, converted to ours (support 2h: the M4 cubic
spline reaches zero at r = 2h)::

    code      dataset            meaning in the file                   our h
    GADGET-3/4 SmoothingLength   full kernel support H (W = 0 at H)    H / 2
    GIZMO     SmoothingLength    full kernel support H                 H / 2
    EAGLE     SmoothingLength    full support H (Wendland C2 kernel)   H / 2
    SWIFT     SmoothingLengths   h_s, support H = gamma_K h_s          gamma_K h_s / 2
                                 (gamma_K = 1.825742 cubic spline,
                                 1.936492 Wendland C2; from HydroScheme
                                 "Kernel function", default cubic)
    AREPO     (none: a mesh)     cell volume V = Masses / Density      hfact V^(1/3)
                                                                      (hfact = 1.2)

Override with ``code=`` (``"gadget"``, ``"gizmo"``, ``"eagle"``, ``"swift"``,
``"arepo"``); otherwise the code is recognised from the file (SWIFT: ``Code`` attribute or
``SmoothingLengths``; EAGLE: ``Constants`` and ``RuntimePars`` groups; GIZMO:
``GIZMO_version`` header attribute; AREPO: no smoothing length but a density; else GADGET).

Density: the stored one, else rho = m (hfact / h)^3. Fields: every other 1-D dataset
under its own name; ``Velocities`` -> vx, vy, vz, speed; other (N, 3) datasets ->
``<name>_x/_y/_z`` and ``<name>_magnitude``; (N, k) -> ``<name>_0..``.

Units and cosmology: values are read as stored (comoving, with the code's h-factors).
The header's scale factor (``Scale-factor``, ``ExpansionFactor``, else 1/(1+Redshift),
else 1), Hubble parameter (``HubbleParam``, ``Cosmology/h``, ``Parameters/HubbleParam``,
else 1), unit system (GADGET-4 / EAGLE / SWIFT unit attributes) and each dataset's
declared scaling exponents and CGS factor go into ``attributes`` (``units``,
``field_units``). ``physical=True`` multiplies every dataset that declares them
(EAGLE ``aexp-scale-exponent``/``h-scale-exponent``, SWIFT ``a-scale exponent``/
``h-scale exponent``, GADGET-4 ``a_scaling``/``h_scaling``) by a^a_exp h^h_exp: positions,
masses, smoothing lengths, densities and every field, so h and rho stay consistent
(rho from h is computed after the scaling). The header MassTable has no attributes: it is
taken as h^-1 when the coordinates scale with h (GADGET/EAGLE units), else as is.
Datasets that declare no exponents are left as stored and listed in
``attributes["physical_unscaled"]`` (no exponents are guessed from the code).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Collection, Optional, Union

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from ._common import (reader_entry, StrPath, check_file, check_hdf5_claim, is_hdf5,
                      make_particles, read_head, require_finite, require_positive,
                      vector_to_fields, wrap_errors)

if TYPE_CHECKING:
    from ..particles import Particles

SWIFT_GAMMA = {"cubic": 1.825742, "quartic": 2.018932, "quintic": 2.195775,
               "wendland c2": 1.936492, "wendland c4": 2.207940, "wendland c6": 2.449490}
CODES = ("gadget", "gizmo", "eagle", "swift", "arepo")
_ALIASES = {"coordinates": ("Coordinates",),
            "mass": ("Masses",),
            "hsml": ("SmoothingLength", "SmoothingLengths"),
            "density": ("Density", "Densities")}
_FIELD_RENAME = {"InternalEnergy": "u", "InternalEnergies": "u"}
_A_EXP = ("aexp-scale-exponent", "a-scale exponent", "a_scaling")
_H_EXP = ("h-scale-exponent", "h-scale exponent", "h_scaling")
_CGS = ("CGSConversionFactor",
        "Conversion factor to CGS (not including cosmological corrections)", "to_cgs")
_PHYS_CGS = "Conversion factor to physical CGS (including cosmological corrections)"


def _attr(obj, key, default=None):
    try:
        if key not in obj.attrs:
            return default
        v = obj.attrs[key]
    except Exception:  # noqa: BLE001
        return default
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.dtype.kind == "S":
        return v.astype(str).tolist()
    return v


def _first(obj, keys):
    for k in keys:
        v = _attr(obj, k)
        if v is not None:
            return v
    return None


def detect_code(f, group):
    """One of CODES for an open h5py.File (see module docstring)."""
    for where in (f.get("Header"), f.get("Code")):
        if where is not None:
            c = _attr(where, "Code")
            if isinstance(c, str) and "swift" in c.lower():
                return "swift"
    if "SmoothingLengths" in group:
        return "swift"
    # SWIFT's own unit names (swiftsimio's older Writer writes SmoothingLength, no Code)
    units = f.get("Units")
    if units is not None and "Unit length in cgs (U_L)" in units.attrs:
        return "swift"
    coords = group.get("Coordinates")
    if coords is not None and "a-scale exponent" in coords.attrs:
        return "swift"
    if ("Constants" in f and "RuntimePars" in f):
        return "eagle"
    hdr = f.get("Header")
    if hdr is not None and any("gizmo" in k.lower() for k in hdr.attrs.keys()):
        return "gizmo"
    if "SmoothingLength" not in group and "Density" in group:
        return "arepo"
    return "gadget"


def _swift_gamma(f):
    hs = f.get("HydroScheme")
    name = _attr(hs, "Kernel function") if hs is not None else None
    if isinstance(name, str):
        low = name.lower()
        for key, g in SWIFT_GAMMA.items():
            if key in low:
                return g, name
    return SWIFT_GAMMA["cubic"], name or "unknown (cubic spline assumed)"


@reader_entry
def read_gadget_hdf5(path: StrPath, types: Union[int, np.integer, str] = 0,
                     code: Optional[str] = None, hfact: float = 1.2,
                     fields: Optional[Collection[str]] = None,
                     physical: bool = False) -> Particles:
    """Read one particle type (default gas, PartType0) of a GADGET-style HDF5 snapshot."""
    path = check_file(path)
    head = read_head(path, 8)
    if not is_hdf5(head):
        raise ReaderError(path, f"wrong magic {head!r}: expected the HDF5 signature; not an "
                                "HDF5 file", field="magic")
    if code is not None and code not in CODES:
        raise ReaderError(path, f"unknown code {code!r}; expected one of {CODES}",
                          field="code")
    if types in ("gas",):
        types = 0
    if not isinstance(types, (int, np.integer)) or not 0 <= types < 64:
        raise ReaderError(path, f"types must be one particle type number (0 = gas), got "
                                f"{types!r}", field="types")
    import h5py
    with wrap_errors(path, field="file", what="open as HDF5 (truncated or corrupt?)"):
        f = h5py.File(path, "r")
    with f:
        with wrap_errors(path, field="file", what="read the snapshot structure"):
            return _read(path, f, int(types), code, hfact, fields, physical, h5py)


def _read(path, f, ptype, code, hfact, fields, physical, h5py):
    gname = f"PartType{ptype}"
    hdr = f.get("Header")
    if hdr is None:
        raise ReaderError(path, "required group missing: not a GADGET-style HDF5 snapshot",
                          field="Header")
    npart = _attr(hdr, "NumPart_ThisFile")
    if npart is not None:
        npart = np.asarray(npart).reshape(-1)
        if ptype < len(npart) and int(npart[ptype]) == 0:
            raise ReaderError(path, f"particle type {ptype} is empty "
                                    f"(Header NumPart_ThisFile = {npart.tolist()})",
                              field=gname)
    if gname not in f or not isinstance(f[gname], h5py.Group):
        raise ReaderError(path, f"particle type {ptype} is empty: no group {gname}",
                          field=gname)
    g = f[gname]
    code = code or detect_code(f, g)
    def load(name):
        key = f"{gname}/{name}"
        with wrap_errors(path, field=key, what="read dataset"):
            ds = g[name]
            if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "biuf":
                raise ReaderError(path, "expected a numeric dataset", field=key)
            check_hdf5_claim(path, ds, key)
            return ds[()], ds

    def find(kind):
        return next((k for k in _ALIASES[kind] if k in g), None)

    cname = find("coordinates")
    if cname is None:
        raise ReaderError(path, "required dataset missing", field=f"{gname}/Coordinates")
    pos, pds = load(cname)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ReaderError(path, f"expected shape (N, 3), got {pos.shape}",
                          field=f"{gname}/{cname}")
    n = len(pos)
    if n == 0:
        raise ReaderError(path, f"particle type {ptype} is empty", field=gname)

    a = _first(hdr, ("Scale-factor", "ExpansionFactor"))
    redshift = _attr(hdr, "Redshift")
    if a is None and redshift is not None:
        a = 1.0 / (1.0 + float(np.asarray(redshift).reshape(-1)[0]))
    hub = _attr(hdr, "HubbleParam")
    if hub is None and "Cosmology" in f:
        hub = _attr(f["Cosmology"], "h")
    if hub is None and "Parameters" in f:
        hub = _attr(f["Parameters"], "HubbleParam")
    a = float(np.asarray(a).reshape(-1)[0]) if a is not None else 1.0
    hub = float(np.asarray(hub).reshape(-1)[0]) if hub is not None else 1.0

    field_units = {}
    unscaled = []  # datasets that declare no exponents: left as stored under physical=True

    def scaled(name, arr, ds):
        info = {}
        ae, he, cgs = _first(ds, _A_EXP), _first(ds, _H_EXP), _first(ds, _CGS)
        if ae is not None:
            info["a_exp"] = float(np.asarray(ae).reshape(-1)[0])
        if he is not None:
            info["h_exp"] = float(np.asarray(he).reshape(-1)[0])
        if cgs is not None:
            info["to_cgs"] = float(np.asarray(cgs).reshape(-1)[0])
        phys = _attr(ds, _PHYS_CGS)
        if phys is not None and "to_cgs" in info and 0 < a != 1:
            # SWIFT also writes the physical CGS factor, to_cgs * a^a_exp: where the two
            # disagree (swiftsimio's Writer writes "a-scale exponent" 1 for every a^0
            # quantity) the factor, which is what converts the values, wins
            try:
                ratio = float(np.asarray(phys).reshape(-1)[0]) / info["to_cgs"]
                a_from = float(np.log(ratio) / np.log(a)) if ratio > 0 else None
            except (TypeError, ValueError, ZeroDivisionError):
                a_from = None
            if a_from is not None and np.isfinite(a_from) \
                    and abs(a_from - info.get("a_exp", a_from)) > 1e-3:
                info["a_exp_declared"] = info["a_exp"]
                info["a_exp"] = round(a_from, 6) + 0.0
        if info:
            field_units[name] = info
        arr = np.asarray(arr, dtype=np.float64)
        if physical and ("a_exp" in info or "h_exp" in info):
            arr = arr * (a ** info.get("a_exp", 0.0)) * (hub ** info.get("h_exp", 0.0))
        elif physical:
            unscaled.append(name)
        return arr

    def per_particle(name):
        arr, ds = load(name)
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ReaderError(path, f"expected {n} values (one per particle, as in "
                                    f"{cname}), got shape {arr.shape}", field=f"{gname}/{name}")
        return scaled(name, arr, ds)

    pos = scaled(cname, pos, pds)
    mname = find("mass")
    if mname is not None:
        mass = per_particle(mname)
        mass_field = f"{gname}/{mname}"
    else:
        mt = _attr(hdr, "MassTable")
        mt = None if mt is None else np.asarray(mt, dtype=np.float64).reshape(-1)
        if mt is None or ptype >= len(mt) or not mt[ptype] > 0:
            raise ReaderError(path, f"required dataset missing: no Masses and Header "
                                    f"MassTable[{ptype}] is "
                                    f"{None if mt is None else mt[ptype:ptype + 1].tolist()}",
                              field=f"{gname}/Masses")
        mass = np.full(n, mt[ptype])
        mass_field = "Header/MassTable"
        # the MassTable carries no attributes: in a file whose lengths scale with h
        # (GADGET/EAGLE "per h" units) its masses are per h too (h^-1), never with a
        h_units = field_units.get(cname, {}).get("h_exp", 0.0) != 0.0
        field_units["MassTable"] = {"a_exp": 0.0, "h_exp": -1.0 if h_units else 0.0,
                                    "assumed": True}
        if physical and h_units:
            mass = mass / hub
    require_finite(path, mass_field, mass)
    require_positive(path, mass_field, mass, strict=False)

    attrs = {"code": code, "format": "gadget_hdf5", "h_convention": "support_2h",
             "particle_type": ptype, "scale_factor": a, "hubble_param": hub,
             "physical": bool(physical)}
    for k in ("Time", "Redshift", "BoxSize", "NumFilesPerSnapshot", "Omega0", "OmegaLambda"):
        v = _attr(hdr, k)
        if v is not None:
            v = np.asarray(v)
            attrs[k.lower() if k in ("Time", "Redshift") else k] = \
                v.item() if v.ndim == 0 or v.size == 1 else v.tolist()
    if npart is not None:
        attrs["NumPart_ThisFile"] = np.asarray(npart).tolist()
    attrs["units"] = _units(f)

    dname = find("density")
    hname = find("hsml")
    rho = per_particle(dname) if dname is not None else None
    if rho is not None:
        require_finite(path, f"{gname}/{dname}", rho)
        require_positive(path, f"{gname}/{dname}", rho)
    if hname is not None:
        raw = per_particle(hname)
        require_finite(path, f"{gname}/{hname}", raw)
        require_positive(path, f"{gname}/{hname}", raw)
        if code == "swift":
            gamma, kname = _swift_gamma(f)
            factor = gamma / 2.0
            attrs["swift_kernel"] = kname
            attrs["h_conversion"] = f"h = {gamma} * SmoothingLengths / 2"
            h = raw * factor
        else:
            # every GADGET-family code documents the full support; the densities, when
            # stored, confirm it (or catch a converter that wrote h instead)
            from .hcheck import choose_convention
            h, chosen, how = choose_convention(pos, mass, rho, raw, "support_h")
            attrs["h_convention_check"] = how
            attrs["h_conversion"] = ("h = SmoothingLength / 2 (file: full support)"
                                     if chosen == "support_h" else
                                     "h = SmoothingLength (file: support 2h, by the "
                                     "density check)")
        h_name = f"{gname}/{hname}"
    elif rho is not None:
        h = hfact * (mass / rho) ** (1.0 / 3.0)
        h_name = f"h (from {gname}/{dname})"
        attrs["h_conversion"] = f"h = hfact (m/rho)^(1/3), hfact = {hfact} (no smoothing length)"
    else:
        raise ReaderError(path, "required dataset missing: neither SmoothingLength(s) nor "
                                "Density", field=f"{gname}/SmoothingLength")
    if rho is None:
        density = density_from_h(mass, h, hfact)
        d_name = f"density (from {h_name})"
        attrs["hfact"] = hfact
    else:
        density, d_name = rho, f"{gname}/{dname}"

    out, names = {}, {}
    skip = {cname, mname, dname, hname}
    for kind, used in (("coordinates", cname), ("mass", mname), ("density", dname),
                       ("hsml", hname)):
        if used is not None:  # the other spelling is a link to the same data (SWIFT)
            skip.update(_ALIASES[kind])
    want = None if fields is None else set(fields)
    with wrap_errors(path, field=gname, what="list datasets"):
        keys = list(g.keys())
    for key in keys:
        if key in skip:
            continue
        name = _FIELD_RENAME.get(key, key)
        if want is not None and key not in want and name not in want:
            continue
        if isinstance(g.get(key, getlink=True), h5py.SoftLink):
            continue  # an alias of another dataset (SWIFT's InternalEnergy(ies), ...)
        ds = g[key]
        if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "biuf":
            continue
        if key == "ParticleIDs" and want is None:
            continue  # ids as float64 lose precision; ask for them explicitly
        arr = per_particle(key)
        if arr.ndim == 1:
            out[name] = arr
            names[name] = f"{gname}/{key}"
        elif arr.ndim == 2 and arr.shape[1] == 3:
            if key == "Velocities":
                vector_to_fields("v", arr, out, magnitude="speed")
                new = ("vx", "vy", "vz", "speed")
            else:
                vector_to_fields(name + "_", arr, out)
                new = tuple(f"{name}_{c}" for c in ("x", "y", "z", "_magnitude"))
            names.update({k: f"{gname}/{key}" for k in new})
        elif arr.ndim == 2:
            for j in range(arr.shape[1]):
                out[f"{name}_{j}"] = arr[:, j]
                names[f"{name}_{j}"] = f"{gname}/{key}"
    attrs["field_units"] = field_units
    if physical:
        attrs["physical_unscaled"] = unscaled
    return make_particles(path, pos, h, mass, density, out, attrs,
                          names={"positions": f"{gname}/{cname}", "smoothing_length": h_name,
                                 "mass": mass_field, "density": d_name, **names})


def _units(f):
    out = {}
    spots = [("Units", ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s",
                        "UnitTime_in_s", "Unit length in cgs (U_L)", "Unit mass in cgs (U_M)",
                        "Unit time in cgs (U_t)", "Unit temperature in cgs (U_T)")),
             ("Header", ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s")),
             ("Parameters", ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s"))]
    for group, keys in spots:
        if group in f:
            for k in keys:
                v = _attr(f[group], k)
                if v is not None and k not in out:
                    try:
                        out[k] = float(np.asarray(v).reshape(-1)[0])
                    except (TypeError, ValueError):
                        pass
    return out


read = read_gadget_hdf5
