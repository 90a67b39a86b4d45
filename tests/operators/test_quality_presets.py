"""The panel's Quality presets (operators/quality.py): each sets every knob that trades speed
for accuracy, the panel shows which one the knobs are, and the Exact preset's frame is
closer to the continuous reference than the default's."""
import numpy as np
import pytest

from tests import panel_layout
from tests.blender_scene import CLOUD_PARTICLES, add_camera, bpy, empty_scene, set_resolution

from sph_volume_render.operators.api import camera_from_scene, render_dataset, render_settings
from sph_volume_render.operators.quality import current_preset
from sph_volume_render.sph_volume.datasets import Dataset
from sph_volume_render.sph_volume.demo import clustered_cloud
from sph_volume_render.sph_volume.reference.continuous import continuous_datasets
from sph_volume_render.sph_volume.settings import (QUALITY_KNOBS, QUALITY_PRESETS,
                                                  quality_knobs)

W, H = 48, 36


def imported(cloud_file):
    scene = empty_scene()
    assert bpy.ops.sph_volume.import_file(filepath=str(cloud_file)) == {"FINISHED"}
    obj = [o for o in scene.objects if o.sph_volume.is_dataset][0]
    bpy.context.view_layer.objects.active = obj
    return scene, obj


def knobs_of(settings):
    return {k: getattr(settings, k) for k in QUALITY_KNOBS}


@pytest.mark.parametrize("preset", list(QUALITY_PRESETS))
def test_a_preset_sets_every_knob_the_render_reads(registered, cloud_file, preset):
    """Knobs of the user's own first (so a knob the preset forgot would keep its value):
    after the preset, the RenderSettings the render builds from the panel have the preset's
    value of every knob (the pair budget through its millions), and the panel shows it."""
    scene, obj = imported(cloud_file)
    s = obj.sph_volume
    s.grid_scale, s.depth_scale, s.lod_threshold, s.pair_budget_millions = 0.5, 2.0, 3.0, 7.0
    s.occlusion_transmittance, s.terminate_transmittance = 0.2, 0.1
    s.footprint, s.min_footprint_voxels, s.preintegrate = "point", 1.5, False
    assert current_preset(obj) is None
    assert bpy.ops.sph_volume.quality_preset(preset=preset) == {"FINISHED"}
    particles = clustered_cloud(n=CLOUD_PARTICLES, seed=9)
    got, want = knobs_of(render_settings(obj, particles)), quality_knobs(preset)
    for knob, value in want.items():
        if isinstance(value, (str, bool)):
            assert got[knob] == value, knob
        else:   # (the panel keeps floats in float32)
            assert got[knob] == pytest.approx(value, rel=1e-6, abs=0.0), knob
    assert current_preset(obj) == preset
    s.grid_scale = 0.75   # one knob of the user's own: no preset any more
    assert current_preset(obj) is None


def test_the_exact_preset_draws_the_continuous_references_picture(registered, cloud_file):
    """The shared cloud seen far (2000 particles, clumps under a pixel) at 48x36: each
    preset's frame against the continuous reference (the exact field along pixel-centre
    rays) of the same transfer function. Measured (llvmpipe): default 3.1e-3 / 1.3e-1 RMS /
    max of the peak (the sub-pixel particles' pixel-area picture), Exact 2.0e-6 / 4.7e-5
    (bounds 2e-5 / 5e-4). The frame is under the pair budget, so Thin Slices is the same
    frame as Exact."""
    scene, obj = imported(cloud_file)
    set_resolution(scene, W, H)
    add_camera(scene, (0.5, -9.0, 1.5), (0.0, 0.0, 0.0))
    particles = clustered_cloud(n=CLOUD_PARTICLES, seed=9)
    errors, images = {}, {}
    for preset in QUALITY_PRESETS:
        bpy.ops.sph_volume.quality_preset(preset=preset)
        result, _ = render_dataset(scene, obj)
        if preset == "default":
            assert result.stats["pairs"] < obj.sph_volume.pair_budget_millions * 1e6
            layer = Dataset(particles, render_settings(obj, particles), name=obj.name)
            ref, _, conv = continuous_datasets([layer], camera_from_scene(scene, W, H), W, H,
                                               tol=2e-5)
            assert conv.converged, conv.summary()
            ref = ref.rgba[..., :3]
            peak = ref.max()
        images[preset] = result.image.rgba
        diff = np.abs(images[preset][..., :3] - ref) / peak
        errors[preset] = (float(np.sqrt(np.mean(diff ** 2))), float(diff.max()))
    assert errors["exact"][0] < 2e-5 and errors["exact"][1] < 5e-4, errors
    assert errors["default"][0] > 10 * errors["exact"][0], errors
    assert np.array_equal(images["thin_slices"], images["exact"])


def test_the_panel_shows_the_preset_the_knobs_are(registered, cloud_file):
    """The dataset panel's Quality buttons: one per preset, each setting its preset, and
    only the one the knobs now match pressed (none after a knob of the user's own)."""
    from sph_volume_render.operators.panels import SPHVOLUME_PT_dataset
    scene, obj = imported(cloud_file)

    def pressed():
        buttons = panel_layout.draw(SPHVOLUME_PT_dataset, object=obj, scene=scene).all_buttons()
        presets = [(b[3].preset, b[1], b[2]) for b in buttons
                   if b[0] == "sph_volume.quality_preset"]
        assert [(p, label) for p, label, _ in presets] == \
            [(name, QUALITY_PRESETS[name][0]) for name in QUALITY_PRESETS]
        return [p for p, _, down in presets if down]

    assert pressed() == ["default"]
    bpy.ops.sph_volume.quality_preset(preset="exact")
    assert pressed() == ["exact"]
    obj.sph_volume.lod_threshold = 0.5
    assert pressed() == []
