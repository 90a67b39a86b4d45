"""The sph_volume ``.npz`` layout: a plain NumPy archive any code can write.

Keys (each an array in ``numpy.savez`` / ``numpy.savez_compressed``; no pickles)::

    positions         (N, 3) float   required  particle positions
    smoothing_length  (N,)   float   required  h, see h_convention
    mass              (N,) or ()     required  per-particle masses, or one for all
    density           (N,)   float   optional  if absent: rho = m (hfact / h)^3
    hfact             ()     float   optional  default 1.2 (used only without density)
    h_convention      ()     str     optional  "support_2h" (default): the cubic spline
                                               reaches zero at 2h (Phantom's h);
                                               "support_h": stored value is the full
                                               support radius (GADGET HSML, yt, ...);
                                               it is halved on reading
    attributes_json   ()     str     optional  JSON object -> Particles.attributes
    fields/<name>     (N,)           optional  field <name> (any name, even a reserved one)
    <any other key>   (N,)           optional  field of that name
    <any other key>   (N, 3)         optional  fields <key>_x, <key>_y, <key>_z

Arrays of any other shape are ignored and listed in ``attributes["npz_ignored"]``.
All numbers are read as float64. Writing one from any code::

    np.savez("snap.npz", positions=xyz, smoothing_length=h, mass=m, temperature=T)

:func:`write_npz` writes Particles so that :func:`read_npz` gives back positions, h,
mass, density and every field bit for bit (attributes too, where JSON can hold them).
"""
from __future__ import annotations

import json
from typing import TYPE_CHECKING, Collection, Optional

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from ._common import (reader_entry, ZIP_MAGIC, StrPath, check_file, check_npy_claim,
                      make_particles, read_head, require_finite, wrap_errors)

if TYPE_CHECKING:
    from ..particles import Particles

RESERVED = ("positions", "smoothing_length", "mass", "density", "hfact", "h_convention",
            "attributes_json")
H_CONVENTIONS = ("support_2h", "support_h")
DEFAULT_HFACT = 1.2
FIELD_PREFIX = "fields/"


def _scalar_string(path, key, arr):
    a = np.asarray(arr)
    if a.ndim != 0 or a.dtype.kind not in "US":
        raise ReaderError(path, f"expected a 0-d string, got {a.dtype} {a.shape}", field=key)
    v = a.item()
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


def _check_member(path, archive, key):
    """The member's .npy header against the bytes the archive says follow it, before
    NumPy allocates the array the header claims."""
    fmt = np.lib.format
    names = archive.zip.namelist()
    member = key + ".npy" if key + ".npy" in names else key
    info = archive.zip.getinfo(member)
    with archive.zip.open(member) as fp:
        version = fmt.read_magic(fp)
        shape, _, dtype = (fmt.read_array_header_1_0(fp) if version == (1, 0)
                           else fmt.read_array_header_2_0(fp))
        header = fp.tell()
    if not dtype.hasobject:
        check_npy_claim(path, key, shape, dtype, info.file_size - header)


@reader_entry
def read_npz(path: StrPath, hfact: Optional[float] = None, h_convention: Optional[str] = None,
             fields: Optional[Collection[str]] = None) -> Particles:
    """Read an ``.npz`` in the layout above.

    ``hfact`` / ``h_convention`` override the file's values (or the defaults);
    ``fields`` limits which fields are read (None: all).
    """
    path = check_file(path)
    head = read_head(path, 4)
    if not head.startswith(ZIP_MAGIC):
        raise ReaderError(path, f"wrong magic {head!r}: expected a zip archive (PK\\x03\\x04) "
                                "as written by numpy.savez", field="magic")
    with wrap_errors(path, field="file", what="open as .npz (truncated or corrupt?)"):
        archive = np.load(path, allow_pickle=False)
    with archive:
        with wrap_errors(path, field="file", what="list the archive"):
            keys = list(archive.files)

        def get(key, required=True):
            if key not in keys:
                if required:
                    raise ReaderError(path, "required array missing (layout: see "
                                            "sph_volume.io.npz)", field=key)
                return None
            with wrap_errors(path, field=key, what="read array"):
                _check_member(path, archive, key)
                a = archive[key]
            if a.dtype.kind not in "biufUS":
                raise ReaderError(path, f"unsupported dtype {a.dtype}", field=key)
            return a

        def numeric(key, a):
            if a.dtype.kind not in "biuf":
                raise ReaderError(path, f"expected numbers, got dtype {a.dtype}", field=key)
            a = a.astype(np.float64)
            require_finite(path, key, a)
            return a

        pos = numeric("positions", get("positions"))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ReaderError(path, f"expected shape (N, 3), got {pos.shape}",
                              field="positions")
        n = len(pos)
        h = numeric("smoothing_length", get("smoothing_length"))
        mass = numeric("mass", get("mass"))
        if mass.ndim == 0:
            mass = np.full(n, float(mass))
        dens = get("density", required=False)

        conv = h_convention
        if conv is None:
            a = get("h_convention", required=False)
            conv = "support_2h" if a is None else _scalar_string(path, "h_convention", a)
        if conv not in H_CONVENTIONS:
            raise ReaderError(path, f"unknown h_convention {conv!r}; expected one of "
                                    f"{H_CONVENTIONS}", field="h_convention")
        if hfact is None:
            a = get("hfact", required=False)
            if a is None:
                hfact = DEFAULT_HFACT
            else:
                a = numeric("hfact", a)
                if a.ndim != 0:
                    raise ReaderError(path, f"expected a scalar, got shape {a.shape}",
                                      field="hfact")
                hfact = float(a)
        if not (np.isfinite(hfact) and hfact > 0):
            raise ReaderError(path, f"must be > 0, got {hfact!r}", field="hfact")

        if h.shape != (n,):
            raise ReaderError(path, f"expected shape ({n},), got {h.shape}",
                              field="smoothing_length")
        if (h <= 0).any():
            i = int(np.flatnonzero(h <= 0)[0])
            raise ReaderError(path, f"must be > 0; index {i} holds {h[i]!r}",
                              field="smoothing_length")
        if conv == "support_h":
            h = 0.5 * h
        if mass.shape != (n,):
            raise ReaderError(path, f"expected shape ({n},) or a scalar, got {mass.shape}",
                              field="mass")
        if dens is None:
            density = density_from_h(mass, h, hfact)
            dens_name = "density (from mass, smoothing_length, hfact)"
        else:
            density = numeric("density", dens)
            dens_name = "density"

        attributes = {}
        a = get("attributes_json", required=False)
        if a is not None:
            text = _scalar_string(path, "attributes_json", a)
            with wrap_errors(path, field="attributes_json", what="parse JSON"):
                attributes = json.loads(text)
            if not isinstance(attributes, dict):
                raise ReaderError(path, "expected a JSON object", field="attributes_json")
        if "format" in attributes:
            attributes["original_format"] = attributes["format"]
        attributes["format"] = "npz"
        attributes["h_convention_in_file"] = conv
        if dens is None:
            attributes["hfact"] = hfact

        out, names, ignored = {}, {}, []
        for key in keys:
            if key in RESERVED:
                continue
            name = key[len(FIELD_PREFIX):] if key.startswith(FIELD_PREFIX) else key
            if fields is not None and name not in fields:
                continue
            a = get(key)
            if a.dtype.kind not in "biuf" or a.ndim == 0 or a.shape[0] != n:
                ignored.append(key)
                continue
            a = numeric(key, a)
            if a.ndim == 1:
                out[name] = a
                names[name] = key
            elif a.ndim == 2 and a.shape[1] == 3:
                for j, c in enumerate("xyz"):
                    out[f"{name}_{c}"] = a[:, j]
                    names[f"{name}_{c}"] = key
            else:
                ignored.append(key)
        if ignored:
            attributes["npz_ignored"] = ignored
    return make_particles(path, pos, h, mass, density, out, attributes,
                          names={"density": dens_name, **names})


def write_npz(path: StrPath, particles: Particles, compressed: bool = True) -> str:
    """Write Particles in the layout above so that read_npz gives them back exactly.

    Positions, h (support-2h), mass (one scalar when all equal), density and every field
    are written as float64; attributes as JSON (values JSON cannot hold become strings).
    """
    arrays = {"positions": np.asarray(particles.positions, dtype=np.float64),
              "smoothing_length": np.asarray(particles.smoothing_length, dtype=np.float64),
              "density": np.asarray(particles.density, dtype=np.float64),
              "h_convention": np.array("support_2h")}
    m = np.asarray(particles.mass, dtype=np.float64)
    arrays["mass"] = np.array(m[0]) if len(m) and np.all(m == m[0]) else m
    for name, v in particles.fields.items():
        key = name if (name not in RESERVED and "/" not in name and name) \
            else FIELD_PREFIX + name
        if key in arrays:
            key = FIELD_PREFIX + name
        arrays[key] = np.asarray(v, dtype=np.float64)
    attrs = {k: v for k, v in (particles.attributes or {}).items()
             if k not in ("h_convention_in_file", "npz_ignored")}
    arrays["attributes_json"] = np.array(json.dumps(attrs, default=_jsonable))
    save = np.savez_compressed if compressed else np.savez
    with open(path, "wb") as fh:  # a file object: numpy must not append ".npz"
        save(fh, **arrays)
    return str(path)


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return str(v)


read = read_npz
