"""SPH kernels in 3D, all in the *support 2h* convention: W(r, h) = w(r / h) / h^3, zero for
r >= 2h.

Conventions of other codes (SWIFT's gamma_K, GADGET's HSML = full support, yt's
"smoothing length" = full support) are converted to this one by the readers.

The GLSL counterparts live in gpu_shaders/kernels.glsl; keep the two in step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Kernel:
    """An SPH kernel: its name, support radius (in units of h) and id in the shaders, with
    its dimensionless profile ``w(q)``, ``W(r, h)`` (call) and line integrals."""

    name: str
    support: float  # support radius in units of h (2 for both kernels here)
    glsl_id: int    # selects the kernel in kernels.glsl

    def w(self, q):
        """Dimensionless kernel w(q), q = r/h; W(r, h) = w(r/h) / h^3."""
        raise NotImplementedError

    def __call__(self, r, h):
        """W(r, h) = w(r / h) / h^3 at distance ``r`` for smoothing length ``h``."""
        h = np.asarray(h, dtype=np.float64)
        return self.w(np.asarray(r, dtype=np.float64) / h) / h ** 3

    def column(self, b, h, n_nodes=64):
        """Column density: the integral of W along a line at impact parameter b.

        Gauss-Legendre quadrature in the line coordinate on [0, sqrt(R^2 - b^2)], split at
        the kernel's inner knot (where w has a kink) so each piece is a polynomial in
        l^2 only through a square root; 64 nodes per piece give about 1e-12 relative.
        """
        b = np.atleast_1d(np.asarray(b, dtype=np.float64))
        h = float(h)
        x, wts = np.polynomial.legendre.leggauss(n_nodes)
        out = np.zeros_like(b)
        R = self.support * h
        edges = sorted({0.0, *[k * h for k in self.knots()], R})
        for i, bi in enumerate(b):
            if bi >= R:
                continue
            # integrate in r from b to R with dl = r dr / sqrt(r^2 - b^2); substitute
            # r = sqrt(b^2 + l^2) over l pieces whose ends hit the knots
            total = 0.0
            l_edges = [np.sqrt(max(e * e - bi * bi, 0.0)) for e in edges if e > bi]
            l_edges = [0.0] + l_edges
            for a, c in zip(l_edges[:-1], l_edges[1:]):
                if c <= a:
                    continue
                l = 0.5 * (c - a) * x + 0.5 * (c + a)
                total += 0.5 * (c - a) * np.sum(wts * self(np.sqrt(bi * bi + l * l), h))
            out[i] = 2.0 * total
        return out

    def knots(self):
        """Values of q inside the support where w has a kink (none for the base class)."""
        return ()

    #: w as polynomials in q: ((q from, q to), coefficients of q^0, q^1, ...) per piece
    pieces = ()

    def partial_column(self, beta, u):
        """G(u) = int_0^u w(sqrt(beta^2 + s^2)) ds: w along a line at impact parameter beta
        from its closest point, in closed form (float64; odd in u, constant outside the
        support). Each piece of w is a polynomial in q and q^2 = beta^2 + s^2, so every power
        integrates exactly (_line_moments). The shaders' counterpart:
        glsl/resample/partial_column.glsl."""
        beta = np.abs(np.asarray(beta, np.float64))
        u = np.asarray(u, np.float64)
        b = beta * beta
        total = np.zeros(np.broadcast(beta, u).shape)
        for (q_lo, q_hi), coefficients in self.pieces:
            s_lo = np.sqrt(np.maximum(q_lo * q_lo - b, 0.0))   # where the line enters it
            s_hi = np.sqrt(np.maximum(q_hi * q_hi - b, 0.0))
            end = np.clip(np.abs(u), s_lo, s_hi)
            degree = len(coefficients) - 1
            at_end, at_start = _line_moments(b, end, degree), _line_moments(b, s_lo, degree)
            total += sum(c * (e - a) for c, e, a in zip(coefficients, at_end, at_start))
        return np.sign(u) * total / self.norm


def _line_moments(b, u, degree):
    """J_n(u) = int_0^u q^n ds, q = sqrt(b + s^2), n = 0 .. degree, for u >= 0:
    J_n = (u q^n + n b J_(n-2)) / (n + 1), J_0 = u, J_1 from asinh(u / beta)."""
    q = np.sqrt(b + u * u)
    beta = np.sqrt(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        asinh = np.where(b > 0.0, np.arcsinh(u / np.where(b > 0.0, beta, 1.0)), 0.0)
    moments = [u, 0.5 * (u * q + b * asinh)]
    for n in range(2, degree + 1):
        moments.append((u * q ** n + n * b * moments[n - 2]) / (n + 1))
    return moments[:degree + 1]


class CubicSplineM4(Kernel):
    """Monaghan & Lattanzio M4: w(q) = (1/pi) [1 - 3/2 q^2 + 3/4 q^3] on [0,1),
    (1/4pi)(2-q)^3 on [1,2)."""

    def __init__(self):
        super().__init__("cubic_spline", 2.0, 0)

    def w(self, q):
        """The M4 profile w(q), zero for q >= 2."""
        q = np.asarray(q, dtype=np.float64)
        out = np.where(q < 1.0, 1.0 - 1.5 * q * q + 0.75 * q ** 3,
                       0.25 * np.clip(2.0 - q, 0.0, None) ** 3)
        return out / np.pi

    def knots(self):
        """The M4 spline's inner knot, q = 1."""
        return (1.0,)

    norm = np.pi
    pieces = (((0.0, 1.0), (1.0, 0.0, -1.5, 0.75)),
              ((1.0, 2.0), (2.0, -3.0, 1.5, -0.25)))   # (2 - q)^3 / 4


class WendlandC2(Kernel):
    """Wendland C2 with support 2h: w(q) = 21/(16 pi) (1 - q/2)^4 (1 + 2q) on [0, 2)."""

    def __init__(self):
        super().__init__("wendland_c2", 2.0, 1)

    def w(self, q):
        """The Wendland C2 profile w(q), zero for q >= 2."""
        q = np.asarray(q, dtype=np.float64)
        t = np.clip(1.0 - 0.5 * q, 0.0, None)
        return 21.0 / (16.0 * np.pi) * t ** 4 * (1.0 + 2.0 * q)

    norm = 16.0 * np.pi / 21.0
    pieces = (((0.0, 2.0), (1.0, 0.0, -2.5, 2.5, -15.0 / 16.0, 1.0 / 8.0)),)


KERNELS = {k.name: k for k in (CubicSplineM4(), WendlandC2())}


def get_kernel(name):
    """The kernel called ``name`` (a key of ``KERNELS``); ValueError for an unknown name."""
    try:
        return KERNELS[name]
    except KeyError:
        raise ValueError(f"unknown kernel '{name}'; known: {', '.join(KERNELS)}") from None
