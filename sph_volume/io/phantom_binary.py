"""Phantom native binary dumps (``disc_00000``: Phantom's default output, also sphNG's
"tagged" format, Phantom >= 2016).

File layout (Fortran unformatted sequential records, each ``<int32 n> n bytes <int32 n>``;
both markers are checked; byte order from the first marker, so little- and big-endian
files both read)::

    record 1   int1=60769 (int*4), r1=60878.0 (default real), int2=60878 (int*4),
               iversion (default int), int3=690706 (int*4)
                 -> the record length and r1 give the default real (4 or 8 bytes)
                    and the default integer size (4 or 8)
    record 2   fileid, 100 characters: "FT:Phantom:..." (F full / S small dump,
               T = tagged; untagged files are refused)
    header     for each of the 8 data types (default int, int*1, int*2, int*4, int*8,
               default real, real*4, real*8):
                 <nvars>  [<nvars 16-character tags>  <nvars values>]   (if nvars > 0)
               array values repeat their tag (npartoftype, massoftype: one per type)
    record     nblockarrays = narraylengths * nblocks   (nblocks = header "nblocks",
               one per MPI rank; narraylengths = 2: hydro + sinks, 4 with MHD)
    per MPI block:
       narraylengths records  <int*8 n> <8 x int: arrays of each data type>
       then for each array length, for each data type, for each array:
                              <16-character tag> <n values>

Array length 1 holds the SPH particles (``itype`` int*1, ``x y z`` default real,
``vx vy vz u``, ``h`` as real*4, ``alpha``, ``divv``, ``iorig``, ...), array length 2 the
sink particles (counted in ``attributes["n_sinks"]``; ``types="sinks"`` reads them:
:mod:`sph_volume.io.phantom_sinks`), array length 4 the MHD
arrays (``Bx By Bz psi divB ...``, per particle). The header holds ``hfact``,
``massoftype`` (one per type), ``npartoftype``, ``time``, ``gamma``, ``udist``,
``umass``, ``utime``, ``umagfd``, ...

Conversions are Phantom's, shared with the HDF5 reader
(:func:`sph_volume.io.phantom_hdf5.build_phantom_particles`): h as stored (support 2h),
mass ``massoftype[itype-1]`` (divided by 2^(apr_level-1) with adaptive resolution),
rho = m (hfact/h)^3, dead (h = 0) and accreted (h < 0) particles dropped and counted,
gas (type 1) by default. ``vx vy vz`` also give ``speed``, ``Bx By Bz`` give
``B_magnitude``; ``iorig`` (particle ids) is read only when asked for in ``fields``.

Errors name the file and the field: ``magic``, ``fileid``, ``header (real*8 block)``,
``nblockarrays``, ``block 1 header``, ``block 1 array 'vx'``, the tag of a truncated
array, ``x``/``y``/``z``/``h`` when missing, ``massoftype``, ``hfact``.
:func:`write_phantom_binary` writes this layout (tests, fuzzing, data exchange).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Collection, Iterable, Mapping, Optional, TypeVar

import numpy as np

from ..errors import ReaderError
from ._common import StrPath, check_file, file_size, reader_entry, wrap_errors
from .phantom_hdf5 import (PhantomTypes, build_phantom_particles, checked_hfact,
                           header_attributes)
from .phantom_sinks import build_sink_particles, wants_sinks

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..particles import Particles

_Path = TypeVar("_Path", bound=StrPath)   # write_phantom_binary returns the path it was given

INT1, INT2, INT3 = 60769, 60878, 690706   # Phantom's magic numbers (int1, int2, int1o)
INT1_OLD, INT2_OLD = 690706, 780806       # accepted by Phantom in place of int1 / int2
LENTAG = 16
TYPE_NAMES = ("integer", "int*1", "int*2", "int*4", "int*8", "real", "real*4", "real*8")
_LABELS = {"xyz": "x, y, z", "h": "h", "itype": "itype", "massoftype": "massoftype",
           "hfact": "hfact", "apr_level": "apr_level"}
_SKIP_BY_DEFAULT = ("iorig",)
#: Phantom's xyzmh_ptmass_label (part.F90), the tags of the sink block's columns
SINK_TAGS = ("x", "y", "z", "m", "h", "hsoft", "maccreted", "spinx", "spiny", "spinz",
             "tlast")


def _dtypes(endian, isize, rsize):
    return [np.dtype(f"{endian}i{isize}"), np.dtype("i1"), np.dtype(f"{endian}i2"),
            np.dtype(f"{endian}i4"), np.dtype(f"{endian}i8"), np.dtype(f"{endian}f{rsize}"),
            np.dtype(f"{endian}f4"), np.dtype(f"{endian}f8")]


def looks_like_phantom(head):
    """True if the first bytes are Phantom's magic record (either byte order)."""
    if len(head) < 8:
        return False
    for e in ("<", ">"):
        m, i1 = np.frombuffer(head[:8], dtype=e + "i4")
        if m in (20, 24, 28) and i1 in (INT1, INT1_OLD):
            return True
    return False


class _Records:
    """Sequential Fortran records of one open file, markers checked."""

    def __init__(self, path, fh, total, endian):
        self.path, self.fh, self.total = path, fh, total
        self.endian = endian
        self.i4 = np.dtype(endian + "i4")
        self.pos = 0

    def _marker(self, at, what):
        self.fh.seek(at)
        b = self.fh.read(4)
        if len(b) < 4:
            raise ReaderError(self.path, f"file ends inside a record marker at byte {at} "
                                         f"(truncated; file is {self.total} bytes)",
                              field=what)
        return int(np.frombuffer(b, dtype=self.i4)[0])

    def skip(self, what, size=None):
        """(payload offset, payload size) of the next record; checks both markers."""
        at = self.pos
        if at >= self.total:
            raise ReaderError(self.path, f"file ends at byte {at} where a record was "
                                         "expected (truncated)", field=what)
        n = self._marker(at, what)
        if n < 0:
            raise ReaderError(self.path, f"bad record marker {n} at byte {at} (negative: "
                                         "corrupt, or a record over 2 GiB split into "
                                         "gfortran subrecords, which is not supported)",
                              field=what)
        if at + 8 + n > self.total:
            raise ReaderError(self.path, f"record of {n} bytes at byte {at} does not fit in "
                                         f"the file ({self.total} bytes): truncated or bad "
                                         "record marker", field=what)
        end = self._marker(at + 4 + n, what)
        if end != n:
            raise ReaderError(self.path, f"bad record marker: {n} before and {end} after "
                                         f"the record at byte {at} (corrupt)", field=what)
        if size is not None and n != size:
            raise ReaderError(self.path, f"record of {n} bytes, expected {size}",
                              field=what)
        self.pos = at + 8 + n
        return at + 4, n

    def read(self, what, size=None):
        off, n = self.skip(what, size)
        self.fh.seek(off)
        return self.fh.read(n)


def _magic(path, head):
    """(endian, default int size, default real size, iversion) from the first record."""
    if len(head) < 8:
        raise ReaderError(path, f"file too short ({len(head)} bytes) for Phantom's magic "
                                "record", field="magic")
    for e in ("<", ">"):
        m = int(np.frombuffer(head[:4], dtype=e + "i4")[0])
        if m not in (20, 24, 28) or len(head) < m + 8:
            continue
        rec = head[4:4 + m]
        i1 = int(np.frombuffer(rec[:4], dtype=e + "i4")[0])
        if i1 not in (INT1, INT1_OLD):
            continue
        for rsize, isize in ((4, 4), (8, 4), (4, 8), (8, 8)):
            if 12 + rsize + isize != m:
                continue
            r1 = float(np.frombuffer(rec[4:4 + rsize], dtype=f"{e}f{rsize}")[0])
            i2 = int(np.frombuffer(rec[4 + rsize:8 + rsize], dtype=e + "i4")[0])
            iv = int(np.frombuffer(rec[8 + rsize:8 + rsize + isize],
                                   dtype=f"{e}i{isize}")[0])
            i3 = int(np.frombuffer(rec[8 + rsize + isize:m], dtype=e + "i4")[0])
            if i2 in (INT2, INT2_OLD) and r1 == float(i2) and i3 == INT3:
                return e, isize, rsize, (0 if iv == INT3 else iv)
        raise ReaderError(path, "magic record found but the default real/integer sizes do "
                                f"not check out (record of {m} bytes: expected r1 = 60878.0 "
                                "and int3 = 690706; corrupt?)", field="magic")
    raise ReaderError(path, f"wrong magic {head[:8]!r}: expected a Fortran record of 20, 24 "
                            "or 28 bytes starting with 60769 (Phantom's native dump format)",
                      field="magic")


def _read_header(path, rec, dtypes):
    """{tag: [(datatype index, values)]}, in file order."""
    header = {}
    for k, dt in enumerate(dtypes):
        what = f"header ({TYPE_NAMES[k]} block)"
        raw = rec.read(what + " count")
        if len(raw) not in (4, 8):
            raise ReaderError(path, f"count record of {len(raw)} bytes, expected 4 or 8",
                              field=what)
        nvars = int(np.frombuffer(raw, dtype=f"{rec.endian}i{len(raw)}")[0])
        if nvars <= 0:
            continue
        if nvars > rec.total:
            raise ReaderError(path, f"claims {nvars} values, more than the file can hold "
                                    "(corrupt)", field=what)
        tags = rec.read(what + " tags", LENTAG * nvars)
        vals = np.frombuffer(rec.read(what + " values", dt.itemsize * nvars), dtype=dt)
        for j in range(nvars):
            tag = tags[j * LENTAG:(j + 1) * LENTAG].decode("ascii", "replace").strip()
            header.setdefault(tag, [])
            if not header[tag] or header[tag][-1][0] != k:
                header[tag].append((k, []))
            header[tag][-1][1].append(vals[j].item())
    return header


def _header_array(header, tag):
    """The values of ``tag`` from the first data-type block that has it (None if none)."""
    if tag not in header:
        return None
    return np.asarray(header[tag][0][1])


def _header_value(header, tag):
    v = _header_array(header, tag)
    return None if v is None or v.size == 0 else v[0].item()


@reader_entry
def read_phantom_binary(path: StrPath, types: PhantomTypes = 1,
                        fields: Optional[Collection[str]] = None,
                        drop_dead: bool = True) -> Particles:
    """Read a Phantom native binary dump into Particles.

    ``types``: Phantom particle types (1 = gas, the default; a name such as ``"dust"``, a
    list, or ``"all"``); ``fields``: which arrays to read as fields, by their tags (None:
    all but ``iorig``); ``drop_dead``: drop particles with h <= 0 (accreted or dead).
    """
    path = check_file(path)
    total = file_size(path)
    with wrap_errors(path, field="file", what="open"):
        fh = open(path, "rb")
    with fh:
        head = fh.read(36)
        endian, isize, rsize, iversion = _magic(path, head)
        rec = _Records(path, fh, total, endian)
        rec.skip("magic")
        fileid = rec.read("fileid").decode("ascii", "replace").rstrip()
        if len(fileid) < 2 or fileid[1] not in "Tt":
            raise ReaderError(path, f"untagged dump (file id {fileid[:40]!r}): only the "
                                    "tagged format (second letter 'T', Phantom >= 2016) is "
                                    "read", field="fileid")
        dtypes = _dtypes(endian, isize, rsize)
        header = _read_header(path, rec, dtypes)
        arrays, sinks, n_sinks, nblocks = _scan_blocks(path, rec, header, dtypes)
        extra = {"fileident": fileid, "iversion": iversion, "endian": endian,
                 "real_bytes": rsize, "int_bytes": isize, "n_sinks": n_sinks,
                 "nblocks": nblocks, "small_dump": fileid[:1] in "Ss"}
        if wants_sinks(path, types):
            return _build_sinks(path, fh, header, sinks, dtypes, fields, extra)
        return _build(path, fh, header, arrays, dtypes, types, fields, drop_dead, extra)


def _scan_blocks(path, rec, header, dtypes):
    """Per-particle arrays {tag: [(datatype, offset, count) per MPI block]}, sink arrays
    {tag: [(datatype, offset, count) per block that has sinks]}, sink count, MPI blocks."""
    raw = rec.read("nblockarrays")
    if len(raw) not in (4, 8):
        raise ReaderError(path, f"record of {len(raw)} bytes, expected one integer",
                          field="nblockarrays")
    nblockarrays = int(np.frombuffer(raw, dtype=f"{rec.endian}i{len(raw)}")[0])
    nblocks = _header_value(header, "nblocks")
    nblocks = 1 if nblocks is None else int(nblocks)
    if nblocks < 1 or nblockarrays < 1 or nblockarrays % nblocks:
        raise ReaderError(path, f"{nblockarrays} array blocks for {nblocks} MPI blocks "
                                "(header nblocks): expected a positive multiple",
                          field="nblockarrays")
    narraylengths = nblockarrays // nblocks
    if narraylengths > 4:
        raise ReaderError(path, f"{narraylengths} array lengths per block, expected 1 to 4",
                          field="nblockarrays")
    isize = dtypes[0].itemsize
    bh = np.dtype([("n", rec.endian + "i8"), ("nums", f"{rec.endian}i{isize}", 8)])
    arrays, sinks, n_sinks = {}, {}, 0
    for b in range(nblocks):
        heads = []
        for j in range(narraylengths):
            what = f"block {b + 1} header {j + 1}"
            h = np.frombuffer(rec.read(what, bh.itemsize), dtype=bh)[0]
            n, nums = int(h["n"]), [int(x) for x in h["nums"]]
            if n < 0 or min(nums) < 0:
                raise ReaderError(path, f"negative length {n} or array counts {nums}",
                                  field=what)
            heads.append((n, nums))
        n_hydro = heads[0][0]
        seen = {}
        for j, (n, nums) in enumerate(heads):
            for k, count in enumerate(nums):
                dt = dtypes[k]
                for _ in range(count):
                    what = f"block {b + 1} tag"
                    tag = rec.read(what, LENTAG).decode("ascii", "replace").strip()
                    off, size = rec.skip(tag or "(blank tag)")
                    if size != n * dt.itemsize:
                        raise ReaderError(path, f"array record of {size} bytes, expected "
                                                f"{n} x {dt.itemsize} ({TYPE_NAMES[k]}) "
                                                "(corrupt or truncated)",
                                          field=f"block {b + 1} array {tag!r}")
                    if j == 1:  # sink particles: x y z m h hsoft ... and vx vy vz
                        if n:
                            sinks.setdefault(tag, []).append((k, off, n))
                        continue
                    if n != n_hydro:
                        continue  # not one value per particle
                    seen[tag] = seen.get(tag, 0) + 1
                    name = tag if seen[tag] == 1 else f"{tag}_{seen[tag]}"
                    arrays.setdefault(name, {})[b] = (k, off, n)
            if j == 1:
                n_sinks += n
    # keep the arrays every MPI block has
    full = {name: [per[b] for b in range(nblocks)] for name, per in arrays.items()
            if len(per) == nblocks}
    return full, sinks, n_sinks, nblocks


def _load_array(path, fh, dtypes, name, pieces):
    """One array from its (datatype, offset, count) pieces, concatenated."""
    parts = []
    for k, off, n in pieces:
        fh.seek(off)
        with wrap_errors(path, field=name, what="read array"):
            a = np.fromfile(fh, dtype=dtypes[k], count=n)
        if a.size != n:
            raise ReaderError(path, f"expected {n} values, read {a.size} (truncated)",
                              field=name)
        parts.append(a)
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


def _build_sinks(path, fh, header, sinks, dtypes, fields, extra):
    """``types="sinks"``: the sink block (Phantom's xyzmh_ptmass, vxyz_ptmass)."""
    columns = {tag: _load_array(path, fh, dtypes, f"sink {tag}", pieces)
               for tag, pieces in sinks.items() if tag}

    def header_value(tag):
        return _header_value(header, tag)

    hfact = checked_hfact(path, header_value("hfact"), "hfact")
    attrs = {**header_attributes(header_value, hfact), **extra}
    return build_sink_particles(path, fmt="phantom_binary", columns=columns, hfact=hfact,
                                label="sink", attrs=attrs,
                                fields=None if fields is None else set(fields))


def _build(path, fh, header, arrays, dtypes, types, fields, drop_dead, extra):
    for c in ("x", "y", "z", "h"):
        if c not in arrays:
            raise ReaderError(path, "required array missing (no per-particle array with "
                                    "this tag in the first array block)", field=c)

    def load(name):
        return _load_array(path, fh, dtypes, name, arrays[name])

    xyz = np.column_stack([load(c).astype(np.float64) for c in ("x", "y", "z")])
    if len(xyz) == 0:
        raise ReaderError(path, "no particles in the file", field="x")
    h = load("h").astype(np.float64)
    itype = load("itype") if "itype" in arrays else None
    if itype is not None and itype.dtype.kind not in "iu":
        raise ReaderError(path, f"expected integers, got {itype.dtype}", field="itype")
    apr = load("apr_level") if "apr_level" in arrays else None
    skip = {"x", "y", "z", "h", "itype"}
    want = None if fields is None else set(fields)

    def load_fields(keep):
        out, names = {}, {}
        for name in arrays:
            if name in skip or (want is None and name in _SKIP_BY_DEFAULT) \
                    or (want is not None and name not in want):
                continue
            out[name] = load(name)[keep]
            names[name] = name
        for p, mag in (("v", "speed"), ("B", "B_magnitude")):
            comps = [p + c for c in "xyz"]
            if all(c in out for c in comps) and mag not in out:
                out[mag] = np.sqrt(sum(out[c].astype(np.float64) ** 2 for c in comps))
                names[mag] = f"|{', '.join(comps)}|"
        return out, names

    def header_value(tag):
        return _header_value(header, tag)

    return build_phantom_particles(
        path, fmt="phantom_binary", xyz=xyz, h=h, itype=itype,
        hfact=header_value("hfact"), massoftype=_header_array(header, "massoftype"),
        npartoftype=_header_array(header, "npartoftype"), header_value=header_value,
        types=types, drop_dead=drop_dead, apr_level=apr, load_fields=load_fields,
        labels=_LABELS, extra_attrs=extra)


# -- writer -----------------------------------------------------------------------------------

def write_phantom_binary(path: _Path, xyz: ArrayLike, h: ArrayLike, *, massoftype: ArrayLike,
                         hfact: float = 1.2, itype: Optional[ArrayLike] = None,
                         vxyz: Optional[ArrayLike] = None, u: Optional[ArrayLike] = None,
                         fields: Optional[Mapping[str, ArrayLike]] = None,
                         bxyz: Optional[ArrayLike] = None, sinks: Optional[ArrayLike] = None,
                         time: float = 0.0, gamma: float = 5 / 3,
                         units: Iterable[float] = (1.0, 1.0, 1.0, 1.0), double: bool = True,
                         endian: str = "<", nblocks: int = 1, maxtypes: int = 8,
                         fileid: str = "FT:Phantom:2024.0.0:sph_volume writer",
                         iorig: bool = True, int1_fields: Optional[Mapping[str, ArrayLike]] = None,
                         sink_vxyz: Optional[ArrayLike] = None) -> _Path:
    """Write a full dump in Phantom's tagged native layout (as write_fulldump does).

    ``massoftype`` (maxtypes,) or a number (gas mass); ``itype`` (N,) 1-based types (written
    as int*1, as Phantom does when more than gas is present); ``vxyz`` (N, 3), ``u`` (N,);
    ``fields`` {tag: (N,) array} written as default reals, ``int1_fields`` as int*1
    (``apr_level``); ``bxyz`` (N, 3): an MHD block
    (array length 4); ``sinks`` (M, k) columns of Phantom's xyzmh_ptmass (x y z m h hsoft
    maccreted ..., k >= 4) and ``sink_vxyz`` (M, 3): the sink block; ``double``: default real of
    8 bytes (else 4, a single-precision build); ``nblocks``: split the particles into that
    many MPI blocks; ``units`` udist, umass, utime, umagfd. h is written as real*4.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    n = len(xyz)
    e = endian
    rdt = np.dtype(f"{e}f8" if double else f"{e}f4")
    i4, i8, f4, f8 = (np.dtype(e + c) for c in ("i4", "i8", "f4", "f8"))
    mt = np.zeros(maxtypes)
    mt[:np.size(massoftype)] = np.ravel(massoftype)
    it = np.ones(n, np.int8) if itype is None else np.asarray(itype, np.int8)
    npt = np.bincount(it, minlength=maxtypes + 1)[1:maxtypes + 1]
    write_itype = bool(itype is not None and np.any(npt[1:] > 0))
    nptmass = 0 if sinks is None else len(sinks)
    mhd = bxyz is not None
    narraylengths = 4 if mhd else 2

    out = bytearray()

    def record(*payloads):
        data = b"".join(payloads)
        out.extend(np.array([len(data)], i4).tobytes())
        out.extend(data)
        out.extend(np.array([len(data)], i4).tobytes())

    def tag(t):
        return t.encode("ascii")[:LENTAG].ljust(LENTAG)

    record(np.array([INT1], i4).tobytes(), np.array([INT2], rdt).tobytes(),
           np.array([INT2], i4).tobytes(), np.array([1], i4).tobytes(),
           np.array([INT3], i4).tobytes())
    record(fileid.encode("ascii")[:100].ljust(100))
    ints = [("nparttot", n), ("ntypes", maxtypes)] + [("npartoftype", int(c)) for c in npt] \
        + [("nblocks", nblocks), ("nptmass", nptmass), ("ndustlarge", 0), ("ndustsmall", 0),
           ("idust", 7), ("idtmax_n", 1), ("idtmax_frac", 0), ("idumpfile", 0),
           ("majorv", 2024), ("minorv", 0), ("microv", 0)]
    int8s = [("nparttot", n), ("ntypes", maxtypes)] + [("npartoftype", int(c)) for c in npt]
    int4s = [("iexternalforce", 0), ("ieos", 2)]
    reals = [("time", time), ("dtmax", 0.1), ("gamma", gamma), ("rhozero", 1.0),
             ("hfact", hfact), ("tolh", 1e-4), ("C_cour", 0.3), ("C_force", 0.25),
             ("alpha", 1.0), ("alphau", 1.0), ("alphaB", 1.0)] \
        + [("massoftype", float(m)) for m in mt] + [("Bextx", 0.0), ("Bexty", 0.0),
                                                    ("Bextz", 0.0), ("dum", 0.0)]
    real8s = list(zip(("udist", "umass", "utime", "umagfd"), units))
    blocks = [(i4, ints), (np.dtype("i1"), []), (np.dtype(e + "i2"), []), (i4, int4s),
              (i8, int8s), (rdt, reals), (f4, []), (f8, real8s)]
    for dt, items in blocks:
        record(np.array([len(items)], i4).tobytes())
        if items:
            record(b"".join(tag(t) for t, _ in items))
            record(np.array([v for _, v in items], dt).tobytes())
    record(np.array([narraylengths * nblocks], i4).tobytes())

    bounds = np.linspace(0, n, nblocks + 1).astype(int)
    for b in range(nblocks):
        sl = slice(bounds[b], bounds[b + 1])
        m = bounds[b + 1] - bounds[b]
        # arrays of the hydro block, by data type (the order write_fulldump uses)
        hydro = {k: [] for k in range(8)}
        if write_itype:
            hydro[1].append(("itype", it[sl]))
        for t, arr in (int1_fields or {}).items():
            hydro[1].append((t, np.asarray(arr)[sl]))
        if iorig:
            hydro[4].append(("iorig", np.arange(bounds[b], bounds[b + 1]) + 1))
        hydro[5] += [("x", xyz[sl, 0]), ("y", xyz[sl, 1]), ("z", xyz[sl, 2])]
        if vxyz is not None:
            v = np.asarray(vxyz, np.float64)
            hydro[5] += [("vx", v[sl, 0]), ("vy", v[sl, 1]), ("vz", v[sl, 2])]
        if u is not None:
            hydro[5].append(("u", np.asarray(u, np.float64)[sl]))
        for t, arr in (fields or {}).items():
            hydro[5].append((t, np.asarray(arr, np.float64)[sl]))
        hydro[6].append(("h", h[sl]))
        lists = [(m, hydro)]
        sink = {k: [] for k in range(8)}
        ns = nptmass if b == 0 else 0
        if ns:
            s = np.asarray(sinks, np.float64)
            sink[5] += [(t, s[:, j]) for j, t in enumerate(SINK_TAGS[:s.shape[1]])]
            if sink_vxyz is not None:
                sv = np.asarray(sink_vxyz, np.float64)
                sink[5] += [(t, sv[:, j]) for j, t in enumerate(("vx", "vy", "vz"))]
        lists.append((ns, sink))
        if mhd:
            lists.append((0, {k: [] for k in range(8)}))
            bb = np.asarray(bxyz, np.float64)
            mag = {k: [] for k in range(8)}
            mag[6] += [("Bx", bb[sl, 0]), ("By", bb[sl, 1]), ("Bz", bb[sl, 2])]
            lists.append((m, mag))
        dts = [i4, np.dtype("i1"), np.dtype(e + "i2"), i4, i8, rdt, f4, f8]
        for length, arrs in lists:
            record(np.array([length], i8).tobytes(),
                   np.array([len(arrs[k]) for k in range(8)], i4).tobytes())
        for length, arrs in lists:
            for k in range(8):
                for t, arr in arrs[k]:
                    record(tag(t))
                    record(np.asarray(arr).astype(dts[k]).tobytes())
    with open(path, "wb") as fh:
        fh.write(bytes(out))
    return path


read = read_phantom_binary
