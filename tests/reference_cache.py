"""The exact references computed once per test command, not once per GPU backend.

tools/test.sh runs the GPU tests on three backends; the float64 references they are judged
against (the continuous ray integral, the exact grid, the same-planes image) are pure CPU
functions of their arguments, so the second and third runs would compute the same arrays
again. With SPH_VOLUME_REFERENCE_CACHE naming a folder (tools/test.sh makes one per run and
removes it after), each call's result is stored there under a hash of its pickled
arguments and read back by a later call with the same arguments. Unset (a plain pytest
run), nothing is cached. A call whose arguments cannot be pickled is computed as usual.
"""
import functools
import hashlib
import os
import pickle
from pathlib import Path

ENV = "SPH_VOLUME_REFERENCE_CACHE"

#: (module, function) pairs wrapped in both packages the tests import from: the plain
#: core ``sph_volume`` and the extension ``sph_volume_render.sph_volume``.
CACHED = (
    ("reference.continuous", "continuous_image"),
    ("reference.continuous", "continuous_datasets"),
    ("reference", "reference_grid"),
    ("reference.same_planes", "reference_image"),
)


def _key(fn, args, kwargs):
    try:
        blob = pickle.dumps((fn.__qualname__, args, sorted(kwargs.items())), protocol=5)
    except Exception:   # noqa: BLE001 - unpicklable arguments: not cached
        return None
    return hashlib.sha256(blob).hexdigest()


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
                return pickle.load(f)
        result = fn(*args, **kwargs)
        part = path.with_suffix(f".{os.getpid()}.part")
        with open(part, "wb") as f:
            pickle.dump(result, f, protocol=5)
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
