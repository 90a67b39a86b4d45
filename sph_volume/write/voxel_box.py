"""The world-aligned voxel box an OpenVDB bake fills (pure maths; the bake itself is
gpu_shaders/bake.py, the file and the Blender objects operators/bake.py).

Voxel (i, j, k) is the cube [origin + (i, j, k) * voxel, origin + (i + 1, j + 1, k + 1) *
voxel); its value is the SPH field averaged over that cube. OpenVDB's linear transform of
voxel size ``voxel`` puts index (i, j, k) at world (i, j, k) * voxel, the cube's centre, so
the box's origin is a whole number of voxels away from the world's: ``first`` is the index
of the box's first voxel, and index space is world / voxel - 0.5."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SPHVolumeError
from ..frustum.camera import fit_near_far

#: Voxels a bake may hold without the user asking for it (float32 each: 512 MiB).
MAX_VOXELS = 512 ** 3
#: Margin around the camera's view a bake keeps, as a fraction of the view box's size on
#: each side: the volume just outside the frame still casts shadows and scatters into it.
VIEW_MARGIN = 0.25


@dataclass(frozen=True)
class VoxelBox:
    """``shape`` = (nx, ny, nz) voxels of side ``voxel`` from index ``first`` (i, j, k);
    index (i, j, k) centred at (i, j, k) x voxel + ``shift`` (the same on each axis: the
    coarser cascades' lattices are shifted so that their voxels nest in the finest's,
    sph_volume/write/cascades.py)."""

    first: tuple[int, int, int]
    shape: tuple[int, int, int]
    voxel: float
    shift: float = 0.0

    @property
    def lo(self) -> np.ndarray:
        """World corner of the first voxel (its lower faces)."""
        return (np.asarray(self.first, np.float64) - 0.5) * self.voxel + self.shift

    @property
    def hi(self) -> np.ndarray:
        """World corner opposite ``lo``."""
        return self.lo + np.asarray(self.shape, np.float64) * self.voxel

    @property
    def voxels(self) -> int:
        """How many voxels the box holds."""
        return int(np.prod(self.shape))

    def centres(self, axis: int) -> np.ndarray:
        """World coordinates of the voxel centres along ``axis`` (0, 1, 2)."""
        return (self.first[axis] + np.arange(self.shape[axis])) * self.voxel + self.shift


def voxel_box(lo, hi, voxel: float, max_voxels: int = MAX_VOXELS,
              shift: float = 0.0) -> VoxelBox:
    """The smallest box of whole voxels (on the world lattice of ``voxel``, moved by
    ``shift``) that holds the world box [lo, hi]; a clear error when it would hold more
    than ``max_voxels``."""
    voxel = float(voxel)
    if not (np.isfinite(voxel) and voxel > 0.0):
        raise SPHVolumeError(f"voxel size must be a positive number, got {voxel}")
    lo, hi = np.asarray(lo, np.float64) - shift, np.asarray(hi, np.float64) - shift
    first = np.floor(lo / voxel + 0.5).astype(np.int64)
    stop = np.ceil(hi / voxel + 0.5).astype(np.int64)
    shape = np.maximum(stop - first, 1)
    count = int(np.prod(shape.astype(np.float64)))
    if count > max_voxels:
        raise SPHVolumeError(
            f"a bake at voxel size {voxel:g} would hold {count:,} voxels "
            f"({' x '.join(str(int(n)) for n in shape)}), over the limit of {max_voxels:,}: "
            "choose a larger voxel size")
    return VoxelBox(tuple(int(v) for v in first), tuple(int(v) for v in shape), voxel,
                    float(shift))


def default_voxel_size(lo, hi, nearest_pixel: float | None = None,
                       max_voxels: int = 256 ** 3) -> float:
    """A voxel size a user need not think about: about a pixel's footprint at the nearest
    visible particles (``nearest_pixel``, world units) when a camera sees the data, never
    finer than ``max_voxels`` over the box [lo, hi] allows."""
    extent = np.maximum(np.asarray(hi, np.float64) - np.asarray(lo, np.float64), 1e-30)
    coarsest = float(np.prod(extent) / max_voxels) ** (1.0 / 3.0)
    if nearest_pixel is None or not np.isfinite(nearest_pixel) or nearest_pixel <= 0.0:
        return coarsest
    return max(float(nearest_pixel), coarsest)


def camera_view(camera, positions, support_radii, res_y: int,
                margin: float = VIEW_MARGIN):
    """What a bake for ``camera`` needs: (lo, hi) of the world box around the part of the
    view that holds visible supports, ``margin`` of its size added on each side, and a
    pixel's footprint at the nearest visible support (world units); None when the camera
    sees no particle."""
    fitted, visible = fit_near_far(camera, positions, support_radii)
    if not visible.any():
        return None
    corners = []     # the window's corners (lens shift included) at the near and far depth
    for depth in (fitted.near, fitted.far):
        g = float(camera.plane_scale(np.float64(depth)))
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                corners.append([(sx * camera.tan_x + camera.shift_x) * g,
                                (sy * camera.tan_y + camera.shift_y) * g, depth])
    world = camera.to_world(np.array(corners))
    lo, hi = world.min(axis=0), world.max(axis=0)
    pad = margin * (hi - lo)
    r = np.asarray(support_radii, np.float64)
    r = np.broadcast_to(r, (len(positions),))
    data_lo = (positions[visible] - r[visible, None]).min(axis=0)
    data_hi = (positions[visible] + r[visible, None]).max(axis=0)
    lo, hi = np.maximum(lo - pad, data_lo), np.minimum(hi + pad, data_hi)
    pixel = float(camera.voxel_width(fitted.near, res_y)) if not camera.is_ortho else \
        float(camera.voxel_width(1.0, res_y))
    return lo, hi, pixel
