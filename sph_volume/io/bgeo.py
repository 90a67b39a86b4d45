"""Houdini ``.bgeo`` point files as written by partio (SPlisHSPlasH's particle export).

The classic binary geometry format (version 5), big-endian, optionally gzip-compressed
(partio compresses by default)::

    "Bgeo" 'V' int32 version(5)
    int32 nPoints, nPrims, nPointGroups, nPrimGroups, nPointAttrib, nVertexAttrib,
          nPrimAttrib, nAttrib
    nPointAttrib x { int16 len, name, int16 size, int32 type, defaults }
        type 0 float (size floats), 1 int, 5 vector (size floats), 4 index (strings:
        int32 count, then count x {int16 len, chars}; default int32)
    nPoints x { float32 x, y, z, w; then each attribute's values }

Point attributes become fields: ``density`` -> the density, ``velocity`` (vector) -> vx,
vy, vz and speed, others under their names (``<name>_<i>`` for multi-component ones;
``id`` is skipped unless asked for in ``fields``). The file holds no smoothing length and
no mass: see :mod:`sph_volume.io.fluid` for ``particle_radius`` / ``rest_density`` /
k-nearest-neighbour estimation.
"""
from __future__ import annotations

import zlib
from typing import TYPE_CHECKING, Collection, Optional

import numpy as np

from ..errors import ReaderError
from ._common import reader_entry, GZIP_MAGIC, StrPath, check_file, add_array_fields, wrap_errors
from .fluid import DEFAULT_KNN, DEFAULT_REST_DENSITY, complete_fluid

if TYPE_CHECKING:
    from ..particles import Particles

_TRAILER = b"\x00\xff"   # partio's end of a geometry
_MAX_BYTES = 1 << 34  # refuse a decompressed size beyond 16 GiB (corrupt sizes)


_IN_CHUNK = 1 << 16    # compressed bytes read at a time (small: measured faster)
_OUT_CHUNK = 1 << 20   # at most this much output per zlib call (bounds a zip bomb's step)


def _gunzip(path, fh, first):
    """The decompressed bytes of a gzip file (all members), read in chunks: neither the
    whole compressed file nor a list of output chunks is held beside the output, which
    grows in place (one bytearray)."""
    out, d, pending = bytearray(), zlib.decompressobj(wbits=31), first
    while True:
        if not pending:
            pending = fh.read(_IN_CHUNK)
            if not pending:
                break
        out += d.decompress(pending, _OUT_CHUNK)
        pending = d.unconsumed_tail
        if len(out) > _MAX_BYTES:
            raise ReaderError(path, f"decompresses to more than {_MAX_BYTES} bytes "
                                    "(corrupt file?)", field="file")
        if d.eof:   # a member ends: another may follow (zero padding may too)
            pending = (d.unused_data or fh.read(_IN_CHUNK)).lstrip(b"\x00")
            if not pending:
                pending = fh.read().lstrip(b"\x00")
                if not pending:
                    return out
            d = zlib.decompressobj(wbits=31)
    raise ReaderError(path, f"gzip stream is corrupt or truncated: the file ends inside "
                            f"a compressed member (after {len(out)} decompressed bytes)",
                      field="file")


def _payload(path):
    with wrap_errors(path, field="file", what="read"), open(path, "rb") as fh:
        head = fh.read(_IN_CHUNK)
        if not head.startswith(GZIP_MAGIC):
            fh.seek(0)
            return fh.read()
        try:
            return _gunzip(path, fh, head)
        except zlib.error as exc:
            raise ReaderError(path, f"gzip stream is corrupt or truncated: {exc}",
                              field="file") from None


def parse_bgeo(path, data):
    """(positions (N,3) float32, {name: array (N,) or (N,k)}) from the bytes of a .bgeo."""
    if not data.startswith(b"BgeoV"):
        raise ReaderError(path, f"wrong magic {data[:5]!r}: expected b'BgeoV' (Houdini "
                                "binary geometry, possibly gzip-compressed)", field="magic")
    off = 5

    def take(fmt, count, what):
        nonlocal off
        dt = np.dtype(fmt)
        nbytes = dt.itemsize * count
        if off + nbytes > len(data):
            raise ReaderError(path, f"file ends at byte {len(data)} inside {what} "
                                    "(truncated)", field=what)
        a = np.frombuffer(data, dtype=dt, count=count, offset=off)
        off += nbytes
        return a

    version = int(take(">i4", 1, "header")[0])
    if version != 5:
        raise ReaderError(path, f"bgeo version {version}, expected 5 (partio / classic "
                                "Houdini bgeo)", field="header")
    (npoints, nprims, _, _, npattr, _, _, ndetail) = (int(v) for v in take(">i4", 8, "header"))
    if npoints <= 0:
        raise ReaderError(path, f"{npoints} points: expected at least one", field="nPoints")
    if npattr < 0 or npattr > 4096:
        raise ReaderError(path, f"implausible attribute count {npattr}", field="nPointAttrib")
    attrs = []
    for i in range(npattr):
        what = f"point attribute {i}"
        ln = int(take(">i2", 1, what)[0])
        if ln <= 0:
            raise ReaderError(path, f"attribute name of length {ln}", field=what)
        name = bytes(take("S1", ln, what)).decode("ascii", "replace")
        size = int(take(">i2", 1, name)[0])
        htype = int(take(">i4", 1, name)[0])
        if size <= 0 or size > 64:
            raise ReaderError(path, f"implausible component count {size}", field=name)
        if htype in (0, 5):
            take(">f4", size, name)
            kind = ">f4"
        elif htype == 1:
            take(">i4", size, name)
            kind = ">i4"
        elif htype == 4:
            nstr = int(take(">i4", 1, name)[0])
            if nstr < 0 or nstr > 1 << 20:
                raise ReaderError(path, f"implausible string count {nstr}", field=name)
            for _ in range(nstr):
                sl = int(take(">i2", 1, name)[0])
                if sl < 0:
                    raise ReaderError(path, "negative string length", field=name)
                take("S1", sl, name)
            take(">i4", size, name)
            kind = ">i4"
        else:
            raise ReaderError(path, f"unsupported attribute type {htype} (expected 0 float, "
                                    "1 int, 4 index, 5 vector)", field=name)
        attrs.append((name, size, kind))
    rec = [("P", ">f4", 4)] + [(f"a{i}", k, s) if s > 1 else (f"a{i}", k)
                               for i, (_, s, k) in enumerate(attrs)]
    dt = np.dtype(rec)
    if npoints * dt.itemsize > len(data) - off:
        raise ReaderError(path, f"{npoints} points of {dt.itemsize} bytes need "
                                f"{npoints * dt.itemsize} bytes, the file has "
                                f"{len(data) - off} left (truncated or corrupt count)",
                          field="points")
    pts = np.frombuffer(data, dtype=dt, count=npoints, offset=off)
    rest = data[off + npoints * dt.itemsize:]
    if nprims == 0 and ndetail == 0 and rest != _TRAILER:
        # partio ends a point file with the trailer right after the points: anything else
        # is a point count that disagrees with the data
        extra = len(rest) - len(_TRAILER)
        raise ReaderError(path, f"{len(rest)} bytes follow the {npoints} points, expected "
                                f"the 2-byte end marker 00 ff ({extra / dt.itemsize:+.3g} "
                                "points' worth: wrong point count or corrupt file)",
                          field="nPoints")
    out = {}
    for i, (name, size, _) in enumerate(attrs):
        a = pts[f"a{i}"]
        out[name] = a.reshape(npoints, size) if size > 1 else a.reshape(npoints)
    return pts["P"][:, :3], out, {"bgeo_version": version, "n_prims": nprims}


def _float64_fields(raw, fields):
    """(fields, their names in the file) from the attribute views of :func:`parse_bgeo`."""
    flds, names = {}, {"positions": "P"}
    for name, a in raw.items():
        if name == "id" and (fields is None or "id" not in fields):
            continue
        add_array_fields(name, a, flds, names, name)
    return flds, names


@reader_entry
def read_bgeo(path: StrPath, particle_radius: Optional[float] = None,
              rest_density: float = DEFAULT_REST_DENSITY, knn: Optional[int] = DEFAULT_KNN,
              knn_hfact: float = 1.0, fields: Optional[Collection[str]] = None) -> Particles:
    """Read a partio/SPlisHSPlasH ``.bgeo`` (see :mod:`sph_volume.io.fluid` for h and m)."""
    path = check_file(path)
    pos, raw, info = parse_bgeo(path, _payload(path))
    flds, names = _float64_fields(raw, fields)
    # positions and fields are float64 copies now: dropping the views drops the
    # decompressed file before h, mass and the checks allocate (peak memory)
    pos = np.asarray(pos, dtype=np.float64)
    del raw
    attrs = {"code": "partio/bgeo (SPlisHSPlasH)", "format": "bgeo", **info}
    keep = None
    if fields is not None:
        keep = set(fields)
    return complete_fluid(path, pos, flds, attrs, names=names, particle_radius=particle_radius,
                          rest_density=rest_density, knn=knn, knn_hfact=knn_hfact,
                          fields_filter=keep)


read = read_bgeo
