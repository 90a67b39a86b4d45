"""The out-of-core forest (sph_volume/lod/out_of_core.py, issue 16): small data, small chunks
and buckets, so that every pass runs over many chunks and the forest has many buckets."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sph_volume.view.camera import Camera
from sph_volume.lod.hierarchy import HierarchySettings
from sph_volume.lod.out_of_core import Forest, build_forest, plan_buckets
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
