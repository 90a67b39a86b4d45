"""Early ray termination is a dataset setting like the others: panel, properties, script API."""
import numpy as np
import pytest

from tests import panel_layout
from tests.blender_scene import add_camera, bpy, empty_scene, set_resolution
from tests.gpu_helpers import assert_same_in_float32, image_roundings

from sph_volume_render.operators.api import render_dataset, render_settings
from sph_volume_render.operators.datasets import dataset_particles
from sph_volume_render.operators.panels import SPHVOLUME_PT_dataset
from sph_volume_render.sph_volume.settings import RenderSettings


def imported(cloud_file):
    scene = empty_scene()
    bpy.ops.sph_volume.import_file(filepath=str(cloud_file))
    return scene, scene.objects[0]


def test_a_script_can_turn_ray_termination_off(registered, cloud_file):
    scene, obj = imported(cloud_file)
    particles = dataset_particles(obj)
    s = obj.sph_volume
    # the property's default is the renderer's (float32 in Blender)
    assert s.terminate_transmittance == pytest.approx(RenderSettings.terminate_transmittance,
                                                      rel=1e-6)
    s.terminate_transmittance = 0.0
    assert render_settings(obj, particles).terminate_transmittance == 0.0
    s.terminate_transmittance = 0.25
    assert render_settings(obj, particles).terminate_transmittance == pytest.approx(0.25)


def test_the_panel_draws_it(registered, cloud_file):
    scene, obj = imported(cloud_file)
    drawn = panel_layout.draw(SPHVOLUME_PT_dataset, object=obj, scene=scene).all_props()
    assert "terminate_transmittance" in drawn and "occlusion_transmittance" in drawn


def test_the_setting_reaches_the_render(registered, cloud_file):
    # off, no ray stops; at 0.5 a ray stops once less than half the light gets through, so
    # the images differ where the exact image is more than half opaque and nowhere else
    # (but for float32 rounding: TERMINATE_TRANSMITTANCE is compiled into the shader, so the
    # two are different shader variants, which a GPU's compiler may round apart)
    scene, obj = imported(cloud_file)
    set_resolution(scene, 16, 12)
    add_camera(scene, (0.5, -5.0, 1.0), (0.0, 0.0, 0.0))
    obj.sph_volume.lod_threshold = 0.0
    obj.sph_volume.unit_length = 0.02            # opaque enough for rays to stop
    obj.sph_volume.terminate_transmittance = 0.0
    res = render_dataset(scene, obj)[0]
    exact = res.image.rgba
    obj.sph_volume.terminate_transmittance = 0.5
    stopped = render_dataset(scene, obj)[0].image.rgba
    opaque = exact[..., 3] > 0.5 + 1e-3
    assert opaque.sum() >= 5, exact[..., 3].max()
    assert np.abs(stopped - exact)[opaque].max() > 1e-4
    # rays that never stop composite the same res_z slices in both variants: image_roundings
    # (8 per slice) of the peak of those pixels (their running values never exceed it)
    light = exact[..., 3] < 0.4
    assert_same_in_float32(stopped[light], exact[light], image_roundings(res.grid),
                           what="pixels that never stop")
