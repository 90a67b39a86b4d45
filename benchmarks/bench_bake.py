"""Bake time and peak memory of an OpenVDB bake, beside Blender's own Points to Volume.

Datasets: the clustered cloud (sph_volume.demo.clustered_cloud, seed 7 and no SPH
iterations, as bench_speed at 1M; 1M particles, --quick 100k) and a fluid-like uniform block
(a jittered cubic lattice of the same count in the unit cube, h = 1.2 x spacing, m = rho0
spacing^3, so rho = m (1.2 / h)^3 = rho0 = 1 is consistent). Per dataset and per resolution N
(128 and 256): the box holds every particle's support (operators.bake.bake_box) with voxel =
the longest extent / N.

Rows per (dataset, N):

- ``SPH bake``: gpu_shaders.bake.voxel_averages (the density averaged over each voxel) then
  operators.bake.write_vdb, timed apart. Mass ratio: sum of voxels x voxel^3 / total mass,
  of the grid and of the file read back.
- ``Points to Volume``: a mesh of the particle positions (foreach_set), a Geometry Nodes
  modifier Mesh to Points -> Points to Volume (voxel size = ours, radius per point = the
  support 2h through a named attribute, density 1) -> Bake. Resample: the depsgraph
  evaluation; total: the Bake operator (it evaluates again and writes the .vdb blob);
  write: total - resample. Its grid is read back from the blob (bpy has no array access to
  volume grids) and compared with ours on our box, scaled to the same total mass. Blender
  puts point x at index x / voxel - 0.5 (measured here on one point: its cells are the cubes
  from index i to i + 1), half a voxel from OpenVDB's and our convention, so its points are
  translated by that measured offset first and both grids share one lattice.

- ``SPH bake, camera cascades`` (once per dataset, after its N rows): no voxel size, the
  camera cascades (operators.bake.bake_cascades: sph_volume/write/cascades.py) of a
  1920 x 1080 camera one longest extent from the data's centre (cascade_view), within
  their budget of 256^3 voxels in all; 'voxels' gives the cascades' boxes (dense, as
  baked) and the voxels they own.

Every row runs in a process of its own (this script with --worker; it makes the particles
again, untimed), so no row reuses memory another freed. Peak RSS: the process's high-water
mark (VmHWM, reset through /proc/self/clear_refs as the step starts; ru_maxrss where that is
not possible) minus the RSS then, so it counts the step's own memory (llvmpipe's GPU memory
is process memory here); and the process's whole peak beside it.

    VK_ICD_FILENAMES=/nonexistent .venv-py311/bin/python benchmarks/bench_bake.py
        [--quick] [--particles N] [--res 128 256] [--datasets cloud block]
        [--no-blender] [--save] [--tag TAG]

Prints one markdown table; --save writes it (date, device, command line) to
benchmarks/results/bench_bake_<YYYY-MM-DD>.md.
"""
import argparse
import datetime
import json
import os
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tools")]
import load_extension  # noqa: E402
from _report import device, interpreter  # noqa: E402

load_extension.load()
import bpy  # noqa: E402

from sph_volume_render.gpu_shaders.bake import voxel_averages  # noqa: E402
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402
from sph_volume_render.operators import bake  # noqa: E402
from sph_volume_render.operators.bake import bake_box, openvdb_module, write_vdb  # noqa: E402
from sph_volume_render.sph_volume.demo import clustered_cloud  # noqa: E402
from sph_volume_render.sph_volume.frustum.camera import Camera  # noqa: E402
from sph_volume_render.sph_volume.write.cascades import DepthRule  # noqa: E402
from sph_volume_render.sph_volume.write.voxel_box import camera_view  # noqa: E402
from sph_volume_render.sph_volume.particles import Particles  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
KERNEL = "cubic_spline"
#: Points to Volume's sphere radius in units of h (the kernel's support).
RADIUS_H = 2.0
MIB = 2.0 ** 20


# --------------------------------------------------------------------------- memory

def _status(key):
    """A /proc/self/status entry in bytes (None where there is none)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


class PeakRSS:
    """The peak RSS of a step above the RSS it started at (bytes)."""

    exact = None   # whether the high-water mark could be reset (set on first use)

    def __enter__(self):
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")        # resets VmHWM to the current RSS
            PeakRSS.exact = True if PeakRSS.exact is None else PeakRSS.exact
        except OSError:
            PeakRSS.exact = False
        self.start = _status("VmRSS") or 0
        self.start_max = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        return self

    def __exit__(self, *exc):
        self.process = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        if PeakRSS.exact:
            self.process = _status("VmHWM") or 0
            self.peak = self.process - self.start
        else:   # only what rose above the process's earlier peak
            self.peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - \
                self.start_max
        return False


# --------------------------------------------------------------------------- datasets

def cloud(n):
    """The clustered cloud as bench_speed makes it at 1M (no SPH iterations: h and rho from
    the mixture's analytic density, consistent through rho = m (hfact / h)^3)."""
    p = clustered_cloud(n=n, seed=7, iterations=0)
    return p, f"clustered cloud, {len(p):,} particles"


def block(n, jitter=0.1, seed=3):
    """A fluid-like block: ~n particles on a jittered cubic lattice in the unit cube,
    h = 1.2 spacing, rho = m (1.2 / h)^3 = 1 (total mass 1)."""
    side = max(2, int(round(n ** (1.0 / 3.0))))
    s = 1.0 / side
    grid = (np.indices((side,) * 3).reshape(3, -1).T + 0.5) * s
    rng = np.random.default_rng(seed)
    pos = grid + rng.uniform(-jitter, jitter, grid.shape) * s
    count = len(pos)
    h = np.full(count, 1.2 * s)
    m = np.full(count, s ** 3)
    p = Particles(pos, h, m, m * (1.2 / h) ** 3, {}, source="bench_bake:block")
    return p, f"uniform block, {count:,} particles ({side}^3 lattice, h = 1.2 spacing)"


DATASETS = {"cloud": cloud, "block": block}


# --------------------------------------------------------------------------- our bake

def active_voxels(path):
    """Active voxels of each grid of a .vdb file (its metadata; counted if absent)."""
    vdb = openvdb_module()
    total = 0
    for meta in vdb.readAllGridMetadata(str(path)):
        count = meta.metadata.get("file_voxel_count")
        if count is None:
            count = vdb.read(str(path), meta.name).activeVoxelCount()
        total += int(count)
    return total


def traced_peak(p, box, path):
    """Peak bytes that Python and NumPy allocate in one more, untimed bake (tracemalloc: the
    NumPy side only; llvmpipe's and OpenVDB's C++ memory are outside it, and tracing slows
    the allocations, so this pass is neither timed nor counted in the RSS)."""
    tracemalloc.start()
    try:
        write_vdb(str(path), {"density": voxel_averages(p, box, "density", KERNEL)}, box)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def sph_bake(p, box, path, repeat=1):
    """(row dict, values) of our bake into ``path``: the fastest of ``repeat`` bakes, the
    peak RSS of the first (a later one reuses memory the first freed), and the NumPy side's
    peak of one more (traced_peak)."""
    best, mem = None, None
    for _ in range(repeat):
        values = None
        with PeakRSS() as step:
            t0 = time.perf_counter()
            values = voxel_averages(p, box, "density", KERNEL)
            t1 = time.perf_counter()
            write_vdb(str(path), {"density": values}, box)
            t2 = time.perf_counter()
        mem = mem or step
        if best is None or t2 - t0 < best[2] - best[0]:
            best = (t0, t1, t2)
    t0, t1, t2 = best
    numpy_peak = traced_peak(p, box, path)
    mass = float(values.sum(dtype=np.float64)) * box.voxel ** 3 / float(p.mass.sum())
    kept = float(read_grid(path)[2].sum(dtype=np.float64)) * box.voxel ** 3 / \
        float(p.mass.sum())       # what the file holds (inactive voxels are 0)
    row = dict(method="SPH bake", resample=t1 - t0, write=t2 - t1, total=t2 - t0,
               rss=mem.peak, process_rss=mem.process, numpy_peak=numpy_peak,
               file=os.path.getsize(path),
               active=active_voxels(path), mass=mass, file_mass=kept,
               peak_value=float(values.max()))
    return row, values


# --------------------------------------------------------------------------- cascades

#: The cascades row's camera: 1920 x 1080, 50 degrees high, looking at the data's centre
#: from one longest extent away along this direction (outside the box; its depths span
#: ~14x: four cascades).
CASCADE_RES = (1920, 1080)
CASCADE_FROM = np.array([-1.0, -0.6, 0.4]) / np.linalg.norm([-1.0, -0.6, 0.4])


def cascade_view(p):
    """bake.scene_view's (lo, hi, pixel, DepthRule) for the cascades row's camera."""
    lo, hi = p.bounds(2.0)
    extent = float((hi - lo).max())
    centre = 0.5 * (lo + hi)
    camera = Camera.look_at(centre + extent * CASCADE_FROM, centre, fov_y=np.radians(50.0),
                            aspect=CASCADE_RES[0] / CASCADE_RES[1], near=1e-3 * extent,
                            far=1e3 * extent)
    view = camera_view(camera, p.positions, 2.0 * p.smoothing_length, CASCADE_RES[1])
    return (*view, DepthRule.of_camera(camera, view[2], CASCADE_RES[1]))


def cascade_bake(p, path, repeat=1):
    """The row of a bake with the camera's cascades (no voxel size: operators.bake's
    bake_cascades, cascade_grids, write_vdb): the fastest of ``repeat``, the first's
    peak RSS; 'voxels' names the cascades, 'dense' their boxes' voxels."""
    best, mem, view = None, None, cascade_view(p)
    for _ in range(repeat):
        grids = None
        with PeakRSS() as step:
            t0 = time.perf_counter()
            plan = bake.bake_cascades(p, KERNEL, None, view, True)
            grids, boxes = bake.cascade_grids(p, plan, ("density",), KERNEL, False)
            t1 = time.perf_counter()
            write_vdb(str(path), grids, plan[0].box, boxes=boxes)
            t2 = time.perf_counter()
        mem = mem or step
        if best is None or t2 - t0 < best[2] - best[0]:
            best = (t0, t1, t2)
    t0, t1, t2 = best
    total = float(p.mass.sum())
    mass = sum(float(grids[n].sum(dtype=np.float64)) * boxes[n].voxel ** 3
               for n in grids) / total
    kept = sum(float(read_grid(path, n)[2].sum(dtype=np.float64)) * boxes[n].voxel ** 3
               for n in grids) / total
    sizes = ", ".join(f"{c.box.voxel:.3g}" for c in plan)
    return dict(method=f"SPH bake, {len(plan)} camera cascades ({sizes})",
                voxels=f"{sum(c.box.voxels for c in plan) / 1e6:.1f}M dense, "
                       f"{sum(int(c.owned.sum()) for c in plan) / 1e6:.1f}M owned",
                resample=t1 - t0, write=t2 - t1, total=t2 - t0, rss=mem.peak,
                process_rss=mem.process, numpy_peak=None, file=os.path.getsize(path),
                active=active_voxels(path), mass=mass, file_mass=kept)


# --------------------------------------------------------------------------- Points to Volume

class PointsToVolume:
    """A mesh object of the particles with a Geometry Nodes modifier Mesh to Points ->
    Transform (the lattice offset) -> Points to Volume -> Bake."""

    def __init__(self, positions, radii, name="bench_bake_points"):
        mesh = bpy.data.meshes.new(name)
        mesh.vertices.add(len(positions))
        mesh.vertices.foreach_set("co", np.ascontiguousarray(positions, np.float32).ravel())
        attr = mesh.attributes.new("sph_radius", "FLOAT", "POINT")
        attr.data.foreach_set("value", np.ascontiguousarray(radii, np.float32))
        mesh.update()
        self.obj = bpy.data.objects.new(name, mesh)
        bpy.context.scene.collection.objects.link(self.obj)
        bpy.context.view_layer.update()
        ng = bpy.data.node_groups.new(name, "GeometryNodeTree")
        ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
        ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
        nodes, links = ng.nodes, ng.links
        gin, gout = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
        to_points = nodes.new("GeometryNodeMeshToPoints")
        self.shift = nodes.new("GeometryNodeTransform")
        self.p2v = nodes.new("GeometryNodePointsToVolume")
        radius = nodes.new("GeometryNodeInputNamedAttribute")
        radius.data_type = "FLOAT"
        radius.inputs["Name"].default_value = "sph_radius"
        bake = nodes.new("GeometryNodeBake")
        if hasattr(self.p2v, "resolution_mode"):
            self.p2v.resolution_mode = "VOXEL_SIZE"
        else:   # later Blenders: a menu socket
            self.p2v.inputs["Resolution Mode"].default_value = "Size"
        self.p2v.inputs["Density"].default_value = 1.0
        links.new(gin.outputs[0], to_points.inputs["Mesh"])
        links.new(to_points.outputs["Points"], self.shift.inputs["Geometry"])
        links.new(self.shift.outputs["Geometry"], self.p2v.inputs["Points"])
        links.new(radius.outputs["Attribute"], self.p2v.inputs["Radius"])
        links.new(self.p2v.outputs["Volume"], bake.inputs[0])
        links.new(bake.outputs[0], gout.inputs[0])
        self.group = ng
        self.mod = self.obj.modifiers.new(name, "NODES")
        self.mod.node_group = ng
        self.mod.show_viewport = False   # on in evaluate()
        bpy.context.view_layer.update()

    def evaluate(self, voxel, offset):
        """Depsgraph evaluation seconds at ``voxel``, points translated by ``offset`` voxels."""
        self.p2v.inputs["Voxel Size"].default_value = voxel
        self.shift.inputs["Translation"].default_value = (offset * voxel,) * 3
        self.mod.show_viewport = False
        bpy.context.view_layer.update()
        t = time.perf_counter()
        self.mod.show_viewport = True
        bpy.context.view_layer.update()
        dt = time.perf_counter() - t
        dg = bpy.context.evaluated_depsgraph_get()
        if not any(i.object.type == "VOLUME" and len(i.object.data.grids)
                   for i in dg.object_instances):
            raise RuntimeError("Points to Volume made no volume grid")
        return dt

    def bake(self, directory):
        """(seconds, .vdb path) of the Bake operator writing into ``directory``."""
        b = self.mod.bakes[0]
        b.bake_mode = "STILL"
        b.bake_target = "DISK"
        b.use_custom_path = True
        b.directory = str(directory)
        self.mod.bake_directory = str(directory)
        t = time.perf_counter()
        with bpy.context.temp_override(object=self.obj, active_object=self.obj):
            res = bpy.ops.object.geometry_node_bake_single(
                session_uid=self.obj.session_uid, modifier_name=self.mod.name,
                bake_id=b.bake_id)
        dt = time.perf_counter() - t
        files = sorted(Path(directory).rglob("*.vdb"))
        if res != {"FINISHED"} or not files:
            raise RuntimeError(f"the Bake operator gave {res} and {len(files)} .vdb files")
        return dt, files[0]

    def free_bake(self):
        b = self.mod.bakes[0]
        with bpy.context.temp_override(object=self.obj, active_object=self.obj):
            bpy.ops.object.geometry_node_bake_delete_single(
                session_uid=self.obj.session_uid, modifier_name=self.mod.name,
                bake_id=b.bake_id)
        self.mod.show_viewport = False
        bpy.context.view_layer.update()

    def remove(self):
        mesh = self.obj.data
        bpy.data.objects.remove(self.obj)
        bpy.data.meshes.remove(mesh)
        bpy.data.node_groups.remove(self.group)


def read_grid(path, name=None):
    """(grid, lo index, values over its active bounding box) of a file's grid ``name``
    (default: its first)."""
    vdb = openvdb_module()
    grids = vdb.readAll(str(path))[0]
    grid = grids[0] if name is None else next(g for g in grids if g.name == name)
    if grid.activeVoxelCount() == 0:
        return grid, np.zeros(3, int), np.zeros((0, 0, 0), np.float32)
    lo, hi = grid.evalActiveVoxelBoundingBox()
    shape = tuple(int(b - a + 1) for a, b in zip(lo, hi))
    values = np.zeros(shape, np.float32)
    grid.copyToArray(values, ijk=tuple(int(v) for v in lo))
    return grid, np.asarray(lo), values


def blender_offset(tmp):
    """Where Points to Volume centres a point, in voxels from index x / voxel (the fog's
    centroid of one sphere of 5 voxels), rounded to a quarter voxel; also the untimed warm-up
    of its nodes and the Bake operator."""
    voxel = 0.02
    where = np.array([[0.313, -0.171, 0.523]])
    pv = PointsToVolume(where, [5 * voxel], name="bench_bake_offset")
    try:
        pv.evaluate(voxel, 0.0)
        _, path = pv.bake(tmp / "offset")
        _, lo, values = read_grid(path)
        idx = np.indices(values.shape).reshape(3, -1).T + lo
        w = values.reshape(-1).astype(np.float64)
        centroid = (idx * w[:, None]).sum(0) / w.sum()
        shift = where[0] / voxel - centroid            # voxels to add to the points
        pv.free_bake()
    finally:
        pv.remove()
    return float(np.round(np.mean(shift) * 4) / 4), shift


def points_to_volume(pv, p, box, offset, directory, ours, repeat=1):
    """The row of Blender's Points to Volume at ``box``'s voxel size, compared with ours:
    the fastest of ``repeat`` (evaluation + Bake), the peak RSS of the first."""
    best, mem = None, None
    for i in range(repeat):
        if i:
            pv.free_bake()
        with PeakRSS() as step:
            t_eval = pv.evaluate(box.voxel, offset)
            t_bake, path = pv.bake(Path(f"{directory}_{i}"))
        mem = mem or step
        if best is None or t_bake < best[1]:
            best = (t_eval, t_bake)
    t_eval, t_bake = best
    grid, lo, values = read_grid(path)
    size, active = os.path.getsize(path), int(grid.activeVoxelCount())
    pv.free_bake()
    total_mass = float(p.mass.sum())
    union = float(values.sum(dtype=np.float64)) * box.voxel ** 3   # density 1: a volume
    # its values on our box (our index box.first + (i, j, k)), scaled to the same mass
    mine = np.zeros(box.shape, np.float32)
    a = np.maximum(lo, box.first)
    b = np.minimum(lo + values.shape, np.asarray(box.first) + box.shape)
    if np.all(b > a):
        src = tuple(slice(int(x - y), int(z - y)) for x, y, z in zip(a, lo, b))
        dst = tuple(slice(int(x - y), int(z - y)) for x, y, z in zip(a, box.first, b))
        mine[dst] = values[src]
    inside = float(mine.sum(dtype=np.float64)) / max(float(values.sum(dtype=np.float64)), 1e-300)
    scale = total_mass / union if union > 0 else 0.0
    d = mine.astype(np.float64) * scale - ours
    peak = float(np.abs(ours).max()) or 1.0
    return dict(method=f"Points to Volume (radius {RADIUS_H:g}h, density 1)",
                resample=t_eval, write=t_bake - t_eval, total=t_bake, rss=mem.peak,
                process_rss=mem.process,
                file=size, active=active, mass=None, union=union, inside=inside,
                rms=float(np.sqrt(np.mean(d ** 2))) / peak,
                max=float(np.abs(d).max()) / peak, scale=scale,
                misplaced=0.5 * float(np.abs(d).sum()) * box.voxel ** 3 / total_mass,
                blender_peak=float(values.max()) * scale / peak)


# --------------------------------------------------------------------------- one step

def worker(spec):
    """One row, in a process of its own (so no step's memory is another's, and the peak RSS
    is the step's): spec = dataset, n, res, method ("sph" or "p2v"), tmp (folder)."""
    ensure_gpu_context()
    tmp = Path(spec["tmp"])
    t = time.perf_counter()
    p, name = DATASETS[spec["dataset"]](spec["n"])
    made = time.perf_counter() - t
    lo, hi = p.bounds(2.0)
    box = bake_box(p, KERNEL, float((hi - lo).max()) / spec["res"], None)
    stem = tmp / f"{spec['dataset']}_{spec['res']}"
    info = dict(dataset=name, voxels="x".join(str(s) for s in box.shape), made=made,
                device=device(), bpy=bpy.app.version_string)
    if spec["method"] == "cascades":
        few = p.subset(slice(0, 1000))
        voxel_averages(few, bake_box(few, KERNEL, box.voxel * 4, None), "density", KERNEL)
        row = cascade_bake(p, tmp / f"{spec['dataset']}_cascades.vdb", spec["repeat"])
        info.pop("voxels")
    elif spec["method"] == "sph":
        few = p.subset(slice(0, 1000))
        voxel_averages(few, bake_box(few, KERNEL, box.voxel * 4, None), "density", KERNEL)
        row, values = sph_bake(p, box, stem.with_suffix(".vdb"), spec["repeat"])
        np.save(stem.with_suffix(".npy"), values)
    else:
        ours = np.load(stem.with_suffix(".npy"))
        offset, shift = blender_offset(tmp)        # also warms Blender's nodes up
        t = time.perf_counter()
        pv = PointsToVolume(p.positions, RADIUS_H * p.smoothing_length)
        info.update(mesh=time.perf_counter() - t, offset=offset, shift=shift.tolist())
        row = points_to_volume(pv, p, box, offset, Path(f"{stem}_p2v"), ours,
                               spec["repeat"])
        row["total_mass"] = float(p.mass.sum())
        row["sph_peak"] = float(ours.max())
    row.update(info, rss_exact=bool(PeakRSS.exact))
    return row


def run_step(spec, timeout):
    """A worker's row (its output echoed as it comes), or a row saying why there is none."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watchdog = threading.Timer(timeout, proc.kill)
    watchdog.start()
    result, tail = None, []
    try:
        for line in proc.stdout:
            if line.startswith("RESULT "):
                result = json.loads(line[7:])
            elif not line.startswith(("EGL Error", "Info: Bake directory")):
                tail = (tail + [line.rstrip()])[-5:]
                print("    " + line.rstrip(), flush=True)
    finally:
        proc.wait()
        watchdog.cancel()
    wall = time.perf_counter() - t
    if result is None:
        why = "timed out" if wall >= timeout else f"failed (exit {proc.returncode})"
        return dict(spec, failed=f"{why} after {wall:.0f} s: {' / '.join(tail[-2:])}")
    result["wall"] = wall
    return result


# --------------------------------------------------------------------------- output

def masses(r):
    if r.get("mass") is None:
        return "-"
    return f"{r['mass']:.4f} / {r['file_mass']:.4f}"


def numpy_mib(r):
    return "-" if r.get("numpy_peak") is None else f"{r['numpy_peak'] / MIB:.0f}"


def table(rows):
    L = ["| dataset | voxels | method | time s (resample / write / total) | peak RSS MiB "
         "(step / process) | NumPy peak MiB (tracemalloc) | file MiB | active voxels | "
         "mass ratio | error vs SPH bake (RMS / max, of peak) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    last = None
    for r in rows:
        name = r["dataset"] if r["dataset"] != last else ""
        last = r["dataset"]
        if "failed" in r:
            L.append(f"| {name} | {r.get('voxels', r['res'])} | {r['method']} | "
                     f"{r['failed']} | | | | | | |")
            continue
        err = (f"{r['rms']:.2e} / {r['max']:.2e}" if r.get("rms") is not None else
               "(reference)" if r["method"] == "SPH bake" else "-")
        L.append(f"| {name} | {r['voxels']} | {r['method']} | {r['resample']:.2f} / "
                 f"{r['write']:.2f} / {r['total']:.2f} | {r['rss'] / MIB:.0f} / "
                 f"{r['process_rss'] / MIB:.0f} | {numpy_mib(r)} | {r['file'] / MIB:.1f} | "
                 f"{r['active']:,} | "
                 f"{masses(r)} | {err} |")
    return "\n".join(L)


def notes_of(rows):
    out, seen = [], set()
    for r in rows:
        if "failed" in r:
            continue
        if r["dataset"] not in seen:
            seen.add(r["dataset"])
            out.append(f"{r['dataset']}: made in {r['made']:.1f} s (each step's process "
                       "makes it again, untimed).")
        if "union" in r:
            out.append(
                f"{r['dataset']}, {r['voxels']}, Points to Volume: the mesh of the points "
                f"(foreach_set, radius attribute, modifier) took {r['mesh']:.2f} s (untimed); "
                f"union volume of its spheres {r['union']:.4g} (the mass ratio at density 1: "
                f"{r['union'] / r['total_mass']:.4g}), {100 * r['inside']:.2f}% of it inside "
                f"our box; mass in the wrong place against the SPH bake (half the L1 "
                f"difference over the total mass, 0 to 1) {r['misplaced']:.3f}; scaled by "
                f"{r['scale']:.4g} to the particles' mass, its peak is "
                f"{r['blender_peak']:.3g} x the SPH bake's peak ({r['sph_peak']:.4g}).")
    return out


def header(rows, notes, repeat):
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                                capture_output=True).stdout.strip() or "?"
    except OSError:
        commit = "?"
    env = "VK_ICD_FILENAMES=" + os.environ["VK_ICD_FILENAMES"] + " " \
        if "VK_ICD_FILENAMES" in os.environ else ""
    done = [r for r in rows if "failed" not in r]
    first = done[0] if done else {}
    p2v = next((r for r in done if "offset" in r), None)
    exact = all(r["rss_exact"] for r in done)
    offset = (f"Points translated by {p2v['offset']:+g} voxel (measured in each step on one "
              f"point: {np.array2string(np.asarray(p2v['shift']), precision=3)}) so that "
              "its lattice is ours." if p2v else "")
    lines = [f"# bench_bake, {datetime.date.today().isoformat()}", "",
             f"- Device: {first.get('device', '?')}; bpy {first.get('bpy', '?')}",
             f"- Command: `{env}{shlex.join([interpreter(ROOT), *sys.argv])}` (commit {commit})",
             "- Each row runs in a process of its own (particles made there, untimed); "
             f"times: the fastest of {repeat} pass(es), peak RSS: the first pass.",
             "- Box: every particle's support (2h), voxel = its longest extent / N; "
             "'voxels' is the box's shape.",
             "- SPH bake: `voxel_averages` (resample: GPU resampling and read-back) + "
             "`write_vdb` (write: OpenVDB copyFromArray with tolerance 1e-6 of the peak, "
             "then the file). Untimed warm-up bake of 1,000 particles first (shaders).",
             "- Points to Volume: Mesh to Points -> Points to Volume (voxel size = ours, "
             f"radius = {RADIUS_H:g}h per point via a named attribute, density 1) -> Bake "
             "node. Resample = depsgraph evaluation; total = the Bake operator (evaluates "
             "again, then writes its .vdb blob); write = total - resample. " + offset,
             "- Peak RSS: step = the step's high-water mark above the RSS it started at ("
             + ("VmHWM reset through /proc/self/clear_refs" if exact else "ru_maxrss delta: "
                "a lower bound") + "); process = the process's peak (bpy, particles, "
             "the mesh and the step). Both from the kernel's resident-set high-water mark "
             "(what getrusage's ru_maxrss reports), so llvmpipe's GPU memory counts.",
             "- NumPy peak: tracemalloc's peak over one more, untimed SPH bake (Python and "
             "NumPy allocations only: not llvmpipe, OpenVDB or Blender's C/C++ memory; "
             "none for Points to Volume, which allocates none of it in Python).",
             "- Mass ratio: sum of voxels x voxel^3 / total particle mass, of the baked grid "
             "and of the file read back (its inactive voxels, below the tolerance, are 0). "
             "Points to Volume has one constant density: see its union volume in the notes.",
             "- Error: Points to Volume scaled to the particles' total mass, minus the SPH "
             "bake, on the SPH bake's box: RMS over all its voxels and max, both over the "
             "SPH bake's peak voxel."]
    return "\n".join(lines) + "\n\nNotes:\n\n" + "\n".join(f"- {n}" for n in notes)


# --------------------------------------------------------------------------- main

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="100k particles")
    ap.add_argument("--particles", type=int, default=None,
                    help="particles per dataset (default 1M, --quick 100k)")
    ap.add_argument("--res", type=int, nargs="+", default=[128, 256],
                    help="voxels along the box's longest axis")
    ap.add_argument("--datasets", nargs="+", choices=sorted(DATASETS),
                    default=["cloud", "block"])
    ap.add_argument("--no-blender", action="store_true", help="skip Points to Volume")
    ap.add_argument("--no-cascades", action="store_true",
                    help="skip the camera cascades' row")
    ap.add_argument("--repeat", type=int, default=2,
                    help="timed passes per row (the fastest is reported)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per row")
    ap.add_argument("--note", action="append", default=[], help="a line for the notes")
    ap.add_argument("--save", action="store_true",
                    help="write benchmarks/results/bench_bake_<date>[_tag].md")
    ap.add_argument("--tag", default="", help="suffix of the results file")
    ap.add_argument("--keep", metavar="DIR", help="keep the .vdb files in DIR")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        row = worker(json.loads(args.worker))
        print("RESULT " + json.dumps(row), flush=True)
        return
    n = args.particles or (100_000 if args.quick else 1_000_000)
    load = os.getloadavg()[0]
    t_all = time.perf_counter()
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_bake_"))
    tmp.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for key in args.datasets:
            for res in args.res + ([] if args.no_cascades else ["cascades"]):
                methods = ["cascades"] if res == "cascades" else \
                    ["sph"] + ([] if args.no_blender else ["p2v"])
                for method in methods:
                    label = {"sph": "SPH bake", "p2v": "Points to Volume",
                             "cascades": "SPH bake, camera cascades"}[method]
                    print(f"== {key}, {n:,} particles, N = {res}: {label}", flush=True)
                    spec = dict(dataset=key, n=n, res=max(args.res) if res == "cascades"
                                else res, method=method, tmp=str(tmp), repeat=args.repeat)
                    r = run_step(spec, args.timeout)
                    if "failed" in r:
                        r.update(dataset=key, method=label)
                        print(f"  {r['failed']}", flush=True)
                        if method == "sph":
                            rows.append(r)
                            break
                    else:
                        print(f"  {r['voxels']}: {r['resample']:.2f} + {r['write']:.2f} s, "
                              f"{r['rss'] / MIB:.0f} MiB ({r['wall']:.0f} s with its "
                              "process)", flush=True)
                    rows.append(r)
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    notes = notes_of(rows) + args.note + [
        f"Whole run {time.perf_counter() - t_all:.0f} s; load average (1 min) {load:.1f} at "
        f"the start, {os.getloadavg()[0]:.1f} at the end, on {os.cpu_count()} CPU cores."]
    text = header(rows, notes, args.repeat) + "\n\n" + table(rows) + "\n"
    print("\n" + text, flush=True)
    if args.save:
        RESULTS.mkdir(parents=True, exist_ok=True)
        tag = f"_{args.tag}" if args.tag else ""
        path = RESULTS / f"bench_bake_{datetime.date.today().isoformat()}{tag}.md"
        path.write_text(text)
        print(f"wrote {path.relative_to(ROOT)}", flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
