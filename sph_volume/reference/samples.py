"""Sample points along rays, placed from the particle supports alone, and the exact field there.

Every entry and exit of a support (and the near and far planes) is an event; between two
consecutive events of a ray the set of particles it is inside does not change, so the field
is smooth there (up to the kernels' inner knots). Each such segment is cut into equal steps
no longer than h / samples_per_h, h the smallest smoothing length among the particles
covering it (rounded down to a power of 2), and sampled at the step midpoints (the
midpoint rule). A segment inside no support gets one step: the field
there is exactly 0. Steps so follow the particle size along the ray, which matters when h
spans decades (a clump of small particles inside a halo of big ones).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Samples:
    """Sample points along rays: each one's ray, midpoint distance and step length, and
    which of them lie inside each (ray, particle) pair's support."""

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
    entry, exit_ = where[n_rays:n_rays + P], where[n_rays + P:n_rays + 2 * P]
    h_seg = _smallest_h_covering(entry, exit_, h[pairs.particle], len(t))
    with np.errstate(invalid="ignore"):      # uncovered segments: h_seg = inf
        steps = np.ceil(length * samples_per_h / h_seg)
    count = np.where(length > 0, np.where(np.isfinite(h_seg), steps, 1), 0).astype(np.int64)

    first = np.cumsum(count) - count
    seg = np.repeat(np.arange(len(t)), count)
    k = np.arange(int(count.sum())) - first[seg]
    ds = length[seg] / count[seg]
    return Samples(ray[seg], t[seg] + (k + 0.5) * ds, ds, first[entry],
                   first[exit_] - first[entry])


def _smallest_h_covering(entry, exit_, h, n_events):
    """Per segment (events sorted by ray), 2^floor(log2 h) of the smallest h among the
    pairs covering it: a pair covers segments [entry, exit). One running count per
    power-of-2 class of h, smallest first, so no pair is ever expanded over its segments."""
    out = np.full(n_events, np.inf)
    if len(h) == 0:
        return out
    cls = np.floor(np.log2(h)).astype(np.int64)
    for c in np.unique(cls):
        sel = cls == c
        delta = (np.bincount(entry[sel], minlength=n_events + 1)
                 - np.bincount(exit_[sel], minlength=n_events + 1))
        covered = np.cumsum(delta)[:n_events] > 0
        out[covered & ~np.isfinite(out)] = 2.0 ** c   # not the class's min: chunk-free
    return out


def cost(pairs, h, n_rays, samples_per_h):
    """Estimated samples per ray (for splitting work into bounded chunks): each support's
    chord at its own step."""
    per_pair = (pairs.hi - pairs.lo) * samples_per_h / h[pairs.particle] + 2.0
    return np.bincount(pairs.ray, weights=per_pair, minlength=n_rays)


def field_at_samples(pairs, samples, h, weights, kernel, budget=3_000_000):
    """sum_j weights[j, c] W(r, h_j) at every sample: (S, C), float64. Pairs are taken in
    groups of about ``budget`` (pair, sample) evaluations to bound memory."""
    out = np.zeros((len(samples.t), weights.shape[1]))
    load = np.cumsum(samples.pair_count)
    edges = np.unique(np.concatenate([[0], np.searchsorted(load, np.arange(
        budget, load[-1] if len(load) else 0, budget)) + 1, [len(load)]]))
    for a, b in zip(edges[:-1], edges[1:]):
        n = samples.pair_count[a:b]
        pid = a + np.repeat(np.arange(b - a), n)
        si = (np.repeat(samples.pair_first[a:b], n) + np.arange(int(n.sum()))
              - np.repeat(np.cumsum(n) - n, n))
        dt = samples.t[si] - pairs.t_mid[pid]
        j = pairs.particle[pid]
        w = kernel(np.sqrt(pairs.b2[pid] + dt * dt), h[j])
        for c in range(weights.shape[1]):
            out[:, c] += np.bincount(si, weights=w * weights[j, c], minlength=len(samples.t))
    return out
