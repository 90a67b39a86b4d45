"""Transfer functions: field value -> (colour, opacity), shared by the GPU and CPU ray casters.

A value v is scaled to t in [0, 1] (linear or log10 between vmin and vmax, clamped; v <= 0
under log scaling maps to 0), then looked up in an N-entry RGBA table by linear
interpolation at t (N - 1). RGB is the emitted colour; A is the opacity of a path of length
``unit_length`` (world units). A ray segment of length ds gets the corrected opacity
alpha = 1 - (1 - A)^(ds / unit_length), which is what makes the log-spaced slices (deeper,
hence longer, far away) composite to the same image as a fine uniform sampling would.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCALINGS = ("linear", "log")
#: Entries of the pre-integration tables (TransferFunction.extinction_table).
INTEGRAL_ENTRIES = 4096
#: The steepest exponential profile a slice is given under log scaling: ln(back / front)
#: at most this (a factor 256 across one slice), so a neighbour near 0 cannot make one.
MAX_LOG_RISE = float(np.log(256.0))
#: |2 moment / mean| is below 1 for any field >= 0 in the slice; the Pade approximant's
#: pole is at 1 and the cap's ratio is 0.65, so this only keeps the division finite.
MAX_MOMENT_RATIO = 0.99
#: A pre-integrated segment is one mean medium, which forgets the order of what is inside
#: it; one optically thicker than MAX_PIECE_TAU is composited in pieces of about that
#: optical depth (at most MAX_PIECES), front to back (reference.FrontToBack.add_linear).
MAX_PIECE_TAU = 0.1
MAX_PIECES = 16


def slice_profile(before, here, after, scaling):
    """(front, back): the field at a slice's two edges for pre-integration, from its own
    mean ``here`` and its neighbours' (0 beyond the grid). Linear scaling: linear in depth,
    the central slope, limited so that neither edge goes below 0. Log scaling: exponential
    in depth (t then linear, so the table's pre-integral is exact for it), the central log
    slope (one-sided where a neighbour is 0, capped at MAX_LOG_RISE), its level such that
    the mean over the slice is ``here``; a clump's rise and fall across a few slices then
    sits where it is in each slice instead of spread flat over it. Twin of the GPU's
    exponential_t (raycast_frag.glsl)."""
    before, here, after = (np.asarray(v, np.float64) for v in (before, here, after))
    if scaling != "log":
        return _linear_edges(here, 0.25 * (after - before))
    with np.errstate(divide="ignore", invalid="ignore"):
        ln_b, ln_h, ln_a = (np.log(np.where(v > 0, v, 1.0)) for v in (before, here, after))
        rise = np.where(before > 0, np.where(after > 0, 0.5 * (ln_a - ln_b), ln_h - ln_b),
                        np.where(after > 0, ln_a - ln_h, 0.0))
    return _exponential_edges(here, rise)


def moment_profile(mean, moment, scaling):
    """(front, back) as slice_profile, from the slice's own mean and first moment in depth
    instead of its neighbours: ``moment`` is the slice's average of v u, u the depth across
    it from -1/2 (front) to 1/2 (back), which the resampler sums per voxel like the mean
    (the depth-moment channel). It tells where inside the slice the field sits, which no
    neighbour can: a clump a fifth of a slice deep is at the front or the back of it.
    Linear scaling: v = mean + 12 moment u, limited as slice_profile's. Log scaling: the
    exponential with that mean and moment: its rise g = ln(back / front) solves
    moment / mean = coth(g / 2) / 2 - 1 / g (Cohen's Pade approximant of the inverse
    Langevin function, 4% off below the cap, then one Newton step: 1e-3), capped at
    MAX_LOG_RISE. Twin of the GPU's moment_t (raycast_frag.glsl)."""
    mean, moment = np.asarray(mean, np.float64), np.asarray(moment, np.float64)
    if scaling != "log":
        return _linear_edges(mean, 6.0 * moment)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.clip(np.where(mean > 0, 2.0 * moment / np.where(mean > 0, mean, 1.0), 0.0),
                    -MAX_MOMENT_RATIO, MAX_MOMENT_RATIO)
    rise = np.clip(2.0 * y * (3.0 - y * y) / (1.0 - y * y), -MAX_LOG_RISE, MAX_LOG_RISE)
    ratio, slope = _exponential_moment(rise)
    return _exponential_edges(mean, rise - (ratio - 0.5 * y) / slope)


def _exponential_moment(g):
    """(coth(g / 2) / 2 - 1 / g, its derivative in g): an exponential's moment over mean
    at rise g (series below 0.5, where the closed form cancels)."""
    small = np.abs(g) < 0.5
    gs = np.where(small, 1.0, g)
    g2 = g * g
    ratio = np.where(small, g * (1.0 / 12.0 - g2 * (1.0 / 720.0 - g2 / 30240.0)),
                     0.5 / np.tanh(0.5 * gs) - 1.0 / gs)
    slope = np.where(small, 1.0 / 12.0 - g2 * (1.0 / 240.0 - g2 / 6048.0),
                     1.0 / (gs * gs) - 0.25 / np.sinh(0.5 * gs) ** 2)
    return ratio, slope


def _linear_edges(here, half_rise):
    half_rise = np.clip(half_rise, -np.abs(here), np.abs(here))
    return here - half_rise, here + half_rise


def _exponential_edges(here, rise):
    """The edges of the exponential with mean ``here`` and ln(back / front) ``rise``
    (capped at MAX_LOG_RISE; flat where here <= 0)."""
    half = 0.5 * np.clip(rise, -MAX_LOG_RISE, MAX_LOG_RISE)
    x = np.abs(half)   # the profile's mean over the slice is centre x sinh(x) / x
    level = np.where(x < 1e-3, 1.0 - x * x / 6.0, x / np.sinh(np.maximum(x, 1e-3)))
    centre = np.where(here > 0, here * level, here)
    half = np.where(here > 0, half, 0.0)
    return centre * np.exp(-half), centre * np.exp(half)


@dataclass
class TransferFunction:
    """An RGBA lookup table over [vmin, vmax] (linear or log scaling); A is the opacity of
    a path of ``unit_length`` (see the module docstring)."""

    lut: np.ndarray            # (N, 4) RGBA, float32 values in [0, 1]
    vmin: float
    vmax: float
    scaling: str = "log"
    unit_length: float = 1.0

    def __post_init__(self):
        self.lut = np.ascontiguousarray(self.lut, dtype=np.float32).reshape(-1, 4)
        if self.scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {SCALINGS}, got {self.scaling!r}")
        if not (self.vmax > self.vmin) or (self.scaling == "log" and self.vmin <= 0):
            raise ValueError(f"bad value range [{self.vmin}, {self.vmax}] for {self.scaling} "
                             f"scaling")
        if not self.unit_length > 0:
            raise ValueError(f"unit_length must be > 0, got {self.unit_length}")

    # the two numbers the shader needs to scale: t = v * scale + offset (of log10 v for log)
    @property
    def scale_offset(self):
        """(scale, offset) with t = v * scale + offset (of log10 v under log scaling)."""
        if self.scaling == "log":
            lo, hi = np.log10(self.vmin), np.log10(self.vmax)
        else:
            lo, hi = self.vmin, self.vmax
        return 1.0 / (hi - lo), -lo / (hi - lo)

    def position(self, v):
        """t of values v before the clamp to [0, 1] (0 for v <= 0 under log scaling): what
        pre-integration takes as linear along a segment."""
        v = np.asarray(v, dtype=np.float64)
        scale, offset = self.scale_offset
        if self.scaling == "log":
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)) * scale + offset, 0.0)
        return v * scale + offset

    def normalise(self, v):
        """t of values v in [0, 1]: :meth:`position` clamped."""
        return np.clip(self.position(v), 0.0, 1.0)

    def lookup(self, t):
        """RGBA (…, 4) at normalised t by linear interpolation of the table."""
        x = np.asarray(t, dtype=np.float64) * (len(self.lut) - 1)
        i0 = np.clip(np.floor(x).astype(np.int64), 0, len(self.lut) - 2)
        f = (x - i0)[..., None]
        lut = self.lut.astype(np.float64)
        return lut[i0] * (1.0 - f) + lut[i0 + 1] * f

    # -- pre-integration (Engel, Kraus & Ertl 2001) ---------------------------------------
    def extinction_table(self, entries=INTEGRAL_ENTRIES):
        """(entries, 4) at evenly spaced t: (kappa r, kappa g, kappa b, kappa), with kappa =
        -ln(1 - A) the extinction per unit_length (capped where A = 1, as the shader's
        optical_depth) and RGBA the table's own linear interpolation there. Between
        entries both are taken linear in t, so their integrals over any t interval are
        exact quadratics (``integral_table``); the entries are many more than the table's,
        so that this model stays within a few 1e-6 of kappa(A(t)) (where A is small,
        kappa's chord across an entry's interval is off by A / 2 of itself)."""
        rgba = self.lookup(np.linspace(0.0, 1.0, int(entries)))
        kappa = -np.log(np.maximum(1.0 - np.clip(rgba[:, 3], 0.0, 1.0), 1e-30))
        return np.column_stack([rgba[:, :3] * kappa[:, None], kappa])

    def integral_table(self):
        """(N, 4) running integrals over t of extinction_table, from t = 0 to each entry."""
        f = self.extinction_table()
        step = 1.0 / (len(f) - 1)
        prefix = np.zeros_like(f)
        prefix[1:] = np.cumsum(0.5 * step * (f[1:] + f[:-1]), axis=0)
        return prefix

    def _running_integral(self, t):
        """int_0^t of the piecewise-linear extinction_table (constant beyond the ends, as
        the table is clamped): (…, 4) for t (…)."""
        f, prefix = self.extinction_table(), self.integral_table()
        n = len(f)
        t = np.asarray(t, dtype=np.float64)
        x = np.clip(t, 0.0, 1.0) * (n - 1)
        i = np.clip(np.floor(x).astype(np.int64), 0, n - 2)
        u = (x - i)[..., None]
        inner = prefix[i] + (f[i] * u + 0.5 * (f[i + 1] - f[i]) * u * u) / (n - 1)
        return inner + f[0] * np.minimum(t, 0.0)[..., None] \
            + f[-1] * np.maximum(t - 1.0, 0.0)[..., None]

    def segment_means(self, t_a, t_b):
        """Mean of extinction_table over t from t_a to t_b (the field linear along a ray
        segment): (…, 4) = (mean kappa rgb, mean kappa). Equal ends: the entry at t."""
        t_a, t_b = np.asarray(t_a, np.float64), np.asarray(t_b, np.float64)
        span = t_b - t_a
        close = np.abs(span) < 1e-9    # (float64 cancellation; the mean is the midpoint's)
        safe = np.where(close, 1.0, span)[..., None]
        mean = (self._running_integral(t_b) - self._running_integral(t_a)) / safe
        f = self.extinction_table()
        x = np.clip(0.5 * (t_a + t_b), 0.0, 1.0) * (len(f) - 1)
        i = np.clip(np.floor(x).astype(np.int64), 0, len(f) - 2)
        u = (x - i)[..., None]
        return np.where(close[..., None], f[i] * (1.0 - u) + f[i + 1] * u, mean)

    @staticmethod
    def preset(name, vmin, vmax, scaling="log", unit_length=1.0, n=256, max_opacity=0.9):
        """A ready-made table: 'fire' (black-red-yellow-white), 'ocean' (blue-cyan-white)
        or 'grey'; opacity ramps with t."""
        t = np.linspace(0.0, 1.0, n)
        if name == "fire":
            rgb = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1),
                            np.clip(3 * t - 2, 0, 1)], 1)
        elif name == "grey":
            rgb = np.stack([t, t, t], 1)
        elif name == "ocean":   # deep blue through cyan to white: water, cold gas
            rgb = np.stack([t ** 2, 0.15 + 0.85 * t ** 1.2, 0.45 + 0.55 * np.sqrt(t)], 1)
        else:
            raise ValueError(f"unknown preset '{name}'")
        alpha = max_opacity * t ** 3   # faint gas stays see-through, dense gas glows
        return TransferFunction(np.column_stack([rgb, alpha]), vmin, vmax, scaling, unit_length)


def corrected_opacity(alpha_unit, ds, unit_length):
    """Opacity of a segment of length ds when alpha_unit is the opacity of unit_length."""
    return 1.0 - np.power(np.maximum(1.0 - alpha_unit, 0.0), ds / unit_length)
