"""Phantom HDF5 dumps (``*.h5`` written by Phantom with HDF5 output switched on).

Layout read (Phantom >= 1.x, the same one plonk and sarracen read)::

    header/      scalars: time, gamma, hfact, udist, umass, utime, umagfd, nparttot,
                 fileident, ...; arrays npartoftype (ntypes+), massoftype (ntypes+)
    particles/   xyz (N,3), h (N,) float32, itype (N,) int8, and per-particle extras:
                 vxyz (N,3), u, alpha, divv, dustfrac, Bxyz, ...; rarely a mass array
    sinks/       sink particles: counted; read on their own with ``types="sinks"``
                 (:mod:`sph_volume.io.phantom_sinks`)

Conversions to :class:`sph_volume.Particles`:

* Smoothing length: Phantom's h is already the *support 2h* convention (the M4 cubic
  spline reaches zero at 2h), so h is taken as stored.
* Mass: a per-particle ``m``/``mass`` dataset if present, else ``massoftype[itype-1]``
  from the header (Phantom's ``itype`` is 1-based).
* Density: Phantom stores none; rho = m (hfact / h)^3 (Phantom's own h-rho closure).
* Dead and accreted particles: Phantom keeps them in the arrays and marks them by h:
  ``h < 0`` accreted (onto a sink), ``h == 0`` killed (``isdead_or_accreted`` in Phantom's
  part.F90 is ``h < tiny(h)``). They are dropped (``drop_dead=True``) and counted in
  ``attributes["n_accreted"]`` / ``attributes["n_dead"]``; with ``drop_dead=False`` they
  are an error (h <= 0).
* Vector datasets become scalar fields: ``vxyz`` -> ``vx, vy, vz`` and ``speed``;
  any other ``<p>xyz`` -> ``<p>x, <p>y, <p>z`` and ``<p>_magnitude`` (``Bxyz`` -> Bx, By,
  Bz, B_magnitude); other (N, k) arrays, such as a dust mixture's per-species
  ``dustfrac`` and ``tstop`` (N, ndust), -> ``<name>_0 .. <name>_{k-1}``; per-species
  vectors (N, ndust, 3), the multigrain ``deltavxyz``, -> ``deltavx_0, deltavy_0,
  deltavz_0, deltav_magnitude_0, ...``; 1-D per-particle
  datasets (u, alpha, divv, ...) are fields under their own names; ``itype`` is kept as a
  field when more than one type is read.
* Attributes: code "Phantom", fileident, time, gamma, hfact, ieos, units (udist, umass,
  utime, umagfd: code unit -> cgs), particle types read, counts per type, dropped counts.

Everything after reading the arrays (types, dead particles, masses, density,
attributes) is :func:`build_phantom_particles`, shared with the native binary reader
(:mod:`sph_volume.io.phantom_binary`).

Particle types: ``types=1`` (gas, the default), a name (``"gas"``, ``"boundary"``,
``"star"``, ``"darkmatter"``, ``"bulge"``, ``"dust"``, ``"dustbound"``), a list of these,
or ``"all"`` (every SPH particle type present). Asking for a type with no particles is an
error. ``types="sinks"`` reads the sink particles instead (point masses, sized by their
softening length or accretion radius: :mod:`sph_volume.io.phantom_sinks`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Collection, Optional, Sequence, Union

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from .phantom_sinks import build_sink_particles, wants_sinks
from ._common import (reader_entry, StrPath, check_file, check_hdf5_claim, is_hdf5,
                      make_particles, read_head, require_finite, vector_to_fields, wrap_errors)

if TYPE_CHECKING:
    from ..particles import Particles

#: What the Phantom readers' ``types=`` takes: a type number or name (``"sinks"``,
#: ``"all"`` too), or a sequence of numbers and names.
PhantomTypes = Union[int, np.integer, str, Sequence[Union[int, np.integer, str]]]

#: Phantom's particle type numbers (part.F90); dust numbers come from the header.
PHANTOM_TYPES = {"gas": 1, "boundary": 3, "star": 4, "darkmatter": 5, "bulge": 6,
                 "dust": 7, "dustbound": 8}

_UNIT_KEYS = ("udist", "umass", "utime", "umagfd")
_SCALAR_KEYS = ("time", "gamma", "hfact", "ieos", "polyk2", "qfacdisc", "rhozero",
                "nparttot", "ntypes", "nptmass", "ndustsmall", "ndustlarge", "isink",
                "majorv", "minorv", "microv")


def is_phantom_hdf5(h5file):
    """True if an open h5py.File looks like a Phantom dump."""
    return ("particles" in h5file and "header" in h5file
            and "xyz" in h5file["particles"] and "massoftype" in h5file["header"])


def _resolve_types(path, types, names, present):
    if isinstance(types, str) and types.lower() == "all":
        return sorted(int(t) for t in present)
    if isinstance(types, (int, np.integer, str)):
        types = [types]
    out = []
    for t in types:
        if isinstance(t, str):
            key = t.lower()
            if key not in names:
                raise ReaderError(path, f"unknown particle type {t!r}; known: "
                                        f"{', '.join(sorted(names))} or 'all'", field="itype")
            out.append(names[key])
        else:
            out.append(int(t))
    return out


@reader_entry
def read_phantom_hdf5(path: StrPath, types: PhantomTypes = 1,
                      fields: Optional[Collection[str]] = None,
                      drop_dead: bool = True) -> Particles:
    """Read a Phantom HDF5 dump into Particles.

    Parameters
    ----------
    path : str or Path
    types : int, str, sequence or "all"
        Phantom particle types to read (1 = gas, the default).
    fields : None or iterable of str
        Which per-particle datasets to read as fields (names as in the file, e.g. ``u``,
        ``vxyz``); None reads all of them. Positions, h, itype and masses are always read.
    drop_dead : bool
        Drop particles with h <= 0 (accreted or killed; see module docstring).
    """
    path = check_file(path)
    head = read_head(path, 8)
    if not is_hdf5(head):
        raise ReaderError(path, f"wrong magic {head!r}: expected the HDF5 signature "
                                "(\\x89HDF\\r\\n\\x1a\\n); not an HDF5 file",
                          field="magic")
    import h5py  # optional dependency, only needed here

    with wrap_errors(path, field="file", what="open as HDF5 (truncated or corrupt?)"):
        f = h5py.File(path, "r")
    with f:
        return _read(path, f, types, fields, drop_dead)


def _dataset(path, group, name, gname):
    import h5py
    key = f"{gname}/{name}"
    with wrap_errors(path, field=key, what="open dataset"):
        if name not in group:
            raise ReaderError(path, "required dataset missing", field=key)
        ds = group[name]
        if not isinstance(ds, h5py.Dataset):
            raise ReaderError(path, "expected a dataset, found a group", field=key)
    return ds


def _load(path, ds, key):
    with wrap_errors(path, field=key, what="read dataset"):
        if ds.dtype.kind not in "biuf":
            raise ReaderError(path, f"expected numbers, got dtype {ds.dtype}", field=key)
        check_hdf5_claim(path, ds, key)
        return ds[()]


def _header_scalar(path, header, key, default=None):
    if key not in header:
        return default
    with wrap_errors(path, field=f"header/{key}", what="read header value"):
        v = header[key][()]
        if isinstance(v, bytes):
            return v.decode("utf-8", "replace").strip()
        v = np.asarray(v)
        if v.ndim != 0:
            return None
        return v.item()


def _read(path, f, types, fields, drop_dead):
    import h5py
    for g in ("header", "particles"):
        with wrap_errors(path, field=g, what="open group"):
            ok = g in f and isinstance(f[g], h5py.Group)
        if not ok:
            raise ReaderError(path, "required group missing: not a Phantom HDF5 dump "
                                    "(expected groups header/ and particles/)", field=g)
    header, parts = f["header"], f["particles"]
    if wants_sinks(path, types):
        return _read_sinks(path, f, header, fields)

    xyz = _load(path, _dataset(path, parts, "xyz", "particles"), "particles/xyz")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ReaderError(path, f"expected shape (N, 3), got {xyz.shape}",
                          field="particles/xyz")
    n = xyz.shape[0]
    if n == 0:
        raise ReaderError(path, "no particles in the file", field="particles/xyz")

    def per_particle(name, required=True):
        key = f"particles/{name}"
        if name not in parts:
            if required:
                raise ReaderError(path, "required dataset missing", field=key)
            return None
        arr = _load(path, _dataset(path, parts, name, "particles"), key)
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ReaderError(path, f"expected {n} values (one per particle, as in "
                                    f"particles/xyz), got shape {arr.shape}", field=key)
        return arr

    h = per_particle("h").astype(np.float64)
    if h.ndim != 1:
        raise ReaderError(path, f"expected shape ({n},), got {h.shape}", field="particles/h")
    itype = per_particle("itype", required=False)
    if itype is not None and (itype.ndim != 1 or itype.dtype.kind not in "iu"):
        raise ReaderError(path, f"expected integer types of shape ({n},), got "
                                f"{itype.dtype} {itype.shape}", field="particles/itype")

    massoftype = None
    if "massoftype" in header:
        massoftype = _load(path, header["massoftype"], "header/massoftype")
    npartoftype = None
    if "npartoftype" in header:
        npartoftype = _load(path, header["npartoftype"], "header/npartoftype")

    mass_ds = next((k for k in ("m", "mass") if k in parts), None)
    mass = per_particle(mass_ds) if mass_ds is not None else None
    apr = per_particle("apr_level") if "apr_level" in parts else None

    skip = {"xyz", "h", "itype", "m", "mass"}
    with wrap_errors(path, field="particles", what="list datasets"):
        keys = list(parts.keys())
    wanted_fields = None if fields is None else set(fields)

    def load_fields(keep):
        out_fields, names = {}, {}
        for name in keys:
            if name in skip or (wanted_fields is not None and name not in wanted_fields):
                continue
            with wrap_errors(path, field=f"particles/{name}", what="open dataset"):
                ds = parts[name]
                if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "biuf":
                    continue
            arr = per_particle(name)[keep]
            key = f"particles/{name}"
            before = set(out_fields)
            if arr.ndim == 1:
                out_fields[name] = arr
            elif arr.ndim == 2 and arr.shape[1] == 3 and name.endswith("xyz"):
                prefix = name[:-3]
                vector_to_fields(prefix, arr, out_fields,
                                 magnitude="speed" if prefix == "v" else None)
            elif arr.ndim == 2:
                for j in range(arr.shape[1]):
                    out_fields[f"{name}_{j}"] = np.ascontiguousarray(arr[:, j])
            elif arr.ndim == 3 and arr.shape[2] == 3:
                species_vectors(name, arr, out_fields)
            else:
                raise ReaderError(path, f"unexpected shape {arr.shape}: expected (N,), "
                                        "(N, k) or (N, ndust, 3)", field=key)
            names.update({k: key for k in set(out_fields) - before})
        return out_fields, names

    def header_value(key):
        return _header_scalar(path, header, key)

    attrs = {}
    if "sinks" in f:
        with wrap_errors(path, field="sinks", what="read sinks"):
            s = f["sinks"]
            attrs["n_sinks"] = int(s["xyz"].shape[0]) if isinstance(s, h5py.Group) \
                and "xyz" in s else 0

    return build_phantom_particles(
        path, fmt="phantom_hdf5", xyz=xyz, h=h, itype=itype,
        hfact=header_value("hfact"), massoftype=massoftype, npartoftype=npartoftype,
        header_value=header_value, types=types, drop_dead=drop_dead,
        mass=mass, mass_name=None if mass_ds is None else f"particles/{mass_ds}",
        apr_level=apr, load_fields=load_fields, extra_attrs=attrs,
        labels={"xyz": "particles/xyz", "h": "particles/h", "itype": "particles/itype",
                "massoftype": "header/massoftype", "hfact": "header/hfact",
                "apr_level": "particles/apr_level"})


def _read_sinks(path, f, header, fields):
    """``types="sinks"``: the ``sinks/`` group (Phantom's write_hdf5_arrays) as Particles;
    (M, 3) datasets (xyz, vxyz, spinxyz) split into x, y, z columns."""
    import h5py
    columns = {}
    with wrap_errors(path, field="sinks", what="open group"):
        group = f["sinks"] if "sinks" in f and isinstance(f["sinks"], h5py.Group) else {}
        names = list(group.keys())
    for name in names:
        key = f"sinks/{name}"
        with wrap_errors(path, field=key, what="open dataset"):
            if not isinstance(group[name], h5py.Dataset):
                continue
        arr = _load(path, group[name], key)
        if arr.ndim == 2 and arr.shape[1] == 3:
            stem = name[:-3] if name.endswith("xyz") else name + "_"
            columns.update((stem + c, arr[:, i]) for i, c in enumerate("xyz"))
        elif arr.ndim == 1:
            columns[name] = arr
        else:
            raise ReaderError(path, f"unexpected shape {arr.shape}: expected (nptmass,) or "
                                    "(nptmass, 3)", field=key)

    def header_value(key):
        return _header_scalar(path, header, key)

    hfact = checked_hfact(path, header_value("hfact"), "header/hfact")
    return build_sink_particles(path, fmt="phantom_hdf5", columns=columns, hfact=hfact,
                                label="sinks", attrs=header_attributes(header_value, hfact),
                                fields=None if fields is None else _sink_field_names(fields))


def _sink_field_names(fields):
    """Field names as the file spells them (``vxyz``, ``spinxyz``) -> our columns."""
    out = set()
    for name in fields:
        out.add(name)
        if name.endswith("xyz"):
            out.update(name[:-3] + c for c in "xyz")
    return out


def species_vectors(name, arr, out):
    """A per-dust-species vector (N, ndust, 3), e.g. multigrain ``deltavxyz`` (Phantom
    writes Fortran deltav(3, ndust, N)): fields ``deltavx_0, deltavy_0, deltavz_0,
    deltav_magnitude_0`` for species 0, and so on."""
    prefix = name[:-3] if name.endswith("xyz") else name + "_"
    for j in range(arr.shape[1]):
        cols = [np.array(arr[:, j, i], dtype=np.float64) for i in range(3)]
        for c, col in zip("xyz", cols):
            out[f"{prefix}{c}_{j}"] = col
        out[f"{prefix}_magnitude_{j}"] = np.sqrt(cols[0] ** 2 + cols[1] ** 2 + cols[2] ** 2)


def checked_hfact(path, hfact, label):
    """The header's hfact as a float > 0, or ReaderError naming ``label``."""
    if hfact is None:
        raise ReaderError(path, "required header value missing (needed for "
                                "rho = m (hfact/h)^3)", field=label)
    try:
        hfact = float(hfact)
    except (TypeError, ValueError):
        raise ReaderError(path, f"expected a number, got {hfact!r}", field=label) from None
    if not np.isfinite(hfact) or hfact <= 0:
        raise ReaderError(path, f"must be a finite number > 0, got {hfact!r}", field=label)
    return hfact


def header_attributes(header_value, hfact, massoftype=None, npartoftype=None):
    """The attributes every Phantom read carries: header scalars, file id, units,
    massoftype and npartoftype (cut to ntypes)."""
    attrs = {"hfact": hfact, "units": {}}
    for k in _SCALAR_KEYS:
        v = header_value(k)
        if v is not None:
            attrs[k] = v
    fid = header_value("fileident")
    if fid is not None:
        attrs["fileident"] = fid
    for k in _UNIT_KEYS:
        v = header_value(k)
        if v is not None:
            try:
                attrs["units"][k] = float(v)
            except (TypeError, ValueError):
                pass
    nt = attrs.get("ntypes")
    nt = int(nt) if isinstance(nt, (int, np.integer)) and 0 < nt else None
    if massoftype is not None:
        attrs["massoftype"] = np.asarray(massoftype, np.float64).reshape(-1)[:nt].tolist()
    if npartoftype is not None:
        attrs["npartoftype"] = np.asarray(npartoftype).reshape(-1)[:nt].astype(int).tolist()
    return attrs


def build_phantom_particles(path, *, fmt, xyz, h, itype, hfact, massoftype, npartoftype,
                            header_value, types, drop_dead, load_fields, labels, mass=None,
                            mass_name=None, apr_level=None, extra_attrs=None):
    """The Phantom conventions shared by the HDF5 and the native binary readers.

    ``xyz`` (N, 3), ``h`` (N,) as stored, ``itype`` (N,) integers or None (all gas),
    ``hfact`` the header value (None: missing), ``massoftype`` / ``npartoftype`` header
    arrays or None, ``header_value(tag)`` a header scalar or None, ``mass`` a per-particle
    mass array or None, ``apr_level`` Phantom's adaptive-resolution level per particle or
    None (mass = massoftype / 2^(apr_level - 1)), ``load_fields(keep)`` ->
    (fields, {field: name in file}) for the kept particles, ``labels`` the names the file
    uses for xyz, h, itype, massoftype, hfact, apr_level (for error messages).
    Selects the types, drops dead/accreted particles, computes masses and rho = m
    (hfact/h)^3, gathers the attributes and returns Particles.
    """
    n = len(h)
    require_finite(path, labels["h"], h)
    hfact = checked_hfact(path, hfact, labels["hfact"])
    if itype is None:
        itype = np.ones(n, dtype=np.int64)  # a gas-only dump written without itype
    itype = np.asarray(itype).astype(np.int64)
    if massoftype is not None:
        massoftype = np.asarray(massoftype, dtype=np.float64).reshape(-1)
    if npartoftype is not None:
        npartoftype = np.asarray(npartoftype).reshape(-1).astype(np.int64)

    names = dict(PHANTOM_TYPES)
    for key in ("idust", "idustbound"):
        v = header_value(key)
        if isinstance(v, (int, np.integer)) and v > 0:
            names[key[1:]] = int(v)
    present, counts = np.unique(itype, return_counts=True)
    wanted = _resolve_types(path, types, names, present[present > 0])
    if not wanted:
        raise ReaderError(path, "no particle types to read", field="itype")
    counts_in_file = {int(t): int(c) for t, c in zip(present, counts)}
    for t in wanted:
        if counts_in_file.get(t, 0) == 0:
            label = next((k for k, v in names.items() if v == t), f"type {t}")
            raise ReaderError(path, f"particle type {t} ({label}) is empty: no particle "
                                    f"has this itype (types present: "
                                    f"{sorted(counts_in_file)})", field="itype")

    sel = np.isin(itype, wanted)
    dead = sel & (h == 0)
    accreted = sel & (h < 0)
    if (dead.any() or accreted.any()) and not drop_dead:
        i = int(np.flatnonzero(dead | accreted)[0])
        raise ReaderError(path, f"must be > 0; index {i} holds {h[i]!r} (a dead or "
                                "accreted particle; use drop_dead=True)", field=labels["h"])
    keep = sel & (h > 0)
    if keep.all():
        keep = slice(None)   # every particle kept: views, not copies, of every array
    elif not keep.any():
        raise ReaderError(path, f"every particle of type(s) {wanted} is dead or accreted "
                                "(h <= 0): nothing to read", field=labels["h"])

    # mass: per particle if stored, else the header's mass of each type
    if mass is not None:
        mass = np.asarray(mass).astype(np.float64)[keep]
    else:
        mass_name = labels["massoftype"]
        if massoftype is None:
            raise ReaderError(path, "required header array missing (no per-particle mass "
                                    "either)", field=mass_name)
        t = itype[keep]
        if t.min() < 1 or t.max() > len(massoftype):
            raise ReaderError(path, f"itype outside 1..{len(massoftype)}",
                              field=labels["itype"])
        mass = massoftype[t - 1]
        require_finite(path, mass_name, mass)
        zero = mass <= 0
        if zero.any():
            bad = int(t[np.flatnonzero(zero)[0]])
            raise ReaderError(path, f"massoftype[{bad - 1}] (type {bad}) is "
                                    f"{massoftype[bad - 1]!r}: expected > 0",
                              field=mass_name)
        if apr_level is not None:
            lev = np.asarray(apr_level)[keep]
            if lev.dtype.kind not in "iu" or lev.min() < 1 or lev.max() > 60:
                raise ReaderError(path, "expected integer levels 1..60",
                                  field=labels["apr_level"])
            mass = mass / 2.0 ** (lev.astype(np.float64) - 1.0)
            mass_name = f"{mass_name} / 2^(apr_level-1)"

    hk = h[keep]
    density = density_from_h(mass, hk, hfact)
    out_fields, field_names = load_fields(keep)
    if len(wanted) > 1:
        out_fields["itype"] = itype[keep]

    attrs = {"code": "Phantom", "format": fmt, "h_convention": "support_2h",
             "types": wanted,
             "npart_by_type": {int(t): int(np.count_nonzero(itype[keep] == t))
                               for t in wanted},
             "n_accreted": int(np.count_nonzero(accreted)),
             "n_dead": int(np.count_nonzero(dead)),
             **header_attributes(header_value, hfact, massoftype, npartoftype),
             **(extra_attrs or {})}

    return make_particles(path, xyz[keep], hk, mass, density, out_fields, attrs,
                          names={"positions": labels["xyz"],
                                 "smoothing_length": labels["h"],
                                 "mass": mass_name, "density": "density (from h)",
                                 **field_names})


read = read_phantom_hdf5
