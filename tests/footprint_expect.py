"""Independent float64 expectations for one particle seen through a perspective grid:
the kernel's integral along any ray between two depths (Gauss-Legendre on pieces split
where the ray crosses the kernel's knot spheres, no tables), and what a read-back grid
says about mass and columns. Shares nothing with sph_volume/plan/footprint.py."""
import numpy as np

_X, _W = np.polynomial.legendre.leggauss(48)


def ray_columns(kernel, centre, h, a, z_near, z_far, moment=False):
    """int W ds along the rays (a_x z, a_y z, z), z in [z_near, z_far]; a is (..., 2).
    ``moment``: int W u ds instead, u the depth across [z_near, z_far] from -1/2 to 1/2
    (arc length is linear in depth along a ray)."""
    a = np.asarray(a, np.float64)
    d = np.concatenate([a, np.ones(a.shape[:-1] + (1,))], -1)
    L = np.linalg.norm(d, axis=-1)
    d = d / L[..., None]
    t_c = d @ centre                                   # closest approach along the ray
    b2 = np.maximum(centre @ centre - t_c ** 2, 0.0)
    t_lo, t_hi = z_near * L, z_far * L
    breaks = []
    for radius in [k * h for k in kernel.knots()] + [kernel.support * h]:
        half = np.sqrt(np.maximum(radius ** 2 - b2, 0.0))
        breaks += [t_c - half, t_c + half]
    def along(t):
        w = kernel(np.sqrt(b2[..., None] + (t - t_c[..., None]) ** 2), h)
        if not moment:
            return w
        return w * ((t - 0.5 * (t_lo + t_hi)[..., None]) / (t_hi - t_lo)[..., None])

    return _gauss_pieces(along, t_lo, t_hi, np.stack(breaks, -1))


def pixel_rays(grid, sub=1):
    """Ray slopes a of sub x sub rays per pixel, shape (res_y, res_x, sub * sub, 2)."""
    offsets = (np.arange(sub) + 0.5) / sub
    sx = np.arange(grid.res_x)[None, :, None, None] + offsets[None, None, None, :]
    sy = np.arange(grid.res_y)[:, None, None, None] + offsets[None, None, :, None]
    sx, sy = np.broadcast_arrays(sx, sy)
    ax = (sx / (0.5 * grid.res_x) - 1.0) * grid.tan_x
    ay = (sy / (0.5 * grid.res_y) - 1.0) * grid.tan_y
    return np.stack([ax, ay], -1).reshape(grid.res_y, grid.res_x, sub * sub, 2)


def grid_columns(grid, values):
    """The column each pixel's centre ray sees through a grid of values (res_z, res_y,
    res_x): sum of value x path length in the slice."""
    edges = grid.slice_edges()
    s = np.arange(grid.res_x) + 0.5, np.arange(grid.res_y) + 0.5
    L = grid.ray_length_factor(s[0][None, :], s[1][:, None])
    return np.tensordot(np.diff(edges), values, axes=(0, 0)) * L


def grid_integral(grid, values):
    """sum of value x voxel volume, the frustum voxels' exact volumes."""
    edges = grid.slice_edges()
    area = (2.0 * grid.tan_x / grid.res_x) * (2.0 * grid.tan_y / grid.res_y)
    volumes = area * np.diff(edges ** 3) / 3.0
    return float(np.tensordot(volumes, values.sum(axis=(1, 2)), axes=(0, 0)))


def image_mass(grid, columns, depth):
    """The mass an image of columns shows for a particle at ``depth``: each pixel's column
    times the pixel's cross-section there across its ray, (2 tan / res)^2 depth^2 / L."""
    s = np.arange(grid.res_x) + 0.5, np.arange(grid.res_y) + 0.5
    L = grid.ray_length_factor(s[0][None, :], s[1][:, None])
    area = (2.0 * grid.tan_x / grid.res_x) * (2.0 * grid.tan_y / grid.res_y) * depth ** 2
    return float(np.sum(columns * area / L))


def ray_points(a, z):
    """Points (a_x z, a_y z, z) of the rays a (..., 2) at depths z (n,): (..., n, 3)."""
    a = np.asarray(a, np.float64)[..., None, :]
    z = np.asarray(z, np.float64)
    depth = np.broadcast_to(z[:, None], a.shape[:-2] + (len(z), 1))
    return np.concatenate([a * z[:, None], depth], -1)


def gauss_average(kernel, centre, h, a, z0, z1, nodes):
    """The average of W along the rays a between depths z0 and z1 by ``nodes``-point
    Gauss-Legendre in depth (arc length is depth times the ray's length factor)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    r = np.linalg.norm(ray_points(a, 0.5 * (z0 + z1) + 0.5 * (z1 - z0) * x) - centre, axis=-1)
    return np.sum(kernel(r, h) * w, axis=-1) / 2.0


def _gauss_pieces(f, lo, hi, breaks):
    """int_lo^hi f (arrays lo <= hi), split at ``breaks`` (one list for all, or one per
    element: lo.shape + (n,)): 48-point Gauss-Legendre per piece, so each piece is one
    polynomial of the kernel."""
    breaks = np.asarray(breaks, np.float64)
    cuts = np.sort(np.concatenate([lo[..., None], np.clip(np.broadcast_to(
        breaks, lo.shape + breaks.shape[-1:]), lo[..., None], hi[..., None]), hi[..., None]],
        -1), -1)
    total = np.zeros(lo.shape)
    for i in range(cuts.shape[-1] - 1):
        a, b = cuts[..., i], cuts[..., i + 1]
        half = 0.5 * (b - a)
        total += half * np.sum(f((0.5 * (a + b))[..., None] + half[..., None] * _X) * _W, -1)
    return total


def depth_shares(kernel, depth, h, edges):
    """The share of a particle's mass (centre at ``depth``) between consecutive depth
    planes ``edges``: each slab's integral of the marginal M(u) = 2 pi int_|u|^R w(q) q dq
    (u, q in units of h), nested Gauss-Legendre split at the kernel's knots."""
    R = kernel.support
    knots = np.array([0.0, *kernel.knots(), R])

    def marginal(u):
        q_lo = np.minimum(np.abs(u), R)
        return 2.0 * np.pi * _gauss_pieces(lambda q: kernel.w(q) * q, q_lo,
                                           np.full(q_lo.shape, R), knots)

    u = np.clip((np.asarray(edges, np.float64) - depth) / h, -R, R)
    return _gauss_pieces(marginal, u[:-1], u[1:], np.concatenate([-knots[::-1], knots]))
