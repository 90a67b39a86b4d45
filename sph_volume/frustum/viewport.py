"""Viewport preview logic, pure Python/NumPy (no bpy, no gpu): a Camera from a viewport's
view and projection matrices, and the progressive refinement (coarse while the view moves,
full once it settles). The Blender layer feeds it the matrices and a clock.

    state = Refinement(moving_factor=0.25, settle_seconds=0.3)
    factor = state.factor(view_key(view, projection, w, h))     # at every redraw
    if state.needs_refine():                                    # coarse image on screen:
        schedule a redraw in state.remaining() seconds

The factor multiplies the preview's width and height (``scaled_size``). The very first view
counts as a change: it is drawn coarse first, then refined.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .camera import Camera


def camera_from_matrices(view_matrix, projection_matrix):
    """The Camera of an OpenGL-style perspective view (what Blender's region_data gives:
    view_matrix world -> view, window_matrix view -> clip).

    fov_y = 2 atan(1 / P[1][1]), aspect = P[1][1] / P[0][0], near/far from P[2][2] and
    P[2][3]; position and rotation (columns right, up, back) from the inverse view matrix.
    Off-centre projections (P[0][2], P[1][2] != 0: lens shift, a zoomed camera view) become
    the camera's window shift: ndc_x = P00 x / d - P02 = (x / d - shift_x) / tan_x, so
    shift_x = P02 / P00 (and shift_y likewise). Raises ValueError for an orthographic
    projection."""
    v = np.asarray(view_matrix, dtype=np.float64).reshape(4, 4)
    p = np.asarray(projection_matrix, dtype=np.float64).reshape(4, 4)
    if abs(p[3, 3]) > 1e-6 or abs(p[3, 2] + 1.0) > 1e-6:
        raise ValueError("only perspective projections are supported (this one is "
                         "orthographic)")
    inv = np.linalg.inv(v)
    rot = inv[:3, :3] / np.linalg.norm(inv[:3, :3], axis=0)
    # re-orthonormalise float32 noise away (Gram-Schmidt on back, then up)
    back = rot[:, 2] / np.linalg.norm(rot[:, 2])
    up = rot[:, 1] - back * (rot[:, 1] @ back)
    up /= np.linalg.norm(up)
    rot = np.column_stack([np.cross(up, back), up, back])
    p22, p23 = p[2, 2], p[2, 3]
    near = p23 / (p22 - 1.0)
    far = p23 / (p22 + 1.0) if abs(p22 + 1.0) > 1e-12 else near * 1e8
    return Camera(inv[:3, 3], rot, 2.0 * math.atan(1.0 / p[1, 1]), p[1, 1] / p[0, 0],
                  near, far, shift_x=p[0, 2] / p[0, 0], shift_y=p[1, 2] / p[1, 1])


def window_depth(view_depth, projection_matrix):
    """Window depth in [0, 1] (OpenGL depth range) of positive view depths under P."""
    p = np.asarray(projection_matrix, dtype=np.float64).reshape(4, 4)
    z = np.asarray(view_depth, dtype=np.float64)
    return np.clip(0.5 * (-p[2, 2] + p[2, 3] / z) + 0.5, 0.0, 1.0)


def view_key(view_matrix, projection_matrix, width, height, decimals=6):
    """A hashable summary of a view: both 4x4 matrices rounded to ``decimals`` decimal
    places (float32 noise between redraws of an unchanged view is not a change) and the
    region size."""
    def rounded(m):
        return tuple(round(float(v), decimals) + 0.0 for row in m for v in row)
    return rounded(view_matrix), rounded(projection_matrix), int(width), int(height)


def scaled_size(width, height, factor, minimum=4):
    """(w, h) of a preview drawn at ``factor`` of width x height, at least ``minimum``
    pixels a side (never more than the full size)."""
    w = min(int(width), max(minimum, int(math.ceil(width * factor))))
    h = min(int(height), max(minimum, int(math.ceil(height * factor))))
    return max(1, w), max(1, h)


class Refinement:
    """The resolution factor for the next redraw, from the time since the view last changed.

    ``moving_factor`` while the view changed less than ``settle_seconds`` ago, 1.0 after."""

    def __init__(self, moving_factor=0.25, settle_seconds=0.3, clock=time.monotonic):
        if not 0.0 < moving_factor <= 1.0:
            raise ValueError(f"moving_factor must be in (0, 1], got {moving_factor}")
        if settle_seconds < 0:
            raise ValueError(f"settle_seconds must be >= 0, got {settle_seconds}")
        self.moving_factor = float(moving_factor)
        self.settle_seconds = float(settle_seconds)
        self.clock = clock
        self._key = None
        self._changed_at = None
        self._last_factor = None

    def _now(self, now):
        return self.clock() if now is None else float(now)

    def factor(self, key, now=None):
        """Note the view ``key`` of this redraw and return the factor to draw it at."""
        now = self._now(now)
        if self._changed_at is None or key != self._key:
            self._key, self._changed_at = key, now
        settled = now - self._changed_at >= self.settle_seconds
        self._last_factor = 1.0 if settled else self.moving_factor
        return self._last_factor

    def needs_refine(self):
        """True when the last image drawn was coarse: another redraw will refine it."""
        return self._last_factor is not None and self._last_factor < 1.0

    def remaining(self, now=None):
        """Seconds until the current view counts as settled (0 when it already does)."""
        if self._changed_at is None:
            return 0.0
        return max(0.0, self.settle_seconds - (self._now(now) - self._changed_at))

    def reset(self):
        """Forget the view and the last factor: the next redraw counts as a new view."""
        self._key = self._changed_at = self._last_factor = None
