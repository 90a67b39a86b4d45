"""Depth slabs and occlusion culling on the GPU (headless bpy, llvmpipe).

Slabs change only where the work happens: the same shaders run (no define depends on the
slab: its slices and layers are integer push constants), every voxel is the float32 sum of
the same pairs in the same order (blending follows primitive order), and the rays' state
passes from slab to slab through RGBA32F textures, which keep it exactly. So the grid and
the image are the same bits on any GPU that runs a shader deterministically (measured equal
on llvmpipe and lavapipe, bpy 4.5 and 5.3). Culling and the per-slice fallback do change
the work: their bounds are the threshold and counted float32 roundings (tests.gpu_helpers)."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy, run_in_fresh_process  # noqa: F401  (bpy: the GPU context)
from tests.gpu_helpers import assert_same_grids_in_float32

from sph_volume_render.gpu_shaders.render import render
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

#: the compositing's float32 rounding (test_gpu_render.py), beside culling's threshold
IMAGE_TOL = 2e-5


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=3000, seed=5)


def camera():
    return Camera.look_at((0.6, -3.5, 0.9), (0, 0, 0), fov_y=np.radians(45), near=1e-3, far=1e3)


def settings(cloud, unit_length=0.02, scaling="log", **kw):
    tf = TransferFunction.preset("fire", np.quantile(cloud.density, 0.2), cloud.density.max(),
                                 scaling, unit_length=unit_length)
    base = dict(transfer=tf, lod_threshold=0.0, terminate_transmittance=0.0,
                occlusion_transmittance=0.0)
    base.update(kw)
    return RenderSettings(**base)


def test_many_slabs_render_what_one_slab_renders(cloud):
    one = render(cloud, camera(), 32, 24, settings(cloud, scaling="linear"), keep_grid=True)
    per_slice = 32 * 24 * 8
    # a budget smaller than one slab of the grid: 7 slices per slab, borders everywhere
    # (5 of them the slab's own and a ghost each side, which pre-integration reads: a
    # linear table, since log-scaled frames skip it)
    many = render(cloud, camera(), 32, 24, settings(cloud, scaling="linear",
                                                    memory_budget_mb=7 * per_slice / 2**20),
                  keep_grid=True)
    assert one.stats["preintegrated"] and one.stats["slabs"] == 1
    assert many.stats["slabs"] == -(-one.grid.res_z // 5)
    # the same shaders on the same values (module docstring): the same bits
    assert np.array_equal(one.grid_values, many.grid_values)
    for name in ("rgba", "transmittance", "depth"):
        assert np.array_equal(getattr(one.image, name), getattr(many.image, name)), name


def test_one_slice_per_slab_still_renders_the_same_image(cloud):
    one = render(cloud, camera(), 24, 18, settings(cloud))
    thin = render(cloud, camera(), 24, 18, settings(cloud, memory_budget_mb=1e-9))
    assert thin.stats["slab_slices"] == 1 and thin.stats["slabs"] == thin.grid.res_z
    # the same shaders on the same values, a slab a slice (module docstring): the same bits
    for name in ("rgba", "transmittance", "depth"):
        assert np.array_equal(getattr(one.image, name), getattr(thin.image, name)), name


@pytest.fixture(scope="module")
def wall_and_cloud(cloud):
    """An opaque wall over the left part of the view, and the cloud, half hidden behind it."""
    from sph_volume_render.sph_volume.particles import Particles
    u = np.linspace(-3, 3, 61)
    x, z = np.meshgrid(np.linspace(-3, 0.0, 31), u)
    wall = np.column_stack([x.ravel(), np.full(x.size, -1.5), z.ravel()])
    behind = cloud.positions * 0.5 + (0, 1.0, 0)
    pos = np.vstack([wall, behind])
    n_wall = len(wall)
    h = np.concatenate([np.full(n_wall, 0.1), cloud.smoothing_length * 0.5])
    rho = np.concatenate([np.full(n_wall, cloud.density.max()), cloud.density])
    # the wall's field ~ m / (spacing^2 x thickness): at the top of the transfer function
    m = np.concatenate([np.full(n_wall, 0.01 * cloud.density.max()), cloud.mass])
    return Particles(pos, h, m, rho), n_wall


@pytest.mark.parametrize("threshold", [1e-3, 1e-2])
def test_culling_changes_the_image_by_less_than_its_threshold(cloud, wall_and_cloud, threshold):
    scene, n_wall = wall_and_cloud
    per_slice = 40 * 30 * 8
    kw = dict(memory_budget_mb=12 * per_slice / 2**20, unit_length=0.01)
    exact = render(scene, camera(), 40, 30, settings(cloud, **kw))
    culled = render(scene, camera(), 40, 30,
                    settings(cloud, occlusion_transmittance=threshold, **kw))
    assert (exact.image.transmittance < threshold).mean() > 0.3, "the wall must be opaque"
    # part of the cloud hides behind the wall and is not resampled; the rest still is
    n_cloud = len(scene) - n_wall
    assert culled.stats["slabs_rendered"] == culled.stats["slabs"]
    assert culled.stats["particles_culled"] > 0.05 * n_cloud
    assert culled.stats["pairs_drawn"] < exact.stats["pairs_drawn"]
    # skipped particles only sit behind pixels passing < threshold of the light, and light
    # emitted there is at most 1 per channel: the bound is the threshold itself
    assert np.abs(exact.image.rgba - culled.image.rgba).max() <= threshold + IMAGE_TOL


FALLBACK_SCRIPT = """
import os, sys
sys.path.insert(0, sys.argv[1])
import load_extension
load_extension.load()
import bpy
import numpy as np
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
from sph_volume_render.gpu_shaders.render import frame_grid
from sph_volume_render.gpu_shaders.resample.resampler import SlabResampler
from sph_volume_render.gpu_shaders.device.textures import layer_framebuffer, read_pixels
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.gpu_shaders.slabs import SlabPairs
from sph_volume_render.sph_volume.plan.splatting import plan_splats
ensure_gpu_context()
from sph_volume_render.sph_volume.particles import Particles
cloud = clustered_cloud(n=1500, seed=5)
# the same cloud with particles under a pixel: most pairs are pixel masses, drawn in blocks
# of slices through the scratch (mass_blocks.py), several scratch windows per slab
small = Particles(cloud.positions, cloud.smoothing_length / 6, cloud.mass, cloud.density)
camera = Camera.look_at((0.6, -3.5, 0.9), (0, 0, 0), fov_y=np.radians(45), near=1e-3, far=1e3)
kernel = get_kernel("cubic_spline")
from sph_volume_render.gpu_shaders.resample import mass_blocks_plan as mass_blocks
for particles, max_slices in ((cloud, 40), (small, 200)):
    # (the small cloud's scratch a quarter of the slab: several windows per slab)
    mass_blocks.SCRATCH_BYTES = 0 if particles is small else 32 << 20
    cam, grid, _ = frame_grid(particles, camera, 24, 18, RenderSettings(max_slices=max_slices))
    plan = plan_splats(particles, "density", cam, grid, kernel, "average")   # every rule
    pairs = SlabPairs(plan.pairs).pairs
    grids = []
    for layered in (True, False):
        tex = SlabResampler(plan, grid, kernel, grid.res_z, layered=layered).resample(pairs, 0)
        grids.append(np.stack([read_pixels(layer_framebuffer(tex, k), 24, 18, 2)
                               for k in range(grid.res_z)]))
    # compared in the test (tests.gpu_helpers' float32 bounds: the test's own imports)
    name = "small" if particles is small else "cloud"
    np.savez(os.path.join(os.path.dirname(os.path.abspath(__file__)), name + ".npz"),
             layered=grids[0], per_slice=grids[1], pairs=pairs)
    print("GRIDS", name, f"slices {grid.res_z}",
          f"mass {np.mean(plan.mass_share[plan.pairs[:, 0].astype(int)] > 0):.2f}", flush=True)
os._exit(0)
"""


def test_per_slice_fallback_resamples_the_same_grid_as_layered_rendering(tmp_path):
    """Backends whose self-test finds no working gl_Layer (Metal's Python shaders) get one
    single-layer attachment of the 2D-array slab per slice; the pairs and their order per
    slice are the same, so the sums are the same (bit for bit on llvmpipe) but for float32
    rounding, which another vertex path may do apart: at most PAIR_ROUNDINGS per pair of a
    voxel's slice, of that slice's peak (tests.gpu_helpers).

    Run in a fresh process: forcing the fallback on OpenGL and then rendering through a
    RenderEngine's own GPU context in the same process gave empty engine renders
    (seen with bpy 4.5 and 5.3 on llvmpipe; on OpenGL the fallback is never chosen)."""
    stdout, stderr = run_in_fresh_process(tmp_path, FALLBACK_SCRIPT, "fallback.py")
    lines = [line.split() for line in stdout.splitlines() if line.startswith("GRIDS")]
    assert [line[1] for line in lines] == ["cloud", "small"], stdout[-2000:] + stderr[-2000:]
    for name in ("cloud", "small"):
        saved = np.load(tmp_path / f"{name}.npz")
        assert saved["layered"].max() > 0, name
        assert_same_grids_in_float32(saved["layered"], saved["per_slice"], saved["pairs"],
                                     what=f"{name}: layered against per-slice")
    # the sub-pixel cloud's pairs are mostly pixel masses, over many scratch windows
    assert float(lines[1][-1]) > 0.5 and int(lines[1][3]) > 100, stdout[-2000:]
