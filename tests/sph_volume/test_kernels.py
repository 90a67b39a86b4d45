import numpy as np
import pytest

from sph_volume.kernels import KERNELS, get_kernel


def radial_integral(kernel, h, n=200):
    """4 pi int r^2 W dr by Gauss-Legendre on each polynomial piece (exact to rounding)."""
    x, w = np.polynomial.legendre.leggauss(n)
    edges = [0.0] + [k * h for k in kernel.knots()] + [kernel.support * h]
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        r = 0.5 * (b - a) * x + 0.5 * (b + a)
        total += 0.5 * (b - a) * np.sum(w * 4 * np.pi * r * r * kernel(r, h))
    return total


@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("h", [1e-4, 1.0, 1e3])
def test_kernel_integrates_to_one(name, h):
    assert abs(radial_integral(get_kernel(name), h) - 1.0) < 1e-6


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_kernel_integrates_to_one_on_a_cartesian_lattice(name):
    # independent of the radial formula: a midpoint sum over a 3D lattice (h = 1)
    k = get_kernel(name)
    s = np.arange(-2.0, 2.0, 0.02) + 0.01
    x, y, z = np.meshgrid(s, s, s, indexing="ij")
    total = k(np.sqrt(x * x + y * y + z * z), 1.0).sum() * 0.02 ** 3
    assert abs(total - 1.0) < 1e-4  # midpoint rule, O(dx^2) with a kink: 1e-4 at dx = h/50


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_kernel_support_is_2h(name):
    k = get_kernel(name)
    assert k(np.array([1.999]), 1.0)[0] > 0
    assert k(np.array([2.0, 2.5]), 1.0).max() == 0


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_column_density_integrates_to_one_over_the_plane(name):
    # int 2 pi b Sigma(b) db = 1: the column densities of a unit-mass particle hold its mass
    k = get_kernel(name)
    x, w = np.polynomial.legendre.leggauss(80)
    edges = [0.0, 1.0, 2.0]
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        r = 0.5 * (b - a) * x + 0.5 * (b + a)
        total += 0.5 * (b - a) * np.sum(w * 2 * np.pi * r * k.column(r, 1.0))
    assert abs(total - 1.0) < 1e-6


def test_cubic_spline_central_column_is_analytic():
    # M4 column through the centre: 2 [int_0^1 (1 - 1.5 q^2 + .75 q^3) + int_1^2 (2-q)^3 / 4] / pi
    expect = 2 * ((1 - 0.5 + 0.75 / 4) + 1 / 16) / np.pi
    assert abs(get_kernel("cubic_spline").column(0.0, 1.0)[0] - expect) < 1e-12
    assert abs(get_kernel("cubic_spline").column(0.0, 2.0)[0] - expect / 4) < 1e-12


def test_unknown_kernel_is_named():
    with pytest.raises(ValueError, match="gauss"):
        get_kernel("gauss")


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_partial_column_closed_form_is_the_line_integral(name):
    """Kernel.partial_column (powers of q integrated exactly, pieces split at the knots)
    against Gauss-Legendre along the line on pieces split where it crosses the knot spheres
    and near its closest point: float64 agreement (measured 1e-15 of w(0)); odd in u; the
    whole line is the kernel's column (Kernel.column), past the support and at beta 0."""
    k = get_kernel(name)
    x, wts = np.polynomial.legendre.leggauss(40)
    rng = np.random.default_rng(3)
    for beta, u in zip(rng.uniform(0.0, 2.2, 200), rng.uniform(0.0, 2.5, 200)):
        chord = np.sqrt(max(4.0 - beta * beta, 0.0))
        end = min(u, chord)
        knots = [np.sqrt(max(kn * kn - beta * beta, 0.0)) for kn in k.knots()]
        # (also at beta x 1, 10, 100: the integrand's near-kink at the closest point)
        ends = sorted({0.0, end, *[min(s, end) for s in knots + [beta, 10 * beta, 100 * beta]]})
        quad = sum(0.5 * (b - a)
                   * np.sum(wts * k.w(np.hypot(beta, 0.5 * (b - a) * x + 0.5 * (a + b))))
                   for a, b in zip(ends[:-1], ends[1:]))
        assert abs(k.partial_column(beta, u) - quad) <= 1e-13 * k.w(0.0)
        assert k.partial_column(beta, -u) == -k.partial_column(beta, u)
    b = np.array([0.0, 0.3, 1.0, 1.7, 1.999])
    # (absolute: near the support's edge the closed form's terms cancel to ~1e-16)
    assert np.abs(2.0 * k.partial_column(b, 3.0) - k.column(b, 1.0)).max() <= 1e-13 * k.w(0.0)
