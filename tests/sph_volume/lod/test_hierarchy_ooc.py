"""The out-of-core forest (sph_volume/lod/out_of_core.py, issue 16): small data, small chunks
and buckets, so that every pass runs over many chunks and the forest has many buckets."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sph_volume.frustum.camera import Camera
from sph_volume.lod.hierarchy import HierarchySettings, build
from sph_volume.lod.out_of_core import Forest, build_forest, plan_buckets
from sph_volume.lod.select import select
from sph_volume.particles import Particles
from tests.sph_volume.lod.test_hierarchy import random_cloud

RTOL = 1e-12
MAX_BUCKET = 3000


@pytest.fixture(scope="module")
def cloud():
    return random_cloud(n=20000, seed=8)


def write_columns(cloud, src):
    """The cloud as a folder of float32 .npy columns (the forest's input); returns it."""
    np.save(src / "positions.npy", cloud.positions.astype(np.float32))
    for name in ("smoothing_length", "mass", "density"):
        np.save(src / f"{name}.npy", getattr(cloud, name).astype(np.float32))
    np.save(src / "temperature.npy", cloud.fields["temperature"].astype(np.float32))
    return src


@pytest.fixture(scope="module")
def forest_dir(cloud, tmp_path_factory):
    src = write_columns(cloud, tmp_path_factory.mktemp("columns"))
    out = tmp_path_factory.mktemp("forest")
    build_forest(src, out, max_bucket=MAX_BUCKET, level=4, chunk=1777,
                 settings=HierarchySettings(max_leaf_size=32))
    return out


def as_float32(p):
    """The cloud as the float32 columns hold it (float64 again)."""
    return {"positions": p.positions.astype(np.float32).astype(np.float64),
            "mass": p.mass.astype(np.float32).astype(np.float64),
            "density": p.density.astype(np.float32).astype(np.float64)}


def camera_on_everything():
    return Camera.look_at((0.5, -3.0, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), np.radians(60), 1.0,
                          0.1, 10.0)


def test_buckets_split_the_particles_and_respect_the_limit(cloud, forest_dir):
    forest = Forest.open(forest_dir)
    assert len(forest.hierarchies) > 6
    sizes = [h.n_original for h in forest.hierarchies]
    assert sum(sizes) == len(cloud) and max(sizes) <= MAX_BUCKET
    originals = np.concatenate([np.asarray(h.positions[:h.n_original])
                                for h in forest.hierarchies])
    want = as_float32(cloud)["positions"]
    assert np.array_equal(np.unique(originals, axis=0), np.unique(want, axis=0))
    assert isinstance(forest.hierarchies[0].records, np.memmap)     # read lazily


@pytest.mark.parametrize("threshold", [0.0, 1.0, 1e9])
def test_a_view_keeps_the_mass_and_volume_of_everything_it_sees(cloud, forest_dir, threshold):
    forest = Forest.open(forest_dir)
    q = forest.particles(forest.select(camera_on_everything(), 64, threshold))
    f = as_float32(cloud)
    assert np.isclose(q.mass.sum(), f["mass"].sum(), rtol=RTOL)
    assert np.isclose((q.mass / q.density).sum(), (f["mass"] / f["density"]).sum(), rtol=RTOL)
    if threshold == 0.0:
        assert len(q) == len(cloud)
    if threshold == 1e9:
        assert len(q) < len(cloud) / 4
    assert set(q.fields) == {"temperature"}


def test_memory_mapped_and_in_memory_forests_select_the_same(forest_dir):
    camera = Camera.look_at((0.3, 0.1, 0.45), (0.6, 0.6, 0.5), (0, 0, 1), np.radians(30), 1.0,
                            0.02, 0.6)
    a = Forest.open(forest_dir, mmap=True)
    b = Forest.open(forest_dir, mmap=False)
    qa = a.particles(a.select(camera, 32, 1.0))
    qb = b.particles(b.select(camera, 32, 1.0))
    assert 0 < len(qa) < a.n_original
    assert np.array_equal(qa.positions, qb.positions) and np.array_equal(qa.mass, qb.mass)


def test_plan_buckets_cuts_runs_of_cells():
    bucket, sizes = plan_buckets(np.array([2, 2, 0, 5, 1, 1, 3, 0]), 4)
    assert bucket.tolist() == [0, 0, 0, 1, 2, 2, 3, 3]
    assert sizes.tolist() == [4, 5, 2, 3]


def test_the_scatter_holds_one_bucket_file_open_at_a_time(cloud, tmp_path):
    """Rows scattered into 40 buckets of 5 columns each under a limit of 32 open files
    (the limit is the process's, so the scatter runs in a child), every row once. Holding
    every bucket's files open at once failed with "Too many open files"."""
    resource = pytest.importorskip("resource")
    src = write_columns(cloud, tmp_path)
    out = tmp_path / "scatter"
    out.mkdir()
    code = (f"import resource; resource.setrlimit(resource.RLIMIT_NOFILE, (32, "
            f"{resource.getrlimit(resource.RLIMIT_NOFILE)[1]}))\n"
            "import numpy as np\n"
            "from pathlib import Path\n"
            "from sph_volume.lod.out_of_core import open_columns, scatter\n"
            f"cols, out = open_columns({str(src)!r}), Path({str(out)!r})\n"
            "names = ['positions', 'smoothing_length', 'mass', 'density', 'temperature']\n"
            "scatter(cols, names, lambda p: np.arange(len(p)) % 40, 40, out, 1777)\n"
            "print(sum(len(np.fromfile(f, np.float32)) for f in out.glob('*.mass.bin')))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[3], timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert int(run.stdout.split()[-1]) == len(cloud)


def _open_forest_under(forest_dir, soft, hard):
    """Forest.open in a child whose open-file limit is (soft, hard): (returncode, output)."""
    code = ("import resource\n"
            f"resource.setrlimit(resource.RLIMIT_NOFILE, ({soft}, {hard}))\n"
            "from sph_volume.lod.out_of_core import Forest\n"
            f"f = Forest.open({str(forest_dir)!r})\n"
            "print(len(f.hierarchies), resource.getrlimit(resource.RLIMIT_NOFILE)[0])")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[3], timeout=300)
    return run.returncode, run.stdout + run.stderr


def test_a_forest_opens_past_the_soft_open_file_limit(forest_dir):
    """Every memory-mapped array holds a file descriptor: the forest raises the soft limit
    (here 64, far below its arrays) up to the hard limit, or says what to do where the
    hard limit is too low, in one line naming the forest."""
    resource = pytest.importorskip("resource")
    hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
    mapped = sum(len(list(d.glob("*.npy"))) for d in forest_dir.glob("bucket_*"))
    assert mapped > 64
    code, out = _open_forest_under(forest_dir, 64, hard)
    assert code == 0, out[-2000:]
    assert int(out.split()[0]) == len(list(forest_dir.glob("bucket_*")))
    code, out = _open_forest_under(forest_dir, 64, 64)
    assert code != 0
    assert f"{forest_dir}: memory-mapping the forest needs" in out


# -- every record is its own particle's (issue 16 review) ---------------------------------
# The tests above check totals, the set of positions and the field names: a scatter or a
# column write that moved one column against the others (a particle carrying another's
# mass, h, density or fields) passed them all. Here every original record is matched to
# its input particle by position and each of its columns compared, and the forest's view
# compared with one in-memory hierarchy of the same particles (select(build(...))).
TAGGED_FIELDS = ("temperature", "vx", "index")


def tagged(cloud):
    """The cloud as the float32 columns hold it (float64 again), with a third field
    ``index`` = the particle's input row (exact in float32 below 2^24): every column of
    every particle is its own, and ``index`` is unique."""
    f32 = lambda a: np.asarray(a, dtype=np.float32).astype(np.float64)  # noqa: E731
    fields = {k: f32(cloud.fields[k]) for k in ("temperature", "vx")}
    fields["index"] = np.arange(len(cloud), dtype=np.float64)
    return Particles(f32(cloud.positions), f32(cloud.smoothing_length), f32(cloud.mass),
                     f32(cloud.density), fields)


@pytest.fixture(scope="module")
def tagged_cloud(cloud):
    return tagged(cloud)


@pytest.fixture(scope="module")
def tagged_forest_dir(tagged_cloud, tmp_path_factory):
    """The tagged cloud's forest: many buckets (3000 of 20000), many chunks (1777 rows),
    so that rows cross chunks and buckets on their way."""
    src = tmp_path_factory.mktemp("tagged_columns")
    p = tagged_cloud
    np.save(src / "positions.npy", p.positions.astype(np.float32))
    for name in ("smoothing_length", "mass", "density"):
        np.save(src / f"{name}.npy", getattr(p, name).astype(np.float32))
    for name in TAGGED_FIELDS:
        np.save(src / f"{name}.npy", p.fields[name].astype(np.float32))
    out = tmp_path_factory.mktemp("tagged_forest")
    build_forest(src, out, max_bucket=MAX_BUCKET, level=4, chunk=1777,
                 settings=HierarchySettings(max_leaf_size=32))
    return out


def columns(p):
    """name -> (N,) column of a Particles: the three base columns and every field."""
    out = {name: getattr(p, name) for name in ("smoothing_length", "mass", "density")}
    out.update(p.fields)
    return out


def assert_records_are_their_inputs(q, ref):
    """Every particle of ``q`` is a particle of ``ref`` found by its position, and every
    column of it equals that particle's: exact, as an original's record is the input's
    float32 values copied (no arithmetic). Returns the input rows of ``q``."""
    assert set(q.fields) == set(ref.fields)
    key = lambda p: np.lexsort(p.positions.T[::-1])  # noqa: E731  (sort rows by x, y, z)
    rk = key(ref)
    rpos = ref.positions[rk]
    assert len(np.unique(rpos, axis=0)) == len(ref)          # a position names one particle
    qpos = q.positions
    # rows of ref with q's positions: binary search on the sorted rows, via a view of
    # each row as one void scalar (byte order is no order; equality is all that is used)
    void = np.dtype((np.void, 3 * 8))
    rv = np.ascontiguousarray(rpos).view(void).ravel()
    qv = np.ascontiguousarray(qpos).view(void).ravel()
    sorter = np.argsort(rv)
    at = sorter[np.searchsorted(rv, qv, sorter=sorter).clip(0, len(rv) - 1)]
    found = rv[at] == qv
    assert found.all(), f"{(~found).sum()} of {len(q)} positions are no input particle's"
    rows = rk[at]
    assert len(np.unique(rows)) == len(rows)                 # no particle twice
    want = columns(ref)
    for name, got in columns(q).items():
        wrong = np.flatnonzero(got != want[name][rows])
        assert len(wrong) == 0, (f"{name}: {len(wrong)} of {len(q)} records carry another "
                                 f"particle's value (first at {wrong[0]})")
    return rows


def test_the_tagged_columns_can_tell_particles_apart(tagged_cloud):
    """The comparisons below can fail: each column varies from particle to particle (a
    column moved against the positions changes almost every record) and ``index`` is
    unique."""
    n = len(tagged_cloud)
    for name, col in columns(tagged_cloud).items():
        assert len(np.unique(col)) > 0.99 * n, name
    assert np.array_equal(np.unique(tagged_cloud.fields["index"]), np.arange(n))


def test_every_original_record_in_the_forest_is_its_own_particles(tagged_cloud,
                                                                  tagged_forest_dir):
    forest = Forest.open(tagged_forest_dir)
    assert len(forest.hierarchies) > 6
    parts = [h.originals() for h in forest.hierarchies]
    q = Particles(np.concatenate([p.positions for p in parts]),
                  np.concatenate([p.smoothing_length for p in parts]),
                  np.concatenate([p.mass for p in parts]),
                  np.concatenate([p.density for p in parts]),
                  {k: np.concatenate([p.fields[k] for p in parts]) for k in TAGGED_FIELDS})
    rows = assert_records_are_their_inputs(q, tagged_cloud)
    assert np.array_equal(np.sort(rows), np.arange(len(tagged_cloud)))     # each once
    assert np.array_equal(q.fields["index"], rows)


def test_full_resolution_view_is_the_input_and_the_in_memory_selection(tagged_cloud,
                                                                        tagged_forest_dir):
    """Threshold 0 over a view of everything: the forest's particles (Forest.particles,
    the path a render takes) and those of one in-memory hierarchy of the same particles
    are both the input exactly, record by record."""
    camera = camera_on_everything()
    forest = Forest.open(tagged_forest_dir)
    q = forest.particles(forest.select(camera, 64, 0.0))
    mem = select(build(tagged_cloud, HierarchySettings(max_leaf_size=32)), camera, 64, 0.0)
    for p in (q, mem.particles()):
        rows = assert_records_are_their_inputs(p, tagged_cloud)
        assert np.array_equal(np.sort(rows), np.arange(len(tagged_cloud)))


def integrals(p, absolute=False):
    """What every merge keeps (hierarchy.py, "Merging rule"), summed over the items of a
    view: mass, volume m / rho, the mass moment m x (3), and each field's integral A V
    (``absolute``: of |A|, the scale of a sum whose terms cancel, such as vx's)."""
    v = p.mass / p.density
    a = np.abs if absolute else np.asarray
    return np.concatenate([[p.mass.sum(), v.sum()], p.mass @ p.positions,
                           [a(p.fields[k]) @ v for k in TAGGED_FIELDS]])


#: Largest difference of the integrals below from the input's, relative to the sum of
#: the terms' magnitudes (a field such as vx sums to near 0): measured 3.1e-15 for the
#: forest and 2.0e-15 for the in-memory hierarchy (the merges' and sums' float64 rounding
#: over 20000 items); bound about 3x that. Records moved to other particles changed them by
#: 1e-3 to 5e-3 (scatter reordering the positions only; one field's column rolled by one).
INTEGRAL_RTOL = 1e-14


@pytest.mark.parametrize("threshold", [1.0, 1e9])
def test_merged_view_of_everything_keeps_what_the_in_memory_hierarchy_keeps(
        tagged_cloud, tagged_forest_dir, threshold):
    """A view of everything at LOD thresholds that merge: the forest's buckets and one
    in-memory hierarchy merge differently (other trees, other bins), but every merge keeps
    mass, volume, mass moment and the field integrals, so both equal the input's. A record
    moved to another particle keeps the totals but not the moments m x or A V."""
    camera = camera_on_everything()
    forest = Forest.open(tagged_forest_dir)
    sels = forest.select(camera, 64, threshold)
    q = forest.particles(sels)
    mem = select(build(tagged_cloud, HierarchySettings(max_leaf_size=32)), camera, 64,
                 threshold)
    pm = mem.particles()
    assert len(q) < 0.9 * len(tagged_cloud) > len(pm)         # merged (measured: 79%, 78%)
    assert sum(s.n_represented for s in sels) == mem.n_represented == len(tagged_cloud)
    want = integrals(tagged_cloud)
    scale = integrals(tagged_cloud, absolute=True)
    for got in (integrals(q), integrals(pm)):
        err = np.abs(got - want) / scale
        assert err.max() < INTEGRAL_RTOL, (err.max(), err)


def test_a_partial_view_selects_every_particle_it_touches_as_in_memory(tagged_cloud,
                                                                       tagged_forest_dir):
    """A view of part of the cloud at full resolution (culls 23% of it): the
    forest's and the in-memory hierarchy's selections both hold every particle whose
    support touches the frustum, each record its own particle's; they differ only in
    particles outside it that their (different) culled boxes keep."""
    from tests.sph_volume.lod.test_hierarchy import cameras, touches_frustum
    camera = cameras()[2]
    forest = Forest.open(tagged_forest_dir)
    q = forest.particles(forest.select(camera, 32, 0.0))
    mem = select(build(tagged_cloud, HierarchySettings(max_leaf_size=32)), camera, 32, 0.0)
    touching = np.flatnonzero(touches_frustum(camera, tagged_cloud))
    assert 0 < len(touching) and len(q) < 0.9 * len(tagged_cloud) > len(mem.particles())
    chosen = []
    for p in (q, mem.particles()):
        rows = assert_records_are_their_inputs(p, tagged_cloud)
        assert np.isin(touching, rows).all()
        chosen.append(rows)
    differ = np.setxor1d(*chosen)
    assert not np.isin(differ, touching).any()
