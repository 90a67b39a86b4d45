"""Slices, projections and 1D cuts of SPH particles, their colour bars and units, and vector
fields on the plane as arrows and streamlines (pure Python/NumPy; docs/views.md)."""
from .colour_bar import bar_pixels, colour_bar_layout, row_values
from .cut import line_cut
from .maps import cross_section, projection
from .ticks import nice_ticks, tick_label
from .units import field_units, time_label
from .vectors import Arrows, arrows, draw_segments, streamlines, vector_map

__all__ = ["cross_section", "projection", "line_cut", "nice_ticks", "tick_label",
           "colour_bar_layout", "bar_pixels", "row_values", "field_units", "time_label",
           "Arrows", "arrows", "draw_segments", "streamlines", "vector_map"]
