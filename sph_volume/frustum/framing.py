"""Frame a camera on particles, as Blender's *View > Frame Selected* does for meshes: keep
the camera's orientation and lens, move it so that every particle's support is inside the
frame (the data filling it), and fit the clip range around the supports.

Perspective: in the camera's own axes (x right, y up, z forward, about the data's centre),
a support (centre x, y, z, radius r) is inside the right side plane of half-angle
tan_x when x - e_x + r sec_x <= tan_x (z + D), for the eye at (e_x, e_y, -D); the left
plane likewise with -x. The tightest eye is then e_x = (A - B) / 2 and D = (A + B) /
(2 tan_x), with A = max(x + r sec - tan z) and B = max(-x + r sec - tan z); the same in y,
and D is the larger of the two. A support inside the frustum cannot hold the eye (its apex),
so the framed camera is outside every support. Orthographic: the window is the supports'
extent across the view, the eye in front of the nearest."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Room left around the supports: the frame is this much wider than the tightest fit.
FRAME_MARGIN = 1.05


@dataclass(frozen=True)
class Framing:
    """Where the framed camera goes: its eye, its clip range and (orthographic) window."""

    eye: np.ndarray            # (3,) world position; the orientation is the camera's own
    clip_start: float
    clip_end: float
    ortho_scale: float = 0.0   # orthographic: the window's span on its fitted side


def _side_fit(across, depth, radius, tan):
    """(offset of the eye across, distance back) that fits the supports between the two
    side planes of half-angle ``tan`` (see the module notes)."""
    reach = radius * np.sqrt(1.0 + tan * tan)
    a = np.max(across + reach - tan * depth)
    b = np.max(-across + reach - tan * depth)
    return 0.5 * (a - b), 0.5 * (a + b) / tan


def frame_supports(rotation, tan_x: float, tan_y: float, positions, radii,
                   ortho_aspect: float | None = None,
                   margin: float = FRAME_MARGIN) -> Framing:
    """The framing of supports (``positions`` (N, 3), ``radii``) for a camera of world
    ``rotation`` (columns right, up, backward) and half-angles tan_x, tan_y (perspective),
    or an orthographic one (``ortho_aspect`` = width / height, tan_x and tan_y unused)."""
    rotation = np.asarray(rotation, np.float64)
    positions = np.asarray(positions, np.float64)
    radii = np.broadcast_to(np.asarray(radii, np.float64), (len(positions),))
    centre = 0.5 * (positions.min(axis=0) + positions.max(axis=0))
    local = (positions - centre) @ rotation          # x right, y up, z backward
    x, y, z = local[:, 0], local[:, 1], -local[:, 2]  # z forward
    if ortho_aspect is not None:
        return _frame_ortho(rotation, centre, x, y, z, radii, ortho_aspect, margin)
    ex, dx = _side_fit(x, z, radii, tan_x / margin)
    ey, dy = _side_fit(y, z, radii, tan_y / margin)
    back = max(dx, dy)
    eye = centre + rotation @ np.array([ex, ey, back])
    depth = z + back
    near = float(np.min(depth - radii))
    far = float(np.max(depth + radii))
    return Framing(eye, max(0.5 * near, far * 1e-6), 1.1 * far)


def _frame_ortho(rotation, centre, x, y, z, radii, aspect, margin):
    lo_x, hi_x = np.min(x - radii), np.max(x + radii)
    lo_y, hi_y = np.min(y - radii), np.max(y + radii)
    width, height = margin * (hi_x - lo_x), margin * (hi_y - lo_y)
    # Blender's AUTO sensor fit: the window's span is along the image's longer side
    scale = max(width, height * aspect) if aspect >= 1.0 else max(height, width / aspect)
    front = float(np.max(radii - z))              # in front of the nearest support
    span = float(np.max(z + radii)) + front
    eye = centre + rotation @ np.array([0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y),
                                        front + 0.05 * span])
    return Framing(eye, 0.01 * span, 1.2 * span, ortho_scale=float(scale))


def inside_supports(point, positions, radii) -> bool:
    """Whether ``point`` lies inside any particle's support (a camera there starts every
    ray in the fog)."""
    d2 = np.sum((np.asarray(positions, np.float64) - np.asarray(point, np.float64)) ** 2,
                axis=1)
    return bool(np.any(d2 < np.asarray(radii, np.float64) ** 2))
