"""Camera cascades of an OpenVDB bake: voxels coarser with distance, each cascade owning a
disjoint part of the baked box, so that Cycles, which adds overlapping volumes, never counts
a particle twice (pure NumPy; gpu_shaders/bake.py fills the voxels, operators/bake.py
writes them).

Cascade k has voxels of v_k = v_0 2^k on one lattice: its index n is centred at
n v_k + (v_k - v_0) / 2 (VoxelBox.shift), so every cube face lies at (m 2^k - 1/2) v_0 for
a whole m, and a voxel of cascade k + 1 is exactly 2 x 2 x 2 voxels of cascade k. Faces
are counted in whole finest voxels ("corners", q) below, which makes every test exact.

Ownership is decided on the coarsest cascade K and refined down: a voxel of cascade k is
kept when its level is at least k, else split into its 8 children for cascade k - 1
(cascade 0 keeps what reaches it, cascade K what its level allows). A voxel's level is how
many of the depths near x 2, near x 4, ..., near x 2^K the depth of its nearest point
reaches (depth along the view axis; near: the nearest visible support's): a voxel then
spans at most v_0 / near times the depth of its nearest point, about a pixel at every
depth when v_0 is a pixel at ``near``. A voxel's level is at most its children's (its
nearest point is no farther; the depth sums below are monotone in whole corners), so
"kept at k" is a local test on a voxel and its parent (``owned``), evaluated densely over
each cascade's box, and every point of the box lies in exactly one cascade's owned voxels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .voxel_box import VoxelBox, voxel_box

#: Cascades a bake makes at most (the farthest gets the coarsest voxels beyond near x 2^5).
MAX_CASCADES = 6
#: Voxels all cascades together may hold without the user asking (float32: 64 MiB), as a
#: one-grid bake without a voxel size.
CASCADE_VOXELS = 256 ** 3


def grid_name(field: str, index: int) -> str:
    """The file's grid of ``field`` in cascade ``index``: the field's own name for the
    finest (what a one-grid bake, Volume to Mesh and other tools read), then field_1,
    field_2, ... (a material adds them: operators/volume_material.py)."""
    return field if index == 0 else f"{field}_{index}"


def cascade_count(field: str, names) -> int:
    """How many cascades of ``field`` the grid ``names`` hold (1 + the highest index)."""
    names = set(names)
    return 1 + max([k for k in range(1, 64) if grid_name(field, k) in names], default=0)


@dataclass(frozen=True)
class DepthRule:
    """Depth from the eye along the view axis, and the nearest visible support's depth."""

    eye: np.ndarray
    forward: np.ndarray
    near: float

    @staticmethod
    def of_camera(camera, pixel: float, res_y: int) -> Optional["DepthRule"]:
        """The rule of a perspective camera whose nearest visible support has a pixel's
        footprint of ``pixel`` (voxel_box.camera_view); None for an orthographic camera
        (a pixel's footprint does not grow with depth: one grid)."""
        if camera.is_ortho:
            return None
        eye = np.asarray(camera.position, np.float64)
        forward = camera.to_view(eye + np.eye(3))[:, 2]       # depth = forward . (x - eye)
        near = float(pixel) / float(camera.voxel_width(1.0, res_y))
        return DepthRule(eye, forward / np.linalg.norm(forward), near)

    def nearest(self, corners: list, voxel0: float, size: int) -> np.ndarray:
        """Depth of the nearest point of the cubes of ``size`` finest voxels whose lower
        corners are ``corners`` (three 1-D int arrays, in finest voxels: world
        (q - 1/2) v_0), broadcast to their grid. Each axis's term is monotone in q and
        they are added in one order, so a parent's nearest depth never exceeds a child's."""
        terms = []
        for axis, q in enumerate(corners):
            f = self.forward[axis]
            q = np.asarray(q, np.int64) + (size if f < 0 else 0)   # the nearest face
            terms.append(f * ((q - 0.5) * voxel0 - self.eye[axis]))
        return (terms[0][:, None, None] + terms[1][None, :, None]) + terms[2][None, None, :]

    def level(self, depth: np.ndarray, cascades: int) -> np.ndarray:
        """How many of near x 2, ..., near x 2^(cascades - 1) each depth reaches."""
        steps = self.near * 2.0 ** np.arange(1, cascades)
        return np.searchsorted(steps, depth, side="right")


@dataclass(frozen=True)
class Cascade:
    """Cascade ``index``: its voxels (``box``) and the ones it owns (bool, box.shape;
    None: all, a one-grid bake)."""

    index: int
    box: VoxelBox
    owned: np.ndarray

    @property
    def voxels(self) -> int:
        """How many voxels its box holds."""
        return self.box.voxels


def cascade_box(lo, hi, voxel0: float, index: int, max_voxels: int) -> VoxelBox:
    """The box of cascade ``index``'s voxels (v_0 2^index, on the shared lattice) that
    holds the world box [lo, hi]."""
    voxel = voxel0 * 2 ** index
    return voxel_box(lo, hi, voxel, max_voxels, shift=0.5 * (voxel - voxel0))


def corners(box: VoxelBox, voxel0: float) -> list:
    """The lower corners of ``box``'s voxels along each axis, in finest voxels."""
    scale = int(round(box.voxel / voxel0))
    return [(box.first[a] + np.arange(box.shape[a])) * scale for a in range(3)]


def owned(rule: DepthRule, box: VoxelBox, voxel0: float, index: int,
          cascades: int) -> np.ndarray:
    """Which voxels of cascade ``index``'s ``box`` it owns: its own level reaches
    ``index`` (not for cascade 0) and its parent's does not reach index + 1 (not for the
    coarsest)."""
    size = 2 ** index
    q = corners(box, voxel0)
    keep = np.ones(box.shape, bool)
    if index > 0:
        keep &= rule.level(rule.nearest(q, voxel0, size), cascades) >= index
    if index < cascades - 1:
        parent = [c - c % (2 * size) for c in q]          # the parent's lower corner
        keep &= rule.level(rule.nearest(parent, voxel0, 2 * size), cascades) <= index
    return keep


def slab_bounds(lo, hi, forward, eye, depth_lo: float, depth_hi: float):
    """The world bounding box of the box [lo, hi] cut to depths [depth_lo, depth_hi]
    (either may be infinite), or None where they do not meet: the box's corners in the
    slab and its edges' crossings of the two planes."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    grid = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T   # 8
    depth = (grid - eye) @ forward
    points = [grid[(depth >= depth_lo) & (depth <= depth_hi)]]
    for a in range(8):
        for b in range(a + 1, 8):
            if np.count_nonzero(grid[a] != grid[b]) != 1:
                continue                                   # not an edge
            for plane in (depth_lo, depth_hi):
                if np.isfinite(plane) and (depth[a] - plane) * (depth[b] - plane) < 0:
                    t = (plane - depth[a]) / (depth[b] - depth[a])
                    points.append((grid[a] + t * (grid[b] - grid[a]))[None])
    points = np.concatenate(points)
    if not len(points):
        return None
    pad = 1e-9 * float(np.max(hi - lo))                   # conservative: a voxel too many
    return points.min(axis=0) - pad, points.max(axis=0) + pad


def cascade_boxes(lo, hi, voxel0: float, rule: Optional[DepthRule],
                  max_cascades: int = MAX_CASCADES) -> list:
    """[(index, box)] of the cascades that partition the box [lo, hi] (grown to the
    coarsest cascade's voxels) from finest voxels ``voxel0``: as many as the depth of the
    box's farthest point needs (at most ``max_cascades``), one without a ``rule``; each
    box holds the voxels its cascade may own (the box cut to the cascade's depths, its
    parents' depth spread added). Cheap: no voxel is looked at."""
    if rule is None:
        return [(0, voxel_box(lo, hi, voxel0, np.inf))]
    reach = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    far = float(np.max((reach - rule.eye) @ rule.forward))
    count = int(min(max_cascades, 1 + rule.level(np.array([far]), max_cascades)[0]))
    outer = cascade_box(lo, hi, voxel0, count - 1, np.inf)
    out = []
    for k in range(count):
        depth_lo = rule.near * 2.0 ** k if k > 0 else -np.inf
        spread = voxel0 * 2 ** (k + 1) * float(np.abs(rule.forward).sum())
        depth_hi = rule.near * 2.0 ** (k + 1) + spread if k < count - 1 else np.inf
        bounds = slab_bounds(outer.lo, outer.hi, rule.forward, rule.eye, depth_lo, depth_hi)
        if bounds is not None:
            out.append((k, within(outer, bounds, voxel0, k)))
    return out


def within(outer: VoxelBox, bounds, voxel0: float, index: int) -> VoxelBox:
    """The voxels of cascade ``index`` that hold the world box ``bounds`` and lie in
    ``outer`` (the coarsest cascade's box), in whole finest voxels: exact, so that the
    cascades' boxes lie within ``outer`` however the world numbers round."""
    size, scale = 2 ** index, 2 ** int(round(np.log2(outer.voxel / voxel0)))
    start = np.asarray(outer.first) * scale
    stop = start + np.asarray(outer.shape) * scale
    q_lo = np.floor(bounds[0] / voxel0 + 0.5).astype(np.int64) // size * size
    q_hi = -(-np.ceil(bounds[1] / voxel0 + 0.5).astype(np.int64) // size) * size
    q_lo, q_hi = np.clip(q_lo, start, stop), np.clip(q_hi, start, stop)
    voxel = voxel0 * size
    return VoxelBox(tuple(int(v) for v in q_lo // size),
                    tuple(int(v) for v in np.maximum(q_hi - q_lo, size) // size), voxel,
                    0.5 * (voxel - voxel0))


def fit_voxel(lo, hi, voxel0: float, rule: Optional[DepthRule],
              budget: int = CASCADE_VOXELS, max_cascades: int = MAX_CASCADES) -> float:
    """``voxel0``, made coarser by 2^(1/3) steps (about half the voxels each) until all
    cascades' boxes together hold at most ``budget`` voxels (from the whole box's share
    of the budget where ``voxel0`` is no size)."""
    if not (np.isfinite(voxel0) and voxel0 > 0.0):
        voxel0 = float(np.prod(np.asarray(hi, float) - np.asarray(lo, float)) / budget) ** (1 / 3)
    while sum(b.voxels for _, b in cascade_boxes(lo, hi, voxel0, rule, max_cascades)) > budget:
        voxel0 *= 2.0 ** (1.0 / 3.0)
    return voxel0


def plan_cascades(lo, hi, voxel0: float, rule: Optional[DepthRule],
                  max_cascades: int = MAX_CASCADES, max_voxels: int = 512 ** 3) -> list:
    """The Cascades of cascade_boxes with the voxels each owns; the ones that own none
    are left out. A clear error where a cascade would hold over ``max_voxels``."""
    boxes = cascade_boxes(lo, hi, voxel0, rule, max_cascades)
    count = boxes[-1][0] + 1
    out = []
    for k, box in boxes:
        if box.voxels > max_voxels:
            voxel_box(box.lo, box.hi, box.voxel, max_voxels, box.shift)   # its clear error
        keep = np.ones(box.shape, bool) if rule is None else \
            owned(rule, box, voxel0, k, count)
        if keep.any():
            out.append(Cascade(k, box, keep))
    return out
