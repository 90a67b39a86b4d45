"""The exact references computed once per test command, not once per GPU backend.

tools/test.sh runs the GPU tests on three backends; the float64 references they are judged
against (the continuous ray integral, the exact grid, the same-planes image) are pure CPU
functions of their arguments, so the second and third runs would compute the same arrays
again. With SPH_VOLUME_REFERENCE_CACHE naming a folder (tools/test.sh makes one per run and
removes it after), each call's result is stored there under a hash of its arguments'
content and read back by a later call with the same arguments (the code is the same within
one run). Unset (a plain pytest run), nothing is cached. A call with an argument the key
does not know (not an array, number, string, container or dataclass of those) is computed
as usual.
"""
import dataclasses
import functools
import hashlib
import os
import pickle
from pathlib import Path

import numpy as np

ENV = "SPH_VOLUME_REFERENCE_CACHE"

#: (module, function) pairs wrapped in both packages the tests import from: the plain
#: core ``sph_volume`` and the extension ``sph_volume_render.sph_volume``.
CACHED = (
    ("reference.continuous", "continuous_image"),
    ("reference.continuous", "continuous_datasets"),
    ("reference", "reference_grid"),
    ("reference.same_planes", "reference_image"),
)


def _feed(digest, value):
    """Hash ``value`` by its content, the same under numpy 1 and 2 and Python 3.11 and
    3.13 (their pickles differ: the runs of tools/test.sh use both)."""
    if isinstance(value, (np.ndarray, np.generic)):
        value = np.ascontiguousarray(value)
        digest.update(f"array {value.dtype.str} {value.shape}".encode())
        digest.update(value.tobytes())
    elif value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        digest.update(f"{type(value).__name__} {value!r};".encode())
    elif isinstance(value, (list, tuple)):
        digest.update(f"{type(value).__name__} {len(value)}(".encode())
        for item in value:
            _feed(digest, item)
        digest.update(b")")
    elif isinstance(value, dict):
        digest.update(f"dict {len(value)}(".encode())
        for k in sorted(value, key=repr):
            _feed(digest, k)
            _feed(digest, value[k])
        digest.update(b")")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        digest.update(f"{type(value).__qualname__}(".encode())
        for f in dataclasses.fields(value):
            _feed(digest, f.name)
            _feed(digest, getattr(value, f.name))
        digest.update(b")")
    else:   # anything else: not cached (no key is safer than a wrong one)
        raise TypeError(type(value).__qualname__)


def _key(fn, args, kwargs):
    digest = hashlib.sha256(fn.__qualname__.encode())
    try:
        _feed(digest, (args, kwargs))
    except TypeError:
        return None
    return digest.hexdigest()


def _pack(value):
    """``value`` with its arrays as plain bytes, so that a result pickled under numpy 1 loads
    under numpy 2 and back without either's private module paths."""
    if isinstance(value, np.ndarray):
        value = np.ascontiguousarray(value)
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [_pack(v) for v in value])
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return ("dataclass", type(value), {k: _pack(v) for k, v in vars(value).items()})
    return ("plain", value)


def _unpack(packed):
    kind = packed[0]
    if kind == "array":
        _, dtype, shape, data = packed
        return np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    if kind in ("list", "tuple"):
        items = [_unpack(v) for v in packed[1]]
        return items if kind == "list" else tuple(items)
    if kind == "dataclass":
        _, cls, attrs = packed
        obj = cls.__new__(cls)
        for k, v in attrs.items():
            object.__setattr__(obj, k, _unpack(v))
        return obj
    return packed[1]


def cached(fn, folder):
    """``fn`` with its results kept in ``folder`` (written to a temporary name, then
    renamed, so a run that dies mid-write leaves no half file)."""
    folder = Path(folder)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        key = _key(fn, args, kwargs)
        if key is None:
            return fn(*args, **kwargs)
        path = folder / f"{fn.__name__}-{key}.pickle"
        if path.exists():
            with open(path, "rb") as f:
                return _unpack(pickle.load(f))
        result = fn(*args, **kwargs)
        part = path.with_suffix(f".{os.getpid()}.part")
        with open(part, "wb") as f:
            pickle.dump(_pack(result), f, protocol=5)
        os.replace(part, path)
        return result

    wrapper.uncached = fn
    return wrapper


def install():
    """Wrap the CACHED functions in place (before any test module imports them)."""
    folder = os.environ.get(ENV)
    if not folder:
        return
    import importlib
    Path(folder).mkdir(parents=True, exist_ok=True)
    for package in ("sph_volume", "sph_volume_render.sph_volume"):
        for module_name, name in CACHED:
            try:
                module = importlib.import_module(f"{package}.{module_name}")
            except ImportError:   # the extension package needs bpy
                continue
            fn = getattr(module, name)
            if not hasattr(fn, "uncached"):
                setattr(module, name, cached(fn, folder))
