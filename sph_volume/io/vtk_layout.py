"""Completeness of a legacy *binary* VTK file, checked before meshio parses it.

meshio reads a legacy VTK file cut short as if it ended there: a file truncated at 56%
gives every point and silently no velocity or id. The binary layout is exact, so the
sections can be walked without decoding them: every keyword line announces how many
bytes follow (``POINTS n type``: 3 n values; ``CELLS n m`` then ``OFFSETS`` n and
``CONNECTIVITY`` m values in version 5, m int32 before; ``CELL_TYPES n``: n int32;
``SCALARS name type k`` plus its ``LOOKUP_TABLE`` line, ``VECTORS``/``NORMALS``, and
``FIELD name k`` with one ``name ncomp ntuples type`` line per array). A section that
runs past the end of the file is an error naming it. ASCII files, and keywords this walk
does not know, are left to meshio.
"""
from __future__ import annotations

from ..errors import ReaderError

_SIZES = {"bit": None, "unsigned_char": 1, "char": 1, "unsigned_short": 2, "short": 2,
          "unsigned_int": 4, "int": 4, "unsigned_long": 8, "long": 8, "float": 4,
          "double": 8, "vtktypeint64": 8, "vtktypeint32": 4, "vtkidtype": 8}


class _Walk:
    def __init__(self, path, data):
        self.path, self.data, self.pos = path, data, 0

    def line(self):
        while self.pos < len(self.data) and self.data[self.pos] in b" \t\r\n":
            self.pos += 1
        if self.pos >= len(self.data):
            return None
        end = self.data.find(b"\n", self.pos)
        end = len(self.data) if end < 0 else end
        text = self.data[self.pos:end].decode("ascii", "replace").split()
        self.pos = end + 1
        return text

    def payload(self, what, count, vtype):
        size = _SIZES.get(vtype.lower())
        if size is None:
            raise _Unknown
        need = count * size
        if self.pos + need > len(self.data):
            raise ReaderError(self.path, f"file ends at byte {len(self.data)} inside "
                                         f"'{what}', which needs {need} bytes from byte "
                                         f"{self.pos} (truncated)", field=what)
        self.pos += need


class _Unknown(Exception):
    """A section this walk does not know: stop checking, meshio decides."""


def check_legacy_binary(path, data):
    """ReaderError if a binary legacy VTK file ends inside a section; else None."""
    w = _Walk(path, data)
    head = [w.line() for _ in range(3)]
    if None in head or [t.upper() for t in head[2]] != ["BINARY"]:
        return
    version = float(head[0][-1]) if head[0][-1].replace(".", "").isdigit() else 0.0
    try:
        _walk(w, version)
    except ReaderError:
        raise
    except (_Unknown, ValueError, IndexError):   # unparsable counts: meshio decides
        return


def _walk(w, version):
    count = cells = conn = 0
    while (t := w.line()) is not None:
        kw = t[0].upper()
        if kw == "DATASET":
            continue
        if kw == "POINTS":
            w.payload("POINTS", 3 * int(t[1]), t[2])
        elif kw == "CELLS":
            cells, conn = int(t[1]), int(t[2])
            if version < 5:
                w.payload("CELLS", conn, "int")
        elif kw in ("OFFSETS", "CONNECTIVITY"):
            w.payload(kw, cells if kw == "OFFSETS" else conn, t[1])
        elif kw == "CELL_TYPES":
            w.payload("CELL_TYPES", int(t[1]), "int")
        elif kw in ("POINT_DATA", "CELL_DATA"):
            count = int(t[1])
        elif kw == "SCALARS":
            ncomp = int(t[3]) if len(t) > 3 else 1
            if (w.line() or [""])[0].upper() != "LOOKUP_TABLE":
                raise _Unknown
            w.payload(t[1], count * ncomp, t[2])
        elif kw in ("VECTORS", "NORMALS"):
            w.payload(t[1], 3 * count, t[2])
        elif kw == "FIELD":
            for _ in range(int(t[2])):
                a = w.line()
                if a is None:
                    raise ReaderError(w.path, "file ends before the field's arrays "
                                              "(truncated)", field=t[1])
                w.payload(a[0], int(a[1]) * int(a[2]), a[3])
        else:
            raise _Unknown
