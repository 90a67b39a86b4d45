"""Vector fields on a plane: the interpolated in-plane vector, arrows, evenly spaced
streamlines, and a NumPy rasteriser for them (pure NumPy, float64; docs/views.md).

The plane and its pixels are those of :mod:`.maps`: ``origin`` is the image's corner,
``axis_u`` spans its ``cols`` columns and ``axis_v`` its ``rows`` rows, pixel (row j,
column i) is centred at origin + (i + 0.5) / cols axis_u + (j + 0.5) / rows axis_v.

Pixel coordinates (x, y) are continuous: x along the columns, y along the rows, pixel
(j, i) covering [i, i + 1] x [j, j + 1], so its centre is (i + 0.5, j + 0.5) and the plane
point of (x, y) is origin + x / cols axis_u + y / rows axis_v. An image ``img[j, i]``
holds pixel (x, y) at ``img[int(y), int(x)]``; row 0 lies at ``origin`` (draw it at the
bottom if axis_v points up).

Directions in pixel coordinates follow the field in the plane: a vector (w_u, w_v) along
the unit axes is drawn as (w_u, w_v du / dv) (du, dv the pixel sides), which is (w_u, w_v)
for square pixels; lengths are in pixels of side du.

* :func:`vector_map`: the vector's two in-plane components at the pixel centres (on the
  slice, Shepard-normalised by default, or density-weighted along the line of sight).
* :func:`arrows`: arrows on a regular grid, the field evaluated exactly at their bases.
* :func:`streamlines`: evenly spaced streamlines (Jobard & Lefer 1997) of the bilinear
  interpolant of the vector map; :func:`streamlines_from_map` does it for any map.
* :func:`draw_segments`: antialiased polylines composited into an RGBA float image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..particles import Particles
from .maps import _particle_data, _plane, cross_section, projection

#: Names under which readers store a vector's three components (sph_volume/io): velocity as
#: vx vy vz, Phantom's B as Bx By Bz, any other as <name>_x <name>_y <name>_z.
VECTOR_SUFFIXES = (("x", "y", "z"), ("_x", "_y", "_z"))

#: A seed may lie this fraction of d_sep from a line (its own side seeds lie at d_sep).
SEED_MARGIN = 1.0 - 1e-9

#: A streamline step is halved where the field's direction turns by more than MAX_TURN
#: radians within it; after MAX_SPLITS halvings the line stops there.
MAX_TURN = 0.05
COS_MAX_TURN = math.cos(MAX_TURN)
MAX_SPLITS = 4

#: Values a rasterised block evaluates at once.
DRAW_BLOCK_VALUES = 1 << 21


# -- which fields are vectors -------------------------------------------------------------

def vector_fields(particles):
    """The vectors these particles hold: {name: (x, y, z component field names)}.

    ``velocity`` for vx, vy, vz; ``B`` for Bx, By, Bz; ``name`` for name_x, name_y, name_z.
    """
    names = set(particles.field_names())
    found = {}
    for name in particles.field_names():
        for sx, sy, sz in VECTOR_SUFFIXES:
            stem = name[:-len(sx)]
            if stem and name.endswith(sx) and {stem + sy, stem + sz} <= names:
                found["velocity" if stem == "v" else stem] = (name, stem + sy, stem + sz)
    return found


def _components(particles, field):
    """The three component field names of ``field`` (a vector's name or three names)."""
    if not isinstance(field, str):
        try:
            names = tuple(field)
        except TypeError:
            names = ()
        if len(names) != 3 or not all(isinstance(n, str) for n in names):
            raise ValueError(f"field must be a vector's name or three field names, got {field!r}")
        missing = [n for n in names if n not in particles.field_names()]
        if missing:
            raise ValueError(f"field {field!r}: no field {missing[0]!r} in these particles; "
                             f"available: {', '.join(particles.field_names())}")
        return names
    found = vector_fields(particles)
    if field in found:
        return found[field]
    if field == "v" and "velocity" in found:
        return found["velocity"]
    listed = ", ".join(f"{k} ({' '.join(v)})" for k, v in found.items()) or "none"
    raise ValueError(f"field {field!r} is not a vector of these particles (no {field}x/y/z or "
                     f"{field}_x/_y/_z fields); vectors available: {listed}")


# -- the interpolated vector --------------------------------------------------------------

def vector_map(particles, origin, axis_u, axis_v, shape, field="velocity", mode="slice",
               normalise=True, exact=False, kernel="cubic_spline"):
    """The vector field's two in-plane components at the pixel centres.

    w_u = w . axis_u / |axis_u| and w_v = w . axis_v / |axis_v| interpolated as
    :func:`.maps.cross_section` (``mode="slice"``) or :func:`.maps.projection`
    (``mode="projection"``) interpolates a scalar, with the same plane, pixels, kernel and
    errors. ``normalise=True`` (the default, as SPLASH draws vectors): on the slice the
    Shepard-normalised sum sum_j w_j m_j/rho_j W / sum_j m_j/rho_j W; in projection the
    density-weighted mean along the line of sight, sum_j w_j m_j F / h_j^2 over
    sum_j m_j F / h_j^2 (``projection(weighted=True)``); both 0 where no particle reaches.
    ``normalise=False``: the plain SPH sum on the slice, the column of w in projection.

    Parameters
    ----------
    particles : sph_volume.Particles
        The particles.
    origin, axis_u, axis_v : array_like
        The image's corner and its two orthogonal sides (3-vectors, world units).
    shape : tuple of int
        (rows, cols): rows along ``axis_v``, columns along ``axis_u``.
    field : str or sequence of three str
        A vector's name (``vector_fields``: "velocity", "B", ...) or three field names.
    mode : {"slice", "projection"}
        The plane's cross-section or the projection along its normal.
    normalise : bool
        See above.
    exact : bool
        Projection only: each pixel's average over its area (``projection(exact=True)``).
    kernel : str
        A name of ``sph_volume.KERNELS``.

    Returns
    -------
    ndarray
        (2, rows, cols) float64: w_u, w_v (``wu, wv = vector_map(...)``).

    Raises
    ------
    ValueError
        Naming the argument: field (no such vector: lists those available), mode, exact,
        and those of :func:`.maps.cross_section`.
    """
    if mode not in ("slice", "projection"):
        raise ValueError(f"mode must be 'slice' or 'projection', got {mode!r}")
    if exact and mode != "projection":
        raise ValueError("exact=True needs mode='projection' (slices are point samples)")
    _, _, uh, vh, _, _, _ = _plane(origin, axis_u, axis_v, shape)
    names = _components(particles, field)
    pos, h, m, rho, _ = _particle_data(particles, "density")   # checks the arrays
    w = np.stack([np.asarray(particles.scalar(n), dtype=np.float64) for n in names], axis=1)
    # the two components as scalar fields of the same particles: the scalar maps then
    # interpolate them with exactly their conventions, checks and errors
    inplane = Particles(pos, h, m, rho, {"_wu": w @ uh, "_wv": w @ vh})
    if mode == "slice":
        maps = [cross_section(inplane, origin, axis_u, axis_v, shape, f, normalise=normalise,
                              kernel=kernel) for f in ("_wu", "_wv")]
    else:
        maps = [projection(inplane, origin, axis_u, axis_v, shape, f, weighted=normalise,
                           exact=exact, kernel=kernel) for f in ("_wu", "_wv")]
    return np.stack(maps)


# -- arrows -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Arrows:
    """Arrows on a grid of an image of ``shape`` (rows, cols); K arrows, row-major.

    Attributes
    ----------
    base_px : ndarray
        (K, 2) pixel coordinates (x, y) of each arrow's tail.
    base_plane : ndarray
        (K, 2) the same points in the plane: world distances from ``origin`` along the
        unit axis_u and axis_v.
    vector : ndarray
        (K, 2) the field's in-plane components (w_u, w_v) there (the field's units).
    tip_px : ndarray
        (K, 2) pixel coordinates of each arrow's head: base_px + scale (w_u, w_v du / dv).
    length_px : ndarray
        (K,) scale |w|: arrow lengths in pixels (of side du).
    scale : float
        Pixels per unit of the field (pass it back to fix arrow lengths across frames).
    grid : tuple of int
        (rows, cols) of the arrow grid.
    """

    base_px: np.ndarray
    base_plane: np.ndarray
    vector: np.ndarray
    tip_px: np.ndarray
    length_px: np.ndarray
    scale: float
    grid: tuple

    def polylines(self, head=0.3, angle_deg=25.0):
        """Each arrow as a shaft [base, tip] and a head [left, tip, right] (pixel
        coordinates): the head's sides ``head`` x the arrow's length, ``angle_deg`` off the
        shaft. Arrows of zero length are left out."""
        keep = self.length_px > 0
        base, tip = self.base_px[keep], self.tip_px[keep]
        back = (base - tip) * head
        c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
        left = tip + np.stack([c * back[:, 0] - s * back[:, 1], s * back[:, 0] + c * back[:, 1]], 1)
        right = tip + np.stack([c * back[:, 0] + s * back[:, 1], -s * back[:, 0] + c * back[:, 1]],
                               1)
        return ([np.stack([b, t]) for b, t in zip(base, tip)]
                + [np.stack([a, t, b]) for a, t, b in zip(left, tip, right)])


def _positive(name, value, zero=False):
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if not (math.isfinite(x) and (x > 0 or (zero and x == 0))):
        raise ValueError(f"{name} must be a {'non-negative' if zero else 'positive'} finite "
                         f"number, got {value!r}")
    return x


def arrows(particles, origin, axis_u, axis_v, shape, field="velocity", mode="slice",
           spacing_px=16.0, length_px=None, scale=None, normalise=True, kernel="cubic_spline"):
    """Arrows of the in-plane vector on a regular grid, ``spacing_px`` pixels apart.

    The grid holds floor(cols / spacing_px) x floor(rows / spacing_px) points, centred in
    the image: x = (cols - nx spacing) / 2 + (k + 1/2) spacing, likewise y. The field is
    :func:`vector_map`'s, evaluated at exactly those points (as the pixel centres of a
    coarser plane over the same area).

    Parameters
    ----------
    particles, origin, axis_u, axis_v, shape, field, mode, normalise, kernel
        As for :func:`vector_map`.
    spacing_px : float
        Distance between neighbouring arrows, in pixels (at most the image's side).
    length_px : float, optional
        The longest arrow's length in pixels (default ``spacing_px``); ignored if ``scale``
        is given.
    scale : float, optional
        Pixels per unit of the field, to keep lengths comparable across frames.

    Returns
    -------
    Arrows
        Bases, vectors, tips, lengths and the scale used (0 when every vector is 0).
    """
    (rows, cols), o, uh, vh, _, du, dv = _plane(origin, axis_u, axis_v, shape)
    s = _positive("spacing_px", spacing_px)
    nx, ny = int(cols // s), int(rows // s)
    if nx < 1 or ny < 1:
        raise ValueError(f"spacing_px must be at most the image's side ({min(rows, cols)} px), "
                         f"got {spacing_px!r}")
    longest = s if length_px is None else _positive("length_px", length_px)
    if scale is not None:
        scale = _positive("scale", scale, zero=True)
    x0, y0 = 0.5 * (cols - nx * s), 0.5 * (rows - ny * s)
    corner = o + x0 * du * uh + y0 * dv * vh
    w = vector_map(particles, corner, nx * s * du * uh, ny * s * dv * vh, (ny, nx), field,
                   mode, normalise, kernel=kernel)
    wu, wv = w[0].ravel(), w[1].ravel()
    xs, ys = np.meshgrid(x0 + (np.arange(nx) + 0.5) * s, y0 + (np.arange(ny) + 0.5) * s)
    base = np.stack([xs.ravel(), ys.ravel()], axis=1)
    speed = np.hypot(wu, wv)
    if scale is None:
        top = float(speed.max())
        scale = longest / top if top > 0 else 0.0
    tip = base + scale * np.stack([wu, wv * (du / dv)], axis=1)
    return Arrows(base, base * np.array([du, dv]), np.stack([wu, wv], axis=1), tip,
                  scale * speed, scale, (ny, nx))


# -- streamlines --------------------------------------------------------------------------

class _Field:
    """Bilinear interpolation of a (2, rows, cols) map given at pixel centres, held at
    the edge value beyond the outer centres; ``direction`` is the unit vector or None
    where the field is below ``floor``."""

    def __init__(self, uv, floor):
        self.rows, self.cols = uv.shape[1:]
        self.u, self.v = uv[0].tolist(), uv[1].tolist()
        self.floor2 = floor * floor

    def _axis(self, x, n):
        x = min(max(x - 0.5, 0.0), n - 1.0)
        i = min(int(x), n - 2) if n > 1 else 0
        return i, min(i + 1, n - 1), x - i

    def direction(self, x, y):
        i0, i1, t = self._axis(x, self.cols)
        j0, j1, s = self._axis(y, self.rows)
        a, b = self.u[j0], self.u[j1]
        fu = (1 - s) * ((1 - t) * a[i0] + t * a[i1]) + s * ((1 - t) * b[i0] + t * b[i1])
        a, b = self.v[j0], self.v[j1]
        fv = (1 - s) * ((1 - t) * a[i0] + t * a[i1]) + s * ((1 - t) * b[i0] + t * b[i1])
        n2 = fu * fu + fv * fv
        if not n2 > self.floor2:
            return None
        n = math.sqrt(n2)
        return fu / n, fv / n


class _Occupancy:
    """Streamline points binned in square cells, for distance queries."""

    def __init__(self, cell):
        self.cell, self.cells = cell, {}

    def add(self, x, y, line, arc):
        key = (int(x // self.cell), int(y // self.cell))
        self.cells.setdefault(key, []).append((x, y, line, arc))

    def clear_of(self, x, y, radius, line=-1, arc=0.0, gap=0.0):
        """No point within ``radius`` of (x, y), except points of ``line`` less than
        ``gap`` away along it."""
        r2, reach = radius * radius, int(math.ceil(radius / self.cell))
        cx, cy = int(x // self.cell), int(y // self.cell)
        for kx in range(cx - reach, cx + reach + 1):
            for ky in range(cy - reach, cy + reach + 1):
                for px, py, pl, pa in self.cells.get((kx, ky), ()):
                    if (px - x) ** 2 + (py - y) ** 2 < r2 and not (pl == line
                                                                   and abs(pa - arc) < gap):
                        return False
        return True


def _rk4(field, x, y, h):
    """One RK4 step of the unit field: (x, y, the least cosine between the first stage's
    direction and the others), or None where the field vanishes or a stage turns back."""
    k1 = field.direction(x, y)
    if k1 is None:
        return None
    stages, least = [k1], 1.0
    for f in (0.5, 0.5, 1.0):
        k = field.direction(x + f * h * stages[-1][0], y + f * h * stages[-1][1])
        if k is None:
            return None
        cos = k[0] * k1[0] + k[1] * k1[1]
        if cos <= 0.0:
            return None
        stages.append(k)
        least = min(least, cos)
    k1, k2, k3, k4 = stages
    return (x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            y + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), least)


def _steps(field, x, y, h, depth=0):
    """The points of one step of h, halved where the field turns by more than MAX_TURN
    within it: (points, whether the whole step was made). Where it still turns so after
    MAX_SPLITS halvings, a zero of the field is near, and the line stops."""
    end = _rk4(field, x, y, h)
    if end is not None and end[2] >= COS_MAX_TURN:
        return [end[:2]], True
    if depth == MAX_SPLITS:
        return [], False
    first, ok = _steps(field, x, y, 0.5 * h, depth + 1)
    if not ok:
        return first, False
    second, ok = _steps(field, first[-1][0], first[-1][1], 0.5 * h, depth + 1)
    return first + second, ok


def _trace(field, occupied, seed, sign, step, d_test, line, max_length):
    """Points from ``seed`` (excluded) along sign x the field, until the image's edge, a
    point closer than d_test to another line (or to this one, further than 3 d_test back
    along it), a zero of the field (``_steps``), a turn back, or ``max_length`` of arc."""
    x, y = seed
    points, arc, gap, last = [], 0.0, 3.0 * d_test, None
    while arc < max_length:
        new, ok = _steps(field, x, y, sign * step)
        for nx, ny in new:
            d = (nx - x, ny - y)
            if not (0.0 <= nx <= field.cols and 0.0 <= ny <= field.rows) or (
                    last is not None and d[0] * last[0] + d[1] * last[1] < 0.0):
                return points
            length = math.hypot(*d)
            if not occupied.clear_of(nx, ny, d_test, line, sign * (arc + length), gap):
                return points
            x, y, last, arc = nx, ny, d, arc + length
            points.append((x, y))
            occupied.add(x, y, line, sign * arc)
        if not ok:
            break
    return points


def streamlines_from_map(uv, separation_px=8.0, test_ratio=0.5, step_px=None, aspect=1.0,
                         max_length_px=None):
    """Evenly spaced streamlines of a vector map (Jobard & Lefer 1997).

    The field is the bilinear interpolant of ``uv`` between pixel centres, followed with
    unit speed by fourth-order Runge-Kutta steps of ``step_px`` (halved where the direction
    turns by more than MAX_TURN within a step). Each line grows both ways
    from a seed that is at least ``separation_px`` (d_sep) from every line, and stops where
    it comes within d_test = ``test_ratio`` d_sep of another line (or of itself, more than
    3 d_test back), leaves the image, or meets a zero of the field (a turn of more than
    MAX_TURN within step / 2^MAX_SPLITS, or back). New seeds lie d_sep to either side of
    each finished line's points (every d_sep / 4 along it); when none is left, the next
    point of a grid of spacing d_sep (nearest the image's centre first) that is still free
    seeds a line.

    Parameters
    ----------
    uv : array_like
        (2, rows, cols): the field's components along the columns and rows at the pixel
        centres (:func:`vector_map`'s w_u, w_v).
    separation_px : float
        d_sep, in pixels.
    test_ratio : float
        d_test / d_sep, in (0, 1].
    step_px : float, optional
        Integration step in pixels (default min(0.5, d_test / 4)).
    aspect : float
        du / dv, the pixel's width over its height: the rows' component is drawn times this
        (1 for square pixels).
    max_length_px : float, optional
        The longest line, each way from its seed (default 4 (rows + cols)).

    Returns
    -------
    list of ndarray
        Polylines, each (n, 2) pixel coordinates (x, y), n >= 2, in the order traced.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[0] != 2 or min(uv.shape[1:]) < 1:
        raise ValueError(f"uv must have shape (2, rows, cols), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError("uv must be finite")
    d_sep, d_test, step = _spacing(separation_px, test_ratio, step_px)
    rows, cols = uv.shape[1:]
    reach = 4.0 * (rows + cols) if max_length_px is None else _positive("max_length_px",
                                                                        max_length_px)
    scaled = np.stack([uv[0], uv[1] * _positive("aspect", aspect)])
    top = float(np.abs(scaled).max())
    if top == 0.0:
        return []
    field = _Field(scaled, 1e-9 * top)   # below this the direction is rounding noise
    occupied = _Occupancy(d_test)
    lines = []
    for seed in _grid_seeds(rows, cols, d_sep):
        queue = [seed]
        while queue:
            s = queue.pop()
            # d_sep less a rounding margin: a side seed lies d_sep from its own point
            if not occupied.clear_of(s[0], s[1], SEED_MARGIN * d_sep) or \
                    field.direction(*s) is None:
                continue
            line = _grow(field, occupied, s, step, d_test, len(lines), reach)
            if line is None:
                continue
            lines.append(line)
            queue.extend(_side_seeds(field, line, d_sep, step))
    return lines


def _spacing(separation_px, test_ratio, step_px):
    """d_sep, d_test and the step, checked."""
    d_sep = _positive("separation_px", separation_px)
    ratio = _positive("test_ratio", test_ratio)
    if ratio > 1.0:
        raise ValueError(f"test_ratio must be in (0, 1], got {test_ratio!r}")
    d_test = ratio * d_sep
    return d_sep, d_test, min(0.5, d_test / 4) if step_px is None else _positive("step_px",
                                                                                  step_px)


def _grow(field, occupied, seed, step, d_test, index, max_length):
    occupied.add(seed[0], seed[1], index, 0.0)
    back = _trace(field, occupied, seed, -1.0, step, d_test, index, max_length)
    ahead = _trace(field, occupied, seed, 1.0, step, d_test, index, max_length)
    if not back and not ahead:
        return None
    return np.array(back[::-1] + [tuple(seed)] + ahead)


def _side_seeds(field, line, d_sep, step):
    every = max(1, int(round(0.25 * d_sep / step)))
    seeds = []
    for k in range(0, len(line), every):
        d = field.direction(*line[k])
        if d is None:
            continue
        for side in (1.0, -1.0):
            x, y = line[k, 0] - side * d_sep * d[1], line[k, 1] + side * d_sep * d[0]
            if 0.0 <= x <= field.cols and 0.0 <= y <= field.rows:
                seeds.append((x, y))
    return seeds[::-1]   # popped from the end: the seeds in the line's order


def _grid_seeds(rows, cols, d_sep):
    xs = np.arange(0.5 * d_sep, cols, d_sep)
    ys = np.arange(0.5 * d_sep, rows, d_sep)
    gx, gy = np.meshgrid(xs, ys)
    order = np.argsort(np.hypot(gx - 0.5 * cols, gy - 0.5 * rows).ravel(), kind="stable")
    return [(float(gx.ravel()[k]), float(gy.ravel()[k])) for k in order]


def streamlines(particles, origin, axis_u, axis_v, shape, field="velocity", mode="slice",
                separation_px=8.0, test_ratio=0.5, step_px=None, normalise=True,
                kernel="cubic_spline"):
    """Evenly spaced streamlines of the in-plane vector: :func:`streamlines_from_map` of
    :func:`vector_map` (the same arguments), in pixel coordinates."""
    (_, _), _, _, _, _, du, dv = _plane(origin, axis_u, axis_v, shape)
    _spacing(separation_px, test_ratio, step_px)   # before the map: its arguments' errors
    uv = vector_map(particles, origin, axis_u, axis_v, shape, field, mode, normalise,
                    kernel=kernel)
    return streamlines_from_map(uv, separation_px, test_ratio, step_px, aspect=du / dv)


# -- drawing ------------------------------------------------------------------------------

def _segment_ends(polylines):
    """(S, 2) starts and ends of every polyline's segments (a single point: one dot)."""
    starts, ends = [], []
    for k, line in enumerate(polylines):
        p = np.asarray(line, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) == 0:
            raise ValueError(f"polylines[{k}] must have shape (n, 2), n >= 1, got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"polylines[{k}] must be finite")
        if len(p) == 1:
            p = np.concatenate([p, p])
        starts.append(p[:-1])
        ends.append(p[1:])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)


def _pieces(a, b, longest):
    """The segments a -> b cut into collinear pieces no longer than ``longest``."""
    n = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / longest)).astype(np.int64)
    which = np.repeat(np.arange(len(a)), n)
    k = np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n)
    t0, t1 = (k / n[which])[:, None], ((k + 1) / n[which])[:, None]
    d = (b - a)[which]
    return a[which] + t0 * d, a[which] + t1 * d


def coverage(shape, polylines, width=1.0):
    """(rows, cols) share of each pixel the polylines of ``width`` pixels cover.

    A pixel's share is min(width, 1) x clip(max(width, 1) / 2 + 1/2 - d, 0, 1), d the
    distance from its centre to the nearest segment: a one-pixel ramp across the line's
    edge, so that each cross-section of a line holds ``width`` pixels' worth of ink.
    """
    rows, cols = (int(s) for s in shape)
    width = _positive("width", width)
    a, b = _segment_ends(polylines)
    out = np.zeros(rows * cols)
    if len(a) == 0:
        return out.reshape(rows, cols)
    piece = 4.0
    a, b = _pieces(a, b, piece)
    r = 0.5 * max(width, 1.0) + 0.5   # beyond r from a segment a pixel gets nothing
    side = int(math.ceil(piece + 2 * r)) + 1
    lo = np.floor(np.minimum(a, b) - r).astype(np.int64)
    span = np.arange(side)
    step = max(1, DRAW_BLOCK_VALUES // (side * side))
    for s in range(0, len(a), step):
        sa, sb, sl = a[s:s + step], b[s:s + step], lo[s:s + step]
        ii = sl[:, 0, None] + span          # (K, side) columns
        jj = sl[:, 1, None] + span          # (K, side) rows
        px = (ii + 0.5)[:, None, :] - sa[:, 0, None, None]
        py = (jj + 0.5)[:, :, None] - sa[:, 1, None, None]
        d = sb - sa
        dd = np.maximum((d * d).sum(1), 1e-300)[:, None, None]
        t = np.clip((px * d[:, 0, None, None] + py * d[:, 1, None, None]) / dd, 0.0, 1.0)
        dist = np.hypot(px - t * d[:, 0, None, None], py - t * d[:, 1, None, None])
        c = min(width, 1.0) * np.clip(r - dist, 0.0, 1.0)
        inside = ((ii >= 0) & (ii < cols))[:, None, :] & ((jj >= 0) & (jj < rows))[:, :, None]
        keep = inside & (c > 0.0)
        flat = (jj[:, :, None] * cols + ii[:, None, :])[keep]
        np.maximum.at(out, flat, c[keep])
    return out.reshape(rows, cols)


def draw_segments(rgba, polylines, colour, width=1.0, premultiplied=False):
    """Composite antialiased polylines over an RGBA float image, in place.

    Parameters
    ----------
    rgba : ndarray
        (rows, cols, 4) float image; pixel (x, y) is ``rgba[int(y), int(x)]``.
    polylines : sequence of array_like
        Each (n, 2) pixel coordinates (x, y): :func:`streamlines`, ``Arrows.polylines()``.
    colour : sequence of float
        RGB or RGBA (alpha default 1), straight (not premultiplied).
    width : float
        Line width in pixels (:func:`coverage` says how edges are shaded).
    premultiplied : bool
        Whether ``rgba`` holds premultiplied colour (as EXR does) or straight colour (as PNG).

    Returns
    -------
    ndarray
        ``rgba``, with the lines drawn "over" it.
    """
    if not (isinstance(rgba, np.ndarray) and rgba.ndim == 3 and rgba.shape[2] == 4
            and rgba.dtype.kind == "f"):
        raise ValueError("rgba must be a (rows, cols, 4) float array")
    c = np.asarray(colour, dtype=np.float64).ravel()
    if c.shape not in ((3,), (4,)) or not np.all(np.isfinite(c)):
        raise ValueError(f"colour must be 3 or 4 finite numbers, got {colour!r}")
    rgb, alpha = c[:3], (c[3] if len(c) == 4 else 1.0)
    src = alpha * coverage(rgba.shape[:2], polylines, width)[..., None]
    dst_a = rgba[..., 3:4].astype(np.float64)
    out_a = src + dst_a * (1.0 - src)
    if premultiplied:
        rgba[..., :3] = rgb * src + rgba[..., :3] * (1.0 - src)
    else:
        num = rgb * src + rgba[..., :3] * dst_a * (1.0 - src)
        rgba[..., :3] = np.divide(num, out_a, out=np.zeros_like(num), where=out_a > 0)
    rgba[..., 3:4] = out_a
    return rgba


def pixel_to_world(points_px, origin, axis_u, axis_v, shape):
    """World points of pixel coordinates (..., 2): origin + x / cols axis_u + y / rows
    axis_v (for drawing polylines on the plane in 3D, e.g. a POST_VIEW handler)."""
    (rows, cols), o, _, _, _, _, _ = _plane(origin, axis_u, axis_v, shape)
    p = np.asarray(points_px, dtype=np.float64)
    u, v = np.asarray(axis_u, dtype=np.float64), np.asarray(axis_v, dtype=np.float64)
    return o + (p[..., 0:1] / cols) * u + (p[..., 1:2] / rows) * v
