"""The hierarchy of a snapshot larger than memory: a forest of bucket hierarchies on disk.

The input is a folder of .npy columns, read chunk by chunk:
``positions.npy`` (N, 3), ``smoothing_length.npy``, ``mass.npy``, ``density.npy`` and any
other (N,) column as a field. ``build_forest`` never holds more than a chunk of the input,
or one bucket's build, in memory:

1. the bounding box, in chunks;
2. a count of particles per cell of a fine Morton grid over that box (2^level cells per
   axis), in chunks;
3. buckets: runs of consecutive Morton cells holding at most ``max_bucket`` particles
   together. A run of Morton cells is a union of octree cells, so a bucket is spatially
   compact; a single cell holding more than ``max_bucket`` is a bucket of its own;
4. every chunk's particles appended to their bucket's files;
5. each bucket built in memory (hierarchy.build) and saved (hierarchy_cache.save).

``Forest.open`` reopens the buckets memory-mapped. A view selects in every bucket
(lod.select); each bucket's hierarchy is exact on its own, and the buckets split the
particles, so every original particle is represented exactly once and mass and volume
are kept, as in one hierarchy. Only the items a view selects are read from disk.
What a forest does not have are nodes above the buckets: a view of everything from far
away still takes at least each bucket's root rep.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import cache as hierarchy_cache
from .hierarchy import MORTON_BITS, HierarchySettings, build, morton_keys, quantise
from .select import select
from ..particles import Particles

BASE = ("positions", "smoothing_length", "mass", "density")


class Column:
    """One .npy column, read a block of rows at a time with plain file reads. (Slicing a
    memory map would leave every page read mapped, and counted, in this process until
    the end of the build: the whole input, for a file larger than memory.)"""

    def __init__(self, path):
        self.path = Path(path)
        with open(self.path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read = {(1, 0): np.lib.format.read_array_header_1_0,
                    (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read is None:
                raise ValueError(f"{path}: .npy format {version} is not supported")
            shape, fortran, dtype = read(f)
            self.offset = f.tell()
        if fortran:
            raise ValueError(f"{path}: Fortran-ordered arrays are not supported")
        self.shape, self.dtype = shape, dtype
        self.row = int(np.prod(shape[1:], dtype=np.int64))

    def __len__(self):
        return self.shape[0]

    def read(self, a, b):
        """Rows ``a`` to ``b`` (exclusive) of the column, read from the file."""
        with open(self.path, "rb") as f:
            f.seek(self.offset + a * self.row * self.dtype.itemsize)
            out = np.fromfile(f, dtype=self.dtype, count=(b - a) * self.row)
        return out.reshape((b - a,) + tuple(self.shape[1:]))


def open_columns(folder):
    """{name: Column} of the .npy columns in ``folder``."""
    cols = {p.stem: Column(p) for p in sorted(Path(folder).glob("*.npy"))}
    missing = [c for c in BASE if c not in cols]
    if missing:
        raise ValueError(f"{folder}: no {', '.join(missing)}.npy")
    return cols


def _chunks(n, chunk):
    return ((c, min(c + chunk, n)) for c in range(0, n, chunk))


def _box(positions, chunk):
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for a, b in _chunks(len(positions), chunk):
        p = np.asarray(positions.read(a, b), dtype=np.float64)
        lo = np.minimum(lo, p.min(axis=0))
        hi = np.maximum(hi, p.max(axis=0))
    extent = float(np.max(hi - lo))
    return lo, (extent * (1.0 + 1e-9) if extent > 0 else 1.0)


def _cells(positions, lo, size, level):
    keys = morton_keys(quantise(np.asarray(positions, dtype=np.float64), lo, size))
    return (keys >> np.uint64(3 * (MORTON_BITS - level))).astype(np.int64)


def plan_buckets(counts, max_bucket):
    """Bucket of every cell: consecutive cells, at most ``max_bucket`` particles a bucket
    (a cell over the limit alone). Returns (bucket per cell, particles per bucket)."""
    cum = np.cumsum(counts)
    ends = []
    start = 0
    while start < len(counts) and cum[-1] > (cum[start - 1] if start else 0):
        base = cum[start - 1] if start else 0
        end = int(np.searchsorted(cum, base + max_bucket, side="right"))
        end = max(end, start + 1)                    # a cell over the limit: alone
        ends.append(end)
        start = end
    bucket = np.zeros(len(counts), dtype=np.int64)
    edges = np.array(ends[:-1], dtype=np.int64)
    bucket[edges] = 1
    bucket = np.cumsum(bucket)
    sizes = np.bincount(bucket, weights=counts, minlength=len(ends)).astype(np.int64)
    return bucket, sizes


def scatter(cols, names, bucket_of, n_buckets, tmp, chunk):
    """Append each chunk's rows of the columns ``names`` to their buckets' files
    ``tmp / f"{bucket}.{name}.bin"``, in the input's own dtype (float32 input scatters at
    half the bytes); ``bucket_of(positions)`` gives each row's bucket."""
    for a, b in _chunks(len(cols["positions"]), chunk):
        blocks = {name: cols[name].read(a, b) for name in names}
        which = bucket_of(blocks["positions"])
        order = np.argsort(which, kind="stable")
        cuts = np.searchsorted(which[order], np.arange(n_buckets + 1))
        blocks = {name: block[order] for name, block in blocks.items()}
        for k in np.flatnonzero(np.diff(cuts)):
            s, e = cuts[k], cuts[k + 1]
            for name in names:
                # one file open at a time: buckets x columns held open at once passed the
                # usual limit of 1024 open files from about 10^9 particles
                with open(tmp / f"{k}.{name}.bin", "ab") as f:
                    blocks[name][s:e].tofile(f)


def build_forest(folder, out_dir, max_bucket=8_000_000, level=7, settings=None,
                 chunk=1 << 22):
    """Build the forest of the columns in ``folder`` into ``out_dir``; returns its Forest
    (memory-mapped). Peak memory: about one chunk plus one bucket's build."""
    settings = settings or HierarchySettings()
    cols = open_columns(folder)
    pos = cols["positions"]
    n = len(pos)
    fields = [k for k in cols if k not in BASE]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lo, size = _box(pos, chunk)
    counts = np.zeros(8 ** level, dtype=np.int64)
    for a, b in _chunks(n, chunk):
        counts += np.bincount(_cells(pos.read(a, b), lo, size, level), minlength=len(counts))
    cell_bucket, sizes = plan_buckets(counts, max_bucket)
    del counts

    # scatter: append each chunk's rows to its buckets' files
    tmp = out_dir / "scatter.tmp"
    shutil.rmtree(tmp, ignore_errors=True)      # (left by an interrupted build)
    tmp.mkdir()
    names = ["positions", "smoothing_length", "mass", "density", *fields]
    scatter(cols, names, lambda p: cell_bucket[_cells(p, lo, size, level)], len(sizes), tmp,
            chunk)

    buckets = []
    for k, count in enumerate(sizes):
        if count == 0:
            continue
        arrays = {name: np.fromfile(tmp / f"{k}.{name}.bin", dtype=cols[name].dtype)
                  for name in names}
        p = Particles(arrays.pop("positions").reshape(-1, 3), arrays.pop("smoothing_length"),
                      arrays.pop("mass"), arrays.pop("density"), arrays)
        name = f"bucket_{k:05d}"
        hierarchy_cache.save(build(p, settings), out_dir / name)
        del p, arrays
        for col in names:
            (tmp / f"{k}.{col}.bin").unlink()
        buckets.append({"dir": name, "particles": int(count)})
    shutil.rmtree(tmp, ignore_errors=True)
    with open(out_dir / "forest.json", "w") as f:
        json.dump({"particles": int(n), "max_bucket": int(max_bucket), "level": level,
                   "buckets": buckets}, f, indent=1)
    return Forest.open(out_dir)


#: Open files left for everything else once a forest's arrays are mapped.
SPARE_OPEN_FILES = 256


def allow_open_files(mapped, where):
    """Raise the process's soft limit on open files (up to its hard limit) so that
    ``mapped`` memory-mapped arrays and SPARE_OPEN_FILES more fit; a clear error where the
    hard limit is lower. (13 arrays a bucket: 125 buckets of 8 million particles passed
    the usual soft limit of 1024.)"""
    try:
        import resource
    except ImportError:   # (Windows: no such per-process limit to raise)
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = mapped + SPARE_OPEN_FILES
    if soft == resource.RLIM_INFINITY or soft >= want:
        return
    if hard != resource.RLIM_INFINITY and hard < want:
        raise OSError(f"{where}: memory-mapping the forest needs {want} open files, the "
                      f"system allows {hard}: rebuild it with a larger max_bucket, raise "
                      "the hard limit (ulimit -Hn), or open it with mmap=False")
    resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))


@dataclass
class Forest:
    """The bucket hierarchies of a snapshot built by ``build_forest``; together they hold
    every original particle exactly once."""

    hierarchies: list

    @classmethod
    def open(cls, out_dir, mmap=True):
        """The forest in ``out_dir``, memory-mapped (``mmap=False``: read into memory)."""
        out_dir = Path(out_dir)
        with open(out_dir / "forest.json") as f:
            meta = json.load(f)
        dirs = [out_dir / b["dir"] for b in meta["buckets"]]
        if mmap:   # every mapped array holds a file descriptor while it lives
            allow_open_files(sum(len(hierarchy_cache.array_files(d)) for d in dirs), out_dir)
        return cls([hierarchy_cache.load(d, mmap=mmap) for d in dirs])

    @property
    def n_original(self):
        """Number of original particles over all buckets."""
        return sum(h.n_original for h in self.hierarchies)

    def select(self, camera, res_y, threshold=1.0):
        """One lod.Selection per bucket (empty where a bucket is culled)."""
        return [select(h, camera, res_y, threshold) for h in self.hierarchies]

    def particles(self, selections):
        """The selected items of every bucket as one Particles (read from disk here)."""
        parts = [s.particles() for s in selections if s.n_particles]
        if not parts:
            raise ValueError("nothing of the forest is in view")
        fields = {k: np.concatenate([p.fields[k] for p in parts]) for k in parts[0].fields}
        return Particles(np.concatenate([p.positions for p in parts]),
                         np.concatenate([p.smoothing_length for p in parts]),
                         np.concatenate([p.mass for p in parts]),
                         np.concatenate([p.density for p in parts]), fields)
