"""PySPH output files (``pysph.solver.utils.dump`` / ``pysph.solver.output``): ``.hdf5``
(PySPH's default when h5py is installed) or ``.npz``.

Layouts read (PySPH 1.0b1 and its master, ``pysph/solver/output.py``)::

    .hdf5   particles/<array>/arrays/<prop>   one dataset per property, attributes
                                              stored (bool), stride, type, default, name
            particles/<array>/constants/<c>   per-array constants
            solver_data                       attributes t, dt, count
    .npz    version = 2: particles  pickled dict {array: {"arrays": {prop: ndarray},
                                    "properties": {prop: {"stride", ...}}, "constants",
                                    "output_property_arrays"}}
            version = 1: arrays     pickled dict {array: {prop: ndarray}} (strides from
                                    the array sizes)
            solver_data             pickled dict {t, dt, count}

The ``.npz`` dicts are pickles: they are read with a restricted unpickler that builds
only dicts, lists, strings, numbers and NumPy arrays/scalars (any other object in the
pickle is refused), never with ``allow_pickle=True``.

A PySPH simulation holds several particle arrays ("fluid", "boundary", "solid", ...):
``arrays=None`` reads "fluid" (or the only array); give a name, a list, or ``"all"``
(several arrays are concatenated, with a field ``array_index``).

Properties: x, y, z (z = 0 when a 2D run did not save it), h, m, rho (else rho = m
(hfact/h)^3), and any other property as a field; PySPH's velocities u, v, w become
``vx, vy, vz`` and ``speed`` (in PySPH ``u`` is the x velocity, not an internal energy);
``gid``, ``pid``, ``tag`` are read only when asked for in ``fields``; strided properties
(stride k) become ``<name>_0 .. <name>_{k-1}``.

Smoothing length: PySPH's kernels take q = r/h and reach zero at q = radius_scale: 2 for
CubicSpline (the same M4 spline, 1/(pi h^3) in 3D: our support-2h h as stored) and the
Wendland kernels, 3 for QuinticSpline, Gaussian and SuperGaussian. Our h = h_file *
``radius_scale`` / 2 (default radius_scale = 2: h as stored), so the support is kept.
"""
from __future__ import annotations

import io
import pickle
import zipfile
from collections import OrderedDict
from typing import TYPE_CHECKING, Collection, Iterable, Optional, Union

import numpy as np

from ..errors import ReaderError
from ..particles import density_from_h
from ._common import (HDF5_MAGIC, ZIP_MAGIC, StrPath, check_file, check_hdf5_claim,
                      check_npy_claim, make_particles, read_head, reader_entry, require_finite,
                      wrap_errors)

if TYPE_CHECKING:
    from ..particles import Particles

_NOT_BY_DEFAULT = ("gid", "pid", "tag")
_VELOCITY = {"u": "vx", "v": "vy", "w": "vz"}
_SAFE = None


def _safe_classes():
    global _SAFE
    if _SAFE is None:
        rec = np.empty(1, dtype=object).__reduce__()[0]   # numpy's _reconstruct
        scalar = np.float64(1.0).__reduce__()[0]          # numpy's scalar
        _SAFE = {}
        for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
            _SAFE[(mod, "_reconstruct")] = rec
            _SAFE[(mod, "scalar")] = scalar
        _SAFE.update({("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
                      ("collections", "OrderedDict"): OrderedDict})
    return _SAFE


class _SafeUnpickler(pickle.Unpickler):
    """Only NumPy arrays, dtypes, scalars and OrderedDict; everything else is refused."""

    def find_class(self, module, name):
        obj = _safe_classes().get((module, name))
        if obj is None:
            raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a pickle")
        return obj


def _load_npy(path, zf, member):
    """One .npy member of the archive; object arrays through the restricted unpickler."""
    fmt = np.lib.format
    with wrap_errors(path, field=member, what="read archive member"):
        raw = zf.read(member)
        fp = io.BytesIO(raw)
        version = fmt.read_magic(fp)
        shape, fortran, dtype = (fmt.read_array_header_1_0(fp) if version == (1, 0)
                                 else fmt.read_array_header_2_0(fp))
        if not dtype.hasobject:
            check_npy_claim(path, member, shape, dtype, len(raw) - fp.tell())
        if dtype.hasobject:
            try:
                return _SafeUnpickler(fp, encoding="bytes").load()
            except pickle.UnpicklingError as exc:
                raise ReaderError(path, f"unsafe or corrupt pickle: {exc}",
                                  field=member) from None
        fp.seek(0)
        return fmt.read_array(fp, allow_pickle=False)


def _str(s):
    return s.decode("utf-8", "replace") if isinstance(s, bytes) else str(s)


def _strkeys(d):
    if isinstance(d, dict):
        return {_str(k): _strkeys(v) for k, v in d.items()}
    return d


def _unbox(obj):
    """A 0-d object array (how np.savez stores a dict) -> its item."""
    if isinstance(obj, np.ndarray) and obj.dtype.hasobject and obj.size == 1:
        return obj.reshape(-1)[0]
    return obj


def is_pysph_npz(path):
    """Whether ``path`` is a zip archive with PySPH's members (``solver_data.npy`` and
    ``particles.npy`` or ``arrays.npy``); False for a file that cannot be read as a zip."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except Exception:  # noqa: BLE001 - not a readable zip: not ours to judge here
        return False
    return "solver_data.npy" in names and bool({"particles.npy", "arrays.npy"} & names)


def _read_npz(path):
    """({array: {prop: (values, stride)}}, solver_data, constants)."""
    with wrap_errors(path, field="file", what="open as .npz (truncated or corrupt?)"):
        zf = zipfile.ZipFile(path)
    with zf:
        with wrap_errors(path, field="file", what="list the archive"):
            names = set(zf.namelist())
        if "version.npy" not in names:
            raise ReaderError(path, "no 'version' in the archive: not a PySPH output file",
                              field="version")
        version = np.asarray(_load_npy(path, zf, "version.npy"))
        if version.size != 1 or version.dtype.kind not in "iu":
            raise ReaderError(path, f"expected an integer version, got {version!r}",
                              field="version")
        version = int(version.reshape(-1)[0])
        solver = {}
        if "solver_data.npy" in names:
            solver = _strkeys(_unbox(_load_npy(path, zf, "solver_data.npy")))
            if not isinstance(solver, dict):
                solver = {}
        out, constants = {}, {}
        if version == 2:
            if "particles.npy" not in names:
                raise ReaderError(path, "required member missing (version 2)",
                                  field="particles")
            particles = _strkeys(_unbox(_load_npy(path, zf, "particles.npy")))
            if not isinstance(particles, dict):
                raise ReaderError(path, f"expected a dict of particle arrays, got "
                                        f"{type(particles).__name__}", field="particles")
            for name, info in particles.items():
                if not isinstance(info, dict) or not isinstance(info.get("arrays"), dict):
                    raise ReaderError(path, "expected a dict with 'arrays'",
                                      field=f"particles/{name}")
                props = info.get("properties") if isinstance(info.get("properties"),
                                                             dict) else {}
                out[name] = {}
                for prop, arr in info["arrays"].items():
                    meta = props.get(prop) if isinstance(props.get(prop), dict) else {}
                    out[name][prop] = (arr, meta.get("stride", 1))
                if isinstance(info.get("constants"), dict):
                    constants[name] = info["constants"]
        elif version == 1:
            if "arrays.npy" not in names:
                raise ReaderError(path, "required member missing (version 1)",
                                  field="arrays")
            arrays = _strkeys(_unbox(_load_npy(path, zf, "arrays.npy")))
            if not isinstance(arrays, dict):
                raise ReaderError(path, "expected a dict of particle arrays", field="arrays")
            for name, props in arrays.items():
                if not isinstance(props, dict):
                    raise ReaderError(path, "expected a dict of properties",
                                      field=f"arrays/{name}")
                out[name] = {p: (a, None) for p, a in props.items()}  # stride from size
        else:
            raise ReaderError(path, f"version {version} not understood (PySPH writes 1 "
                                    "or 2)", field="version")
    return out, solver, constants


def _read_hdf5(path):
    import h5py
    with wrap_errors(path, field="file", what="open as HDF5 (truncated or corrupt?)"):
        f = h5py.File(path, "r")
    with f, wrap_errors(path, field="file", what="read the PySPH layout"):
        if "particles" not in f or not isinstance(f["particles"], h5py.Group):
            raise ReaderError(path, "required group missing: not a PySPH output file",
                              field="particles")
        solver = {}
        if "solver_data" in f:
            for k, v in f["solver_data"].attrs.items():
                solver[_str(k)] = v
        out, constants = {}, {}
        for name, grp in f["particles"].items():
            if not isinstance(grp, h5py.Group) or "arrays" not in grp:
                raise ReaderError(path, "expected a group with arrays/",
                                  field=f"particles/{name}")
            out[name] = {}
            for prop, ds in grp["arrays"].items():
                key = f"particles/{name}/arrays/{prop}"
                if not isinstance(ds, h5py.Dataset):
                    continue
                if "stored" in ds.attrs and not bool(ds.attrs["stored"]):
                    continue  # declared but not saved
                check_hdf5_claim(path, ds, key)
                stride = ds.attrs["stride"] if "stride" in ds.attrs else 1
                out[name][prop] = (ds[()], stride)
            if "constants" in grp and isinstance(grp["constants"], h5py.Group):
                constants[name] = {k: v[()] for k, v in grp["constants"].items()
                                   if isinstance(v, h5py.Dataset)}
    return out, solver, constants


def _select(path, available, arrays):
    if not available:
        raise ReaderError(path, "the file holds no particle arrays", field="particles")
    if arrays is None:
        if "fluid" in available:
            return ["fluid"]
        if len(available) == 1:
            return list(available)
        raise ReaderError(path, f"several particle arrays and none called 'fluid': "
                                f"{sorted(available)}; pass arrays=<name>, a list or 'all'",
                          field="arrays")
    if isinstance(arrays, str):
        arrays = list(available) if arrays == "all" else [arrays]
    out = []
    for a in arrays:
        if a not in available:
            raise ReaderError(path, f"no particle array {a!r}; the file has "
                                    f"{sorted(available)}", field="arrays")
        out.append(a)
    if not out:
        raise ReaderError(path, "no particle arrays to read", field="arrays")
    return out


def _columns(path, name, props):
    """{prop: float/int array (N,) or (N, stride)} with N from x; checked shapes."""
    label = f"{name}/x"
    if "x" not in props:
        raise ReaderError(path, "required property missing", field=label)
    x = np.asarray(props["x"][0]).reshape(-1)
    n = len(x)
    cols = {}
    for prop, (arr, stride) in props.items():
        key = f"{name}/{prop}"
        a = np.asarray(arr)
        if a.dtype.kind not in "biuf":
            raise ReaderError(path, f"expected numbers, got dtype {a.dtype}", field=key)
        if stride is None:  # version 1 files do not record it
            stride = a.size // n if n and a.size % n == 0 else 0
        try:
            stride = int(np.asarray(stride).reshape(-1)[0])
        except (TypeError, ValueError, IndexError):
            raise ReaderError(path, f"bad stride {stride!r}", field=key) from None
        if stride < 1 or a.size != n * stride:
            raise ReaderError(path, f"expected {n} x stride {stride} values (one per "
                                    f"particle, as in {label}), got {a.size}", field=key)
        cols[prop] = a.reshape(n, stride) if stride > 1 else a.reshape(n)
    return n, cols


@reader_entry
def read_pysph(path: StrPath, arrays: Optional[Union[str, Iterable[str]]] = None,
               fields: Optional[Collection[str]] = None, radius_scale: float = 2.0,
               hfact: float = 1.2) -> Particles:
    """Read a PySPH output file (``.hdf5`` or ``.npz``) into Particles.

    ``arrays``: particle array name(s) or "all" (None: "fluid" or the only one);
    ``fields``: property names to read as fields (None: all but gid, pid, tag);
    ``radius_scale``: the kernel's support in units of h (2: CubicSpline, Wendland;
    3: QuinticSpline, Gaussian); ``hfact``: only for rho = m (hfact/h)^3 when no rho.
    """
    path = check_file(path)
    try:
        radius_scale = float(radius_scale)
    except (TypeError, ValueError):
        radius_scale = float("nan")
    if not np.isfinite(radius_scale) or radius_scale <= 0:
        raise ReaderError(path, f"radius_scale must be a number > 0, got {radius_scale!r}",
                          field="radius_scale")
    head = read_head(path, 8)
    if head.startswith(HDF5_MAGIC):
        data, solver, constants = _read_hdf5(path)
        kind = "hdf5"
    elif head.startswith(ZIP_MAGIC):
        data, solver, constants = _read_npz(path)
        kind = "npz"
    else:
        raise ReaderError(path, f"wrong magic {head!r}: expected an HDF5 file or a zip "
                                "archive (.npz) written by PySPH", field="magic")
    names = _select(path, data, arrays)
    per = [_columns(path, a, data[a]) for a in names]
    common = set.intersection(*(set(c) for _, c in per))
    want = None if fields is None else set(fields)

    def column(prop, required=True):
        if prop not in common:
            missing = [a for a, (_, c) in zip(names, per) if prop not in c]
            if not required:
                return None
            raise ReaderError(path, "required property missing",
                              field=f"{missing[0]}/{prop}")
        parts = [c[prop] for _, c in per]
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    label = names[0] if len(names) == 1 else "{" + ",".join(names) + "}"
    xs, ys = column("x"), column("y")
    zs = column("z", required=False)
    attrs = {"code": "PySPH", "format": "pysph", "file_kind": kind, "arrays": names,
             "npart_by_array": {a: n for a, (n, _) in zip(names, per)},
             "radius_scale": radius_scale, "h_convention": "support_2h",
             "h_conversion": f"h = h_pysph * {radius_scale:g} / 2"}
    if zs is None:
        zs = np.zeros(len(xs))
        attrs["z_missing"] = True  # a 2D run that saved no z
    pos = np.column_stack([np.asarray(c, dtype=np.float64).reshape(len(xs), -1)[:, 0]
                           for c in (xs, ys, zs)])
    h_raw = np.asarray(column("h"), dtype=np.float64)
    require_finite(path, f"{label}/h", h_raw)
    h = h_raw * (radius_scale / 2.0)
    mass = np.asarray(column("m"), dtype=np.float64)
    rho = column("rho", required=False)
    if rho is not None:
        density, d_name = np.asarray(rho, dtype=np.float64), f"{label}/rho"
    else:
        with np.errstate(all="ignore"):
            density = density_from_h(mass, h, hfact)
        d_name = f"density (from {label}/h)"
        attrs["hfact"] = hfact

    out, fnames = {}, {}
    for prop in sorted(common, key=lambda p: list(per[0][1]).index(p)):
        if prop in ("x", "y", "z", "h", "m", "rho"):
            continue
        if want is None and prop in _NOT_BY_DEFAULT:
            continue
        if want is not None and prop not in want and _VELOCITY.get(prop) not in want:
            continue
        arr = column(prop)
        if arr.ndim == 1:
            key = _VELOCITY.get(prop, prop)
            out[key] = arr
            fnames[key] = f"{label}/{prop}"
        else:
            for j in range(arr.shape[1]):
                out[f"{prop}_{j}"] = arr[:, j]
                fnames[f"{prop}_{j}"] = f"{label}/{prop}"
    if all(c in out for c in ("vx", "vy", "vz")):
        out["speed"] = np.sqrt(sum(np.asarray(out[c], np.float64) ** 2
                                   for c in ("vx", "vy", "vz")))
    if len(names) > 1:
        out["array_index"] = np.concatenate([np.full(n, i) for i, (n, _) in enumerate(per)])
    for k, v in solver.items():
        v = np.asarray(v)
        if v.dtype.kind in "biuf" and v.size == 1:
            attrs["time" if k == "t" else k] = v.reshape(-1)[0].item()
    consts = {}
    for a in names:
        for k, v in (constants.get(a) or {}).items():
            v = np.asarray(v)
            if v.dtype.kind in "biuf" and v.size <= 16:
                consts.setdefault(a, {})[_str(k)] = v.reshape(-1).tolist()
    if consts:
        attrs["constants"] = consts
    return make_particles(path, pos, h, mass, density, out, attrs,
                          names={"positions": f"{label}/x, y, z",
                                 "smoothing_length": f"{label}/h",
                                 "mass": f"{label}/m", "density": d_name, **fnames})


read = read_pysph
