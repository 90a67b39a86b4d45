"""Several datasets in one frame, stop depths and column densities (gpu_shaders.render
.render_datasets) against the continuous reference (reference.continuous.continuous_datasets:
its own ray steps, no render grid) and against closed forms.

Errors are RGB over the reference's RGB peak, as in test_gpu_true_error.py; bounds are the
errors measured at 24x18 (llvmpipe and lavapipe) times about 2, the measured values are in
each test. The reference is converged to 5e-5 (a fifth of the GPU's RMS error or less).
"""
import numpy as np
import pytest

from tests.gpu_helpers import bpy, run_in_fresh_process  # noqa: F401  (bpy: the GPU context)
from tests.gpu_helpers import (EPS32, assert_same_depths, assert_same_grids_in_float32,
                               assert_same_hits, assert_same_in_float32, image_roundings)

from sph_volume_render.gpu_shaders.device.profile import ENVIRONMENT
from sph_volume_render.gpu_shaders.render import Dataset, render, render_datasets
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.errors import SPHVolumeError
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.particles import Particles
from sph_volume_render.sph_volume.reference.continuous import continuous_datasets
from sph_volume_render.sph_volume.settings import EXACT_MODE as EXACT, RenderSettings
from sph_volume_render.sph_volume.transfer import TransferFunction

W, H = 24, 18
REF_TOL = 5e-5


def cloud(seed, shift):
    """A clustered cloud with h widened 1.5x (median 2.7 voxels, smallest 0.4) so that
    the point-sampled image is near the true one and the comparison is about the mixing."""
    p = clustered_cloud(n=300, seed=seed)
    return Particles(p.positions + shift, 1.5 * p.smoothing_length, p.mass, p.density,
                     p.fields)


def blue_table(vmax):
    t = np.linspace(0.0, 1.0, 64)
    lut = np.column_stack([np.full(64, 0.1), 0.4 * t, np.ones(64), 0.6 * t ** 2])
    return TransferFunction(lut, 0.0, vmax, "linear", 0.3)


@pytest.fixture(scope="module")
def scene():
    """Gas (density, log fire table) and dust (temperature, linear blue table), two
    interpenetrating clouds, and the camera."""
    gas, dust = cloud(4, (0.0, 0.0, 0.0)), cloud(7, (0.25, 0.0, 0.1))
    fire = TransferFunction.preset("fire", float(np.quantile(gas.density, 0.05)),
                                   float(gas.density.max()), "log", 0.3)
    layers = [Dataset(gas, RenderSettings(transfer=fire, **EXACT), name="gas"),
              Dataset(dust, RenderSettings(field="temperature", **EXACT,
                                         transfer=blue_table(dust.scalar("temperature").max())),
                    name="dust")]
    camera = Camera.look_at((0.3, -4.0, 0.8), (0, 0, 0), fov_y=np.radians(45), near=1e-3,
                            far=1e3)
    return layers, camera


def with_footprint(layers, footprint):
    from dataclasses import replace
    return [replace(l, settings=replace(l.settings, footprint=footprint)) for l in layers]


@pytest.fixture(scope="module")
def mixed(scene):
    layers, camera = scene
    res = render_datasets(layers, camera, W, H)
    ref, columns, conv = continuous_datasets(layers, res.camera, W, H, column_density=True,
                                           tol=REF_TOL)
    assert conv.converged, conv.summary()
    return res, ref, columns


def rgb_errors(rgba, ref):
    d = rgba[..., :3] - ref.rgba[..., :3]
    peak = np.abs(ref.rgba[..., :3]).max()
    assert peak > 0.1
    return float(np.sqrt(np.mean(d ** 2)) / peak), float(np.abs(d).max() / peak)


def test_two_interpenetrating_clouds_match_the_continuous_reference(mixed):
    """Measured 2.4e-4 RMS, 3.9e-3 max (bpy 4.5 and 5.3 on llvmpipe and lavapipe alike;
    voxel averages, the default footprint: point samples, which is what the reference's
    pixel-centre rays see, give 6.0e-5 / 1.5e-3)."""
    res, ref, _ = mixed
    rms, worst = rgb_errors(res.image.rgba, ref)
    assert rms <= 5e-4 and worst <= 8e-3, (rms, worst)
    assert [l.name for l in res.datasets] == ["gas", "dust"]
    assert res.stats["pairs"] == sum(l.plan.n_pairs for l in res.datasets)


def test_the_mix_is_not_one_image_pasted_over_the_other(scene, mixed):
    """Either single-dataset image composited over the other ("over", premultiplied) is
    measured 2.8e-2 and 3.9e-2 RMS from the reference, 119x and 163x the mixed render's."""
    layers, camera = scene
    res, ref, _ = mixed
    rms = rgb_errors(res.image.rgba, ref)[0]
    alone = [render(l.particles, camera, W, H, l.settings).image.rgba for l in layers]
    for top, bottom in (alone, alone[::-1]):
        pasted = top + (1.0 - top[..., 3:]) * bottom
        assert rgb_errors(pasted, ref)[0] > 10 * rms


def test_column_densities_match_the_reference(scene, mixed):
    """Voxel-averaged footprints integrate each kernel's depth profile exactly: measured
    2.5e-5 (gas) and 2.0e-5 (dust) of each peak, the worst pixel. (Point sampling of the
    0.4-voxel gas particles misses 11% there.) One ray per pixel, as the reference's."""
    layers, camera = scene
    _, _, columns = mixed
    res = render_datasets(with_footprint(layers, "average"), camera, W, H, column_density=True)
    assert res.column_density.shape == (2, H, W) and res.column_density.dtype == np.float64
    for gpu, cpu in zip(res.column_density, columns):
        assert np.abs(gpu - cpu).max() <= 2e-4 * cpu.max()
    assert columns[1].max() > 1e3 * columns[0].max()     # two very different fields


def test_a_stop_plane_inside_the_clouds(scene):
    """Rays stop at the depth of the gas cloud's median particle (its left quarter sees no
    surface). Measured 2.7e-4 RMS, 4.0e-3 max from the reference with the same stop (bpy
    4.5 and 5.3 on llvmpipe and lavapipe alike); the render without a stop is 0.28 RMS
    away from it. Column densities (voxel-averaged) to the stop: 3.8e-4 (gas) and 7.8e-6
    (dust) RMS of each peak; the slice holding the stop keeps its average over the whole
    slice for the part in front of the stop (the worst gas pixel: 0.83% under the
    reference). Bounds about twice these."""
    layers, camera = scene
    depth = float(np.median(camera.to_view(layers[0].particles.positions)[:, 2]))
    stop = np.full((H, W), depth)
    stop[:, :W // 4] = np.inf
    res = render_datasets(layers, camera, W, H, stop_depth=stop)
    ref, columns, conv = continuous_datasets(layers, res.camera, W, H, stop_depth=stop,
                                           column_density=True, tol=REF_TOL)
    assert conv.converged, conv.summary()
    averaged = render_datasets(with_footprint(layers, "average"), camera, W, H,
                             stop_depth=stop, column_density=True)
    for gpu, cpu, bound in zip(averaged.column_density, columns, (8e-4, 1.6e-5)):
        assert np.sqrt(np.mean((gpu - cpu) ** 2)) <= bound * cpu.max()
    rms, worst = rgb_errors(res.image.rgba, ref)
    assert rms <= 6e-4 and worst <= 8e-3, (rms, worst)
    unstopped = render_datasets(layers, camera, W, H).image.rgba
    assert rgb_errors(unstopped, ref)[0] > 0.05
    # the left quarter (no surface) composites the same slices without and with the
    # STOP_DEPTH shader variant: to float32 rounding (image_roundings, 8 per slice)
    assert_same_in_float32(unstopped[:, :W // 4], res.image.rgba[:, :W // 4],
                           image_roundings(res.grid), what="no surface, no stop")
    hit = res.image.depth < 1e9
    assert hit.any() and np.all(res.image.depth[hit] <= stop[hit] * (1 + 1e-6))


def test_no_surface_is_no_stop(scene):
    """A stop beyond everything composites the same slices as none, but through the
    STOP_DEPTH shader variant (which a GPU's compiler may round apart): the images to
    float32 rounding, res_z slices of SLICE_ROUNDINGS (image_roundings); the depths are
    slice centres, the same but where a ray's T passes within that bound of 1/2."""
    layers, camera = scene
    plain_res = render_datasets(layers, camera, W, H)
    plain = plain_res.image
    roundings = image_roundings(plain_res.grid)
    for far in (np.inf, 1e10):
        stopped = render_datasets(layers, camera, W, H, stop_depth=np.full((H, W), far)).image
        assert_same_in_float32(stopped.rgba, plain.rgba, roundings, what=f"rgba, stop {far}")
        assert_same_in_float32(stopped.transmittance, plain.transmittance, roundings,
                               what=f"transmittance, stop {far}")
        assert_same_depths(stopped.depth, plain.depth, stopped.transmittance,
                           plain.transmittance, roundings * EPS32, what=f"depth, stop {far}")


def frame_settings(layers, **changes):
    """The layers with the first one's (the frame's) settings changed."""
    from dataclasses import replace
    return [replace(layers[0], settings=replace(layers[0].settings, **changes))] + layers[1:]


def slab_budget(slices, datasets=2):
    """memory_budget_mb that holds ``slices`` slices of every dataset at W x H."""
    return W * H * 8 * slices * datasets / 2 ** 20


def test_datasets_share_the_slab_budget_and_slabs_change_nothing(scene):
    """A budget of 12 slices for two datasets: 6 each per slab, 4 of them its own and a
    ghost either side (pre-integration reads the neighbours, resampled from the same pairs
    in the same order). The same shaders run on the same values (no define depends on the
    slab; the rays' state, column densities included, passes between slabs through RGBA32F
    textures, exactly): the same bits on any GPU that runs a shader deterministically, as
    measured (bpy 4.5 and 5.3 on llvmpipe, lavapipe)."""
    layers, camera = scene
    whole = render_datasets(layers, camera, W, H, column_density=True)
    sliced = render_datasets(frame_settings(layers, memory_budget_mb=slab_budget(6)), camera,
                           W, H, column_density=True)
    assert whole.stats["slabs"] == 1 and sliced.stats["slab_slices"] == 4
    assert sliced.stats["slabs"] == -(-sliced.grid.res_z // 4) > 5
    for name in ("rgba", "transmittance", "depth"):
        assert np.array_equal(getattr(sliced.image, name), getattr(whole.image, name)), name
    assert np.array_equal(sliced.column_density, whole.column_density)


def test_surfaces_in_front_of_the_clouds_cull_what_is_behind_them(scene):
    """A stop just past the clouds' front: pixels whose stop lies in front of a slab count
    as opaque to the occlusion test, so particles seen only through them are not
    resampled, and once all are, the slabs behind are skipped. Measured: 4 of 11 slabs,
    2626 of 7626 pairs drawn, the image equal to the unculled one."""
    from dataclasses import replace
    layers, camera = scene
    camera = replace(camera, near=1.0)   # (clip start: slices on the clouds, not the eye)
    depth = float(np.quantile(camera.to_view(layers[0].particles.positions)[:, 2], 0.1))
    stop = np.full((H, W), depth)
    budget = slab_budget(6)
    exact = render_datasets(frame_settings(layers, memory_budget_mb=budget), camera, W, H,
                          stop_depth=stop)
    culled = render_datasets(frame_settings(layers, memory_budget_mb=budget,
                                          occlusion_transmittance=1e-3), camera, W, H,
                           stop_depth=stop)
    assert culled.stats["particles_culled"] > 0
    assert culled.stats["slabs_rendered"] < 0.5 * culled.stats["slabs"]
    assert culled.stats["pairs_drawn"] < 0.5 * exact.stats["pairs_drawn"]
    assert np.abs(culled.image.rgba - exact.image.rgba).max() <= 1e-3


SHARED_FALLBACK_SCRIPT = """
import os, sys
sys.path.insert(0, sys.argv[1])
import load_extension
load_extension.load()
import numpy as np
from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context
from sph_volume_render.gpu_shaders.render import frame_grid
from sph_volume_render.gpu_shaders.resample.resampler import SlabResampler, clear, slab_texture
from sph_volume_render.sph_volume.frustum.camera import Camera
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.kernels import get_kernel
from sph_volume_render.sph_volume.settings import RenderSettings
from sph_volume_render.gpu_shaders.slabs import SlabPairs
from sph_volume_render.sph_volume.plan.splatting import plan_splats
ensure_gpu_context()
from sph_volume_render.sph_volume.particles import Particles
second = clustered_cloud(n=800, seed=6)
# the second's particles under a pixel: its pairs are mostly pixel masses, drawn in
# blocks of slices through its scratch and added into its own layers (mass_blocks.py), or
# on the hardware profile a quad per pair into its own layers
clouds = [clustered_cloud(n=800, seed=5),
          Particles(second.positions, second.smoothing_length / 6, second.mass,
                    second.density)]
camera = Camera.look_at((0.6, -3.5, 0.9), (0, 0, 0), fov_y=np.radians(45), near=1e-3, far=1e3)
kernel = get_kernel("cubic_spline")
cam, grid, _ = frame_grid(clouds[0], camera, 24, 18, RenderSettings(max_slices=30))
plans = [plan_splats(c, "density", cam, grid, kernel, "average") for c in clouds]
depth = grid.res_z
grids = []
for layered in (True, False):
    texture = slab_texture(24, 18, 2 * depth)
    clear(texture)
    out = []
    for d, plan in enumerate(plans):
        r = SlabResampler(plan, grid, kernel, depth, layered=layered, texture=texture,
                          layer_offset=d * depth)
        r.draw(SlabPairs(plan.pairs).pairs, 0)
    for d, plan in enumerate(plans):   # read after both drew: neither overwrote the other
        r = SlabResampler(plan, grid, kernel, depth, layered=False, texture=texture,
                          layer_offset=d * depth)
        out.append(r.read_layers(0, depth))
    grids.append(np.stack(out))
alone = SlabResampler(plans[1], grid, kernel, depth, layered=True).resample(
    SlabPairs(plans[1].pairs).pairs, 0)
from sph_volume_render.gpu_shaders.device.textures import layer_framebuffer, read_layers
single = read_layers([layer_framebuffer(alone, k) for k in range(depth)], 24, 18, 2)
massive = np.mean(plans[1].mass_share[plans[1].pairs[:, 0].astype(int)] > 0)
# compared in the test (tests.gpu_helpers' float32 bounds: the test's own imports)
np.savez(os.path.join(os.path.dirname(os.path.abspath(__file__)), "shared.npz"),
         layered=grids[0], per_slice=grids[1], single=single, pairs0=plans[0].pairs,
         pairs1=plans[1].pairs)
from sph_volume_render.gpu_shaders.device.profile import device_profile
print("GRIDS", massive, device_profile().name, flush=True)
os._exit(0)
"""


@pytest.mark.parametrize("device_profile", ["software", "hardware"])
def test_datasets_in_a_shared_slab_land_in_their_own_layers_on_both_paths(tmp_path,
                                                                          monkeypatch,
                                                                          device_profile):
    """Two datasets splatted into one 2D-array slab, dataset d from layer d x depth on,
    through gl_Layer and through per-slice attachments: the same layers, and the second
    dataset's layers equal its own texture's (bit for bit on llvmpipe; elsewhere to float32
    rounding, PAIR_ROUNDINGS per pair of a voxel's slice, of that slice's peak: the paths
    draw the same pairs in the same order, but another vertex path or scratch layout may
    round apart). (A fresh process, as in test_gpu_slabs.py: the per-slice path forced on
    OpenGL spoils later engine renders.) On both device profiles: the second dataset's
    pixel masses drawn as six-slice blocks through a scratch, or a quad per pair straight
    into the shared slab (gpu_shaders/device/profile.py)."""
    monkeypatch.setenv(ENVIRONMENT, device_profile)
    stdout, stderr = run_in_fresh_process(tmp_path, SHARED_FALLBACK_SCRIPT, "shared.py")
    lines = [line.split() for line in stdout.splitlines() if line.startswith("GRIDS")]
    assert len(lines) == 1, stdout[-2000:] + stderr[-2000:]
    assert float(lines[0][1]) > 0.5      # the second dataset's pairs: mostly pixel masses
    assert lines[0][2] == device_profile
    saved = np.load(tmp_path / "shared.npz")
    layered, per_slice = saved["layered"], saved["per_slice"]
    assert layered[0].max() > 0 and layered[1].max() > 0
    for d in (0, 1):
        assert_same_grids_in_float32(layered[d], per_slice[d], saved[f"pairs{d}"],
                                     what=f"dataset {d}: layered against per-slice")
    assert_same_grids_in_float32(layered[1], saved["single"], saved["pairs1"],
                                 what="dataset 1: shared slab against its own texture")


@pytest.mark.parametrize("mode", ["iso", "hybrid"])
def test_iso_surfaces_behind_the_stop_are_not_drawn(scene, mode):
    """The gas cloud's median-density surface, first met at depth z per pixel: a stop at
    z (1 - 1e-4) falls inside the slice holding the crossing, which must then go (only
    what lies before the stop is drawn; the depth never lies beyond it); a stop in front
    of the cloud leaves nothing."""
    from dataclasses import replace
    layers, camera = scene
    camera = replace(camera, near=1.0)
    gas = layers[0].particles
    settings = RenderSettings(mode=mode, iso_values=[float(np.median(gas.density))], **EXACT)
    whole_res = render(gas, camera, W, H, settings)
    whole = whole_res.image
    hit = whole.depth < 1e9
    stop = np.where(hit, whole.depth * (1 - 1e-4), np.inf)
    cut = render(gas, camera, W, H, settings, stop_depth=stop).image
    none = render(gas, camera, W, H, settings, stop_depth=np.full((H, W), 0.5)).image
    assert hit.sum() > 20
    assert np.all(cut.depth[cut.depth < 1e9] <= stop[cut.depth < 1e9])
    assert cut.rgba[..., 3][hit].mean() < 0.5 * whole.rgba[..., 3][hit].mean()
    # no surface there: the same slices, with and without the STOP_DEPTH shader variant
    assert_same_in_float32(cut.rgba[~hit], whole.rgba[~hit], image_roundings(whole_res.grid),
                           what="pixels without a surface")
    assert none.rgba.max() == 0.0    # (exact: every ray stops before its first slice)


# -- one particle: closed forms -------------------------------------------------------------

KERNEL = get_kernel("cubic_spline")
N = 33      # odd: the centre pixel's ray is the optical axis, through the particle


def one_particle(h=0.4, mass=2.0):
    p = Particles(np.zeros((1, 3)), [h], [mass], [1.0])
    camera = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), fov_y=np.radians(20.0),
                            near=1.0, far=10.0)
    return p, camera, mass * KERNEL.column(0.0, h)[0]


def linear_extinction(k, vmax, unit_length, n=4097):
    """kappa = k v / (vmax L): table entries A_i = 1 - exp(-k t_i), grey colour."""
    t = np.linspace(0, 1, n)
    lut = np.column_stack([np.full((n, 3), 0.75), 1 - np.exp(-k * t)])
    return TransferFunction(lut, 0.0, vmax, "linear", unit_length)


@pytest.mark.parametrize("footprint,bound,half_bound", [("point", 1e-5, 2e-4),
                                                        ("average", 1e-5, 1.2e-4)])
def test_column_density_of_one_particle_is_the_kernel_column(footprint, bound, half_bound):
    """Through the centre the column is m / rho x the kernel's column integral (kernels.py);
    a stop at the particle's depth halves it. Measured (h = 7.5 voxels, 31 slices), of the
    whole column: point sampling 1.6e-6 whole, 1.0e-4 halved; voxel averaging 1.3e-6 and
    6.2e-5. The halved column is further off: the slice holding the stop keeps its one
    value (centre sample or slice average) over the part in front of the stop."""
    p, camera, column = one_particle()
    settings = RenderSettings(footprint=footprint, **EXACT)
    full = render(p, camera, N, N, settings, column_density=True).column_density[0]
    stop = np.full((N, N), 5.0)
    half = render(p, camera, N, N, settings, stop_depth=stop, column_density=True)
    c = N // 2
    assert abs(full[c, c] - column) <= bound * column
    assert abs(half.column_density[0][c, c] - column / 2) <= half_bound * column


def test_a_stop_at_the_particle_centre_lets_through_half_the_optical_depth():
    """Linear extinction with tau = 2 along the whole central column: stopped at the
    centre, T = e^-1. Measured 7.5e-5 (GPU: the partial slice, as above; 4e-7 unstopped)
    and 1.1e-8 (reference) from it."""
    p, camera, column = one_particle()
    vmax = 2.0 * KERNEL(0.0, 0.4)
    tf = linear_extinction(2.0, vmax, column / vmax)     # tau = 2 column / (vmax L) = 2
    settings = RenderSettings(transfer=tf, **EXACT)
    stop = np.full((N, N), 5.0)
    gpu = render(p, camera, N, N, settings, stop_depth=stop).image
    ref, _, _ = continuous_datasets([Dataset(p, settings)], camera, N, N, stop_depth=stop,
                                  window=(N // 2, N // 2, N // 2 + 1, N // 2 + 1))
    c = N // 2
    assert abs(gpu.transmittance[c, c] - np.exp(-1.0)) <= 1.5e-4
    assert abs(ref.transmittance[0, 0] - np.exp(-1.0)) <= 1e-7


def constant_table(rgb, a, unit_length=0.5):
    """Transparent at zero field, (rgb, a) wherever the field is positive (every positive
    kernel value clamps to the last entries, as in test_reference_continuous.py)."""
    lut = np.zeros((4, 4))
    lut[1:] = [*rgb, a]
    return TransferFunction(lut, 0.0, 1e-300, "linear", unit_length)


def test_the_reference_mixes_two_uniform_media_in_closed_form():
    """Two datasets filling the same ball with constant opacities: along every ray
    T = ((1 - A)(1 - B))^(chord / L) and the colour is the extinction-weighted mean of the
    two, (k_A c_A + k_B c_B) / (k_A + k_B) x (1 - T), exactly (every step is uniform)."""
    p, camera, _ = one_particle(h=0.3, mass=1.0)
    (ca, a), (cb, b) = ((1.0, 0.2, 0.0), 0.3), ((0.0, 0.4, 1.0), 0.6)
    layers = [Dataset(p, RenderSettings(transfer=constant_table(ca, a), **EXACT)),
              Dataset(p, RenderSettings(transfer=constant_table(cb, b), **EXACT))]
    img, _, conv = continuous_datasets(layers, camera, 16, 16)
    from sph_volume_render.sph_volume.reference.rays import pixel_rays
    rays = pixel_rays(camera, 16, 16, (0, 0, 16, 16))
    e = rays.dirs / rays.length[:, None]
    centre = camera.to_view(np.zeros((1, 3)))[0]
    t = e @ centre
    chord = 2 * np.sqrt(np.maximum(0.36 - (centre @ centre - t * t), 0.0)).reshape(16, 16)
    A, B = float(np.float32(a)), float(np.float32(b))    # the tables are float32
    ka, kb = -np.log1p(-A), -np.log1p(-B)
    T = np.exp(-(ka + kb) * chord / 0.5)
    rgb = (ka * np.float32(ca).astype(float) + kb * np.float32(cb).astype(float)) / (ka + kb)
    assert (chord > 0).sum() > 20
    assert np.abs(img.transmittance - T).max() < 1e-12
    assert np.abs(img.rgba[..., :3] - rgb * (1 - T)[..., None]).max() < 1e-12


# -- what is refused ----------------------------------------------------------------------

def test_bad_layer_lists_and_stop_depths_are_refused(scene):
    layers, camera = scene
    with pytest.raises(SPHVolumeError, match="1 to 4 datasets"):
        render_datasets(layers * 3, camera, W, H)
    iso = RenderSettings(mode="iso", iso_values=[1.0])
    with pytest.raises(SPHVolumeError, match="one dataset at a time"):
        render_datasets([layers[0], Dataset(layers[1].particles, iso, name="dust")], camera, W, H)
    with pytest.raises(SPHVolumeError, match=r"shape \(18, 24\)"):
        render_datasets(layers, camera, W, H, stop_depth=np.ones((W, H)))
    with pytest.raises(SPHVolumeError, match="NaN or negative"):
        render_datasets(layers, camera, W, H, stop_depth=np.full((H, W), np.nan))


# -- Blender: every dataset object of the scene in one render --------------------------------

def test_render_dataset_draws_every_dataset_enabled_for_render(registered, cloud_file):
    """Two imports of the cloud, the second moved, turned and scaled: both show in the
    scene's render; hiding one from render (or naming one) leaves only the other; the
    moved one equals render_datasets with its particles moved to the world by hand; with
    LOD each picks its particles in its own frame."""
    from tests.blender_scene import CLOUD_PARTICLES, add_camera, empty_scene, set_resolution
    from sph_volume_render.operators.api import render_dataset, render_settings
    from sph_volume_render.operators.datasets import dataset_particles
    scene = empty_scene()
    for _ in range(2):
        bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    left, right = sorted((o for o in scene.objects if o.sph_volume.is_dataset),
                         key=lambda o: o.name)
    for obj in (left, right):
        obj.sph_volume.lod_threshold = 0.0
    left.location.x -= 2.5
    right.location.x += 2.5
    right.rotation_euler = (0.0, 0.0, 0.7)
    right.scale = [1.5 * v for v in right.scale]
    right.sph_volume.colormap = "grey"
    set_resolution(scene, 40, 20)
    add_camera(scene, (0.0, -12.0, 0.0), (0.0, 0.0, 0.0))
    bpy.context.view_layer.update()
    both, _ = render_dataset(scene, column_density=True)
    alpha = both.image.rgba[..., 3]
    assert alpha[:, :12].max() > 0.2 and alpha[:, 28:].max() > 0.2
    assert [l.name for l in both.datasets] == [left.name, right.name]
    assert both.column_density.shape == (2, 20, 40)
    assert both.column_density[0][:, 28:].max() < 1e-3 * both.column_density[0].max()
    assert both.column_density[1][:, :12].max() < 1e-3 * both.column_density[1].max()
    right.hide_render = True
    only_left, _ = render_dataset(scene)
    assert only_left.image.rgba[..., 3][:, 28:].max() < 1e-3
    right.hide_render = False
    # one dataset renders in its file's frame: the stop goes in, depth and columns come
    # out in world units, as if its particles had been moved (by hand: density / 1.5^3)
    camera = both.camera
    world = dataset_particles(right)
    right.sph_volume.unit_length = 0.02        # opaque enough for a depth (file units)
    stop = np.full((20, 40), float(camera.to_view(np.array([right.location]))[0, 2]))
    named, _ = render_dataset(scene, right, stop_depth=stop, column_density=True)
    assert named.image.rgba[..., 3][:, :12].max() < 1e-3
    settings = render_settings(right, world)
    settings.transfer.unit_length *= 1.5       # the opacity length in world units
    moved = render_datasets([Dataset(world, settings)], camera, 40, 20, stop_depth=stop,
                          column_density=True)
    # measured 4e-7 (RGBA), 1.5e-7 of the depth, 1.4e-5 of the peak (columns: float32)
    assert np.abs(named.image.rgba - moved.image.rgba).max() < 1e-5
    # (a pixel may hit on one side only where both T lie within the RGBA bound of 1/2)
    hit = assert_same_hits(named.image.depth, moved.image.depth, named.image.transmittance,
                           moved.image.transmittance, 1e-5)
    assert hit.any()
    assert np.abs(named.image.depth - moved.image.depth)[hit].max() <= 1e-5 * stop.max()
    assert np.abs(named.column_density - 1.5 ** 3 * moved.column_density).max() <= \
        1e-4 * named.column_density.max()
    right.sph_volume.unit_length = 0.0
    by_hand = render_datasets([Dataset(dataset_particles(o),
                                       render_settings(o, dataset_particles(o)))
                               for o in (left, right)], camera, 40, 20)
    # by hand, the right cloud's density is divided by 1.5^3 (datasets.dataset_particles)
    # and its automatic table follows; the render keeps the file's values and table. The
    # routes differ by exact factors only: measured 0 on llvmpipe and lavapipe
    assert np.abs(by_hand.image.rgba - both.image.rgba).max() < 1e-5
    for obj in (left, right):   # LOD chosen in each file's own space, cached hierarchy
        obj.sph_volume.lod_threshold = 1.0
        obj.sph_volume.pair_budget_millions = 0.0   # no budget: merged at the threshold
    lod, _ = render_dataset(scene)
    counts = [l.lod for l in lod.datasets]
    assert all(c["resampled"] < c["represented"] == CLOUD_PARTICLES for c in counts)
    # the right cloud is 1.5x larger on screen: fewer of its particles merge (1916 of
    # 2000 kept, the left 1456); the image moves by 0.042 at most (measured)
    assert counts[1]["resampled"] > counts[0]["resampled"]
    assert np.abs(lod.image.rgba - both.image.rgba).max() < 0.1
