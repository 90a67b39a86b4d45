"""The errors sph_volume raises on bad input.

Every error names where the problem is (file, field, index) so that a user can fix
the data; the Blender layer turns them into reports instead of tracebacks.
"""


class SPHVolumeError(Exception):
    """Base class of every error this package raises on purpose."""


class ParticleDataError(SPHVolumeError, ValueError):
    """Particle arrays that break an invariant (non-finite, h <= 0, rho <= 0, ...)."""

    def __init__(self, message, *, field=None, index=None, value=None, source=None):
        self.field, self.index, self.value, self.source = field, index, value, source
        where = f"{source}: " if source else ""
        super().__init__(where + message)


MAX_MESSAGE = 300


def printable_line(text, limit=MAX_MESSAGE):
    """One line of printable characters, at most ``limit`` long (garbage in a corrupt
    file's names must not flood a report)."""
    s = "".join(c if c.isprintable() else "?" for c in " ".join(str(text).split()))
    return s if len(s) <= limit else s[:max(0, limit - 3)] + "..."


class ReaderError(SPHVolumeError, ValueError):
    """A file that cannot be read as the format it claims to be.

    ``str(err)`` is one printable line of at most 300 characters naming the file (its tail
    if the path is long), the field (as the file calls it) and the problem."""

    def __init__(self, path, message, *, field=None):
        self.path = str(path)
        self.field = None if field is None else printable_line(field, 60)
        where = self.path if len(self.path) <= 160 else "..." + self.path[-157:]
        where = printable_line(where, 160)
        what = f" [{self.field}]" if self.field else ""
        text = str(message).strip() or "unreadable (no detail from the library)"
        head = f"{where}{what}: "
        super().__init__(head + printable_line(text, MAX_MESSAGE - len(head)))
