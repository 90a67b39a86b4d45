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


class ReaderError(SPHVolumeError, ValueError):
    """A file that cannot be read as the format it claims to be."""

    def __init__(self, path, message, *, field=None):
        self.path, self.field = str(path), field
        what = f" [{field}]" if field else ""
        super().__init__(f"{path}{what}: {message}")
