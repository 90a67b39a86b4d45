"""Slices and projections of SPH particles onto a plane, and ticks for their colour bars
(pure Python/NumPy; docs/views.md)."""
from .maps import cross_section, projection
from .ticks import nice_ticks, tick_label

__all__ = ["cross_section", "projection", "nice_ticks", "tick_label"]
