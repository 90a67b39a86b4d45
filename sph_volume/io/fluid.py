"""Missing quantities of fluid files (SPlisHSPlasH, DualSPHysics, PySPH, plain point data).

Fluid solvers write positions (and velocity, density, ...) but usually no smoothing length
and no mass: both follow from scene settings. :func:`complete_fluid` fills them in, in
this order of preference:

* smoothing length h (support-2h convention)
    1. ``particle_radius`` r given: h = 2 r. SPlisHSPlasH's kernel support radius is 4 r
       (0.06 for r = 0.015), i.e. our support 2h = 4 r.
    2. a per-particle array in the file named ``smoothing_length``, ``h`` or ``hsml``
       (taken as support-2h unless ``h_convention="support_h"``).
    3. estimated from the k-nearest-neighbour spacing: with d_k the distance to the k-th
       nearest other particle (``knn``, default 32), the local spacing is
       s = (4 pi / (3 k))^(1/3) d_k (one particle per s^3 inside the k-ball) and
       h = ``knn_hfact`` x s (default 1.0, which gives h = 2 r for a fluid sampled at
       spacing 2 r, as SPlisHSPlasH does). Particles at a free surface see a half-empty
       ball and get up to 2^(1/3) = 1.26 times larger h.
* mass m
    1. a per-particle ``mass`` array in the file -- unless it equals the density array
       (SPlisHSPlasH's VTK exporter writes a copy of density under the name "mass"), then
       it is ignored and ``attributes["mass_ignored"]`` says why;
    2. m = rest_density (2 r)^3 (SPlisHSPlasH: 0.027 kg for r = 0.015, rho0 = 1000);
       with estimated h, 2 r is taken as the median h, so every particle has one mass.
* density rho: a ``density`` array in the file, else ``rest_density`` (default 1000,
  water in SI units).

``attributes["h_from"]``, ``["mass_from"]``, ``["density_from"]`` record what was done.
"""
from __future__ import annotations

import numpy as np

from ..errors import ReaderError
from ._common import make_particles, require_finite, require_positive

DEFAULT_REST_DENSITY = 1000.0
DEFAULT_KNN = 32
H_NAMES = ("smoothing_length", "h", "hsml")


def knn_distance(positions, k=DEFAULT_KNN):
    """Distance from each particle to its k-th nearest other particle."""
    x = np.asarray(positions, dtype=np.float64)
    n = len(x)
    if n < 2:
        raise ValueError("need at least two particles to measure a spacing")
    k = int(min(max(1, k), n - 1))
    try:
        from scipy.spatial import cKDTree  # fast path where SciPy exists (not in Blender)
    except ImportError:
        return _knn_hashgrid(x, k)
    d, _ = cKDTree(x).query(x, k=k + 1)
    return d[:, k]


def _knn_hashgrid(x, k):
    """NumPy-only k-th neighbour distance via the neighbours module's hash grid."""
    from ..neighbours import pairs_within
    n = len(x)
    lo, hi = x.min(axis=0), x.max(axis=0)
    extent = np.maximum(hi - lo, 1e-300)
    vol = float(np.prod(np.where(extent > 1e-12 * extent.max(), extent, extent.max())))
    r = (3.0 * vol * (k + 1) / (4.0 * np.pi * n)) ** (1.0 / 3.0)
    out = np.full(n, np.nan)
    todo = np.arange(n)
    for _ in range(60):
        qs, ds = [], []
        for qi, ci, d in pairs_within(x, np.full(n, r), x[todo]):
            keep = todo[qi] != ci
            qs.append(qi[keep])
            ds.append(d[keep])
        q = np.concatenate(qs) if qs else np.zeros(0, np.int64)
        d = np.concatenate(ds) if ds else np.zeros(0)
        counts = np.bincount(q, minlength=len(todo))
        ok = counts >= k
        if ok.any():
            order = np.lexsort((d, q))
            q, d = q[order], d[order]
            start = np.concatenate([[0], np.cumsum(counts)[:-1]])
            sel = np.flatnonzero(ok)
            out[todo[sel]] = d[start[sel] + k - 1]
        todo = todo[~ok]
        if len(todo) == 0:
            break
        r *= 2.0
    return out


def h_from_knn(positions, k=DEFAULT_KNN, hfact=1.0):
    """h = hfact (4 pi / (3 k))^(1/3) d_k (see module docstring)."""
    dk = knn_distance(positions, k)
    return hfact * (4.0 * np.pi / (3.0 * k)) ** (1.0 / 3.0) * dk


def complete_fluid(path, positions, fields, attributes, names=None, particle_radius=None,
                   rest_density=DEFAULT_REST_DENSITY, knn=DEFAULT_KNN, knn_hfact=1.0,
                   h_convention="support_2h", fields_filter=None):
    """Particles from positions and per-particle ``fields`` of a fluid file."""
    names = dict(names or {})
    fields = dict(fields)
    attrs = dict(attributes)
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ReaderError(path, f"expected shape (N, 3), got {pos.shape}",
                          field=names.get("positions", "positions"))
    n = len(pos)
    if n == 0:
        raise ReaderError(path, "no particles", field=names.get("positions", "positions"))
    require_finite(path, names.get("positions", "positions"), pos)
    if not (np.isfinite(rest_density) and rest_density > 0):
        raise ReaderError(path, f"rest_density must be > 0, got {rest_density!r}",
                          field="rest_density")
    if h_convention not in ("support_2h", "support_h"):
        raise ReaderError(path, f"unknown h_convention {h_convention!r}", field="h_convention")

    rho_file = fields.pop("density", None)
    mass_file = fields.pop("mass", None)
    h_key = next((k for k in H_NAMES if k in fields), None)
    h_file = fields.pop(h_key) if h_key else None

    if particle_radius is not None:
        r = float(particle_radius)
        if not (np.isfinite(r) and r > 0):
            raise ReaderError(path, f"particle_radius must be > 0, got {particle_radius!r}",
                              field="particle_radius")
        h = np.full(n, 2.0 * r)
        two_r = 2.0 * r
        attrs["h_from"] = f"particle_radius: h = 2 r = {2 * r}"
    elif h_file is not None:
        h = np.asarray(h_file, dtype=np.float64) * (0.5 if h_convention == "support_h" else 1.0)
        require_finite(path, names.get(h_key, h_key), h)
        require_positive(path, names.get(h_key, h_key), h)
        two_r = float(np.median(h))
        attrs["h_from"] = f"file field '{h_key}' ({h_convention})"
    else:
        if n < 2:
            raise ReaderError(path, "one particle: cannot estimate a spacing; give "
                                    "particle_radius", field="smoothing_length")
        h = h_from_knn(pos, knn, knn_hfact)
        if not np.all(np.isfinite(h)) or not np.all(h > 0):
            raise ReaderError(path, "cannot estimate h from neighbour spacing (coincident "
                                    "particles?); give particle_radius",
                              field="smoothing_length")
        two_r = float(np.median(h))
        attrs["h_from"] = (f"k-nearest-neighbour spacing: k = {min(knn, n - 1)}, "
                           f"h = {knn_hfact} (4 pi/(3k))^(1/3) d_k; median h = {two_r}")
    names.setdefault("smoothing_length", "smoothing_length (from " + attrs["h_from"] + ")")

    if mass_file is not None and rho_file is not None and np.array_equal(mass_file, rho_file):
        attrs["mass_ignored"] = ("file's 'mass' equals its 'density' (SPlisHSPlasH VTK "
                                 "exporter trap); mass computed instead")
        mass_file = None
    if mass_file is not None:
        mass = np.asarray(mass_file, dtype=np.float64)
        attrs["mass_from"] = "file field 'mass'"
    else:
        mass = np.full(n, rest_density * two_r ** 3)
        attrs["mass_from"] = f"rest_density (2r)^3 = {rest_density} x {two_r}^3"
        names.setdefault("mass", "mass (from rest_density and particle radius)")
    if rho_file is not None:
        density = np.asarray(rho_file, dtype=np.float64)
        attrs["density_from"] = "file field 'density'"
        # keep density also under its own name so it can be chosen like the other fields
    else:
        density = np.full(n, float(rest_density))
        attrs["density_from"] = f"rest_density = {rest_density}"
        names.setdefault("density", "density (rest_density)")
    attrs["rest_density"] = float(rest_density)
    attrs.setdefault("h_convention", "support_2h")
    if fields_filter is not None:
        fields = {k: v for k, v in fields.items() if k in fields_filter}
    return make_particles(path, pos, h, mass, density, fields, attrs, names=names)
