"""Point data of fluid codes: legacy VTK and VTU (through meshio), CSV, and ``.npy``.

SPlisHSPlasH, DualSPHysics and PySPH (via its VTK/CSV dumps) write particles as points
with per-point arrays. Recognised names (case-insensitive; units in brackets such as
``Rhop [kg/m^3]`` are dropped):

    positions         VTK/VTU points; CSV/.npy columns x, y, z (also X, Pos.x, pos_x,
                      Points:0, ...)
    density           density, rho, rhop (DualSPHysics), Rho
    mass              mass, m
    smoothing length  smoothing_length, h, hsml (support-2h; see h_convention)
    velocity          velocity, vel, v (vector or .x/.y/.z columns) -> vx, vy, vz, speed

Every other per-point array becomes a field (vectors split into ``<name>_x/_y/_z`` and
``<name>_magnitude``). What is missing (usually h and mass) is completed as described in
:mod:`sph_volume.io.fluid` (``particle_radius``, ``rest_density``, k-NN estimate).

``.npy``: a structured array with named columns as above, or a plain 2-D float array
whose columns are x, y, z [, h [, mass [, density]]].
"""
from __future__ import annotations

import mmap
import os
from typing import TYPE_CHECKING, Collection, Optional

import re

import numpy as np

from ..errors import ReaderError
from ._common import (reader_entry, NPY_MAGIC, StrPath, check_file, read_head, add_array_fields,
                      wrap_errors)
from .fluid import DEFAULT_KNN, DEFAULT_REST_DENSITY, complete_fluid

if TYPE_CHECKING:
    from ..particles import Particles

_DENSITY = {"density", "rho", "rhop", "densities"}
_MASS = {"mass", "m", "masses"}
_H = {"smoothing_length", "h", "hsml", "smoothinglength"}
_COMP = re.compile(r"^(.*?)(?:[._:\- ]?)(x|y|z|0|1|2)$", re.IGNORECASE)


def _clean(name):
    return re.sub(r"\s*[\[(].*?[\])]\s*$", "", str(name)).strip()


def _canonical(name):
    low = name.lower()
    if low in _DENSITY:
        return "density"
    if low in _MASS:
        return "mass"
    if low in _H:
        return "smoothing_length"
    return name


def _add_array(name, arr, flds, names, source):
    add_array_fields(name, arr, flds, names, source, key=_canonical)


def _finish(path, pos, flds, names, attrs, particle_radius, rest_density, knn, knn_hfact,
            h_convention, fields):
    if fields is not None:   # by our name (vx) or the file's (velocity)
        keep = set(fields) | {"density", "mass", "smoothing_length"}
        flds = {k: v for k, v in flds.items() if k in keep or names.get(k) in keep}
    return complete_fluid(path, pos, flds, attrs, names=names,
                          particle_radius=particle_radius, rest_density=rest_density,
                          knn=knn, knn_hfact=knn_hfact, h_convention=h_convention)


def _read_meshio(path, file_format, expect, particle_radius, rest_density, knn, knn_hfact,
                 h_convention, fields):
    path = check_file(path)
    head = read_head(path, 256)
    if expect == "vtk" and not head.startswith(b"# vtk DataFile"):
        raise ReaderError(path, f"wrong magic {head[:16]!r}: expected '# vtk DataFile' "
                                "(legacy VTK)", field="magic")
    if expect == "vtu" and b"<VTKFile" not in head and not head.lstrip().startswith(b"<?xml"):
        raise ReaderError(path, f"wrong magic {head[:16]!r}: expected an XML VTKFile",
                          field="magic")
    try:
        import meshio
    except ImportError:
        raise ReaderError(path, "reading VTK/VTU needs the meshio package "
                                "(pip install meshio)", field="file") from None
    if expect == "vtk":
        from .vtk_layout import check_legacy_binary
        # meshio reads a truncated file without a word: walk its sections first, through a
        # memory map (only the headers are paged in; meshio then reads the file once)
        with wrap_errors(path, field="file", what="read"), open(path, "rb") as fh:
            if os.fstat(fh.fileno()).st_size == 0:
                check_legacy_binary(path, b"")
            else:
                with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                    check_legacy_binary(path, data)
    import warnings
    # call the format's own reader: meshio.read() prints and calls sys.exit on ReadError
    reader = meshio.vtk.read if file_format == "vtk" else meshio.vtu.read
    try:
        with wrap_errors(path, field="file", what=f"read as {expect.upper()} (meshio)"), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = reader(str(path))
            pts = np.asarray(mesh.points)
            pdata = {k: np.asarray(v) for k, v in mesh.point_data.items()}
    except SystemExit as exc:  # never let a library end Blender
        raise ReaderError(path, f"meshio gave up reading it ({exc})", field="file") from None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ReaderError(path, f"points of shape {pts.shape}, expected (N, 3)", field="points")
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    flds, names = {}, {"positions": "points"}
    for name, arr in pdata.items():
        if len(arr) != len(pts):
            raise ReaderError(path, f"{len(arr)} values for {len(pts)} points", field=name)
        if name.lower() in ("id", "idp", "index") and (fields is None or name not in fields):
            continue
        _add_array(_clean(name), arr, flds, names, name)
    attrs = {"format": expect, "code": "VTK point data"}
    return _finish(path, pts, flds, names, attrs, particle_radius, rest_density, knn,
                   knn_hfact, h_convention, fields)


@reader_entry
def read_vtk(path: StrPath, particle_radius: Optional[float] = None,
             rest_density: float = DEFAULT_REST_DENSITY, knn: Optional[int] = DEFAULT_KNN,
             knn_hfact: float = 1.0, h_convention: Optional[str] = None,
             fields: Optional[Collection[str]] = None) -> Particles:
    """Legacy VTK (ASCII or binary) point data, e.g. SPlisHSPlasH or DualSPHysics output."""
    return _read_meshio(path, "vtk", "vtk", particle_radius, rest_density, knn, knn_hfact,
                        h_convention, fields)


@reader_entry
def read_vtu(path: StrPath, particle_radius: Optional[float] = None,
             rest_density: float = DEFAULT_REST_DENSITY, knn: Optional[int] = DEFAULT_KNN,
             knn_hfact: float = 1.0, h_convention: Optional[str] = None,
             fields: Optional[Collection[str]] = None) -> Particles:
    """VTK XML unstructured grid (``.vtu``) point data."""
    return _read_meshio(path, "vtu", "vtu", particle_radius, rest_density, knn, knn_hfact,
                        h_convention, fields)


def _columns_to_particles(path, cols, source_names):
    """(positions, fields, names) from named 1-D columns."""
    lower = {k.lower(): k for k in cols}
    pos_keys = None
    for cand in (("x", "y", "z"), ("pos.x", "pos.y", "pos.z"), ("pos_x", "pos_y", "pos_z"),
                 ("points:0", "points:1", "points:2"), ("px", "py", "pz"),
                 ("position_x", "position_y", "position_z"),
                 ("position.x", "position.y", "position.z"),
                 ("coordinates_x", "coordinates_y", "coordinates_z")):
        if all(c in lower for c in cand):
            pos_keys = [lower[c] for c in cand]
            break
    if pos_keys is None:
        raise ReaderError(path, f"no position columns: expected x, y, z (or Pos.x, Points:0, "
                                f"...); found {list(cols)[:12]}", field="x")
    pos = np.column_stack([cols[k] for k in pos_keys])
    flds, names = {}, {"positions": ",".join(source_names.get(k, k) for k in pos_keys)}
    groups = {}
    for k, v in cols.items():
        if k in pos_keys:
            continue
        m = _COMP.match(k)
        if m and m.group(1) and len(m.group(1)) > 0 and k.lower() not in _H | _MASS:
            base = m.group(1).rstrip("._:- ")
            idx = "xyz012".index(m.group(2).lower()) % 3
            groups.setdefault(base, {})[idx] = k
            continue
        _add_array(k, v, flds, names, source_names.get(k, k))
    for base, comp in groups.items():
        if set(comp) == {0, 1, 2}:
            arr = np.column_stack([cols[comp[i]] for i in range(3)])
            _add_array(base, arr, flds, names, source_names.get(comp[0], comp[0]))
        else:
            for k in comp.values():
                _add_array(k, cols[k], flds, names, source_names.get(k, k))
    return pos, flds, names


@reader_entry
def read_csv(path: StrPath, particle_radius: Optional[float] = None,
             rest_density: float = DEFAULT_REST_DENSITY, knn: Optional[int] = DEFAULT_KNN,
             knn_hfact: float = 1.0, h_convention: Optional[str] = None,
             fields: Optional[Collection[str]] = None,
             delimiter: Optional[str] = None) -> Particles:
    """CSV with a header row of column names (DualSPHysics ';' CSV, ParaView exports, ...)."""
    path = check_file(path)
    with wrap_errors(path, field="file", what="read as text"):
        text = open(path, "r", encoding="utf-8", errors="strict").read()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) < 2:
        raise ReaderError(path, "expected a header row and at least one data row",
                          field="header")
    if delimiter is None:
        first = lines[0]
        delimiter = max((";", ",", "\t"), key=first.count)
        if first.count(delimiter) == 0:
            delimiter = None  # whitespace
    rows = [ln.split(delimiter) for ln in lines] if delimiter else [ln.split() for ln in lines]
    header = [_clean(h.strip().strip('"')) for h in rows[0]]
    if len(set(header)) != len(header):
        raise ReaderError(path, f"duplicate column names in {header}", field="header")
    body = rows[1:]
    bad = next((i for i, r in enumerate(body) if len(r) != len(header)), None)
    if bad is not None:
        raise ReaderError(path, f"row {bad + 2} has {len(body[bad])} values, header has "
                                f"{len(header)} (truncated?)", field="row")
    cols = {}
    for j, name in enumerate(header):
        try:
            cols[name] = np.array([float(r[j]) for r in body])
        except ValueError:
            continue  # a text column (e.g. a type name): not a field
    pos, flds, names = _columns_to_particles(path, cols, {h: h for h in header})
    return _finish(path, pos, flds, names, {"format": "csv"}, particle_radius, rest_density,
                   knn, knn_hfact, h_convention, fields)


@reader_entry
def read_npy(path: StrPath, particle_radius: Optional[float] = None,
             rest_density: float = DEFAULT_REST_DENSITY, knn: Optional[int] = DEFAULT_KNN,
             knn_hfact: float = 1.0, h_convention: Optional[str] = None,
             fields: Optional[Collection[str]] = None) -> Particles:
    """A ``.npy``: structured (named columns) or plain (N, 3..6): x y z [h [m [rho]]]."""
    path = check_file(path)
    head = read_head(path, 6)
    if not head.startswith(NPY_MAGIC):
        raise ReaderError(path, f"wrong magic {head!r}: expected \\x93NUMPY", field="magic")
    with wrap_errors(path, field="file", what="read as .npy"):
        arr = np.load(path, allow_pickle=False, mmap_mode="r")
    if arr.dtype.names:
        cols = {}
        for name in arr.dtype.names:
            a = np.asarray(arr[name])
            if a.ndim == 1:
                cols[_clean(name)] = a
            elif a.ndim == 2 and a.shape[1] == 3:
                for i, c in enumerate("xyz"):
                    cols[f"{name}_{c}" if name.lower() not in ("pos", "positions",
                                                               "position", "coordinates")
                         else c] = a[:, i]
        pos, flds, names = _columns_to_particles(path, cols, {})
    else:
        if arr.ndim != 2 or not 3 <= arr.shape[1] <= 6 or arr.dtype.kind not in "biuf":
            raise ReaderError(path, f"expected a structured array or a (N, 3..6) number "
                                    f"array, got {arr.dtype} {arr.shape}", field="array")
        arr = np.asarray(arr, dtype=np.float64)
        pos = arr[:, :3]
        flds, names = {}, {"positions": "columns 0-2"}
        for j, key in zip(range(3, arr.shape[1]), ("smoothing_length", "mass", "density")):
            flds[key] = arr[:, j]
            names[key] = f"column {j} ({key})"
    return _finish(path, pos, flds, names, {"format": "npy"}, particle_radius, rest_density,
                   knn, knn_hfact, h_convention, fields)
