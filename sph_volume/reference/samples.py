"""Sample points along rays, placed from the particle supports alone, and the exact field there.

Every entry and exit of a support (and the near and far planes) is an event; between two
consecutive events of a ray the set of particles it is inside does not change, so the field
is smooth there (up to the kernels' inner knots). Each such segment is cut into equal steps
no longer than h_min / samples_per_h, h_min the smallest smoothing length the ray meets,
and sampled at the step midpoints (the midpoint rule, second order in the step). A segment
inside no support gets one step: the field there is exactly 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Samples:
    ray: np.ndarray   # (S,) ray index, non-decreasing
    t: np.ndarray     # midpoint, ray distance
    ds: np.ndarray    # step length
    pair_first: np.ndarray  # (P,) first sample inside each pair's support
    pair_count: np.ndarray  # (P,) number of samples inside it


def place_samples(pairs, h, n_rays, t_near, t_far, samples_per_h):
    """Samples of rays 0..n_rays-1 given their crossings (``pairs``, indices local to these
    rays) and their near/far ray distances (n_rays,)."""
    P = len(pairs.ray)
    rays = np.arange(n_rays)
    t = np.concatenate([t_near, pairs.lo, pairs.hi, t_far])
    ray = np.concatenate([rays, pairs.ray, pairs.ray, rays])
    kind = np.repeat([0, 1, 2, 3], [n_rays, P, P, n_rays])     # near, entry, exit, far
    order = np.lexsort((kind, t, ray))
    where = np.empty_like(order)
    where[order] = np.arange(len(order))
    t, ray, kind = t[order], ray[order], kind[order]

    length = np.zeros(len(t))
    length[:-1] = np.where(ray[1:] == ray[:-1], t[1:] - t[:-1], 0.0)
    inside = np.cumsum(np.where(kind == 1, 1, np.where(kind == 2, -1, 0))) > 0
    h_min = np.full(n_rays, np.inf)
    np.minimum.at(h_min, pairs.ray, h[pairs.particle])
    with np.errstate(invalid="ignore"):      # rays that meet nothing: h_min = inf, length 0
        steps = np.ceil(length * samples_per_h / h_min[ray])
    count = np.where(length > 0, np.where(inside, steps, 1), 0).astype(np.int64)

    first = np.cumsum(count) - count
    seg = np.repeat(np.arange(len(t)), count)
    k = np.arange(int(count.sum())) - first[seg]
    ds = length[seg] / count[seg]
    entry, exit_ = where[n_rays:n_rays + P], where[n_rays + P:n_rays + 2 * P]
    return Samples(ray[seg], t[seg] + (k + 0.5) * ds, ds, first[entry],
                   first[exit_] - first[entry])


def cost(pairs, h, n_rays, samples_per_h):
    """Estimated kernel evaluations per ray (for splitting work into bounded chunks)."""
    h_min = np.full(n_rays, np.inf)
    np.minimum.at(h_min, pairs.ray, h[pairs.particle])
    per_pair = (pairs.hi - pairs.lo) * samples_per_h / h_min[pairs.ray] + 2.0
    return np.bincount(pairs.ray, weights=per_pair, minlength=n_rays)


def field_at_samples(pairs, samples, h, weights, kernel):
    """sum_j weights[j, c] W(r, h_j) at every sample: (S, C), float64."""
    n = samples.pair_count
    pid = np.repeat(np.arange(len(n)), n)
    si = np.repeat(samples.pair_first, n) + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    dt = samples.t[si] - pairs.t_mid[pid]
    j = pairs.particle[pid]
    w = kernel(np.sqrt(pairs.b2[pid] + dt * dt), h[j])
    return np.stack([np.bincount(si, weights=w * weights[j, c], minlength=len(samples.t))
                     for c in range(weights.shape[1])], axis=1)
