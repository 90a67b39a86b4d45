"""A 1D cut: the SPH fields at evenly spaced points of a segment (pure NumPy, float64).

A(r) = sum_j A_j m_j / rho_j W(|r - r_j|, h_j) at each sample, summed exactly over every
particle whose support reaches it (sph_volume.neighbours.sph_sum; for density the weight
is m_j itself, as in cross_section).
"""
from __future__ import annotations

import numpy as np

from ..neighbours import sph_sum
from .maps import _kernel, _particle_data, _vector


def line_cut(particles, start, end, samples, fields=("density",), kernel="cubic_spline"):
    """The fields at ``samples`` evenly spaced points from ``start`` to ``end`` (both
    included).

    Returns
    -------
    (distance, points, values)
        distance (S,) from ``start``; points (S, 3); values {field: (S,) float64}.

    Raises
    ------
    ValueError
        Naming the argument: start, end (not finite 3-vectors), samples (an integer >= 2),
        fields (empty, or a name the particles lack), kernel, particles.
    """
    a, b = _vector("start", start), _vector("end", end)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
    if isinstance(fields, str) or not len(fields):
        raise ValueError(f"fields must be a non-empty sequence of field names, got {fields!r}")
    k = _kernel(kernel)
    s = np.linspace(0.0, 1.0, int(samples))
    points = a + s[:, None] * (b - a)
    weights = []
    for name in fields:
        pos, h, m, rho, values = _particle_data(particles, name)
        weights.append(m if values is None else values * m / rho)
    sums = sph_sum(particles.positions, particles.smoothing_length, np.stack(weights, 1),
                   points, k)
    return s * float(np.linalg.norm(b - a)), points, \
        {name: sums[:, i] for i, name in enumerate(fields)}
