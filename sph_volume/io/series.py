"""Time series: many snapshot files as one dataset whose steps map onto Blender frames.

A series comes from

* a folder: every file in it that a reader recognises by extension (the most common
  format wins when several are mixed), in natural order (``snap_2`` before ``snap_10``);
* a numbered pattern: ``"out/snap_####.h5"`` (one ``#`` per digit, zero padded),
  ``"out/snap_%04d.h5"``, ``"out/snap_{:04d}.h5"`` or a glob with ``*`` for the number
  (``"out/snap_*.h5"``). With ``timing="numbers"`` (default) the numbers are the steps,
  spaced by their common stride, so the files' own timing is kept: a gap (1, 10, 20, 30,
  41 when every tenth frame was kept) is a *missing step*, whose frames hold the last
  existing step before it; the gaps are listed in ``warnings``. With ``timing="files"``
  every existing file is one step, one after the other;
* an explicit list of paths (a missing one holds the last existing step before it).

Frames: step i starts at ``start_frame + i * frames_per_step``. Between steps, ``mode``
``"hold"`` shows the last step started, ``"nearest"`` the step whose start frame is
nearest (ties go to the later one). Frames before the first / after the last step show
the first / last step.

Only the current step is read (and kept: reading the same step twice costs nothing);
reader options such as ``fields=`` go to every read, so only the fields in use are read.
``prefetch=True`` reads the next step in a background thread.
"""
from __future__ import annotations

import glob
import math
import os
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

from ..errors import ReaderError

#: Held by every background read while it runs; background_reads_paused() holds it to
#: keep them all out of Python for a while.
_BACKGROUND_READS = threading.Lock()

_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")
_BRACE = re.compile(r"\{:?0?(\d*)d?\}")


def natural_key(p):
    """Sort key of a path that orders its digit runs as numbers ("snap_9" before "snap_10")
    and the rest case-insensitively."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(p))]


def _pattern_to_regex(pattern):
    """(glob, regex with one number group, printf-like formatter) for a numbered pattern."""
    name = os.path.basename(pattern)
    for rx in (_HASHES, _PRINTF, _BRACE):
        m = rx.search(name)
        if m:
            if rx is _HASHES:
                width = len(m.group(0))
            else:
                width = int(m.group(1)) if m.group(1) else 0
            pre, post = name[:m.start()], name[m.end():]
            break
    else:
        if name.count("*") != 1:
            return None
        pre, post = name.split("*")
        width = 0
    regex = re.compile("^" + re.escape(pre) + r"(\d+)" + re.escape(post) + "$")

    def fmt(i):
        return os.path.join(os.path.dirname(pattern), f"{pre}{i:0{width}d}{post}")

    return os.path.join(os.path.dirname(pattern), glob.escape(pre) + "*" + glob.escape(post)), \
        regex, fmt


class Series:
    """Snapshot files mapped to frames; see the module docstring."""

    def __init__(self, source, start_frame=1, frames_per_step=1, mode="hold", format=None,
                 prefetch=False, timing="numbers", **options):
        if mode not in ("hold", "nearest"):
            raise ReaderError(str(source), f"mode must be 'hold' or 'nearest', got {mode!r}",
                              field="mode")
        if timing not in ("numbers", "files"):
            raise ReaderError(str(source), f"timing must be 'numbers' or 'files', got "
                                           f"{timing!r}", field="timing")
        self.timing = timing
        if not frames_per_step or frames_per_step <= 0:
            raise ReaderError(str(source), f"frames_per_step must be > 0, got "
                                           f"{frames_per_step!r}", field="frames_per_step")
        self.start_frame = start_frame
        self.frames_per_step = frames_per_step
        self.mode = mode
        self.format = format
        self.options = options
        self.numbers = None
        self.paths = self._resolve(source)
        if not self.paths:
            raise ReaderError(str(source), "no files found for the series", field="step")
        # which files exist, looked up once (a read checks its own file again)
        self.existing = [i for i, p in enumerate(self.paths) if p.exists()]
        if not self.existing:
            raise ReaderError(str(source), "none of the series' files exists", field="step")
        self._missing = sorted(set(range(len(self.paths))) - set(self.existing))
        self.warnings = self._gap_warnings()
        self._cache = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=1) if prefetch else None
        self._pending = {}

    # -- building the list of steps ----------------------------------------------------
    def _resolve(self, source):
        from . import FORMATS
        from ._common import matches_extension
        if isinstance(source, (list, tuple)):
            return [Path(p) for p in source]
        s = os.fspath(source)
        if os.path.isdir(s):
            files = [Path(s) / f for f in os.listdir(s) if (Path(s) / f).is_file()]
            by_fmt = {}
            for p in files:
                name = p.name.lower()
                for fmt in FORMATS:
                    if fmt.extensions and matches_extension(name, fmt.extensions):
                        by_fmt.setdefault(fmt.extensions, []).append(p)
                        break
            if not by_fmt:
                raise ReaderError(s, "folder holds no file with a known extension",
                                  field="step")
            best = max(by_fmt.values(), key=len)
            return sorted(best, key=natural_key)
        parsed = _pattern_to_regex(s)
        if parsed is None:
            if os.path.exists(s):
                return [Path(s)]
            raise ReaderError(s, "not a folder, a numbered pattern (####, %04d, {:04d}, *) "
                                 "or an existing file", field="step")
        gl, regex, fmt = parsed
        found = {}
        for p in glob.glob(gl):
            m = regex.match(os.path.basename(p))
            if m:
                found[int(m.group(1))] = Path(p)
        if not found:
            raise ReaderError(s, "no file matches the pattern", field="step")
        nums = sorted(found)
        if self.timing == "files":
            self.numbers = nums
            return [found[i] for i in nums]
        stride = 0
        for a, b in zip(nums, nums[1:]):
            stride = math.gcd(stride, b - a)
        stride = stride or 1
        self.numbers = list(range(nums[0], nums[-1] + 1, stride))
        return [found.get(i, Path(fmt(i))) for i in self.numbers]

    def _gap_warnings(self):
        missing = self.missing_steps()
        if not missing:
            return []
        label = [str(self.numbers[i]) if self.numbers else str(i) for i in missing]
        shown = ", ".join(label[:8]) + (", ..." if len(label) > 8 else "")
        return [f"{len(missing)} of {len(self)} steps have no file (numbers {shown}); "
                "their frames hold the last existing step"]

    # -- frames <-> steps --------------------------------------------------------------
    def __len__(self):
        return len(self.paths)

    @property
    def end_frame(self):
        """The frame of the last step."""
        return self.frame_for_step(len(self) - 1)

    def frame_for_step(self, i):
        """The frame at which step ``i`` begins."""
        return self.start_frame + i * self.frames_per_step

    def step_for_frame(self, frame):
        """The step shown at ``frame``: the last one begun (``mode="hold"``) or the nearest
        (``mode="nearest"``), clamped to the series."""
        t = (frame - self.start_frame) / self.frames_per_step
        i = math.floor(t + 1e-9) if self.mode == "hold" else math.floor(t + 0.5)
        return min(max(int(i), 0), len(self) - 1)

    def missing_steps(self):
        """Steps without a file (when the series was opened)."""
        return list(self._missing)

    def existing_step(self, i):
        """Step ``i`` if its file exists, else the last existing step before it (the
        first existing one when none precedes it)."""
        before = [j for j in self.existing if j <= i]
        return before[-1] if before else self.existing[0]

    # -- reading -----------------------------------------------------------------------
    def _load(self, i):
        from . import read, sniff
        p = self.paths[i]
        if not p.exists():   # deleted since the series was opened
            label = f"step {i}" + (f" (number {self.numbers[i]})" if self.numbers else "")
            raise ReaderError(p, f"{label} of the series is missing: no such file",
                              field="step")
        fmt = self.format or sniff(p)
        parts = read(p, format=fmt, **self.options)
        self.format = fmt   # detected once, from the first file that reads, for every step
        return parts

    def _load_in_background(self, i):
        with _BACKGROUND_READS:
            return self._load(i)

    def read_step(self, i):
        """The particles of step ``i`` (of the last existing step before it, for a gap)."""
        if not 0 <= i < len(self):
            raise ReaderError(str(self.paths[0].parent), f"step {i} outside 0..{len(self) - 1}",
                              field="step")
        i = self.existing_step(i)
        with self._lock:
            if i in self._cache:
                parts = self._cache[i]
            else:
                fut = self._pending.pop(i, None)
                parts = fut.result() if fut is not None else self._load(i)
                self._cache = {i: parts}  # only the current step stays in memory
        nxt = next((j for j in self.existing if j > i), None)
        if self._pool is not None and nxt is not None:
            with self._lock:
                if nxt not in self._pending and nxt not in self._cache:
                    self._pending = {nxt: self._pool.submit(self._load_in_background, nxt)}
        return parts

    def read_frame(self, frame):
        """The particles shown at ``frame`` (see :meth:`step_for_frame`)."""
        return self.read_step(self.step_for_frame(frame))

    def close(self):
        """Stop the prefetching thread, if any (waits for a read in progress)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def open_series(source, **kw):
    """A :class:`Series` (same arguments)."""
    return Series(source, **kw)


def numbered_pattern(path):
    """The '####' pattern of a numbered file: out/snap_0042.h5 -> out/snap_####.h5.

    The last run of digits in the file name is the step number (same width); a name
    without digits raises ReaderError."""
    name = os.path.basename(os.fspath(path))
    runs = list(re.finditer(r"\d+", name))
    if not runs:
        raise ReaderError(path, "file name has no step number to build a series from",
                          field="step")
    m = runs[-1]
    return os.path.join(os.path.dirname(os.fspath(path)),
                        name[:m.start()] + "#" * len(m.group(0)) + name[m.end():])


@contextmanager
def background_reads_paused():
    """While inside, no series reads a step in the background: each prefetch in progress
    is finished first, and the next waits (in C, outside Python) until the end. For work
    during which another Python thread must not run: Blender 4.5's throw-away render,
    which makes a background process's GPU context, crashed about one time in three
    with a prefetch reading beside it."""
    with _BACKGROUND_READS:
        yield
