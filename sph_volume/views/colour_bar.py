"""A transfer function's colour bar: where its parts go, and the bar's own pixels (pure
NumPy; gpu_shaders/overlay/colour_bar.py draws it).

Coordinates are pixels of the overlay image, x to the right and y up from its bottom-left
corner (as the GPU and blf draw), edges on integers. The bar is a column of ``bar_rows``
rows; row j (from the bottom) stands for the value at t = (j + 0.5) / bar_rows of the
transfer function's range (log10 or linear between vmin and vmax), and its colour is the
transfer function's RGB there, opaque. A tick for value v sits at
y = bar y0 + t(v) bar_rows (drawn as a line across that height to the right of the bar), its
label beside it; the title (field and units) is above the bar, the time below it.

Ticks are nice values in the units shown (``factor`` x code value: cgs where the file gives
its units, see units.py), from ``nice_ticks``; labels from ``tick_label``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .ticks import nice_ticks, tick_label


@dataclass(frozen=True)
class Tick:
    """One tick: its value shown, the transfer function's value, height and label."""

    value: float        # in the units shown
    code_value: float   # the transfer function's value (value / factor)
    y: float            # its height in the overlay's pixels
    label: str


@dataclass(frozen=True)
class ColourBarLayout:
    """Where each part of a colour bar goes (see the module docstring)."""

    width: int
    height: int
    bar: tuple          # (x0, y0, x1, y1) integer pixel edges
    ticks: tuple        # of Tick
    tick_length: int
    label_x: int        # left end of the tick labels
    title: str
    title_xy: tuple
    time: str
    time_xy: tuple
    font_size: int

    @property
    def bar_rows(self):
        """Rows of the bar (its height in pixels)."""
        return self.bar[3] - self.bar[1]

    @property
    def bar_cols(self):
        """Columns of the bar (its width in pixels)."""
        return self.bar[2] - self.bar[0]


def estimated_width(text, font_size):
    """A text's width in pixels without a font at hand (0.6 em a character: wider than the
    digits of most sans-serif fonts, so nothing is clipped)."""
    return int(math.ceil(0.6 * font_size * len(text)))


def _positive_int(name, value, least=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def colour_bar_layout(transfer, height, title="", time="", factor=1.0, font_size=12,
                      bar_width=16, max_ticks=7,
                      measure: Optional[Callable[[str], float]] = None):
    """The layout of ``transfer``'s colour bar in an overlay ``height`` pixels tall.

    ``factor``: values are shown as factor x the transfer function's (its units' factor,
    1 in code units); ``measure(text)`` gives a label's width in pixels (blf's, when
    drawing; by default ``estimated_width``). The width follows from the widest text."""
    height = _positive_int("height", height)
    font_size = _positive_int("font_size", font_size)
    bar_width = _positive_int("bar_width", bar_width)
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 0):
        raise ValueError(f"factor must be a finite number > 0, got {factor!r}")
    measure = measure or (lambda text: estimated_width(text, font_size))
    margin = max(2, font_size // 2)
    line = font_size + margin
    y0 = margin + (line if time else 0) + font_size // 2
    y1 = height - margin - (line if title else 0) - font_size // 2
    if y1 - y0 < 2:
        raise ValueError(f"height must leave the bar at least 2 rows, got {height!r} pixels "
                         f"(font_size {font_size})")
    x0, x1 = margin, margin + bar_width
    ticks = _ticks(transfer, factor, max_ticks, y0, y1)
    tick_length = max(3, font_size // 3)
    label_x = x1 + tick_length + 2
    widths = [label_x + measure(t.label) for t in ticks]
    widths += [x0 + measure(text) for text in (title, time) if text]
    width = int(math.ceil(max(widths + [x1])) + margin)
    return ColourBarLayout(width, height, (x0, y0, x1, y1), tuple(ticks), tick_length,
                           label_x, title, (x0, height - margin - font_size), time,
                           (x0, margin), font_size)


def _ticks(transfer, factor, max_ticks, y0, y1):
    lo, hi = transfer.vmin * factor, transfer.vmax * factor
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo > -math.inf) or \
            (transfer.scaling == "log" and not lo > 0):
        raise ValueError(f"factor {factor!r} takes the range [{transfer.vmin!r}, "
                         f"{transfer.vmax!r}] outside the doubles")
    out = []
    for v in nice_ticks(lo, hi, transfer.scaling, max_ticks):
        code = v / factor
        t = float(np.clip(transfer.position(code), 0.0, 1.0))
        out.append(Tick(v, code, y0 + t * (y1 - y0), tick_label(v)))
    return out


def row_positions(layout):
    """t of each bar row, bottom to top: (j + 0.5) / bar_rows."""
    return (np.arange(layout.bar_rows) + 0.5) / layout.bar_rows


def row_values(transfer, layout):
    """The transfer function's value each bar row stands for, bottom to top (float64)."""
    t = row_positions(layout)
    if transfer.scaling == "log":
        lo, hi = math.log10(transfer.vmin), math.log10(transfer.vmax)
        return 10.0 ** (lo + t * (hi - lo))
    return transfer.vmin + t * (transfer.vmax - transfer.vmin)


def bar_pixels(transfer, layout):
    """(bar_rows, bar_cols, 4) float32 RGBA, rows bottom to top: each row the transfer
    function's colour at the row's t (``row_positions``), alpha 1."""
    rgb = transfer.lookup(row_positions(layout))[:, :3]
    out = np.ones((layout.bar_rows, layout.bar_cols, 4), np.float32)
    out[..., :3] = rgb[:, None, :]
    return out


def tick_rows(layout):
    """The bar row each tick's height falls in (its value's row), bottom to top."""
    x0, y0, x1, y1 = layout.bar
    return [min(int(math.floor(t.y - y0)), layout.bar_rows - 1) for t in layout.ticks]


def place_right(images, width, height, margin=4):
    """Overlay images ((h, w, 4) premultiplied, rows bottom-up, as render_colour_bar reads
    them back) side by side from the right edge of a (height, width) canvas, each centred
    vertically; what does not fit is cut off. Returns the canvas, (height, width, 4)
    float32, rows top-down (as EXR stores them), transparent elsewhere."""
    width, height = _positive_int("width", width), _positive_int("height", height)
    canvas = np.zeros((height, width, 4), np.float32)
    right = width - margin
    for image in images:
        image = np.asarray(image, np.float32)[::-1]   # top-down
        h, w = image.shape[:2]
        left, top = right - w, (height - h) // 2
        xs, ys = max(left, 0), max(top, 0)
        xe, ye = min(right, width), min(top + h, height)
        if xe > xs and ye > ys:
            canvas[ys:ye, xs:xe] = image[ys - top:ye - top, xs - left:xe - left]
        right = left - margin
    return canvas


def over(top, bottom):
    """Premultiplied ``top`` over premultiplied ``bottom`` ((..., 4) arrays)."""
    top = np.asarray(top, np.float32)
    return top + (1.0 - top[..., 3:4]) * np.asarray(bottom, np.float32)
