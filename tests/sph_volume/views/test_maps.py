"""Cross-sections and projections against independent float64 sums written here.

The references share no code with sph_volume.views: their own kernels (below), their own
pixel centres (origin + (i + 0.5) / cols axis_u + (j + 0.5) / rows axis_v, built point by
point), a plain loop over the pixels with a sum over every particle, and for columns
Gauss-Legendre along the normal over each particle's chord, split where the line meets the
inner knot.
"""
import numpy as np
import pytest

from sph_volume import Particles
from sph_volume.views import cross_section, projection
from sph_volume.views import _kernel_integrals as ki


# -- the reference's own kernels (support 2h, W = w(q) / h^3) ----------------------------

def w_cubic(q):
    q = np.asarray(q, float)
    inner = 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3
    outer = 0.25 * (2.0 - q) ** 3
    return np.select([q < 1.0, q < 2.0], [inner, outer], 0.0) / np.pi


def w_wendland(q):
    q = np.asarray(q, float)
    return np.where(q < 2.0, 21.0 / (16.0 * np.pi) * (1.0 - 0.5 * q) ** 4 * (1.0 + 2.0 * q),
                    0.0)


PROFILES = {"cubic_spline": (w_cubic, (1.0, 2.0)), "wendland_c2": (w_wendland, (2.0,))}
GL_X, GL_W = np.polynomial.legendre.leggauss(20)


def ref_column(name, b, h):
    """int W(sqrt(b^2 + t^2), h) dt over the whole line, by Gauss-Legendre over each
    particle's chord, split at the knots and geometrically at t = 4^k b, k < 6 (the integrand's
    poles at t = +-ib sit close to the chord when b is small; arrays b, h of one shape)."""
    w, knots = PROFILES[name]
    b, h = np.broadcast_arrays(np.asarray(b, float), np.asarray(h, float))
    chord = np.sqrt(np.maximum((knots[-1] * h) ** 2 - b * b, 0.0))
    cuts = [np.sqrt(np.maximum((k * h) ** 2 - b * b, 0.0)) for k in knots]
    cuts += [b * 4.0 ** k for k in range(6)]
    cuts = np.sort(np.minimum(np.stack([np.zeros(b.shape)] + cuts, -1), chord[..., None]), -1)
    total = np.zeros(b.shape)
    for start, end in zip(np.moveaxis(cuts[..., :-1], -1, 0), np.moveaxis(cuts[..., 1:], -1, 0)):
        half = 0.5 * (end - start)
        t = (start + half)[..., None] + half[..., None] * GL_X
        q = np.sqrt(b[..., None] ** 2 + t * t) / h[..., None]
        total += 2.0 * half * ((w(q) / h[..., None] ** 3) @ GL_W)
    return total


def random_particles(n, seed, h_range=(0.08, 0.25)):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.5, 0.5, (n, 3))
    h = rng.uniform(*h_range, n)
    m = rng.uniform(0.5, 2.0, n) / n
    rho = rng.uniform(0.5, 3.0, n)
    return Particles(pos, h, m, rho, {"temperature": rng.uniform(1.0, 10.0, n)})


def tilted_plane(seed, sides=(1.1, 0.8), offset=0.07):
    """A rotated, non-square plane through the particles: origin, axis_u, axis_v."""
    rng = np.random.default_rng(seed)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    u, v, n = R[:, 0] * sides[0], R[:, 1] * sides[1], R[:, 2]
    origin = offset * n - 0.5 * u - 0.5 * v
    return origin, u, v


def pixel_centres(origin, u, v, shape):
    rows, cols = shape
    centres = np.empty((rows, cols, 3))
    for j in range(rows):
        for i in range(cols):
            centres[j, i] = origin + (i + 0.5) / cols * u + (j + 0.5) / rows * v
    return centres


def ref_cross(p, origin, u, v, shape, name, values):
    w, _ = PROFILES[name]
    out = np.zeros(shape)
    centres = pixel_centres(origin, u, v, shape)
    for j in range(shape[0]):
        for i in range(shape[1]):
            r = np.sqrt(((p.positions - centres[j, i]) ** 2).sum(axis=1))
            out[j, i] = np.sum(values * w(r / p.smoothing_length) / p.smoothing_length ** 3)
    return out


def ref_projection(p, origin, u, v, shape, name, values):
    n = np.cross(u, v)
    n /= np.linalg.norm(n)
    out = np.zeros(shape)
    centres = pixel_centres(origin, u, v, shape)
    for j in range(shape[0]):
        for i in range(shape[1]):
            d = p.positions - centres[j, i]
            b = np.sqrt(np.maximum((d * d).sum(axis=1) - (d @ n) ** 2, 0.0))
            out[j, i] = np.sum(values * ref_column(name, b, p.smoothing_length))
    return out


SHAPE = (23, 31)   # rows along axis_v, columns along axis_u: not square, not the same


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_cross_section_is_the_sph_sum_at_pixel_centres(name):
    # Bound: every term is a handful of float64 operations on O(1) numbers (relative
    # error ~1e-15 each, also from rebuilding the pixel centre differently), summed over
    # <= 300 positive terms: ~1e-13 of the peak at worst; 1e-12 of the peak leaves
    # margin (measured 1.3e-15 cubic spline, 1.6e-15 Wendland C2), while half a pixel's
    # shift or a swapped axis changes values by O(1).
    p = random_particles(300, seed=1)
    origin, u, v = tilted_plane(seed=2)
    volume = p.mass / p.density
    got = cross_section(p, origin, u, v, SHAPE, kernel=name)
    want = ref_cross(p, origin, u, v, SHAPE, name, p.mass)
    assert want.max() > 0 and np.count_nonzero(want) > 0.5 * want.size
    assert np.abs(got - want).max() <= 1e-12 * want.max()

    t = p.scalar("temperature")
    got = cross_section(p, origin, u, v, SHAPE, field="temperature", kernel=name)
    want = ref_cross(p, origin, u, v, SHAPE, name, t * volume)
    assert np.abs(got - want).max() <= 1e-12 * want.max()

    got = cross_section(p, origin, u, v, SHAPE, field="temperature", normalise=True,
                        kernel=name)
    den = ref_cross(p, origin, u, v, SHAPE, name, volume)
    ratio = np.where(den > 0, want / np.where(den > 0, den, 1.0), 0.0)
    assert np.abs(got - ratio).max() <= 1e-12 * ratio.max()


def test_shepard_normalisation_gives_a_constant_field_back():
    rng = np.random.default_rng(5)
    side = 14
    s = (np.arange(side) + 0.5) / side - 0.5
    grid = np.stack(np.meshgrid(s, s, s, indexing="ij"), -1).reshape(-1, 3)
    pos = grid + rng.uniform(-0.3, 0.3, grid.shape) / side
    n = len(pos)
    h = rng.uniform(1.1, 1.6, n) / side
    p = Particles(pos, h, rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 2.0, n),
                  {"c": np.full(n, 3.7)})
    origin, u, v = tilted_plane(seed=6, sides=(0.5, 0.4), offset=0.05)
    got = cross_section(p, origin, u, v, (20, 25), field="c", normalise=True)
    # the plane's rectangle stays 0.15 inside the lattice: every pixel is covered
    assert np.abs(got - 3.7).max() <= 1e-12 * 3.7
    raw = cross_section(p, origin, u, v, (20, 25), field="c")
    assert np.abs(raw - 3.7).max() > 0.05     # the raw sum is not constant: it bites


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_projection_is_the_column_integral_of_the_sph_sum(name):
    # Bound: the reference's quadrature is exact to ~1e-14 (polynomial pieces under a
    # square root, 24 nodes per piece); ours reads the column from a table within
    # COLUMN_TABLE_ERROR (1e-8) of F(0) per particle. A pixel sums ~100 such terms, each
    # at most ~1/4 of the peak, so 1e-7 of the peak bounds it (measured: 6.6e-10 cubic
    # spline, 1.3e-9 Wendland C2).
    p = random_particles(300, seed=3)
    origin, u, v = tilted_plane(seed=4)
    got = projection(p, origin, u, v, SHAPE, kernel=name)
    want = ref_projection(p, origin, u, v, SHAPE, name, p.mass)
    assert np.count_nonzero(want) == want.size
    assert np.abs(got - want).max() <= 1e-7 * want.max()

    t = p.scalar("temperature")
    got = projection(p, origin, u, v, SHAPE, field="temperature", kernel=name)
    want = ref_projection(p, origin, u, v, SHAPE, name, t * p.mass / p.density)
    assert np.abs(got - want).max() <= 1e-7 * want.max()

    # density-weighted mean along the line: sum t m col / sum m col
    got = projection(p, origin, u, v, SHAPE, field="temperature", weighted=True,
                     kernel=name)
    num = ref_projection(p, origin, u, v, SHAPE, name, t * p.mass)
    den = ref_projection(p, origin, u, v, SHAPE, name, p.mass)
    assert np.abs(got - num / den).max() <= 1e-7 * (num / den).max()
    assert got.min() >= t.min() and got.max() <= t.max()


def test_projection_counts_the_whole_line_both_sides_of_the_plane():
    p = Particles([[0.3, 0.4, -5.0], [0.6, 0.5, 7.0]], [0.1, 0.1], [1.0, 1.0], [1.0, 1.0])
    got = projection(p, [0, 0, 0], [1, 0, 0], [0, 1, 0], (40, 40))
    assert got.sum() * (1 / 40) ** 2 == pytest.approx(2.0, rel=1e-3)


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_column_table_is_within_its_stated_error(name):
    from sph_volume.kernels import get_kernel
    k = get_kernel(name)
    q = np.random.default_rng(0).uniform(0.0, 2.2, 200_000)
    got = ki.column(k, q * q)
    want = ref_column(name, q, np.ones_like(q))
    assert np.abs(got - want).max() <= ki.COLUMN_TABLE_ERROR * want.max()


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_corner_integral_converged_and_tabulated(name):
    from sph_volume.kernels import get_kernel
    k = get_kernel(name)
    rng = np.random.default_rng(1)
    X, Y = rng.uniform(-2.3, 2.3, (2, 20_000))
    g = ki.corner_integral(k, X, Y)
    assert np.abs(g - ki.corner_integral(k, X, Y, nodes=96)).max() <= 3e-12
    lattice = ki.corner_lattice(k, X[:, None], Y[:, None])[:, 0, 0]
    assert np.abs(lattice - g).max() <= 1e-10
    # and it is the integral of the column: a midpoint sum over one rectangle
    n = 1200
    xs = (np.arange(n) + 0.5) / n * 1.3
    ys = (np.arange(n) + 0.5) / n * 0.6
    b = np.sqrt(xs[:, None] ** 2 + ys[None, :] ** 2)
    ref = ref_column(name, b.ravel()[::97], 1.0)   # spot check of the column first
    assert np.abs(ki.column_exact(k, b.ravel()[::97]) - ref).max() <= 1e-12
    mid = ki.column(k, b * b).sum() * (1.3 / n) * (0.6 / n)
    assert ki.corner_integral(k, np.array(1.3), np.array(0.6)) == pytest.approx(mid, abs=2e-7)


# -- exact (pixel-averaged) projections ---------------------------------------------------

def pixel_average_reference(name, centre, h, mass, shape, pixel, sub):
    """Each pixel's mean of the reference column over sub x sub midpoints (the column
    itself from ref_column on a fine table in b, read linearly: 3e-8 of F(0))."""
    bs = np.linspace(0.0, 2.0 * h, 8001)
    table = ref_column(name, bs, np.full_like(bs, h))
    rows, cols = shape
    out = np.zeros(shape)
    offsets = (np.arange(sub) + 0.5) / sub
    for j in range(rows):
        y = (j + offsets) * pixel - centre[1]
        for i in range(cols):
            x = (i + offsets) * pixel - centre[0]
            b = np.sqrt(x[None, :] ** 2 + y[:, None] ** 2)
            out[j, i] = mass * np.interp(b, bs, table, right=0.0).mean()
    return out


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_exact_projection_keeps_the_mass_of_sub_pixel_particles(name):
    rng = np.random.default_rng(7)
    n = 400
    pos = np.column_stack([rng.uniform(2, 38, n), rng.uniform(2, 28, n), rng.normal(0, 5, n)])
    h = rng.uniform(0.02, 0.4, n)          # pixels are 1 x 1: every particle sub-pixel
    m = rng.uniform(0.5, 2.0, n)
    p = Particles(pos, h, m, np.ones(n))
    args = (p, [0, 0, 0], [40, 0, 0], [0, 30, 0], (30, 40))
    got = projection(*args, exact=True, kernel=name)
    assert abs(got.sum() * 1.0 - m.sum()) <= 1e-6 * m.sum()
    point = []
    for j in range(10):   # particle by particle, too
        one = projection(p.subset([j]), *args[1:], exact=True, kernel=name)
        assert abs(one.sum() - m[j]) <= 1e-6 * m[j]
        point.append(projection(p.subset([j]), *args[1:], kernel=name).sum() / m[j])
    # point-sampled, a sub-pixel particle's mass is what its nearest centres happen to see
    assert np.abs(np.array(point) - 1.0).max() > 0.5


@pytest.mark.parametrize("name", sorted(PROFILES))
@pytest.mark.parametrize("h", [0.3, 1.3, 3.0])
def test_exact_projection_is_the_pixel_average_of_the_column(name, h):
    # Reference: 160 x 160 midpoints per pixel; their error (spacing s = 1/160 pixel, the
    # column C^2 in b) is ~ s^2 / 24 |F''| ~ 1e-5 of the particle's peak at h = 0.3 px,
    # less for larger h; bound 1e-4 of the peak (measured 2.1e-5 at h = 0.3, 4.9e-6 at
    # 1.3, 1.2e-6 at 3: falling as the midpoints' spacing / h squared, so theirs).
    centre = np.array([4.37, 3.81, 0.2])
    shape = (8, 9) if h < 2 else (14, 14)
    if h >= 2:
        centre = centre + 3.0
    p = Particles(centre[None], [h], [1.5], [1.0])
    got = projection(p, [0, 0, 0], [shape[1], 0, 0], [0, shape[0], 0], shape, exact=True,
                     kernel=name)
    want = pixel_average_reference(name, centre, h, 1.5, shape, 1.0, 160)
    assert np.abs(got - want).max() <= 1e-4 * want.max()


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_exact_projection_tends_to_the_point_values_for_large_particles(name):
    # a particle of h = H pixels: pixel average - centre value ~ (1/24)(d2F/dx2 + d2F/dy2)
    # pixel^2, i.e. relative (pixel / h)^2 / 24 x O(1): it shrinks as h^-2
    errors = []
    for H in (8.0, 16.0, 40.0, 64.0):
        n = int(5 * H)
        p = Particles([[n / 2 + 0.3, n / 2 - 0.2, 0.0]], [H], [1.0], [1.0])
        args = (p, [0, 0, 0], [n, 0, 0], [0, n, 0], (n, n))
        exact = projection(*args, exact=True, kernel=name)
        point = projection(*args, kernel=name)
        errors.append(np.abs(exact - point).max() / point.max())
        assert abs(exact.sum() - 1.0) <= 1e-6     # the whole support is inside
    assert errors[-1] < 1e-3
    for a, b in zip(errors[:-1], errors[1:]):
        assert b < a
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.2)   # ~ h^-2 below 32 px


def test_weighted_exact_projection_of_a_constant_is_that_constant():
    p = random_particles(200, seed=9, h_range=(0.005, 0.05))
    p.fields["c"] = np.full(len(p), 2.5)
    got = projection(p, [-0.5, -0.5, 0], [1, 0, 0], [0, 1, 0], (32, 32), field="c",
                     weighted=True, exact=True)
    covered = got != 0
    assert covered.mean() > 0.5
    assert np.abs(got[covered] - 2.5).max() <= 1e-12 * 2.5
