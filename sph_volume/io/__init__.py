"""Readers: one module per format family, each returning :class:`sph_volume.Particles`.

``read(path)`` picks the reader from the file's extension and its magic bytes (HDF5
files are told apart by their groups: Phantom's ``particles/`` vs GADGET-style
``PartType0/`` vs PySPH's ``particles/`` + ``solver_data``; zip archives by their members:
PySPH's ``solver_data`` vs ours); ``read(path, format="npz")`` forces one. ``FORMATS`` lists
every format (name, extensions, reader, description) for menus such as Blender's File >
Import.
Extensions are name suffixes that may hold glob classes (Phantom's binary dumps have no
extension: ``*_[0-9][0-9][0-9][0-9][0-9]`` matches ``disc_00042``); see
:func:`matches_extension`.

Every failure is a :class:`sph_volume.ReaderError` naming the file and the field.
Heavy optional dependencies (h5py, meshio) are imported inside the readers.
"""
from __future__ import annotations

import inspect
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Optional, Tuple, Union

from ..errors import ReaderError
from ._common import (GZIP_MAGIC, HDF5_MAGIC, NPY_MAGIC, ZIP_MAGIC, check_file,
                      matches_extension, read_head)
from .npz import read_npz, write_npz
from .phantom_hdf5 import read_phantom_hdf5
from .phantom_binary import read_phantom_binary, write_phantom_binary
from .pysph import read_pysph
from .gadget import read_gadget, write_gadget
from .gadget_hdf5 import read_gadget_hdf5
from .bgeo import read_bgeo
from .points import read_csv, read_npy, read_vtk, read_vtu

if TYPE_CHECKING:
    from ..particles import Particles


@dataclass(frozen=True)
class Format:
    """One readable format: ``name`` is what ``read(..., format=name)`` takes."""

    name: str
    extensions: Tuple[str, ...]
    reader: Callable[..., Particles]   # read_<format>(path, **options)
    description: str
    label: str = ""
    options: Tuple[str, ...] = field(default_factory=tuple)  # keyword options of reader

    @property
    def filter_glob(self) -> str:
        """``*.h5;*.hdf5`` style pattern for file browsers."""
        return ";".join(f"*{e}" for e in self.extensions) or "*"


_FLUID = ("particle_radius", "rest_density", "knn", "knn_hfact", "fields")

FORMATS = [
    Format("phantom_hdf5", (".h5", ".hdf5"), read_phantom_hdf5,
           "Phantom HDF5 dump (header/, particles/); gas by default, h as stored, "
           "rho = m (hfact/h)^3", "Phantom HDF5", ("types", "fields", "drop_dead")),
    Format("phantom_binary", ("_[0-9][0-9][0-9][0-9][0-9]",), read_phantom_binary,
           "Phantom native binary dump (tagged format, Phantom >= 2016; single or double "
           "precision, either byte order, MPI blocks); gas by default, h as stored, "
           "rho = m (hfact/h)^3", "Phantom binary dump", ("types", "fields", "drop_dead")),
    Format("npz", (".npz",), read_npz,
           "sph_volume .npz layout (positions, smoothing_length, mass, optional density, "
           "hfact, h_convention, any other per-particle array as a field)",
           "SPH NumPy archive (.npz)", ("hfact", "h_convention", "fields")),
    Format("gadget_hdf5", (".hdf5", ".h5"), read_gadget_hdf5,
           "GADGET-3/4, AREPO, GIZMO, EAGLE, SWIFT HDF5 snapshot (PartType0 = gas); each "
           "code's smoothing-length convention converted", "GADGET/SWIFT/EAGLE HDF5",
           ("types", "code", "hfact", "fields", "physical")),
    Format("gadget", (".gadget", ".g2", ".snap"), read_gadget,
           "GADGET format 1/2 binary snapshot (either byte order), gas; h = HSML/2 "
           "(GADGET-2) or HSML (pynbody), told by the stored densities",
           "GADGET binary", ("hsml_convention", "hfact", "fields", "types")),
    Format("bgeo", (".bgeo", ".bgeo.gz"), read_bgeo,
           "Houdini/partio .bgeo points (SPlisHSPlasH); h and mass from particle_radius "
           "and rest_density, or h from k-nearest-neighbour spacing", "SPlisHSPlasH/partio "
           "(.bgeo)", _FLUID),
    Format("vtk", (".vtk",), read_vtk,
           "legacy VTK point data (SPlisHSPlasH, DualSPHysics), through meshio",
           "VTK legacy points (.vtk)", _FLUID + ("h_convention",)),
    Format("vtu", (".vtu",), read_vtu, "VTK XML unstructured grid point data, through meshio",
           "VTK XML points (.vtu)", _FLUID + ("h_convention",)),
    Format("csv", (".csv", ".txt"), read_csv,
           "CSV with a header row: x, y, z and any columns (DualSPHysics ';' CSV too)",
           "CSV points", _FLUID + ("h_convention", "delimiter")),
    Format("npy", (".npy",), read_npy,
           "NumPy .npy: structured array with named columns, or (N, 3..6) x y z [h m rho]",
           "NumPy array (.npy)", _FLUID + ("h_convention",)),
    Format("pysph", (".hdf5", ".npz"), read_pysph,
           "PySPH output (solver dump, .hdf5 or .npz): the 'fluid' particle array by "
           "default; x y z h m rho, u v w as vx vy vz, every other property a field; "
           "h as stored (CubicSpline support 2h; radius_scale for 3h kernels)",
           "PySPH output", ("arrays", "fields", "radius_scale", "hfact")),
]


def _register(fmt):
    FORMATS.append(fmt)


def formats_by_name() -> dict[str, Format]:
    """{name: Format} of every registered format."""
    return {f.name: f for f in FORMATS}


def get_format(name: str, path: Union[str, os.PathLike] = "<format>") -> Format:
    """The Format called ``name`` (ReaderError naming ``path`` if there is none)."""
    try:
        return formats_by_name()[name]
    except KeyError:
        raise ReaderError(path, f"unknown format {name!r}; known: "
                                      f"{', '.join(f.name for f in FORMATS)}",
                          field="format") from None


def _lower_name(path):
    name = Path(path).name.lower()
    return name


def sniff(path: Union[str, os.PathLike]) -> str:
    """The format name for ``path`` from its magic bytes and extension (ReaderError if none)."""
    path = check_file(path)
    head = read_head(path, 512)
    name = _lower_name(path)
    known = formats_by_name()
    if head.startswith(HDF5_MAGIC):
        return _sniff_hdf5(path)
    if head.startswith(ZIP_MAGIC):
        if "pysph" in known:
            from .pysph import is_pysph_npz
            if is_pysph_npz(path):
                return "pysph"
        return "npz"
    if head.startswith(NPY_MAGIC) and "npy" in known:
        return "npy"
    if (head.startswith(b"Bgeo") or name.endswith((".bgeo", ".bgeo.gz", ".geo"))) \
            and "bgeo" in known:
        return "bgeo"
    if head.startswith(GZIP_MAGIC) and name.endswith((".bgeo", ".bgeo.gz")) and "bgeo" in known:
        return "bgeo"
    if head.startswith(b"# vtk DataFile") and "vtk" in known:
        return "vtk"
    if (b"<VTKFile" in head or name.endswith(".vtu")) and "vtu" in known:
        return "vtu"
    if "phantom_binary" in known:
        from .phantom_binary import looks_like_phantom
        if looks_like_phantom(head):
            return "phantom_binary"
    if "gadget" in known:
        from .gadget import looks_like_gadget
        if looks_like_gadget(head):
            return "gadget"
    # no magic matched: fall back to the extension, and let that reader report the mismatch
    for fmt in FORMATS:
        if matches_extension(name, fmt.extensions):
            return fmt.name
    raise ReaderError(path, "unknown format: no reader recognises the extension or the "
                            f"first bytes {head[:16]!r}; known formats: "
                            f"{', '.join(f.name for f in FORMATS)}", field="format")


def _sniff_hdf5(path):
    from ._common import wrap_errors
    import h5py
    with wrap_errors(path, field="file", what="open as HDF5 (truncated or corrupt?)"):
        with h5py.File(path, "r") as f:
            keys = set(f.keys())
    if "particles" in keys and "header" in keys:
        return "phantom_hdf5"
    if "particles" in keys and "solver_data" in keys and "pysph" in formats_by_name():
        return "pysph"
    if any(k.startswith("PartType") for k in keys) or "Header" in keys:
        if "gadget_hdf5" in formats_by_name():
            return "gadget_hdf5"
    raise ReaderError(path, "HDF5 file of unknown layout: expected Phantom's header/ and "
                            "particles/ groups, GADGET-style Header/ and PartType0/, or "
                            "PySPH's particles/ and solver_data/; "
                            f"found groups {sorted(keys)}", field="format")


def read(path: Union[str, os.PathLike], format: Optional[str] = None,
         **options: Any) -> Particles:
    """Read one SPH snapshot into Particles.

    ``format``: a name from ``FORMATS`` (None: detect from magic bytes and extension);
    ``options`` go to that format's reader (see each reader's docstring).
    """
    if format is None:
        format = sniff(path)
    else:
        check_file(path)
    fmt = get_format(format, path)
    try:
        inspect.signature(fmt.reader).bind(path, **options)
    except TypeError as exc:  # a wrong option name
        raise ReaderError(path, f"bad option for format {format!r}: {exc}; options: "
                                f"{', '.join(fmt.options)}", field="options") from None
    return fmt.reader(path, **options)


__all__ = ["FORMATS", "Format", "read", "sniff", "get_format", "formats_by_name",
           "read_npz", "write_npz", "read_phantom_hdf5", "read_phantom_binary",
           "write_phantom_binary", "read_pysph", "matches_extension", "read_gadget",
           "write_gadget", "read_gadget_hdf5", "read_bgeo", "read_vtk", "read_vtu", "read_csv",
           "read_npy"]
