"""Integrals of a 3D kernel that the maps need, in units of h (dimensionless).

* ``column_table(kernel)``: the column F(q) = int w(sqrt(q^2 + s^2)) ds over the whole line
  at impact parameter q, tabulated from the kernel's closed-form partial column on a
  uniform grid in q^2 and read back by linear interpolation (``column``). The measured
  error of that reading is ``COLUMN_TABLE_ERROR`` of F(0) (tests/sph_volume/views guard it).
* ``cylinder_mass(kernel, R)``: the share of the kernel's mass within distance R of a line
  through its centre, in closed form: 1 - 4 pi int_R^2 q w(q) sqrt(q^2 - R^2) dq, each
  polynomial piece of w integrated exactly with the line moments of kernels.py.
* ``corner_integral(kernel, X, Y)``: G(X, Y) = int_0^X int_0^Y F(sqrt(x^2 + y^2)) dy dx
  (signed by the signs of X and Y). A pixel's integral of the column is the difference
  of G at its four corners. G is split along the rectangle's diagonal into two right
  triangles with a vertex at the centre; over the triangle with leg a along x and far side
  x = a, 0 <= y <= b, polar coordinates give
  T(a, b) = int_0^b C(sqrt(a^2 + t^2)) a / (a^2 + t^2) dt with C(R) = cylinder_mass / 2 pi,
  integrated by Gauss-Legendre on the pieces between the kernel's knots (where C is
  smooth), and in closed form beyond the support, where C = 1 / 2 pi.
"""
from __future__ import annotations

import numpy as np

from ..kernels import _line_moments

#: Nodes of the column table in q^2 on [0, support^2].
COLUMN_TABLE_NODES = 1 << 16
#: Bound on the error of the table's linear reading, as a fraction of F(0): measured on
#: 10^6 random q against the closed form, 2.2e-9 (cubic spline) and 6.7e-9 (Wendland C2);
#: tests/sph_volume/views checks it.
COLUMN_TABLE_ERROR = 1e-8
#: Gauss-Legendre nodes per smooth piece of T(a, b): 16 give G within 1.1e-13 (cubic
#: spline) and 1.0e-12 (Wendland C2) of 96 nodes on 2e4 random corners (G ranges over
#: [-1/4, 1/4]); tests/sph_volume/views checks 3e-12.
CORNER_NODES = 16

_tables = {}


def column_exact(kernel, q):
    """F(q): the kernel's column at impact parameter q (units of h), closed form."""
    return 2.0 * kernel.partial_column(np.asarray(q, np.float64), kernel.support)


def column_table(kernel):
    """(F at q^2 = 0, ds, ..., support^2, one trailing zero, 1 / ds) for ``column``."""
    table = _tables.get(kernel.name)
    if table is None:
        s = np.linspace(0.0, kernel.support ** 2, COLUMN_TABLE_NODES + 1)
        values = np.append(column_exact(kernel, np.sqrt(s)), 0.0)
        values[-2] = 0.0
        table = (values, COLUMN_TABLE_NODES / kernel.support ** 2)
        _tables[kernel.name] = table
    return table


def column(kernel, q2):
    """F at q^2 = ``q2`` (units of h) read from the table; zero beyond the support."""
    values, scale = column_table(kernel)
    x = np.minimum(q2 * scale, COLUMN_TABLE_NODES)
    i = x.astype(np.int64)
    f = x - i
    return values[i] * (1.0 - f) + values[i + 1] * f


def cylinder_mass(kernel, R):
    """Share of the kernel's mass within distance R (units of h) of an axis through its
    centre: 0 at R = 0, 1 for R >= support."""
    R = np.asarray(R, np.float64)
    b = R * R
    outside = np.zeros(R.shape)
    for (q_lo, q_hi), coefficients in kernel.pieces:
        s_lo = np.sqrt(np.maximum(q_lo * q_lo - b, 0.0))
        s_hi = np.sqrt(np.maximum(q_hi * q_hi - b, 0.0))
        degree = len(coefficients) + 1
        hi, lo = _line_moments(b, s_hi, degree), _line_moments(b, s_lo, degree)
        # int q^(n+1) sqrt(q^2 - R^2) dq = int q^n s^2 ds = J_(n+2) - R^2 J_n (s^2 = q^2 - b)
        for n, c in enumerate(coefficients):
            if c:
                outside += c * ((hi[n + 2] - lo[n + 2]) - b * (hi[n] - lo[n]))
    return 1.0 - 4.0 * np.pi / kernel.norm * outside


def _triangle(kernel, a, b, nodes):
    """T(a, b) for a, b >= 0 (arrays of one shape): the column's integral over the triangle
    (0, 0), (a, 0), (a, b)."""
    x, wts = np.polynomial.legendre.leggauss(nodes)
    total = np.zeros(a.shape)
    ok = a > 0.0
    a, b = a[ok], b[ok]
    a2 = a * a
    part = np.zeros(a.shape)
    t_start = np.zeros(a.shape)
    edges = list(kernel.knots()) + [kernel.support]
    for k in edges:
        t_end = np.minimum(b, np.sqrt(np.maximum(k * k - a2, 0.0)))
        half = 0.5 * (t_end - t_start)
        run = half > 0.0
        if run.any():
            t = (t_start[run] + half[run])[:, None] + half[run][:, None] * x
            r2 = a2[run][:, None] + t * t
            c = cylinder_mass(kernel, np.sqrt(r2)) / (2.0 * np.pi)
            part[run] += half[run] * ((c * a[run][:, None] / r2) @ wts)
        t_start = np.maximum(t_start, t_end)
    # beyond the support the whole wedge's mass is in: C = 1 / 2 pi
    part += (np.arctan2(b, a) - np.arctan2(t_start, a)) / (2.0 * np.pi)
    total[ok] = part
    return total


def corner_integral(kernel, X, Y, nodes=CORNER_NODES):
    """G(X, Y) = int_0^X int_0^Y F(sqrt(x^2 + y^2)) dy dx, X and Y in units of h (arrays
    of one shape; signed: odd in X and in Y)."""
    X = np.asarray(X, np.float64)
    Y = np.asarray(Y, np.float64)
    a = np.minimum(np.abs(X), kernel.support).ravel()
    b = np.minimum(np.abs(Y), kernel.support).ravel()
    q = _triangle(kernel, a, b, nodes) + _triangle(kernel, b, a, nodes)
    return (np.sign(X) * np.sign(Y)) * q.reshape(X.shape)


# -- G tabulated: bicubic Hermite on [0, support]^2 --------------------------------------

#: Cells of the corner table per side of [0, support].
CORNER_TABLE_CELLS = 256

_corner_tables = {}


def _edge_integral(kernel, a, b, nodes=CORNER_NODES):
    """dG/dX at (a, b) >= 0: int_0^b F(sqrt(a^2 + t^2)) dt (Gauss-Legendre between knots)."""
    x, wts = np.polynomial.legendre.leggauss(nodes)
    a2 = a * a
    total = np.zeros(a.shape)
    t_start = np.zeros(a.shape)
    for k in list(kernel.knots()) + [kernel.support]:
        t_end = np.minimum(b, np.sqrt(np.maximum(k * k - a2, 0.0)))
        half = 0.5 * np.maximum(t_end - t_start, 0.0)
        t = (t_start + half)[..., None] + half[..., None] * x
        total += half * (column_exact(kernel, np.sqrt(a2[..., None] + t * t)) @ wts)
        t_start = np.maximum(t_start, t_end)
    return total


def corner_table(kernel):
    """Per cell of the grid on [0, support]^2, the 16 coefficients c[p, q] of
    G = sum c[p, q] x^p y^q (x, y in [0, 1] across the cell), from G, dG/dX, dG/dY and
    d2G/dXdY = F at the nodes (bicubic Hermite), shape (cells, cells, 4, 4)."""
    table = _corner_tables.get(kernel.name)
    if table is not None:
        return table
    n = CORNER_TABLE_CELLS
    step = kernel.support / n
    s = np.arange(n + 1) * step
    A, B = np.meshgrid(s, s, indexing="ij")
    g = corner_integral(kernel, A, B)
    ga = _edge_integral(kernel, A, B) * step
    gb = _edge_integral(kernel, B, A) * step
    gab = column_exact(kernel, np.sqrt(A * A + B * B)) * step * step
    # Hermite basis in matrix form: f(x) = [1 x x^2 x^3] M [f0 f1 f0' f1']
    M = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [-3, 3, -2, -1], [2, -2, 1, 1]], np.float64)

    def corners(v):
        return np.stack([v[:-1, :-1], v[1:, :-1], v[:-1, 1:], v[1:, 1:]], axis=-1)

    # per cell, F[i, j] over (value/derivative in x) x (value/derivative in y):
    # x-index (f0, f1, f0', f1') from (g, ga) at x0, x1; y likewise
    c00, c10, c01, c11 = (corners(v) for v in (g, ga, gb, gab))
    F = np.empty((n, n, 4, 4))
    # F[..., i, j]: i in (x0, x1, dx0, dx1), j in (y0, y1, dy0, dy1)
    F[..., 0, 0], F[..., 1, 0], F[..., 0, 1], F[..., 1, 1] = (c00[..., 0], c00[..., 1],
                                                              c00[..., 2], c00[..., 3])
    F[..., 2, 0], F[..., 3, 0], F[..., 2, 1], F[..., 3, 1] = (c10[..., 0], c10[..., 1],
                                                              c10[..., 2], c10[..., 3])
    F[..., 0, 2], F[..., 1, 2], F[..., 0, 3], F[..., 1, 3] = (c01[..., 0], c01[..., 1],
                                                              c01[..., 2], c01[..., 3])
    F[..., 2, 2], F[..., 3, 2], F[..., 2, 3], F[..., 3, 3] = (c11[..., 0], c11[..., 1],
                                                              c11[..., 2], c11[..., 3])
    table = (np.einsum("pi,abij,qj->abpq", M, F, M).reshape(n * n, 16), n / kernel.support)
    _corner_tables[kernel.name] = table
    return table


def corner_lattice(kernel, X, Y):
    """G(X[k, i], Y[k, j]) from ``corner_table`` on each row k's lattice of corners: X (K, I)
    and Y (K, J) in units of h, result (K, J, I) (signed like ``corner_integral``). The
    Hermite basis is separable, so only the cell's coefficients are gathered per corner."""
    coefficients, scale = corner_table(kernel)
    n = CORNER_TABLE_CELLS

    def basis(v):
        t = np.minimum(np.abs(v) * scale, n)
        cell = np.minimum(t.astype(np.int64), n - 1)
        f = t - cell
        powers = np.stack([np.ones_like(f), f, f * f, f * f * f], axis=-1)
        return cell, powers * np.sign(v)[..., None]

    i, px = basis(np.asarray(X, np.float64))
    j, py = basis(np.asarray(Y, np.float64))
    c = coefficients.reshape(n * n, 4, 4)[i[:, None, :] * n + j[:, :, None]]  # K J I p q
    return np.einsum("kjip,kip->kji", np.einsum("kjipq,kjq->kjip", c, py), px)
