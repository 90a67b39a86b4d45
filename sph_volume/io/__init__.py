"""Readers: one module per format family, each returning sph_volume.Particles.

``read(path)`` picks the reader from the file's extension (and magic bytes where the
extension is ambiguous)."""
