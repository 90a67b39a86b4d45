"""The perspective grid of Fraedrich et al. 2010: a voxel grid fixed to the view frustum.

Grid coordinates s = (s_x, s_y, s_z) run over [0, res) per axis, voxel i covering
[i, i+1) with its centre at i + 1/2:

    s_x(x, z) = ((x / z - shift_x) / tan_x + 1) res_x / 2    (tan_x = aspect tan(fov_y / 2))
    s_y(y, z) = ((y / z - shift_y) / tan_y + 1) res_y / 2
    s_z(z)    = m ln(z / n) / ln(f / n),   m = res_y / (2 tan_y) ln(f / n) / depth_scale

With depth_scale = 1 a voxel is as deep as it is wide at every depth (dz = z * 2 tan_y /
res_y = voxel width). res_z = ceil(m) and the far plane is pushed out to the edge of the
last slice, so the spacing stays exact rather than rounded; where that would cross the
camera's clip end (camera.clip, kept by fit_near_far), the near plane is pulled in
instead, and where both are clip planes the slices fill [near, far] exactly (at most
1/res_z thinner than cubic): nothing outside the clip range is ever sampled.

Orthographic cameras (camera.is_ortho; tan_x, tan_y, shift in world units) have parallel
rays: x / z above becomes x, and the slices are spaced linearly, s_z = (z - n) / dz with
dz = 2 tan_y / res_y x depth_scale, so voxels are cubic and all the same size. ``plane_scale(z)``
(z, or 1) is the factor that separates the two everywhere below.

depth_scale = 0 (the default) is chosen per frame by ``frame_budget.choose_detail``: slices
thin enough for the small particles in view, within the frame's work budget.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _slice_range(camera, extent):
    """(near, far) of res_z whole slices spanning ``extent`` (in ln depth, or depth if
    ortho) around the camera's [near, far], inside its clip range (camera.clip)."""
    n, f = float(camera.near), float(camera.far)
    lo, hi = camera.clip if camera.clip is not None else (0.0, np.inf)
    if camera.is_ortho:
        grow_far, grow_near = n + extent, f - extent
    else:
        grow_far, grow_near = n * np.exp(extent), f * np.exp(-extent)
    if grow_far <= hi:
        return n, float(grow_far)
    if grow_near >= lo and grow_near > 0.0:
        return float(grow_near), f
    return n, f


@dataclass(frozen=True)
class PerspectiveGrid:
    """A res_x x res_y x res_z grid aligned with the camera's pixel rays: slices evenly
    spaced in log depth (pinhole) or in depth (orthographic) between near and far."""

    res_x: int
    res_y: int
    res_z: int
    tan_x: float
    tan_y: float
    near: float
    far: float          # far edge of the last slice (the fitted camera's far)
    shift_x: float = 0.0   # window centre (camera.shift_x)
    shift_y: float = 0.0
    ortho: bool = False    # orthographic: parallel rays, linear slices

    @staticmethod
    def from_camera(camera, res_x, res_y, depth_scale=1.0, max_slices=None):
        """Grid for ``camera`` (near/far already fitted) at res_x x res_y columns.

        ``max_slices`` caps res_z (coarser depth spacing, voxels deeper than wide)."""
        res_x, res_y = int(res_x), int(res_y)
        step = 2.0 * camera.tan_y / res_y * depth_scale   # ln-depth (or depth) per slice
        extent = camera.far - camera.near if camera.is_ortho else np.log(camera.far / camera.near)
        res_z = max(1, int(np.ceil(extent / step - 1e-9)))
        if max_slices is not None and res_z > max_slices:
            res_z, step = int(max_slices), extent / int(max_slices)
        near, far = _slice_range(camera, res_z * step)
        return PerspectiveGrid(res_x, res_y, res_z, camera.tan_x, camera.tan_y, near, far,
                               float(camera.shift_x), float(camera.shift_y),
                               bool(camera.is_ortho))

    # -- basic quantities -----------------------------------------------------------------
    @property
    def shape(self):
        """Array shape of the grid as stored: (res_z, res_y, res_x)."""
        return (self.res_z, self.res_y, self.res_x)

    @property
    def log_step(self):
        """ln(z_{k+1} / z_k): the constant log-depth thickness of a slice (pinhole)."""
        return np.log(self.far / self.near) / self.res_z

    @property
    def depth_step(self):
        """z_{k+1} - z_k: the constant thickness of a slice (orthographic)."""
        return (self.far - self.near) / self.res_z

    def plane_scale(self, z):
        """View-space size at depth z of one image-plane unit: z, or 1 if orthographic."""
        z = np.asarray(z, dtype=np.float64)
        return np.ones_like(z) if self.ortho else z

    @property
    def m(self):
        """The slope m of s_z = m ln(z/n) / ln(f/n) (equals res_z; linear if ortho)."""
        return float(self.res_z)

    # -- the mapping and its inverse ------------------------------------------------------
    def s_x(self, x, z):
        """Grid column coordinate of view x at depth z."""
        a = np.asarray(x) / self.plane_scale(z)
        return ((a - self.shift_x) / self.tan_x + 1.0) * (0.5 * self.res_x)

    def s_y(self, y, z):
        """Grid row coordinate of view y at depth z."""
        a = np.asarray(y) / self.plane_scale(z)
        return ((a - self.shift_y) / self.tan_y + 1.0) * (0.5 * self.res_y)

    def s_z(self, z):
        """Grid slice coordinate of view depth z (log in depth, or linear if orthographic)."""
        z = np.asarray(z, dtype=np.float64)
        if self.ortho:
            return (z - self.near) / self.depth_step
        return np.log(z / self.near) / self.log_step

    def depth(self, s_z):
        """Inverse of s_z: view depth of grid coordinate s_z."""
        s_z = np.asarray(s_z, dtype=np.float64)
        if self.ortho:
            return self.near + s_z * self.depth_step
        return self.near * np.exp(s_z * self.log_step)

    def plane_x(self, s_x):
        """Image-plane coordinate (x / spread) of the rays of grid column s_x."""
        return (np.asarray(s_x) / (0.5 * self.res_x) - 1.0) * self.tan_x + self.shift_x

    def plane_y(self, s_y):
        """Image-plane coordinate (y / spread) of the rays of grid row s_y."""
        return (np.asarray(s_y) / (0.5 * self.res_y) - 1.0) * self.tan_y + self.shift_y

    def x(self, s_x, z):
        """View x at depth z of the rays of grid column s_x."""
        return self.plane_x(s_x) * self.plane_scale(z)

    def y(self, s_y, z):
        """View y at depth z of the rays of grid row s_y."""
        return self.plane_y(s_y) * self.plane_scale(z)

    def plane_box(self, view, radius, z_lo):
        """The image-plane box (x / spread, y / spread) of the rays that can meet spheres of
        ``radius`` centred at ``view`` (x, y, depth) between depths z_lo and depth + radius:
        (lo, hi), each (N, 2), float64. Corners of the sphere's box seen from both depths
        (z_lo > 0; a tiny one gives huge slopes, for the caller to clip to the window)."""
        view = np.asarray(view, np.float64)
        radius = np.asarray(radius, np.float64)
        g_lo = self.plane_scale(z_lo)
        g_hi = self.plane_scale(view[:, 2] + radius)
        with np.errstate(over="ignore"):
            if not (np.all(g_lo > 0.0) and np.all(g_hi >= g_lo)):
                below = view[:, :2] - radius[:, None]
                above = view[:, :2] + radius[:, None]
                g_lo, g_hi = g_lo[:, None], g_hi[:, None]
                return (np.minimum(below / g_lo, below / g_hi),
                        np.maximum(above / g_lo, above / g_hi))
            # 0 < g_lo <= g_hi: of c / g_lo and c / g_hi the smaller is c / g_hi where
            # c >= 0 and c / g_lo where c < 0, so one division per corner gives the same bits
            lo, hi = np.empty((len(view), 2)), np.empty((len(view), 2))
            for k in range(2):
                corner = view[:, k] - radius
                np.divide(corner, np.where(corner >= 0.0, g_hi, g_lo), out=lo[:, k])
                corner = view[:, k] + radius
                np.divide(corner, np.where(corner >= 0.0, g_lo, g_hi), out=hi[:, k])
        return lo, hi

    def plane_to_pixel(self, a):
        """Grid pixel coordinates (s_x, s_y) of image-plane points a (..., 2): s_x(x, z)
        and s_y(y, z) at a = (x, y) / plane_scale(z)."""
        a = np.asarray(a, np.float64)   # (plane_scale(1) = 1 for either lens)
        return np.stack([self.s_x(a[..., 0], 1.0), self.s_y(a[..., 1], 1.0)], axis=-1)

    def to_grid(self, view):
        """View points (N, 3) = (x, y, depth) to grid coordinates (N, 3)."""
        view = np.asarray(view, dtype=np.float64)
        z = view[..., 2]
        return np.stack([self.s_x(view[..., 0], z), self.s_y(view[..., 1], z), self.s_z(z)], -1)

    def to_view(self, s):
        """Grid coordinates (N, 3) to view points (x, y, depth): the inverse of to_grid."""
        s = np.asarray(s, dtype=np.float64)
        z = self.depth(s[..., 2])
        return np.stack([self.x(s[..., 0], z), self.y(s[..., 1], z), z], -1)

    # -- voxel geometry -------------------------------------------------------------------
    def slice_centres(self):
        """Depth of the centre plane of each slice (where voxels are sampled)."""
        return self.depth(np.arange(self.res_z) + 0.5)

    def slice_edges(self):
        """Depths of the res_z + 1 slice boundaries, near to far."""
        return self.depth(np.arange(self.res_z + 1))

    def voxel_width(self, z):
        """Voxel edge length across the view at depth z (the y edge; x is the same for
        square pixels)."""
        return 2.0 * self.plane_scale(z) * self.tan_y / self.res_y

    def voxel_centres(self):
        """View-space centres of every voxel, shape (res_z, res_y, res_x, 3)."""
        k, j, i = np.meshgrid(np.arange(self.res_z), np.arange(self.res_y),
                              np.arange(self.res_x), indexing="ij")
        return self.to_view(np.stack([i + 0.5, j + 0.5, k + 0.5], -1))

    def ray_length_factor(self, s_x, s_y):
        """Length along a pixel's ray per unit of depth: |(x/z, y/z, 1)| (1 if ortho)."""
        if self.ortho:
            return np.ones(np.broadcast(np.asarray(s_x), np.asarray(s_y)).shape)
        ax, ay = self.plane_x(s_x), self.plane_y(s_y)
        return np.sqrt(1.0 + ax * ax + ay * ay)

    def max_length_factor(self):
        """The largest ray_length_factor over the window (at a corner)."""
        return float(self.ray_length_factor(np.array([0.0, self.res_x]),
                                            np.array([0.0, self.res_y])[:, None]).max())

    def slice_ranges(self, depth, radius, whole_slices=False):
        """First and last slice (inclusive) each sphere reaches: slices whose centre plane it
        cuts (point sampling), or with ``whole_slices`` every slice whose depth interval it
        overlaps (voxel averaging). An empty range has last < first."""
        depth = np.asarray(depth, dtype=np.float64)
        radius = np.asarray(radius, dtype=np.float64)
        tiny = -np.inf if self.ortho else self.near * 1e-300   # (ln z needs z > 0)
        zmin = np.maximum(depth - radius, tiny)
        zmax = depth + radius
        with np.errstate(divide="ignore"):
            if whole_slices:   # slice k spans s_z in [k, k + 1)
                first = np.floor(self.s_z(zmin))
                last = np.ceil(self.s_z(np.maximum(zmax, tiny))) - 1.0
            else:
                first = np.ceil(self.s_z(zmin) - 0.5)
                last = np.floor(self.s_z(np.maximum(zmax, tiny)) - 0.5)
        beyond = first > self.res_z - 1          # the whole support lies past the far edge
        first = np.clip(first, 0, self.res_z - 1).astype(np.int64)
        last = np.minimum(last, self.res_z - 1).astype(np.int64)
        last = np.where((zmax <= self.near) | beyond, -1, last)
        return first, last
