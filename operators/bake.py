"""Bake a dataset's SPH field to OpenVDB files, and the Volume object that shows them, so
that Cycles lights, shadows and scatters it (EEVEE lights it and shadows it within itself,
but casts no volume shadow onto surfaces: a documented EEVEE limit) (issue 31).

The values come from gpu_shaders/bake.py (the field averaged over each world-aligned
voxel); this module writes them with Blender's bundled ``openvdb`` module, one file per
time step, each under a temporary name and then renamed (an interrupted bake leaves no
partial file, and a re-run skips the steps already written), and makes or updates the
Volume object and its Principled Volume material from the dataset's transfer function."""
from __future__ import annotations

import os
from typing import Iterator, Optional, Sequence

import bpy
import numpy as np

from ..gpu_shaders.bake import voxel_averages
from ..sph_volume.errors import SPHVolumeError
from ..sph_volume.kernels import get_kernel
from ..sph_volume.write.cascades import (Cascade, DepthRule, cascade_boxes, cascade_count,
                                          fit_voxel, grid_name, plan_cascades)
from ..sph_volume.write.voxel_box import (VoxelBox, camera_view, default_voxel_size,
                                           voxel_box)
from .datasets import dataset_particles, open_series

#: Velocity components a file may carry (readers name them so), baked as one vec3 grid.
VELOCITY = ("vx", "vy", "vz")
#: Voxels below this fraction of a grid's peak may be inactive (sparse files, background 0),
DEFAULT_TOLERANCE = 1e-6
#: ... as long as all of them together hold at most this fraction of the grid's sum (a
#: faint, wide halo of many voxels would otherwise lose its mass: 0.3% of a cloud's).
DROPPED_SUM = 1e-5
#: Custom property of a Volume object: the dataset object it shows.
SOURCE_KEY = "sph_volume_source"


def openvdb_module():
    """Blender's bundled ``openvdb`` (the bpy module exposes it on request, 4.4 and up)."""
    expose = getattr(bpy.utils, "expose_bundled_modules", None)
    if expose is not None:
        expose()
    try:
        import openvdb
    except ImportError:
        try:
            import pyopenvdb as openvdb   # Blender before 4.4 named it so
        except ImportError:
            raise SPHVolumeError("this Blender has no openvdb Python module; "
                                 "OpenVDB bakes need Blender 4.4 or later") from None
    return openvdb


def bake_frames(obj: bpy.types.Object, scene: bpy.types.Scene,
                frames: Optional[Sequence[int]]) -> list[int]:
    """The frames to bake: ``frames``, else every step's first frame of a series, else the
    scene's current frame."""
    if frames is not None:
        return [int(f) for f in frames]
    s = obj.sph_volume
    if s.series:
        series = open_series(s)
        return sorted({int(round(series.frame_for_step(i))) for i in range(len(series))})
    return [scene.frame_current]


def file_for_frame(filepath: str, frame: int, many: bool) -> str:
    """The .vdb path of ``frame``: ``filepath`` itself for one frame; for a sequence its
    stem + the frame number (4 digits, as Blender's volume sequences read them)."""
    path = bpy.path.abspath(filepath)
    root, ext = os.path.splitext(path)
    ext = ext or ".vdb"
    if not many:
        return root + ext
    return f"{root.rstrip('_')}_{frame:04d}{ext}"


def bake_box(particles, kernel: str, voxel_size: Optional[float],
             view: Optional[tuple] = None) -> VoxelBox:
    """The world box of whole voxels a one-grid bake fills: every particle's support, or
    with the scene camera's ``view`` (scene_view) the part of the data it sees plus a
    margin; voxels of ``voxel_size``, else about a pixel at the nearest visible support."""
    support = get_kernel(kernel).support
    lo, hi = particles.bounds(support)
    pixel = None
    if view is not None:
        lo, hi, pixel = view[:3]
    return voxel_box(lo, hi, voxel_size or default_voxel_size(lo, hi, pixel))


def scene_view(scene: bpy.types.Scene, particles, kernel: str) -> Optional[tuple]:
    """(lo, hi, pixel) of voxel_box.camera_view for the scene camera at the scene's
    resolution and its cascades' DepthRule (None for an orthographic camera), or None
    without a camera or with nothing in its view."""
    from .api import camera_from_scene, scene_resolution
    if scene.camera is None:
        return None
    width, height = scene_resolution(scene)
    camera = camera_from_scene(scene, width, height)
    radii = get_kernel(kernel).support * particles.smoothing_length
    view = camera_view(camera, particles.positions, radii, height)
    return None if view is None else (*view, DepthRule.of_camera(camera, view[2], height))


def cascade_voxel(view: tuple, voxel_size: Optional[float]) -> float:
    """The finest cascade's voxel: ``voxel_size``, else a pixel at the nearest visible
    support, made coarser until all cascades fit cascades.CASCADE_VOXELS."""
    lo, hi, pixel, rule = view
    return voxel_size or fit_voxel(lo, hi, pixel, rule)


def bake_cascades(particles, kernel: str, voxel_size: Optional[float],
                  view: Optional[tuple], cascades: bool) -> list[Cascade]:
    """The grids a bake fills: with ``cascades`` and a camera ``view``, the camera's
    cascades from finest voxels ``voxel_size`` (cascade_voxel's without one), else one
    grid over bake_box."""
    if not cascades or view is None:
        box = bake_box(particles, kernel, voxel_size, view)
        return [Cascade(0, box, None)]
    return plan_cascades(view[0], view[1], cascade_voxel(view, voxel_size), view[3])


def field_grids(particles, box: VoxelBox, fields: Sequence[str], kernel: str,
                normalise: bool, owned: Optional[np.ndarray] = None) -> dict[str, np.ndarray]:
    """Each asked scalar field averaged over the voxels, and ``velocity`` (nx, ny, nz, 3),
    the kernel-weighted mean velocity, where the particles carry vx, vy, vz; 0 outside
    ``owned`` (a cascade's own voxels: the others belong to another cascade)."""
    grids = {}
    for name in fields:
        particles.scalar(name)    # a clear error naming the field when the file lacks it
        grids[name] = voxel_averages(particles, box, name, kernel,
                                     normalise=normalise and name != "density")
    if all(c in particles.fields for c in VELOCITY):
        grids["velocity"] = np.stack([voxel_averages(particles, box, c, kernel,
                                                     normalise=True) for c in VELOCITY], -1)
    if owned is not None:
        for values in grids.values():
            values[~owned] = 0.0
    return grids


def reaching(particles, box: VoxelBox, kernel: str):
    """The particles whose support reaches into ``box``: the others add nothing to its
    voxels, and the bake's exact mode culls none (a cascade's box is a slab of the view:
    most of the particles lie outside it). All of them where none reaches."""
    r = get_kernel(kernel).support * particles.smoothing_length[:, None]
    p = particles.positions
    inside = np.all((p + r > box.lo) & (p - r < box.hi), axis=1)
    return particles.subset(inside) if inside.any() else particles


def cascade_grids(particles, plan: Sequence[Cascade], fields: Sequence[str], kernel: str,
                  normalise: bool) -> tuple[dict, dict]:
    """({grid name: values}, {grid name: box}) of every cascade (cascades.grid_name),
    the finest first."""
    grids, boxes = {}, {}
    for c in plan:
        near = particles if len(plan) == 1 else reaching(particles, c.box, kernel)
        for name, values in field_grids(near, c.box, fields, kernel, normalise,
                                        c.owned).items():
            grids[grid_name(name, c.index)] = values
            boxes[grid_name(name, c.index)] = c.box
    return grids, boxes


def blender_cell_offset() -> float:
    """Where this Blender reads a voxel's value, in voxels from its index: 0 as OpenVDB does
    (Blender 5.3, measured), 0.5 (the cube from index (i, j, k) to (i, j, k) + 1) in Blender
    4.5 (measured; 5.0-5.2 taken as 5.3). Measured by the bake in Cycles against our column
    density, tests/operators/test_bake_cycles.py."""
    return 0.5 if bpy.app.version < (5, 0, 0) else 0.0


def grid_translation(box: VoxelBox, voxel0: float) -> float:
    """The world translation (each axis) of ``box``'s grid in the file: its lattice's
    shift, less what this Blender's cell offset puts beyond the finest grid's, which the
    Volume object makes up (show_volume): one object cannot make up a half voxel of each
    cascade's size, so Blender 4.5's files carry the difference (0 for the finest grid:
    a one-grid file stays standard)."""
    return box.shift - blender_cell_offset() * (box.voxel - voxel0)


def sparse_cut(values: np.ndarray, cut: float, dropped: float = DROPPED_SUM) -> float:
    """``cut``, lowered until the voxels under it hold at most ``dropped`` of the sum of
    ``values`` (OpenVDB leaves |value| <= the tolerance inactive)."""
    magnitude = np.abs(values).ravel()
    below = np.sort(magnitude[magnitude <= cut])
    if below.size == 0:
        return cut
    allowed = dropped * float(magnitude.sum(dtype=np.float64))
    kept = np.searchsorted(np.cumsum(below, dtype=np.float64), allowed, side="right")
    return float(below[kept - 1]) * (1 - 1e-7) if kept > 0 else 0.0


def write_vdb(path: str, grids: dict[str, np.ndarray], box: VoxelBox,
              tolerance: float = DEFAULT_TOLERANCE, boxes: Optional[dict] = None) -> None:
    """One .vdb of float grids (and a vec3 ``velocity``), voxel (i, j, k) of each array at
    index box.first + (i, j, k), centred at world index x voxel + grid_translation
    (OpenVDB's convention); ``boxes``: a grid's own box instead of ``box`` (cascades).
    Written to a temporary name in the same folder, then renamed: never a partial file
    at ``path``."""
    vdb = openvdb_module()
    boxes = boxes or {}
    voxel0 = min([box.voxel] + [b.voxel for b in boxes.values()])
    out = []
    for name, values in grids.items():
        grid_box = boxes.get(name, box)
        grid = vdb.Vec3SGrid() if values.ndim == 4 else vdb.FloatGrid()
        grid.name = name
        peak = float(np.abs(values).max()) if values.size else 0.0
        cut = sparse_cut(values, tolerance * peak) if values.ndim == 3 else tolerance * peak
        grid.copyFromArray(np.ascontiguousarray(values, np.float32), ijk=grid_box.first,
                           tolerance=(cut, cut, cut) if values.ndim == 4 else cut)
        matrix = np.diag([grid_box.voxel] * 3 + [1.0])
        matrix[3, :3] = grid_translation(grid_box, voxel0)   # (OpenVDB: row vectors)
        grid.transform = vdb.createLinearTransform(matrix.tolist())
        grid.gridClass = vdb.GridClass.FOG_VOLUME if values.ndim == 3 else grid.gridClass
        out.append(grid)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    temporary = f"{path}.part{os.getpid()}"
    try:
        vdb.write(temporary, grids=out)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def iter_bake_openvdb(filepath: str, obj: bpy.types.Object, scene: bpy.types.Scene,
                      voxel_size: Optional[float] = None,
                      fields: Sequence[str] = ("density",),
                      frames: Optional[Sequence[int]] = None,
                      skip_existing: bool = True,
                      sequence: Optional[bool] = None,
                      cascades: Optional[bool] = None) -> Iterator[dict]:
    """Bake one frame at a time; yields {'frame', 'file', 'skipped', 'voxel_size', 'shape',
    'grids', 'cascades'} after each (stop between two: every yielded file is whole).
    ``sequence``: name the files as a sequence's (file_for_frame); None: when there is
    more than one. ``cascades``: the camera's cascades (bake_cascades); None: without a
    voxel size."""
    todo = bake_frames(obj, scene, frames)
    many = len(todo) > 1 if sequence is None else bool(sequence)
    cascades = voxel_size is None if cascades is None else bool(cascades)
    original = scene.frame_current
    try:
        from_camera = voxel_size is None or cascades   # the view decides the box
        if voxel_size is None:   # one voxel size for the whole sequence (the first step's)
            voxel_size = sequence_voxel_size(obj, scene, todo[0], cascades)
        for frame in todo:
            path = file_for_frame(filepath, frame, many)
            if skip_existing and os.path.exists(path):
                yield {"frame": frame, "file": path, "skipped": True}
                continue
            if scene.frame_current != frame:
                scene.frame_set(frame)
            particles = dataset_particles(obj, frame)
            s = obj.sph_volume
            view = scene_view(scene, particles, s.kernel) if from_camera else None
            plan = bake_cascades(particles, s.kernel, voxel_size, view, cascades)
            grids, boxes = cascade_grids(particles, plan, fields, s.kernel, s.normalise)
            write_vdb(path, grids, plan[0].box, boxes=boxes)
            yield {"frame": frame, "file": path, "skipped": False,
                   "voxel_size": plan[0].box.voxel, "shape": plan[0].box.shape,
                   "grids": sorted(grids), "cascades": cascade_info(plan, fields)}
    finally:
        if scene.frame_current != original:
            scene.frame_set(original)


def cascade_info(plan: Sequence[Cascade], fields: Sequence[str]) -> list[dict]:
    """What a caller learns of each cascade: its first field's grid, voxel size, shape
    and owned voxels."""
    return [{"grid": grid_name(fields[0], c.index), "voxel_size": c.box.voxel,
             "shape": c.box.shape,
             "owned": c.box.voxels if c.owned is None else int(c.owned.sum())} for c in plan]


def sequence_voxel_size(obj: bpy.types.Object, scene: bpy.types.Scene, frame: int,
                        cascades: bool = False) -> float:
    """The automatic (finest) voxel size at ``frame`` (the whole sequence is baked with
    it, so every file's voxels line up and one Volume object places them all)."""
    if scene.frame_current != frame:
        scene.frame_set(frame)
    particles = dataset_particles(obj, frame)
    kernel = obj.sph_volume.kernel
    view = scene_view(scene, particles, kernel)
    return bake_cascades(particles, kernel, None, view, cascades)[0].box.voxel \
        if not cascades or view is None else cascade_voxel(view, None)


def file_voxel_size(path: str) -> float:
    """The voxel size of a baked file's finest grid (its metadata only)."""
    grids = openvdb_module().readAllGridMetadata(path)
    return min(float(g.transform.voxelSize()[0]) for g in grids)


def file_grid_names(path: str) -> list[str]:
    """The grid names of a baked file (its metadata only)."""
    return [g.name for g in openvdb_module().readAllGridMetadata(path)]


def bake_openvdb(filepath: str, obj: Optional[bpy.types.Object] = None,
                 scene: Optional[bpy.types.Scene] = None, voxel_size: Optional[float] = None,
                 fields: Sequence[str] = ("density",), frames: Optional[Sequence[int]] = None,
                 skip_existing: bool = True, volume_object: bool = True,
                 sequence: Optional[bool] = None, cascades: Optional[bool] = None) -> dict:
    """Bake ``obj``'s SPH field to OpenVDB and show it in the scene.

    Parameters
    ----------
    filepath : the .vdb path (a sequence gets ``<stem>_<frame>.vdb`` beside it).
    obj : the dataset object (default: the active one, or the scene's only dataset).
    voxel_size : world units (the finest cascade's with ``cascades``); None: the part of
        the data the scene camera sees (plus a margin for shadows) at about a pixel of its
        nearest visible particle, coarse enough for at most 256^3 voxels in all (the whole
        data in one grid, without a camera).
    fields : scalar fields, one float grid each (a vec3 ``velocity`` comes with vx, vy, vz).
    frames : scene frames (default: every step of a series, else the current frame).
    skip_existing : keep files already written (resumes an interrupted bake).
    volume_object : make or update the Volume object and its material.
    sequence : name the files ``<stem>_<frame>.vdb`` (True) or ``filepath`` itself (False);
        None: a sequence when there is more than one frame. A farm task baking one step of
        a series says True, so its file is the one the whole series' bake writes.
    cascades : voxels coarser with distance from a perspective camera, v_0 2^k, each
        cascade's grids (density, density_1, ...) active only in its own voxels
        (sph_volume/write/cascades.py); None: on without a voxel size. One grid without
        a camera or with an orthographic one.

    Returns
    -------
    dict with ``files``, ``written``, ``skipped``, ``voxel_size`` and ``shape`` (the
    finest grid's), ``cascades`` ([{grid, voxel_size, shape, owned}] of the first file
    written) and ``volume`` (the Volume object, or None).
    """
    from .api import find_dataset
    scene = scene or bpy.context.scene
    obj = find_dataset(scene, obj)
    info = list(iter_bake_openvdb(filepath, obj, scene, voxel_size, fields, frames,
                                  skip_existing, sequence, cascades))
    done = [i for i in info if not i["skipped"]]
    volume = show_volume(obj, scene, [i["file"] for i in info], [i["frame"] for i in info]) \
        if volume_object else None
    return {"files": [i["file"] for i in info], "written": [i["file"] for i in done],
            "skipped": [i["file"] for i in info if i["skipped"]],
            "voxel_size": done[0]["voxel_size"] if done else None,
            "shape": done[0]["shape"] if done else None,
            "cascades": done[0]["cascades"] if done else None, "volume": volume}


def baked_volume(obj: bpy.types.Object, scene: bpy.types.Scene) -> Optional[bpy.types.Object]:
    """The Volume object that shows ``obj``'s bake in ``scene``, or None before a bake."""
    return next((o for o in scene.objects if o.get(SOURCE_KEY) == obj.name
                 and o.type == "VOLUME"), None)


def show_volume(obj: bpy.types.Object, scene: bpy.types.Scene, files: Sequence[str],
                frames: Sequence[int]) -> bpy.types.Object:
    """The Volume object on the baked files (made once per dataset, updated after), mapped to
    the dataset's frames, with a material from its transfer function."""
    vol_obj = baked_volume(obj, scene)
    if vol_obj is None:
        data = bpy.data.volumes.new(f"{obj.name} volume")
        vol_obj = bpy.data.objects.new(f"{obj.name} volume", data)
        vol_obj[SOURCE_KEY] = obj.name
        scene.collection.objects.link(vol_obj)
    # this Blender's reading of a voxel's place, made up by the object (files stay standard)
    vol_obj.location = (-blender_cell_offset() * file_voxel_size(files[0]),) * 3
    volume = vol_obj.data
    volume.filepath = files[0]
    volume.is_sequence = len(files) > 1
    if volume.is_sequence:
        first, last = min(frames), max(frames)
        volume.frame_start = first
        volume.frame_offset = first - 1        # file number = scene frame
        volume.frame_duration = last - first + 1
        volume.sequence_mode = "EXTEND"
        link_held_frames(files, frames)
    volume.grids.load()
    from .volume_material import volume_material
    count = max(cascade_count(obj.sph_volume.field, file_grid_names(f)) for f in set(files))
    material = volume_material(obj, scene, vol_obj.name, count)
    if volume.materials:
        volume.materials[0] = material
    else:
        volume.materials.append(material)
    return vol_obj


def link_held_frames(files: Sequence[str], frames: Sequence[int]) -> None:
    """A series whose steps last several frames: the frames between two steps get links to
    the step's file (Blender's volume sequence wants one file per frame)."""
    order = sorted(zip(frames, files))
    for (frame, path), (following, _) in zip(order, order[1:] + [(order[-1][0] + 1, None)]):
        root = path[: -len(f"{frame:04d}.vdb")]
        for held in range(frame + 1, following):
            target = f"{root}{held:04d}.vdb"
            if os.path.lexists(target):
                os.remove(target)
            try:
                os.link(path, target)
            except OSError:
                import shutil
                shutil.copyfile(path, target)


def estimate(obj: bpy.types.Object, scene: bpy.types.Scene,
             voxel_size: Optional[float] = None,
             cascades: Optional[bool] = None) -> tuple[list[VoxelBox], float]:
    """(boxes, MiB of their dense float grids) a bake of the current frame would make:
    one per cascade (cascades.cascade_boxes: no voxel looked at)."""
    particles = dataset_particles(obj)
    kernel = obj.sph_volume.kernel
    cascades = voxel_size is None if cascades is None else cascades
    view = scene_view(scene, particles, kernel) if voxel_size is None or cascades else None
    if cascades and view is not None:
        boxes = [b for _, b in cascade_boxes(view[0], view[1],
                                             cascade_voxel(view, voxel_size), view[3])]
    else:
        boxes = [bake_box(particles, kernel, voxel_size, view)]
    return boxes, sum(b.voxels for b in boxes) * 4 / 2 ** 20
