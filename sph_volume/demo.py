"""The bundled demo dataset: a clustered gas cloud made by our own code, SPH-consistent.

A few Plummer-like clumps plus a diffuse halo; h follows Phantom's closure
h = hfact (m / rho)^(1/3) with rho the SPH density sum, iterated to a fixed point, so
the data behaves like a real snapshot (h from the local neighbour count, rho = m (hfact/h)^3).
"""
from __future__ import annotations

import numpy as np

from .kernels import get_kernel
from .neighbours import sph_sum
from .particles import Particles


def clustered_cloud(n=20000, clumps=6, seed=1, hfact=1.2, iterations=3, total_mass=1.0):
    """A reproducible clustered gas cloud: Plummer-like clumps plus a Gaussian halo.

    Parameters
    ----------
    n : int
        Number of particles; a fifth of them form the halo, the rest the clumps.
    clumps : int
        Number of Plummer-like clumps.
    seed : int
        Seed of the random generator (the same seed gives the same cloud).
    hfact : float
        Phantom's smoothing-length factor in h = hfact (m / rho)^(1/3).
    iterations : int
        Fixed-point iterations of the SPH density sum and h.
    total_mass : float
        Mass of the whole cloud, shared equally between the particles.

    Returns
    -------
    Particles
        Positions, h, mass, SPH-consistent density and a ``temperature`` field.
    """
    rng = np.random.default_rng(seed)
    n_halo = n // 5
    n_clump = n - n_halo
    centres = rng.normal(size=(clumps, 3)) * 0.6
    scales = np.exp(rng.uniform(np.log(0.05), np.log(0.25), clumps))
    which = rng.integers(0, clumps, n_clump)
    # Plummer sphere radii: r = a / sqrt(u^(-2/3) - 1), cut at 5 a
    u = rng.uniform(0.01, 0.99, n_clump)
    r = np.minimum(scales[which] / np.sqrt(u ** (-2.0 / 3.0) - 1.0), 5 * scales[which])
    direction = rng.normal(size=(n_clump, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    clump_pos = centres[which] + direction * r[:, None]
    halo_pos = rng.normal(size=(n_halo, 3)) * 0.9
    pos = np.vstack([clump_pos, halo_pos])
    m = np.full(n, total_mass / n)
    kernel = get_kernel("cubic_spline")
    # start from the analytic density of the mixture (Plummer clumps + Gaussian halo), so
    # the SPH iterations begin near the fixed point and stay cheap
    mass_clump = np.bincount(which, minlength=clumps) * m[0]
    d2 = ((pos[:, None, :] - centres[None]) ** 2).sum(-1) / scales ** 2
    rho0 = (3 * mass_clump / (4 * np.pi * scales ** 3) * (1 + d2) ** -2.5).sum(1)
    rho0 += n_halo * m[0] * np.exp(-0.5 * (pos ** 2).sum(1) / 0.81) / (2 * np.pi * 0.81) ** 1.5
    h = hfact * (m / rho0) ** (1.0 / 3.0)
    for _ in range(iterations):
        rho = sph_sum(pos, h, m, pos, kernel)
        h = hfact * (m / rho) ** (1.0 / 3.0)
    rho = m * (hfact / h) ** 3
    temperature = 1e4 * (rho / np.median(rho)) ** -0.4   # a second field that spans decades
    return Particles(pos, h, m, rho, {"temperature": temperature}, source="demo:clustered_cloud",
                     attributes={"hfact": hfact, "code": "sph_volume demo"})
