"""Helpers shared by the readers: error wrapping, magic sniffing, building Particles.

Every reader funnels its arrays through :func:`make_particles`, which turns the core's
``ParticleDataError`` (NaN/Inf, h <= 0, rho <= 0, wrong shape) into a ``ReaderError``
that names the file and the field *as the file calls it* (``h``, ``particles/xyz``,
``PartType0/SmoothingLength``), so the user knows what to fix in which file.
"""
from __future__ import annotations

import functools
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable, TypeVar, Union, cast

import numpy as np

from ..errors import ParticleDataError, ReaderError
from ..particles import Particles

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
ZIP_MAGIC = b"PK\x03\x04"
NPY_MAGIC = b"\x93NUMPY"
GZIP_MAGIC = b"\x1f\x8b"

#: What the readers and writers take as a file name: a str or an os.PathLike of str
#: (``pathlib.Path``); bytes paths are not supported.
StrPath = Union[str, os.PathLike[str]]

_Reader = TypeVar("_Reader", bound=Callable[..., Any])


def check_file(path):
    """The path as a Path; ReaderError if it does not exist, is not a file or is empty."""
    p = Path(os.fspath(path))
    if not p.exists():
        raise ReaderError(p, "no such file", field="file")
    if not p.is_file():
        raise ReaderError(p, "not a regular file (a folder? give a file, or use io.series)",
                          field="file")
    try:
        size = p.stat().st_size
    except OSError as exc:  # pragma: no cover - permissions races
        raise ReaderError(p, f"cannot stat: {exc}", field="file") from None
    if size == 0:
        raise ReaderError(p, "file is empty (0 bytes): truncated or never written",
                          field="file")
    return p


def read_head(path, n=64):
    """The first ``n`` bytes of the file (ReaderError instead of OSError)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError as exc:
        raise ReaderError(path, f"cannot open: {exc}", field="file") from None


def matches_extension(name: StrPath, extensions: Iterable[str]) -> bool:
    """True if the file name ends with one of ``extensions`` (case-insensitive name
    suffixes that may hold glob classes such as ``_[0-9][0-9][0-9][0-9][0-9]``)."""
    import fnmatch
    low = os.path.basename(os.fspath(name)).lower()
    for e in extensions:
        if not e:
            continue
        if any(c in e for c in "*?["):
            if fnmatch.fnmatchcase(low, "*" + e.lower()):
                return True
        elif low.endswith(e.lower()):
            return True
    return False


def is_hdf5(head):
    return head.startswith(HDF5_MAGIC)


@contextmanager
def wrap_errors(path, field=None, what="read"):
    """Turn any library exception (OSError, KeyError, ValueError, ...) into ReaderError.

    ReaderError and ParticleDataError pass through unchanged.
    """
    try:
        yield
    except (ReaderError, ParticleDataError):
        raise
    except MemoryError:
        raise ReaderError(path, f"cannot {what}: sizes in the file need more memory than "
                                "there is (corrupt header?)", field=field) from None
    except Exception as exc:  # noqa: BLE001 - library errors of every kind become ours
        detail = str(exc).strip() or "no detail (corrupt or truncated?)"
        raise ReaderError(path, f"cannot {what}: {type(exc).__name__}: {detail}",
                          field=field) from None


def require_finite(path, field, arr):
    """ReaderError naming ``field`` if ``arr`` holds NaN or Inf."""
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fc":
        return
    if np.isfinite(np.sum(arr)):   # one pass; a sum that overflows gets the full check
        return
    bad = ~np.isfinite(arr)
    if bad.any():
        flat = np.flatnonzero(bad.reshape(len(arr), -1).any(axis=1)) if arr.ndim else [0]
        i = int(flat[0])
        raise ReaderError(path, f"non-finite value at index {i}: {arr[i]!r} "
                                "(expected finite numbers)", field=field)


def require_positive(path, field, arr, strict=True):
    arr = np.asarray(arr)
    bad = (arr <= 0) if strict else (arr < 0)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(-1))[0])
        rule = "> 0" if strict else ">= 0"
        raise ReaderError(path, f"must be {rule}; index {i} holds {arr.reshape(-1)[i]!r}",
                          field=field)


def as_float64_1d(path, field, arr, n):
    """A (n,) float64 array or ReaderError naming ``field``."""
    a = np.asarray(arr)
    if a.dtype.kind not in "biuf":
        raise ReaderError(path, f"expected numbers, got dtype {a.dtype}", field=field)
    a = a.astype(np.float64, copy=False)
    if a.shape != (n,):
        raise ReaderError(path, f"expected shape ({n},), got {a.shape}", field=field)
    return a


def make_particles(path, positions, h, mass, density, fields=None, attributes=None,
                   names=None):
    """Validate and build Particles; every problem becomes ReaderError(path, field=...).

    ``names`` maps the Particles names (positions, smoothing_length, mass, density, or a
    field name) to the names used in the file, for the error messages.
    """
    names = dict(names or {})
    fields = dict(fields or {})
    path = str(path)

    def fname(key):
        return names.get(key, key)

    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ReaderError(path, f"expected shape (N, 3), got {pos.shape}",
                          field=fname("positions"))
    n = pos.shape[0]
    if n == 0:
        raise ReaderError(path, "no particles (expected at least one)",
                          field=fname("positions"))
    require_finite(path, fname("positions"), pos)
    cols = {}
    for key, value in (("smoothing_length", h), ("mass", mass), ("density", density)):
        arr = np.asarray(value, dtype=np.float64) if np.ndim(value) == 0 else value
        if np.ndim(arr) == 0:
            arr = np.full(n, float(arr))
        arr = as_float64_1d(path, fname(key), arr, n)
        require_finite(path, fname(key), arr)
        require_positive(path, fname(key), arr, strict=(key != "mass"))
        cols[key] = arr
    for key, value in list(fields.items()):
        arr = as_float64_1d(path, fname(key), value, n)
        require_finite(path, fname(key), arr)
        fields[key] = arr
    from .plausible import check_plausible
    attrs = dict(attributes or {})
    warnings = list(attrs.get("warnings", [])) + check_plausible(
        path, pos, cols["smoothing_length"], cols["mass"],
        {k: fname(k) for k in ("positions", "smoothing_length", "mass", "density")},
        density=cols["density"])
    if warnings:
        attrs["warnings"] = warnings
    try:
        return Particles(pos, cols["smoothing_length"], cols["mass"], cols["density"],
                         fields, source=path, attributes=attrs)
    except ParticleDataError as exc:  # anything we did not foresee above
        raise ReaderError(path, str(exc), field=fname(exc.field or "")) from None


def vector_to_fields(name, arr, fields, magnitude=None):
    """Split an (N, 3) vector dataset into scalar fields ``<name>x, <name>y, <name>z``.

    ``magnitude`` names the extra |v| field (None: ``<name>_magnitude``; "" for none).
    """
    arr = np.asarray(arr)
    # one contiguous float64 column at a time: no float64 copy of the whole (N, 3) array,
    # and no strided views that would keep it alive beside the columns Particles makes
    cols = [np.array(arr[:, i], dtype=np.float64) for i in range(3)]
    for c, col in zip("xyz", cols):
        fields[f"{name}{c}"] = col
    if magnitude != "":
        fields[magnitude or f"{name}_magnitude"] = np.sqrt(cols[0] ** 2 + cols[1] ** 2
                                                           + cols[2] ** 2)


VELOCITY_NAMES = frozenset({"velocity", "vel", "v", "velocities"})


def add_array_fields(name, arr, fields, names, source, key=None):
    """Add a per-particle array of the file as scalar fields: a column as ``key(name)``
    (default: the name itself), a velocity-like (N, 3) as vx, vy, vz, speed, another (N, 3)
    as <name>_x, _y, _z, _magnitude, other (N, k) as <name>_0.. ; ``names`` records which
    dataset of the file (``source``) each field came from. Non-numeric arrays are skipped."""
    arr = np.asarray(arr)
    if arr.dtype.kind not in "biuf":
        return
    # float64 column by column (vector_to_fields too): no float64 copy of an (N, k) whole
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim == 1:
        k = key(name) if key else name
        fields[k] = arr.astype(np.float64)
        names[k] = source
    elif arr.ndim == 2 and arr.shape[1] == 3:
        if name.lower() in VELOCITY_NAMES:
            vector_to_fields("v", arr, fields, magnitude="speed")
            new = ("vx", "vy", "vz", "speed")
        else:
            vector_to_fields(name + "_", arr, fields)
            new = tuple(f"{name}_{c}" for c in ("x", "y", "z", "_magnitude"))
        names.update({k: source for k in new})
    elif arr.ndim == 2:
        for j in range(arr.shape[1]):
            fields[f"{name}_{j}"] = np.array(arr[:, j], dtype=np.float64)
            names[f"{name}_{j}"] = source


def check_hdf5_claim(path, ds, key):
    """ReaderError when an HDF5 dataset's shape claims more values than the file stores for
    it: h5py allocates the claimed array before reading, so a damaged dataspace would cost
    its size in memory (and unstored chunks would read as silent fill values).
    Contiguous and compact data: its storage size; chunked (compressed or not): the
    number of stored chunks times the chunk's size."""
    item = ds.dtype.itemsize
    claimed = float(np.prod(ds.shape, dtype=np.float64)) * item
    if claimed == 0:
        return
    if ds.chunks is None:
        stored = float(ds.id.get_storage_size())
    else:
        stored = float(ds.id.get_num_chunks()) * float(np.prod(ds.chunks)) * item
    if claimed > stored:
        raise ReaderError(path, f"shape {ds.shape} claims {int(claimed)} bytes, the file "
                                f"stores {int(stored)} for it (corrupt header or truncated)",
                          field=key)


def check_npy_claim(path, key, shape, dtype, available):
    """ReaderError when an .npy header's shape claims more bytes than follow it (NumPy
    allocates the claimed array before reading from an archive member)."""
    claimed = float(np.prod(shape, dtype=np.float64)) * np.dtype(dtype).itemsize
    if claimed > available:
        raise ReaderError(path, f"shape {tuple(shape)} claims {int(claimed)} bytes, the "
                                f"member holds {int(available)} (corrupt header?)",
                          field=key)


def file_size(path):
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def reader_entry(func: _Reader) -> _Reader:
    """Decorator for every public reader: NumPy floating-point warnings off (values are
    checked explicitly), and any exception a library lets slip becomes ReaderError.

    ``functools.wraps`` keeps the reader's name, docstring, annotations and (through
    ``__wrapped__``) its signature, which :func:`sph_volume.io.read` binds options to."""

    @functools.wraps(func)
    def wrapper(path, *args, **kwargs):
        with np.errstate(all="ignore"), wrap_errors(path, field="file", what="read"):
            return func(path, *args, **kwargs)

    return cast(_Reader, wrapper)   # the same signature: functools.wraps
