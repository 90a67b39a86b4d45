"""GADGET format 1 and format 2 binary snapshots (GADGET-2, GADGET-3, and codes that write
them: Gasoline2's GADGET output, pynbody, ...).

File structure: Fortran unformatted records, each ``<int32 n> payload(n bytes) <int32 n>``;
both markers are checked. Byte order is detected from the first marker (256 for the
format-1 header block; 8 for the format-2 label block), so little- and big-endian files
both read. Format 2 prefixes every block with an 8-byte label record
``"POS " <int32 size+8>``; format 1 blocks are identified by their order:

    HEAD POS VEL ID [MASS] U [RHO] [NE NH] [HSML] ...  (gas-only blocks after MASS)

HEAD (256 bytes): npart[6] int32, massarr[6] float64, time, redshift, flag_sfr,
flag_feedback, npartTotal[6], flag_cooling, num_files, BoxSize, Omega0, OmegaLambda,
HubbleParam, ... Float blocks may be float32 or float64 (told apart by the block size);
IDs int32 or int64.

Conversions (gas, type 0, is read):

* Mass: ``massarr[0]`` if > 0, else the gas part of the MASS block (which holds, type by
  type, only the types whose massarr is 0).
* Smoothing length: GADGET-2's HSML is the *full* kernel support (its W reaches zero at
  r = HSML), so h = HSML / 2 (``"support_h"``); files written by pynbody store the
  support-2h h (``"support_2h"``). By default the stored RHO decides which
  (:mod:`sph_volume.io.hcheck`: the SPH sum at a sample of particles under each; pynbody's
  file matches support_2h to 0.1% and support_h is off by a factor 2.8); without RHO,
  GADGET-2's support_h. ``attributes["h_convention_check"]`` says what was done and how
  well it matched; ``hsml_convention=`` forces one.
* Density: RHO when present, else rho = m (hfact / h)^3 (``hfact``, default 1.2). Without
  HSML but with RHO: h = hfact (m / rho)^(1/3). Neither: ReaderError (an IC file).
* Fields: U (internal energy, or entropy when flag_entropy_instead_u) as ``u`` / ``entropy``,
  VEL -> vx, vy, vz, speed (as stored: sqrt(a) x peculiar in cosmological runs), NE, NH,
  SFR, Z, POT, ... under their lower-case labels (format 2), or ``block_<i>`` (format 1).
* Attributes: time, redshift, scale factor (cosmological runs), BoxSize, Omega0,
  OmegaLambda, HubbleParam, npart, massarr, num_files, format version, byte order.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Collection, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from ._common import (StrPath, check_file, file_size, make_particles, reader_entry,
                      require_finite, require_positive, vector_to_fields, wrap_errors)
from .hcheck import choose_convention

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..particles import Particles

HEADER_SIZE = 256
_GAS_LABEL_NAMES = {"U": "u", "RHO": "density", "HSML": "hsml", "NE": "ne", "NH": "nh",
                    "SFR": "sfr", "Z": "metallicity", "POT": "potential",
                    "ACCE": "acceleration", "ENDT": "dentropy_dt", "TSTP": "timestep"}


def _header_dtype(endian):
    return np.dtype([("npart", endian + "i4", 6), ("massarr", endian + "f8", 6),
                     ("time", endian + "f8"), ("redshift", endian + "f8"),
                     ("flag_sfr", endian + "i4"), ("flag_feedback", endian + "i4"),
                     ("npartTotal", endian + "u4", 6), ("flag_cooling", endian + "i4"),
                     ("num_files", endian + "i4"), ("BoxSize", endian + "f8"),
                     ("Omega0", endian + "f8"), ("OmegaLambda", endian + "f8"),
                     ("HubbleParam", endian + "f8"), ("flag_stellarage", endian + "i4"),
                     ("flag_metals", endian + "i4"),
                     ("npartTotalHighWord", endian + "u4", 6),
                     ("flag_entropy_instead_u", endian + "i4"),
                     ("pad", "V", HEADER_SIZE - 196)])


def looks_like_gadget(head):
    """True if the first bytes are a GADGET format 1 or 2 header record."""
    if len(head) < 4:
        return False
    for e in ("<", ">"):
        first = int(np.frombuffer(head[:4], dtype=e + "i4")[0])
        if first == HEADER_SIZE:
            return True
        if first == 8 and len(head) >= 8 and head[4:8] == b"HEAD":
            return True
    return False


class _Block:
    __slots__ = ("label", "offset", "size", "index")

    def __init__(self, label, offset, size, index):
        self.label, self.offset, self.size, self.index = label, offset, size, index


def _scan(path, fh, endian, fmt2, total):
    """All blocks as (label, payload offset, payload size), markers checked."""
    blocks, pos, i = [], 0, 0
    i4 = np.dtype(endian + "i4")

    def marker(at, what):
        fh.seek(at)
        b = fh.read(4)
        if len(b) < 4:
            raise ReaderError(path, f"file ends inside the record markers at byte {at} "
                                    f"(truncated; file is {total} bytes)", field=what)
        return int(np.frombuffer(b, dtype=i4)[0])

    while pos < total:
        label = None
        if fmt2:
            what = f"block {i} label"
            n = marker(pos, what)
            if n != 8:
                raise ReaderError(path, f"label record of size {n}, expected 8 "
                                        "(format 2; corrupt or truncated)", field=what)
            fh.seek(pos + 4)
            raw = fh.read(8)
            if len(raw) < 8:
                raise ReaderError(path, "file ends inside a block label (truncated)",
                                  field=what)
            label = raw[:4].decode("ascii", "replace").strip()
            if marker(pos + 12, what) != 8:
                raise ReaderError(path, "end marker of label record is not 8 "
                                        "(mismatched record markers)", field=what)
            pos += 16
        what = label or f"block {i}"
        n = marker(pos, what)
        if n < 0 or pos + 8 + n > total:
            raise ReaderError(path, f"record of {n} bytes at byte {pos} does not fit in the "
                                    f"file ({total} bytes): truncated or corrupt marker",
                              field=what)
        end = marker(pos + 4 + n, what)
        if end != n:
            raise ReaderError(path, f"record markers differ: {n} before, {end} after the "
                                    "block (mismatched block sizes)", field=what)
        blocks.append(_Block(label, pos + 4, n, i))
        pos += 8 + n
        i += 1
    return blocks


def _read_array(path, fh, block, dtype, count, what):
    fh.seek(block.offset)
    with wrap_errors(path, field=what, what="read block"):
        a = np.fromfile(fh, dtype=dtype, count=count)
    if a.size != count:
        raise ReaderError(path, f"expected {count} values, read {a.size} (truncated)",
                          field=what)
    return a


def _h_and_density(path, pos, mass, hsml, rho, hfact, hsml_convention, attrs):
    """(h, its name, density, its name) from the HSML and RHO blocks (either may be None).

    HSML's convention: forced, or told by RHO (:mod:`.hcheck`), else GADGET-2's full
    support. Without HSML, h = hfact (m/rho)^(1/3); without RHO, rho = m (hfact/h)^3."""
    for label, arr in (("HSML", hsml), ("RHO", rho)):
        if arr is not None:
            require_finite(path, label, arr)
            require_positive(path, label, arr)
    if hsml is not None:
        h, chosen, how = choose_convention(pos, mass, rho, hsml, "support_h",
                                           forced=hsml_convention)
        attrs["hsml_convention_in_file"] = chosen
        attrs["h_convention_check"] = how
        h_name = "HSML"
    elif rho is not None:
        h = hfact * (mass / rho.astype(np.float64)) ** (1.0 / 3.0)
        h_name = "h (from RHO)"
        attrs["h_from"] = f"hfact (m/rho)^(1/3), hfact={hfact}"
    else:
        raise ReaderError(path, "required block missing: no HSML and no RHO (an initial "
                                "conditions file?); nothing gives the smoothing length",
                          field="HSML")
    if rho is not None:
        return h, h_name, rho.astype(np.float64), "RHO"
    attrs["hfact"] = hfact
    return h, h_name, density_from_h(mass, h, hfact), "density (from HSML)"


@reader_entry
def read_gadget(path: StrPath, hsml_convention: Optional[str] = None, hfact: float = 1.2,
                fields: Optional[Collection[str]] = None,
                types: Union[int, str, Sequence[int]] = 0) -> Particles:
    """Read the gas particles of a GADGET format 1/2 binary snapshot (one file).

    ``hsml_convention``: None (default) lets the stored densities decide (see
    :mod:`.hcheck`), falling back to GADGET-2's full support; or force one."""
    path = check_file(path)
    if hsml_convention not in (None, "support_h", "support_2h"):
        raise ReaderError(path, f"hsml_convention must be 'support_h' or 'support_2h', got "
                                f"{hsml_convention!r}", field="hsml_convention")
    if types not in (0, "gas", (0,), [0]):
        raise ReaderError(path, "only gas (type 0) carries smoothing lengths in GADGET "
                                "files; other types are not read", field="types")
    total = file_size(path)
    with wrap_errors(path, field="file", what="open"):
        fh = open(path, "rb")
    with fh:
        head = fh.read(16)
        endian = fmt2 = None
        for e in ("<", ">"):
            if len(head) < 4:
                break
            first = int(np.frombuffer(head[:4], dtype=e + "i4")[0])
            if first == HEADER_SIZE:
                endian, fmt2 = e, False
                break
            if first == 8 and head[4:8] == b"HEAD":
                endian, fmt2 = e, True
                break
        if endian is None:
            raise ReaderError(path, f"wrong magic {head[:8]!r}: expected a GADGET header "
                                    "record (int32 256, or 8 + 'HEAD' for format 2, either "
                                    "byte order)", field="magic")
        blocks = _scan(path, fh, endian, fmt2, total)
        hb = blocks[0]
        if (fmt2 and hb.label != "HEAD") or hb.size < HEADER_SIZE:
            raise ReaderError(path, f"header block of {hb.size} bytes, expected "
                                    f"{HEADER_SIZE}", field="HEAD")
        fh.seek(hb.offset)
        hdr = np.frombuffer(fh.read(HEADER_SIZE), dtype=_header_dtype(endian))[0]
        npart = hdr["npart"].astype(np.int64)
        massarr = hdr["massarr"].astype(np.float64)
        if (npart < 0).any() or not np.isfinite(massarr).all() or (massarr < 0).any():
            raise ReaderError(path, f"implausible header: npart {npart.tolist()}, massarr "
                                    f"{massarr.tolist()}", field="HEAD")
        ntot = int(npart.sum())
        ngas = int(npart[0])
        if ngas == 0:
            raise ReaderError(path, f"particle type 0 (gas) is empty: npart = "
                                    f"{npart.tolist()}", field="HEAD/npart[0]")
        attrs = {"code": "GADGET", "format": f"gadget{2 if fmt2 else 1}",
                 "byte_order": "little" if endian == "<" else "big",
                 "time": float(hdr["time"]), "redshift": float(hdr["redshift"]),
                 "BoxSize": float(hdr["BoxSize"]), "Omega0": float(hdr["Omega0"]),
                 "OmegaLambda": float(hdr["OmegaLambda"]),
                 "HubbleParam": float(hdr["HubbleParam"]),
                 "npart": npart.tolist(), "massarr": massarr.tolist(),
                 "num_files": int(hdr["num_files"]),
                 "flag_cooling": int(hdr["flag_cooling"]),
                 "h_convention": "support_2h"}
        if attrs["Omega0"] > 0 or attrs["redshift"] != 0:
            attrs["scale_factor"] = attrs["time"]
        entropy = int(hdr["flag_entropy_instead_u"]) != 0

        rest = blocks[1:]
        if fmt2:
            by_label = {}
            for b in rest:
                by_label.setdefault(b.label, b)
        else:
            by_label = {}
            order = ["POS", "VEL", "ID"]
            nmass = int(sum(npart[t] for t in range(6) if massarr[t] == 0 and npart[t] > 0))
            if nmass > 0:
                order.append("MASS")
            gas_order = ["U", "RHO"] + (["NE", "NH"] if attrs["flag_cooling"] else []) \
                + ["HSML"]
            k = 0
            for b in rest:
                if k < len(order):
                    by_label[order[k]] = b
                elif k - len(order) < len(gas_order):
                    by_label[gas_order[k - len(order)]] = b
                else:
                    by_label[f"block_{b.index}"] = b
                k += 1

        if "POS" not in by_label:
            raise ReaderError(path, "required block missing (positions)", field="POS")
        pb = by_label["POS"]
        if pb.size not in (12 * ntot, 24 * ntot):
            raise ReaderError(path, f"block of {pb.size} bytes, expected 3 x {ntot} "
                                    "float32 or float64 (mismatched block size)", field="POS")
        prec = pb.size // (3 * ntot)
        fdt = np.dtype(endian + ("f4" if prec == 4 else "f8"))
        # float64 once, here: the density check and Particles then share this array
        pos = _read_array(path, fh, pb, fdt, 3 * ntot, "POS").reshape(ntot, 3)[:ngas] \
            .astype(np.float64)

        def gas_block(label, ncomp=1, required=False):
            b = by_label.get(label)
            if b is None:
                if required:
                    raise ReaderError(path, "required block missing", field=label)
                return None
            for p in sorted({prec, 4, 8}, key=lambda x: x != prec):
                for nrows in (ngas, ntot, ngas + int(npart[4])):
                    if b.size == p * ncomp * nrows:
                        dt = np.dtype(endian + ("f4" if p == 4 else "f8"))
                        a = _read_array(path, fh, b, dt, ncomp * nrows, label)
                        a = a.reshape(nrows, ncomp)[:ngas]
                        return a[:, 0] if ncomp == 1 else a
            if required:
                raise ReaderError(path, f"block of {b.size} bytes matches no particle count "
                                        f"(gas {ngas}, all {ntot}; mismatched block size)",
                                  field=label)
            return None

        # masses
        if massarr[0] > 0:
            mass = np.full(ngas, massarr[0])
            mass_name = "HEAD/massarr[0]"
        else:
            b = by_label.get("MASS")
            if b is None:
                raise ReaderError(path, "required block missing: massarr[0] is 0, so gas "
                                        "masses must be in a MASS block", field="MASS")
            nmass = int(sum(npart[t] for t in range(6) if massarr[t] == 0 and npart[t] > 0))
            if b.size not in (4 * nmass, 8 * nmass):
                raise ReaderError(path, f"block of {b.size} bytes, expected {nmass} masses "
                                        "(types with massarr = 0; mismatched block size)",
                                  field="MASS")
            dt = np.dtype(endian + ("f4" if b.size == 4 * nmass else "f8"))
            mass = _read_array(path, fh, b, dt, nmass, "MASS")[:ngas].astype(np.float64)
            mass_name = "MASS"

        hsml = gas_block("HSML")
        rho = gas_block("RHO")
        h, h_name, density, d_name = _h_and_density(path, pos, mass, hsml, rho, hfact,
                                                    hsml_convention, attrs)

        out, names = {}, {}
        want = None if fields is None else set(fields)
        vel = gas_block("VEL", 3) if (want is None or "vxyz" in want or "VEL" in want) \
            else None
        if vel is not None:
            vector_to_fields("v", vel, out, magnitude="speed")
            names.update({k: "VEL" for k in ("vx", "vy", "vz", "speed")})
        for label in list(by_label):
            if label in ("HEAD", "POS", "VEL", "ID", "MASS", "RHO", "HSML"):
                continue
            name = _GAS_LABEL_NAMES.get(label, label.lower())
            if label == "U" and entropy:
                name = "entropy"
            if want is not None and name not in want and label not in want:
                continue
            a = gas_block(label, 1)
            if a is None:
                a3 = gas_block(label, 3)
                if a3 is not None:
                    vector_to_fields(name + "_", a3, out)
                    names.update({f"{name}_{c}": label for c in ("x", "y", "z", "_magnitude")})
                continue
            out[name] = a
            names[name] = label
    return make_particles(path, pos, h, mass, density, out, attrs,
                          names={"positions": "POS", "smoothing_length": h_name,
                                 "mass": mass_name, "density": d_name, **names})


read = read_gadget


def write_gadget(path: StrPath, positions: ArrayLike, velocities: ArrayLike, ids: ArrayLike,
                 masses: Optional[ArrayLike] = None, mass_table: Optional[ArrayLike] = None,
                 u: Optional[ArrayLike] = None, rho: Optional[ArrayLike] = None,
                 hsml: Optional[ArrayLike] = None, fmt: int = 2, endian: str = "<",
                 double: bool = False, npart: Optional[ArrayLike] = None,
                 time: float = 0.0, redshift: float = 0.0, boxsize: float = 0.0,
                 extra_blocks: Iterable[Tuple[str, Optional[ArrayLike]]] = ()) -> str:
    """Write a GADGET format 1/2 snapshot (gas only unless ``npart`` says otherwise).

    A small writer for tests and for users converting data; blocks POS VEL ID [MASS] U RHO
    HSML in GADGET-2's order; ``hsml`` is written as given (GADGET-2: full support).
    """
    positions = np.asarray(positions)
    n = len(positions)
    npart = np.array(npart if npart is not None else [n, 0, 0, 0, 0, 0], dtype=np.int64)
    mt = np.zeros(6) if mass_table is None else np.asarray(mass_table, dtype=np.float64)
    fdt = np.dtype(endian + ("f8" if double else "f4"))
    hdr = np.zeros(1, dtype=_header_dtype(endian))
    hdr["npart"] = npart
    hdr["massarr"] = mt
    hdr["time"], hdr["redshift"], hdr["BoxSize"] = time, redshift, boxsize
    hdr["npartTotal"] = npart
    hdr["num_files"] = 1
    i4 = np.dtype(endian + "i4")

    def record(fh, label, payload):
        if fmt == 2:
            fh.write(np.array([8], i4).tobytes() + label.ljust(4).encode()
                     + np.array([len(payload) + 8, 8], i4).tobytes())
        m = np.array([len(payload)], i4).tobytes()
        fh.write(m + payload + m)

    with open(path, "wb") as fh:
        record(fh, "HEAD", hdr.tobytes())
        record(fh, "POS", positions.astype(fdt).tobytes())
        record(fh, "VEL", np.asarray(velocities).astype(fdt).tobytes())
        record(fh, "ID", np.asarray(ids).astype(endian + "u4").tobytes())
        if masses is not None:
            record(fh, "MASS", np.asarray(masses).astype(fdt).tobytes())
        for label, arr in (("U", u), ("RHO", rho), ("HSML", hsml), *extra_blocks):
            if arr is not None:
                record(fh, label, np.asarray(arr).astype(fdt).tobytes())
    return str(path)
