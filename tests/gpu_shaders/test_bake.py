"""Voxel averages for OpenVDB bakes (gpu_shaders/bake.py) against the exact cell averages.

The reference is the float64 SPH sum integrated over each voxel's cube by Gauss-Legendre
quadrature (n^3 nodes, n growing as h shrinks so that the nodes resolve the kernel: the
quadrature's own error is under 1e-6 of the peak here, checked by doubling n once), from
the kernel alone: it shares no grid, table or shader with the bake."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (sets up the GPU context)

from sph_volume_render.gpu_shaders.bake import voxel_averages
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.write.voxel_box import voxel_box

VOXEL = 0.05


def cell_averages(kernel, centre, h, weight, box, n):
    """weight x W averaged over each voxel of ``box``: (nx, ny, nz) float64."""
    k = get_kernel(kernel)
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * x * box.voxel, 0.5 * w
    axes = [box.centres(a)[:, None] + x[None, :] - centre[a] for a in range(3)]  # (n_a, n)
    out = np.zeros(box.shape)
    for c in range(n):          # one z node at a time keeps the arrays small
        r2 = (axes[0][:, None, :, None] ** 2 + axes[1][None, :, None, :] ** 2)
        r = np.sqrt(r2[:, :, :, :, None] + axes[2][None, None, None, None, :, c] ** 2)
        values = k.w(r / h) / h ** 3                    # (nx, ny, n, n, nz)
        out += w[c] * np.einsum("xyabz,a,b->xyz", values, w, w)
    return weight * out


def one_particle(h_voxels, kernel, seed):
    rng = np.random.default_rng(seed)
    centre = (rng.uniform(-0.5, 0.5, 3) + [3.2, -1.7, 0.4]) * VOXEL
    h = h_voxels * VOXEL
    support = get_kernel(kernel).support * h
    p = Particles(centre[None], np.array([h]), np.array([2.0]), np.array([4.0]), {})
    return p, centre, h, voxel_box(centre - support, centre + support, VOXEL)


# (h in voxels, bound: measured max error over the peak, 2.4e-6 (the reference's own
# 3e-6 at n = 64), 1.4e-3, 2.4e-2, 5.5e-2, 8.8e-3, 6.0e-4, x about 3): below 1.5 voxels the
# pixel-mass footprint (exact across the voxel's x-y square, its mass split in depth by the
# particle's depth marginal, exact only for the column); above 2 one ray per voxel column
# (exact along z, the midpoint rule across x-y: the error falls as (voxel / h)^2).
CASES = [(0.1, 1e-5), (0.3, 4e-3), (1.0, 6e-2), (2.0, 0.15), (5.0, 2.5e-2), (20.0, 2e-3)]


@pytest.mark.parametrize("h_voxels, bound", CASES)
def test_voxels_hold_the_field_averaged_over_their_cube(h_voxels, bound):
    p, centre, h, box = one_particle(h_voxels, "cubic_spline", seed=int(h_voxels * 10))
    got = voxel_averages(p, box).astype(np.float64)
    n = int(min(64, max(4, np.ceil(6.0 / h_voxels))))
    ref = cell_averages("cubic_spline", centre, h, 2.0, box, n)
    err = np.abs(got - ref).max() / ref.max()
    assert err <= bound, (h_voxels, err)


def _neighbourhood_max(values):
    """Each voxel's maximum over itself and its 26 neighbours."""
    padded = np.pad(values, 1, mode="edge")
    nx, ny, nz = values.shape
    return np.max([padded[1 + dx:1 + dx + nx, 1 + dy:1 + dy + ny, 1 + dz:1 + dz + nz]
                   for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)], axis=0)


def test_the_midpoint_rule_across_the_voxel_bounds_large_particles():
    """Above 2 voxels the bake's error is the x-y midpoint rule's: the voxel's average less
    its centre column is (voxel^2 / 24) times the field's x-y Laplacian, to second order
    (measured: the error and that term correlate to -0.9999). The derived bound, the
    Laplacian's largest value within a voxel of the centre (the support's edge may cross
    the voxel), x 1.5 for the next order, holds at every voxel."""
    p, centre, h, box = one_particle(4.0, "cubic_spline", seed=4)
    got = voxel_averages(p, box).astype(np.float64)
    ref = cell_averages("cubic_spline", centre, h, 2.0, box, 8)
    k = get_kernel("cubic_spline")
    grid = np.meshgrid(*[box.centres(a) - centre[a] for a in range(3)], indexing="ij")
    r = np.maximum(np.sqrt(sum(g ** 2 for g in grid)), 1e-12)
    q = r / h
    # a radial w(q): the x-y Laplacian is w'' (x^2 + y^2) / r^2 + w' / q (2 - (x^2 + y^2) / r^2)
    dq = 1e-4
    w1 = (k.w(q + dq) - k.w(np.maximum(q - dq, 0.0))) / (2 * dq)
    w2 = (k.w(q + dq) - 2 * k.w(q) + k.w(np.maximum(q - dq, 0.0))) / dq ** 2
    across = (grid[0] ** 2 + grid[1] ** 2) / r ** 2
    laplacian = 2.0 * (w2 * across + w1 / np.maximum(q, 1e-12) * (2 - across)) / h ** 5
    bound = 1.5 * box.voxel ** 2 / 24 * _neighbourhood_max(np.abs(laplacian))
    assert np.all(np.abs(got - ref) <= bound + 1e-6 * ref.max())


def test_a_cloud_keeps_its_mass():
    """Sizes from 0.05 to 8 voxels: the voxels times their volume hold the particles' mass
    (the density field's integral); measured 1e-7, bound 1e-5 (float32 sums)."""
    rng = np.random.default_rng(7)
    n = 300
    positions = rng.normal(0.0, 10 * VOXEL, (n, 3))
    h = VOXEL * np.exp(rng.uniform(np.log(0.05), np.log(8.0), n))
    mass = rng.uniform(0.5, 2.0, n)
    p = Particles(positions, h, mass, rng.uniform(1.0, 3.0, n), {})
    lo, hi = p.bounds(2.0)
    box = voxel_box(lo, hi, VOXEL)
    got = voxel_averages(p, box).astype(np.float64)
    assert abs(got.sum() * VOXEL ** 3 / mass.sum() - 1.0) <= 1e-5
