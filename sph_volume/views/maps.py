"""Cross-sections and projections of SPH particles onto a plane (pure NumPy, float64).

The plane: ``origin`` is the image's corner, ``axis_u`` spans its ``cols`` columns and
``axis_v`` its ``rows`` rows (orthogonal, of any length). Pixel (row j, column i) has its
centre at origin + (i + 0.5) / cols axis_u + (j + 0.5) / rows axis_v, and covers the
rectangle around it of sides |axis_u| / cols by |axis_v| / rows. The plane's normal is
axis_u x axis_v normalised.

* :func:`cross_section`: the SPH field A(r) = sum_j A_j m_j / rho_j W(|r - r_j|, h_j) at the
  pixel centres (optionally Shepard-normalised).
* :func:`projection`: the field integrated along the normal over the whole line through
  each pixel centre, sum_j A_j m_j / rho_j F(b_j / h_j) / h_j^2 with F the kernel's column
  and b_j the particle's distance from the line (optionally the density-weighted mean
  along the line, or each pixel's average over its area: ``exact``).

Each particle touches only the pixels its support covers (see ``_footprints.py``); docs/views.md
has the conventions, the references and what the functions cost.
"""
from __future__ import annotations

import numpy as np

from ..errors import ParticleDataError
from ..kernels import get_kernel
from ._footprints import scatter
from ._kernel_integrals import column, corner_lattice

#: exact=True: particles with h below this many pixels (the larger pixel side) get each
#: pixel's integral of their column from the corner differences of G (its bicubic table,
#: _kernel_integrals.py; measured within 2e-9 of G's quadrature, relative to the
#: particle's central column, at h = 0.1 to 32 pixels); larger ones the EXACT_SAMPLES x
#: EXACT_SAMPLES Gauss-Legendre average of the column over the pixel (measured 5.3e-8 at
#: h = 32 pixels, falling as h^-4). docs/views.md has the table.
EXACT_SAMPLED_H = 32.0
EXACT_SAMPLES = 2

#: axis_u . axis_v may be at most this fraction of |axis_u| |axis_v|.
ORTHOGONAL_TOLERANCE = 1e-9


# -- arguments ----------------------------------------------------------------------------

def _vector(name, value):
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    return v


def _plane(origin, axis_u, axis_v, shape):
    """(rows, cols), origin, unit u, v and normal, pixel sides du, dv."""
    try:
        rows, cols = (int(s) for s in shape)
        exact = all(float(s) == int(s) for s in shape) and len(shape) == 2
    except (TypeError, ValueError):
        exact = False
    if not exact:
        raise ValueError(f"shape must be two integers (rows, cols), got {shape!r}")
    if rows <= 0 or cols <= 0:
        raise ValueError(f"shape must be positive (rows, cols), got {(rows, cols)}")
    o = _vector("origin", origin)
    u = _vector("axis_u", axis_u)
    v = _vector("axis_v", axis_v)
    lu, lv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    for name, length in (("axis_u", lu), ("axis_v", lv)):
        if not length > 0.0:
            raise ValueError(f"{name} must not be the zero vector")
    cosine = abs(float(np.dot(u, v))) / (lu * lv)
    if cosine > ORTHOGONAL_TOLERANCE:
        raise ValueError(f"axis_u and axis_v must be orthogonal: |cos angle| = {cosine:.3g} "
                         f"(allowed {ORTHOGONAL_TOLERANCE:g})")
    uh, vh = u / lu, v / lv
    n = np.cross(uh, vh)
    n /= np.linalg.norm(n)
    return (rows, cols), o, uh, vh, n, lu / cols, lv / rows


def _particle_data(particles, field):
    """Positions, h, m, rho and the field's values (None for density), all checked."""
    names = particles.field_names()
    if not isinstance(field, str) or field not in names:
        raise ValueError(f"field {field!r} is not one of these particles' fields; "
                         f"available: {', '.join(names)}")
    try:   # again: the arrays may have been changed since the particles were made
        particles.validate()
    except ParticleDataError as err:
        raise ValueError(f"particles: '{err.field}' is not valid; index {err.index} holds "
                         f"{err.value} ({err})") from None
    values = None
    if field != "density":
        values = np.asarray(particles.scalar(field), dtype=np.float64)
    return (particles.positions, particles.smoothing_length, particles.mass,
            particles.density, values)


def _kernel(name):
    try:
        return get_kernel(name)
    except ValueError as err:
        raise ValueError(f"kernel: {err}") from None


def _in_plane(pos, o, uh, vh, n):
    rel = pos - o
    return rel @ uh, rel @ vh, rel @ n


def _centre_range(centre, radius, pixel, count):
    """Inclusive range of pixels whose centre lies within ``radius`` of ``centre``."""
    lo = np.ceil((centre - radius) / pixel - 0.5)
    hi = np.floor((centre + radius) / pixel - 0.5)
    return (np.clip(lo, 0, count - 1).astype(np.int64), np.clip(hi, 0, count - 1).astype(np.int64),
            (hi >= 0) & (lo <= count - 1) & (lo <= hi))


def _area_range(centre, radius, pixel, count):
    """Inclusive range of pixels whose area meets [centre - radius, centre + radius]."""
    lo = np.floor((centre - radius) / pixel)
    hi = np.floor((centre + radius) / pixel)
    return (np.clip(lo, 0, count - 1).astype(np.int64), np.clip(hi, 0, count - 1).astype(np.int64),
            (hi >= 0) & (lo <= count - 1))


def _ratio(num, den):
    out = np.zeros_like(num)
    np.divide(num, den, out=out, where=den > 0.0)
    return out


# -- cross-sections -----------------------------------------------------------------------

def cross_section(particles, origin, axis_u, axis_v, shape, field="density", normalise=False,
                  kernel="cubic_spline"):
    """The SPH field on a plane, at the pixel centres.

    A(r) = sum_j A_j m_j / rho_j W(|r - r_j|, h_j) at r = origin + (i + 0.5) / cols axis_u
    + (j + 0.5) / rows axis_v for row j, column i (for ``field="density"``, A_j m_j / rho_j
    is m_j). Only particles whose support meets the plane count, each at the pixels its
    support's disc on the plane covers.

    Parameters
    ----------
    particles : sph_volume.Particles
        The particles.
    origin, axis_u, axis_v : array_like
        The image's corner and its two orthogonal sides (3-vectors, world units).
    shape : tuple of int
        (rows, cols): rows along ``axis_v``, columns along ``axis_u``.
    field : str
        A name of ``particles.field_names()``.
    normalise : bool
        Divide by sum_j m_j / rho_j W (Shepard); 0 where no particle reaches.
    kernel : str
        A name of ``sph_volume.KERNELS``.

    Returns
    -------
    ndarray
        (rows, cols) float64.

    Raises
    ------
    ValueError
        Naming the argument: shape, origin, axis_u, axis_v (not orthogonal, zero), field
        (unknown: lists the available ones), kernel, or particles (non-finite values).
    """
    shape, o, uh, vh, n, du, dv = _plane(origin, axis_u, axis_v, shape)
    k = _kernel(kernel)
    pos, h, m, rho, values = _particle_data(particles, field)
    a, b, d = _in_plane(pos, o, uh, vh, n)
    reach = k.support * h
    near = np.flatnonzero(np.abs(d) < reach)
    a, b, d, h, m, rho = a[near], b[near], d[near], h[near], m[near], rho[near]
    disc = np.sqrt(np.maximum(reach[near] ** 2 - d * d, 0.0))
    i_lo, i_hi, ok_i = _centre_range(a, disc, du, shape[1])
    j_lo, j_hi, ok_j = _centre_range(b, disc, dv, shape[0])
    keep = np.flatnonzero(ok_i & ok_j)
    a, b, d, h, m, rho = a[keep], b[keep], d[keep], h[keep], m[keep], rho[keep]
    i_lo, i_hi, j_lo, j_hi = i_lo[keep], i_hi[keep], j_lo[keep], j_hi[keep]
    inv_h = 1.0 / h

    def kernel_values(index, ii, jj):
        x = ((ii + 0.5) * du - a[index, None]) ** 2
        y = ((jj + 0.5) * dv - b[index, None]) ** 2
        r2 = x[:, None, :] + y[:, :, None] + (d[index] ** 2)[:, None, None]
        ih = inv_h[index, None, None]
        return k.w(np.sqrt(r2) * ih) * ih ** 3

    volume = m / rho
    weight = m if values is None else values[near][keep] * volume
    coefficients = [weight, volume] if normalise else [weight]
    images = scatter(shape, i_lo, i_hi, j_lo, j_hi, kernel_values, coefficients)
    return _ratio(*images) if normalise else images[0]


# -- projections --------------------------------------------------------------------------

def projection(particles, origin, axis_u, axis_v, shape, field="density", weighted=False,
               exact=False, kernel="cubic_spline"):
    """The field integrated along the plane's normal, through each pixel.

    sum_j A_j m_j / rho_j F(b_j / h_j) / h_j^2 at each pixel centre, over the whole line
    (in front of the plane and behind it), with F the kernel's column
    (``_kernel_integrals.column``: its closed form, tabulated; error below 1e-8 of F(0))
    and b_j the particle's distance from the line. For ``field="density"`` this is the
    column density sum_j m_j F / h_j^2.

    Parameters
    ----------
    particles : sph_volume.Particles
        The particles.
    origin, axis_u, axis_v : array_like
        The image's corner and its two orthogonal sides (3-vectors, world units).
    shape : tuple of int
        (rows, cols): rows along ``axis_v``, columns along ``axis_u``.
    field : str
        A name of ``particles.field_names()``.
    weighted : bool
        The density-weighted mean along the line instead: sum_j A_j m_j F / h_j^2 over
        sum_j m_j F / h_j^2 (as SPLASH draws a projected quantity); 0 where no particle
        reaches.
    exact : bool
        Each pixel's average of the column over its area instead of the value at its
        centre: a particle smaller than a pixel keeps its whole mass (sum over pixels x
        pixel area = m_j for a particle inside the image). Exact for particles with h
        below ``EXACT_SAMPLED_H`` pixels, a Gauss-Legendre average for larger ones
        (docs/views.md bounds its error).
    kernel : str
        A name of ``sph_volume.KERNELS``.

    Returns
    -------
    ndarray
        (rows, cols) float64.

    Raises
    ------
    ValueError
        Naming the argument: shape, origin, axis_u, axis_v (not orthogonal, zero), field
        (unknown: lists the available ones), kernel, or particles (non-finite values).
    """
    shape, o, uh, vh, n, du, dv = _plane(origin, axis_u, axis_v, shape)
    k = _kernel(kernel)
    pos, h, m, rho, values = _particle_data(particles, field)
    a, b, _ = _in_plane(pos, o, uh, vh, n)
    reach = k.support * h
    if values is None:
        weight = rho * m if weighted else m
    else:
        weight = values * m if weighted else values * (m / rho)
    coefficients = [weight, m] if weighted else [weight]

    if not exact:
        i_lo, i_hi, ok_i = _centre_range(a, reach, du, shape[1])
        j_lo, j_hi, ok_j = _centre_range(b, reach, dv, shape[0])
        keep = np.flatnonzero(ok_i & ok_j)
        images = _project_sampled(k, shape, du, dv, a, b, h, keep, i_lo, i_hi, j_lo, j_hi,
                                  coefficients, samples=1)
    else:
        i_lo, i_hi, ok_i = _area_range(a, reach, du, shape[1])
        j_lo, j_hi, ok_j = _area_range(b, reach, dv, shape[0])
        ok = ok_i & ok_j
        large = h >= EXACT_SAMPLED_H * max(du, dv)
        images = _project_sampled(k, shape, du, dv, a, b, h, np.flatnonzero(ok & large),
                                  i_lo, i_hi, j_lo, j_hi, coefficients, EXACT_SAMPLES)
        small = _project_exact(k, shape, du, dv, a, b, h, np.flatnonzero(ok & ~large),
                               i_lo, i_hi, j_lo, j_hi, coefficients)
        images = [x + y for x, y in zip(images, small)]
    return _ratio(*images) if weighted else images[0]


def _project_sampled(k, shape, du, dv, a, b, h, keep, i_lo, i_hi, j_lo, j_hi, coefficients,
                     samples):
    """Columns at the pixel centres (samples = 1) or averaged over each pixel by
    samples x samples Gauss-Legendre nodes."""
    a, b, h = a[keep], b[keep], h[keep]
    inv_h = 1.0 / h
    if samples == 1:
        nodes, wts = np.zeros(1), np.ones(1)
    else:
        nodes, wts = np.polynomial.legendre.leggauss(samples)
        nodes, wts = 0.5 * nodes, 0.5 * wts   # on [-1/2, 1/2], summing to 1

    def column_values(index, ii, jj):
        ih = inv_h[index, None]
        total = 0.0
        for sy, wy in zip(nodes, wts):
            y = (((jj + 0.5 + sy) * dv - b[index, None]) * ih) ** 2
            for sx, wx in zip(nodes, wts):
                x = (((ii + 0.5 + sx) * du - a[index, None]) * ih) ** 2
                total = total + (wx * wy) * column(k, x[:, None, :] + y[:, :, None])
        return total * ih[:, :, None] ** 2

    return scatter(shape, i_lo[keep], i_hi[keep], j_lo[keep], j_hi[keep], column_values,
                   [c[keep] for c in coefficients])


def _project_exact(k, shape, du, dv, a, b, h, keep, i_lo, i_hi, j_lo, j_hi, coefficients):
    """Each pixel's exact integral of the column over its area, over the area."""
    a, b, h = a[keep], b[keep], h[keep]
    inv_h = 1.0 / h
    inv_area = 1.0 / (du * dv)

    def pixel_averages(index, ii, jj):
        ih = inv_h[index, None]
        xs = np.concatenate([ii, ii[:, -1:] + 1], axis=1) * du - a[index, None]
        ys = np.concatenate([jj, jj[:, -1:] + 1], axis=1) * dv - b[index, None]
        g = corner_lattice(k, xs * ih, ys * ih)
        cell = g[:, 1:, 1:] - g[:, :-1, 1:] - g[:, 1:, :-1] + g[:, :-1, :-1]
        return cell * inv_area

    return scatter(shape, i_lo[keep], i_hi[keep], j_lo[keep], j_hi[keep], pixel_averages,
                   [c[keep] for c in coefficients])
