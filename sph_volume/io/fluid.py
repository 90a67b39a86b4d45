"""Missing quantities of fluid files (SPlisHSPlasH, DualSPHysics, PySPH, plain point data).

Fluid solvers write positions (and velocity, density, ...) but usually no smoothing length
and no mass: both follow from scene settings. :func:`complete_fluid` fills them in, in
this order of preference:

* smoothing length h (support-2h convention)
    1. ``particle_radius`` r given: h = 2 r. SPlisHSPlasH's kernel support radius is 4 r
       (0.06 for r = 0.015), i.e. our support 2h = 4 r.
    2. a per-particle array in the file named ``smoothing_length``, ``h`` or ``hsml``
       (support-2h or full support as ``h_convention`` says; when not given, the
       stored densities decide if masses are stored too (:mod:`.hcheck`), else
       support-2h).
    3. one particle radius r for all, estimated (:func:`estimate_radius`,
       :mod:`sph_volume.io.spacing`): from the stored density by SPlisHSPlasH's own sum
       when there is one, else from the bulk spacing; h = 2 r. The estimate and how it
       was made are in ``attributes["particle_radius_estimate"]`` and ``["h_from"]``.
    4. with ``knn=k``: per particle from the k-nearest-neighbour spacing instead:
       s = (4 pi / (3 k))^(1/3) d_k and h = ``knn_hfact`` x s (free-surface particles see
       a half-empty ball and get up to 1.26 times larger h).
* mass m
    1. a per-particle ``mass`` array in the file -- unless it equals the density array
       (SPlisHSPlasH's VTK exporter writes a copy of density under the name "mass"), then
       it is ignored and ``attributes["mass_ignored"]`` says why;
    2. m = c rest_density (2 r)^3 with c = 1 (SPlisHSPlasH 2.x: 0.027 kg for r = 0.015,
       rho0 = 1000), or the volume factor the density check found (0.8 for older
       SPlisHSPlasH); with per-particle h, 2 r is the median h.
* density rho: a ``density`` array in the file, else ``rest_density`` (default 1000,
  water in SI units).

``attributes["h_from"]``, ``["mass_from"]``, ``["density_from"]`` record what was done.
"""
from __future__ import annotations

import numpy as np

from ..errors import ReaderError
from ..neighbours import knn_distances
from ._common import make_particles, require_finite, require_positive
from .hcheck import choose_convention
from .spacing import radius_from_density, radius_from_spacing, sample_distances

DEFAULT_REST_DENSITY = 1000.0
DEFAULT_KNN = None   # None: one particle radius for all (see estimate_radius)
H_NAMES = ("smoothing_length", "h", "hsml")


def knn_distance(positions, k=32):
    """Distance from each particle to its k-th nearest other particle."""
    x = np.asarray(positions, dtype=np.float64)
    n = len(x)
    if n < 2:
        raise ValueError("need at least two particles to measure a spacing")
    k = int(min(max(1, k), n - 1))
    return knn_distances(x, k)[:, k - 1]


def h_from_knn(positions, k=32, hfact=1.0):
    """h = hfact (4 pi / (3 k))^(1/3) d_k (see module docstring)."""
    dk = knn_distance(positions, k)
    return hfact * (4.0 * np.pi / (3.0 * k)) ** (1.0 / 3.0) * dk


def estimate_radius(path, positions, density, rest_density):
    """(r, volume factor, description) of a file without h: the simulator's density sum
    when the file stores densities, else the bulk spacing (see :mod:`.spacing`)."""
    why = "no stored density"
    distances = None
    if density is not None:
        distances = sample_distances(positions)   # one tree for both estimates
        r, c, info = radius_from_density(positions, density, rest_density, distances)
        if r is not None:
            return r, c, (f"particle radius {r:.6g} estimated from the stored density "
                          f"(SPlisHSPlasH sum, support 4r, m = {c} rho0 (2r)^3; "
                          f"{info['agreeing_fraction']:.0%} of {info['sample']} sampled "
                          "particles agree to 0.1%)")
        why = (f"stored density is not a SPlisHSPlasH sum: only "
               f"{info['agreeing_fraction']:.0%} of particles agree on one radius")
    r, c, info = radius_from_spacing(positions, distances)
    if not (np.isfinite(r) and r > 0):
        raise ReaderError(path, "cannot estimate the particle radius from the spacing "
                                "(coincident particles?); give particle_radius",
                          field="smoothing_length")
    return r, c, (f"particle radius {r:.6g} estimated from the {info['method']} "
                  f"({why}; SPlisHSPlasH lattice 2r, within about 2%)")


def _smoothing_length(path, pos, h_file, h_key, rho_file, mass_file, names, particle_radius,
                      rest_density, knn, knn_hfact, h_convention, attrs):
    """(h per particle, 2r for the mass, volume factor c); records ``h_from``."""
    n = len(pos)
    if particle_radius is not None:
        r = float(particle_radius)
        if not (np.isfinite(r) and r > 0):
            raise ReaderError(path, f"particle_radius must be > 0, got {particle_radius!r}",
                              field="particle_radius")
        attrs["h_from"] = f"particle_radius: h = 2 r = {2 * r}"
        return np.full(n, 2.0 * r), 2.0 * r, 1.0
    if h_file is not None:
        raw = np.asarray(h_file, dtype=np.float64)
        require_finite(path, names.get(h_key, h_key), raw)
        require_positive(path, names.get(h_key, h_key), raw)
        # ambiguous unless given: the stored densities decide when there are masses too
        h, conv, how = choose_convention(pos, mass_file, rho_file if mass_file is not None
                                         else None, raw, "support_2h", forced=h_convention)
        attrs["h_from"] = f"file field '{h_key}' ({conv})"
        attrs["h_convention_check"] = how
        return h, float(np.median(h)), 1.0
    if n < 2:
        raise ReaderError(path, "one particle: cannot estimate a spacing; give "
                                "particle_radius", field="smoothing_length")
    if knn:
        h = h_from_knn(pos, knn, knn_hfact)
        if not np.all(np.isfinite(h)) or not np.all(h > 0):
            raise ReaderError(path, "cannot estimate h from neighbour spacing (coincident "
                                    "particles?); give particle_radius",
                              field="smoothing_length")
        two_r = float(np.median(h))
        attrs["h_from"] = (f"k-nearest-neighbour spacing: k = {min(knn, n - 1)}, "
                           f"h = {knn_hfact} (4 pi/(3k))^(1/3) d_k; median h = {two_r}")
        return h, two_r, 1.0
    r, c, how = estimate_radius(path, pos, rho_file, rest_density)
    attrs["h_from"] = how + f"; h = 2 r = {2 * r:.6g}"
    attrs["particle_radius_estimate"] = r
    return np.full(n, 2.0 * r), 2.0 * r, c


def complete_fluid(path, positions, fields, attributes, names=None, particle_radius=None,
                   rest_density=DEFAULT_REST_DENSITY, knn=DEFAULT_KNN, knn_hfact=1.0,
                   h_convention=None, fields_filter=None):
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
    if h_convention not in (None, "support_2h", "support_h"):
        raise ReaderError(path, f"unknown h_convention {h_convention!r}", field="h_convention")

    rho_file = fields.pop("density", None)
    if rho_file is not None:   # checked before the radius estimate uses it
        require_finite(path, names.get("density", "density"), rho_file)
        require_positive(path, names.get("density", "density"), rho_file)
    mass_file = fields.pop("mass", None)
    # before the h-convention check, which sums these masses
    if mass_file is not None and rho_file is not None and np.array_equal(mass_file, rho_file):
        attrs["mass_ignored"] = ("file's 'mass' equals its 'density' (SPlisHSPlasH VTK "
                                 "exporter trap); mass computed instead")
        mass_file = None
    h_key = next((k for k in H_NAMES if k in fields), None)
    h_file = fields.pop(h_key) if h_key else None

    h, two_r, c = _smoothing_length(path, pos, h_file, h_key, rho_file, mass_file, names,
                                    particle_radius, rest_density, knn, knn_hfact,
                                    h_convention, attrs)
    names.setdefault("smoothing_length", "smoothing_length (from " + attrs["h_from"] + ")")

    if mass_file is not None:
        mass = np.asarray(mass_file, dtype=np.float64)
        attrs["mass_from"] = "file field 'mass'"
    else:
        mass = np.full(n, c * rest_density * two_r ** 3)
        attrs["mass_from"] = f"{c} rest_density (2r)^3 = {c} x {rest_density} x {two_r:.6g}^3"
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
