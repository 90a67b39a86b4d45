"""The frame's work budget (sph_volume.plan.frame_budget): estimated pairs against the splat
plan's own count, and the choice of slices and level of detail against brute force over
the real plans (pure CPU: the grid, the LOD selection and the plan, no GPU)."""
import numpy as np
import pytest

from sph_volume.frustum.camera import Camera, fit_near_far
from sph_volume.demo import clustered_cloud
from sph_volume.plan.frame_budget import (LOD_LADDER, MIN_DEPTH_SCALE, Candidate, choose_detail,
                                     estimate_pairs, frame_detail, needed_depth_scale)
from sph_volume.kernels import get_kernel
from sph_volume.datasets import Dataset
from sph_volume.frustum.perspective_grid import PerspectiveGrid
from sph_volume.settings import RenderSettings
from sph_volume.plan.splatting import plan_splats

RES_Y = 48
KERNEL = get_kernel("cubic_spline")


@pytest.fixture(scope="module")
def cloud():
    return clustered_cloud(n=20000, seed=3, iterations=0)


@pytest.fixture(scope="module")
def camera():
    return Camera.look_at((0.4, -3.5, 0.9), (0, 0, 0), fov_y=np.radians(40), near=1e-3,
                          far=1e3)


def true_pairs(particles, camera, depth_scale, footprint="average"):
    """Pairs of the real splat plan on the grid the render would fit."""
    radii = KERNEL.support * particles.smoothing_length
    cam, _ = fit_near_far(camera, particles.positions, radii)
    grid = PerspectiveGrid.from_camera(cam, RES_Y, RES_Y, depth_scale)
    return plan_splats(particles, "density", cam, grid, KERNEL, footprint).n_pairs


@pytest.mark.parametrize("footprint", ["average", "point"])
@pytest.mark.parametrize("depth_scale", [1.0, 0.5, MIN_DEPTH_SCALE])
def test_estimated_pairs_match_the_splat_plan(cloud, camera, footprint, depth_scale):
    """The estimate (slices spanned, + 1 a particle for whole slices) averages over where
    each support starts in its first slice; the plan counts the real slices. Measured
    within 0.3% on these 20 000 particles (a particle's count is off by under 1, the errors'
    signs random); without the + 1 the average footprint is 30-60% under."""
    radii = KERNEL.support * cloud.smoothing_length
    cam, visible = fit_near_far(camera, cloud.positions, radii)
    est = estimate_pairs(cam, cloud.positions[visible], radii[visible], RES_Y, depth_scale,
                         whole_slices=footprint == "average")
    real = true_pairs(cloud, camera, depth_scale, footprint)
    assert abs(est - real) <= 0.01 * real, (est, real)


def test_a_frame_under_the_budget_is_never_merged(cloud, camera):
    """Under the budget: the thinnest slices the small particles ask for, no LOD, even with
    lod_threshold allowing it."""
    settings = RenderSettings(lod_threshold=4.0, pair_budget=1e9)
    detail, _ = frame_detail([Dataset(cloud, settings)], camera, RES_Y)
    radii = KERNEL.support * cloud.smoothing_length
    cam, vis = fit_near_far(camera, cloud.positions, radii)
    want = needed_depth_scale(cam, cam.to_view(cloud.positions[vis])[:, 2], radii[vis], RES_Y)
    assert want < 1.0    # the cloud's cores ask for thin slices: the test means something
    assert detail.lod_threshold == 0.0 and detail.depth_scale == want
    assert not detail.over_budget


def test_the_budget_thickens_slices_before_it_merges(cloud, camera):
    """A budget between the cubic grid's pairs and the thin grid's: the slices thicken
    to where the real plan just fits (within the estimate's 1%), nothing is merged, and
    slices 10% thinner would not fit."""
    cubic, thin = true_pairs(cloud, camera, 1.0), true_pairs(cloud, camera, MIN_DEPTH_SCALE)
    budget = 0.5 * (cubic + thin)
    detail, _ = frame_detail([Dataset(cloud, RenderSettings(pair_budget=budget))], camera, RES_Y)
    assert detail.lod_threshold == 0.0 and MIN_DEPTH_SCALE < detail.depth_scale < 1.0
    assert true_pairs(cloud, camera, detail.depth_scale) <= 1.01 * budget
    assert true_pairs(cloud, camera, 0.9 * detail.depth_scale) > budget


def test_over_budget_the_finest_lod_that_fits_is_taken(cloud, camera):
    """Over budget at cubic voxels: cubic slices and the first threshold of the ladder
    whose real plan fits; the finer one before it does not fit (the smallest particles,
    whose merging changes the image least, merge first). Merged particles are larger and
    span more slices: here 20 000 particles merge to 6 404 at threshold 16 while the pairs
    fall only from 154k to 119k (measured), hence a budget of 0.9x cubic."""
    budget = 0.9 * true_pairs(cloud, camera, 1.0)
    detail, selections = frame_detail(
        [Dataset(cloud, RenderSettings(lod_threshold=16.0, pair_budget=budget))], camera, RES_Y)
    assert detail.depth_scale == 1.0 and detail.lod_threshold > 0 and not detail.over_budget
    at = {t: true_pairs(selections[0].at(t)[0], camera, 1.0) for t in LOD_LADDER}
    assert at[detail.lod_threshold] <= 1.01 * budget
    finer = [t for t in LOD_LADDER if t < detail.lod_threshold]
    assert finer and at[finer[-1]] > budget


def test_lod_threshold_caps_the_merging_and_zero_never_merges(cloud, camera):
    """A budget no LOD can meet: merged at lod_threshold and flagged over budget; with
    lod_threshold 0 (exact mode) nothing merges whatever the budget."""
    capped, _ = frame_detail([Dataset(cloud, RenderSettings(lod_threshold=1.0, pair_budget=10))],
                             camera, RES_Y)
    assert capped.lod_threshold == 1.0 and capped.over_budget and capped.depth_scale == 1.0
    exact, _ = frame_detail([Dataset(cloud, RenderSettings(lod_threshold=0.0, pair_budget=10))],
                            camera, RES_Y)
    assert exact.lod_threshold == 0.0 and exact.over_budget


def test_no_budget_is_the_fixed_rule(cloud, camera):
    """pair_budget 0: the thinnest needed slices and always lod_threshold (the old rule)."""
    detail, _ = frame_detail([Dataset(cloud, RenderSettings(lod_threshold=2.0, pair_budget=0))],
                             camera, RES_Y)
    fixed, _ = frame_detail([Dataset(cloud, RenderSettings(pair_budget=1e12))], camera, RES_Y)
    assert detail.lod_threshold == 2.0 and detail.depth_scale == fixed.depth_scale < 1.0


def test_a_fixed_depth_scale_is_kept(cloud, camera):
    """The user's depth_scale is never changed by the budget: LOD takes the cut."""
    cubic = true_pairs(cloud, camera, 1.0)
    detail, _ = frame_detail([Dataset(cloud, RenderSettings(depth_scale=0.5,
                                                          pair_budget=cubic))], camera, RES_Y)
    assert detail.depth_scale == 0.5 and detail.lod_threshold > 0


def test_nothing_in_view_costs_nothing(cloud):
    away = Camera.look_at((0, 0, 50), (0, 0, 100), fov_y=np.radians(40), near=1e-3, far=1e3)
    c = Candidate(away, cloud.positions, KERNEL.support * cloud.smoothing_length, True)
    detail = choose_detail([c], RES_Y, 1e6)
    assert detail.estimated_pairs == 0 and detail.lod_threshold == 0 and detail.depth_scale == 1.0


def test_a_frame_of_millions_is_estimated_from_a_sample_within_its_noise(camera, monkeypatch):
    """Over ESTIMATE_SAMPLE particles an estimate looks at every k-th and scales its sums
    by k. On a 1M-particle cloud (k = 4) the sampled work against every particle's:
    measured 2.6e-4 (span) and 5.8e-4 (count: the visible ones); a sample's relative
    error is about its spread over sqrt(n), 2e-3 the bound. The small particles' depth
    scale (at 1024 rows, where it is 0.50, not clamped) comes from the sample's 5%
    quantile: measured 9.6e-4 off the whole's, bound 5e-3."""
    import sph_volume.plan.frame_budget as budget
    big = clustered_cloud(n=1_000_000, seed=5, iterations=0)
    radii = KERNEL.support * big.smoothing_length

    def work_and_scale():
        c = Candidate(camera, big.positions, radii, True)
        cam, z, r, each = c.in_view()
        return c.work(RES_Y), needed_depth_scale(cam, z, r, 1024), each

    (span, count), scale, each = work_and_scale()
    assert each == 4.0
    monkeypatch.setattr(budget, "ESTIMATE_SAMPLE", 1 << 22)
    (span_all, count_all), scale_all, each_all = work_and_scale()
    assert each_all == 1.0
    assert abs(span - span_all) <= 2e-3 * span_all, (span, span_all)
    assert abs(count - count_all) <= 2e-3 * count_all, (count, count_all)
    assert 0.3 < scale_all < 1.0 and abs(scale - scale_all) <= 5e-3 * scale_all, \
        (scale, scale_all)
