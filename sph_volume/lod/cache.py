"""On-disk cache of built hierarchies, one entry per (source file content, time step, settings).

An entry is a directory of plain .npy files (one per array of hierarchy.Hierarchy) plus
meta.json (scalars, settings, the key). .npy rather than .npz because only .npy can be
memory-mapped: ``load`` opens every array with ``np.load(mmap_mode="r")``, so reopening a
10M-particle hierarchy costs milliseconds and pages in only what a view selects.

The key is a BLAKE2b digest of: the source file's *content* digest, the time step (for
files that hold several), HierarchySettings.as_dict() (which carries
hierarchy.FORMAT_VERSION) and any ``extra`` the caller adds (e.g. reader options). A
hierarchy is rebuilt exactly when one of those changes; entries of the same source and
time step under an older key are removed after a rebuild.

Hashing a multi-GB file on every load would cost seconds, so content digests are memoised
in <root>/digests.json under (real path, size, mtime_ns, inode); a file whose stat changes
is hashed again (``verify=True`` always hashes). Writes are atomic: an entry is built in a
temporary directory and renamed into place, meta.json last.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from . import hierarchy as _h

_CHUNK = 1 << 22


def file_digest(path):
    """BLAKE2b-160 hex digest of the file's content."""
    d = hashlib.blake2b(digest_size=20)
    with open(path, "rb") as f:
        while True:
            block = f.read(_CHUNK)
            if not block:
                break
            d.update(block)
    return d.hexdigest()


def cache_key(content_digest, settings, time_step=None, extra=None):
    """BLAKE2b-128 hex key of a source's content digest, its time step, the build settings
    (``settings.as_dict()``) and any ``extra`` (JSON-serialised, sorted keys)."""
    blob = json.dumps({"content": content_digest, "time_step": time_step,
                       "settings": settings.as_dict(), "extra": extra},
                      sort_keys=True, default=str)
    return hashlib.blake2b(blob.encode(), digest_size=16).hexdigest()


def _json_safe(d):
    out = {}
    for k, v in (d or {}).items():
        try:
            json.dumps(v)
        except TypeError:
            if isinstance(v, np.generic):
                v = v.item()
            else:
                continue
        out[str(k)] = v
    return out


def save(hierarchy, directory, key=None, source_path=None, time_step=None):
    """Write ``hierarchy`` to ``directory`` (created; replaced atomically if present)."""
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=directory.name + ".tmp-", dir=directory.parent))
    try:
        for name, arr in hierarchy.arrays().items():
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(arr), allow_pickle=False)
        meta = {"format_version": _h.FORMAT_VERSION, "key": key,
                "settings": hierarchy.settings.as_dict(), "size": hierarchy.size,
                "hfact": hierarchy.hfact, "n_original": hierarchy.n_original,
                "field_names": list(hierarchy.field_names), "source": hierarchy.source,
                "attributes": _json_safe(hierarchy.attributes),
                "source_path": None if source_path is None else str(source_path),
                "time_step": time_step}
        with open(tmp / "meta.json", "w") as f:
            json.dump(meta, f, indent=1)
        if directory.exists():
            shutil.rmtree(directory)
        os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def array_files(directory):
    """The .npy files of an entry: every array load maps (each mapped one holds a file
    descriptor while it lives)."""
    return sorted(Path(directory).glob("*.npy"))


def load(directory, mmap=True):
    """The Hierarchy stored in ``directory``; arrays memory-mapped read-only by default."""
    directory = Path(directory)
    with open(directory / "meta.json") as f:
        meta = json.load(f)
    if meta.get("format_version") != _h.FORMAT_VERSION:
        raise ValueError(f"{directory}: hierarchy format {meta.get('format_version')}, "
                         f"expected {_h.FORMAT_VERSION}")
    mode = "r" if mmap else None
    arr = {p.stem: np.load(p, mmap_mode=mode, allow_pickle=False)
           for p in array_files(directory)}
    s = dict(meta["settings"])
    s.pop("format_version", None)
    return _h.Hierarchy(settings=_h.HierarchySettings(**s), lo=np.array(arr.pop("lo")),
                        size=float(meta["size"]), hfact=float(meta["hfact"]),
                        n_original=int(meta["n_original"]),
                        field_names=tuple(meta["field_names"]),
                        feeds=arr.pop("feeds", None), source=meta.get("source"),
                        attributes=meta.get("attributes") or {}, **arr)


class HierarchyCache:
    """Hierarchies under ``root``, keyed by source content, time step and build settings."""

    def __init__(self, root):
        self.root = Path(root)
        self.builds = 0          # hierarchies built by this object (for tests / reports)

    # -- content digests, memoised on stat -------------------------------------------------
    def _memo_path(self):
        return self.root / "digests.json"

    def digest(self, path, verify=False):
        """The file's content digest, memoised in ``digests.json`` under the root by size,
        mtime and inode; ``verify`` recomputes it anyway."""
        path = Path(path)
        st = path.stat()
        real = str(path.resolve())
        stamp = [st.st_size, st.st_mtime_ns, st.st_ino]
        memo = {}
        if self._memo_path().exists():
            try:
                memo = json.loads(self._memo_path().read_text())
            except (OSError, ValueError):
                memo = {}
        hit = memo.get(real)
        if not verify and hit and hit.get("stat") == stamp:
            return hit["digest"]
        dig = file_digest(path)
        memo[real] = {"stat": stamp, "digest": dig}
        self.root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.root, prefix="digests.", suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(memo, f)
        os.replace(tmp, self._memo_path())
        return dig

    # -- entries ---------------------------------------------------------------------------
    def entry_dir(self, source_path, settings, time_step=None, extra=None, verify=False):
        """(directory, key) of the cache entry for this source content, settings, time step
        and ``extra``; the directory need not exist."""
        key = cache_key(self.digest(source_path, verify), settings, time_step, extra)
        stem = Path(source_path).name.replace(os.sep, "_")
        ts = "" if time_step is None else f"-t{time_step}"
        return self.root / f"{stem}{ts}-{key}", key

    def get(self, source_path, settings=None, time_step=None, extra=None, mmap=True):
        """The cached hierarchy, or None when there is none for the current content."""
        settings = settings or _h.HierarchySettings()
        d, _ = self.entry_dir(source_path, settings, time_step, extra)
        if (d / "meta.json").exists():
            try:
                return load(d, mmap=mmap)
            except (OSError, ValueError, KeyError, TypeError):
                return None
        return None

    def get_or_build(self, source_path, settings=None, time_step=None, particles=None,
                     load_particles=None, extra=None, mmap=True, keep_old=False):
        """(hierarchy, built): the cached hierarchy, or a fresh build that is then stored.

        The particles come from ``particles``, else ``load_particles()``, else
        sph_volume.io.read(source_path); they are only read when a build is needed."""
        settings = settings or _h.HierarchySettings()
        d, key = self.entry_dir(source_path, settings, time_step, extra)
        if (d / "meta.json").exists():
            try:
                return load(d, mmap=mmap), False
            except (OSError, ValueError, KeyError, TypeError):
                pass   # damaged entry: rebuild it
        if particles is None:
            if load_particles is None:
                from ..io import read
                particles = read(source_path)
            else:
                particles = load_particles()
        hier = _h.build(particles, settings)
        self.builds += 1
        save(hier, d, key=key, source_path=Path(source_path).resolve(), time_step=time_step)
        if not keep_old:
            self._remove_stale(d, source_path, time_step)
        return (load(d, mmap=True) if mmap else hier), True

    def _remove_stale(self, keep, source_path, time_step):
        real = str(Path(source_path).resolve())
        for meta in self.root.glob("*/meta.json"):
            entry = meta.parent
            if entry == keep:
                continue
            try:
                m = json.loads(meta.read_text())
            except (OSError, ValueError):
                continue
            if m.get("source_path") == real and m.get("time_step") == time_step:
                shutil.rmtree(entry, ignore_errors=True)
