"""Framing a camera on particles (sph_volume/frustum/framing.py): every support inside the
frame, the data filling it, the clip range around the supports; judged with our own Camera
projection of sphere silhouettes (the Blender test judges with world_to_camera_view)."""
import numpy as np
import pytest

from sph_volume.frustum.camera import Camera, in_frustum
from sph_volume.frustum.framing import FRAME_MARGIN, frame_supports, inside_supports


def cloud(seed=3, n=4000):
    rng = np.random.default_rng(seed)
    positions = rng.normal(0.0, 2.0, (n, 3)) * [3.0, 1.0, 0.6] + [7.0, -6.0, 5.0]
    radii = rng.uniform(0.05, 0.6, n)
    return positions, radii


@pytest.mark.parametrize("target", [(0.0, 0.0, 0.0), (7.0, -6.0, 5.0), (30.0, 20.0, -4.0)])
@pytest.mark.parametrize("aspect", [16 / 9, 0.75])
def test_every_support_is_in_the_frame_and_the_frame_is_filled(target, aspect):
    """From Blender's default camera pose looking at ``target``: after framing, every
    support is inside the frustum (in_frustum, radius included) between the clip planes,
    and some support touches a side within the margin (the data fills the frame)."""
    positions, radii = cloud()
    start = Camera.look_at((7.36, -6.93, 4.96), target, fov_y=np.radians(30.0),
                           aspect=aspect)
    f = frame_supports(start.rotation, start.tan_x, start.tan_y, positions, radii)
    cam = Camera(f.eye, start.rotation, start.fov_y, aspect, f.clip_start, f.clip_end)
    view = cam.to_view(positions)
    assert in_frustum(cam, view, radii).all()
    assert np.all(view[:, 2] - radii > cam.near) and np.all(view[:, 2] + radii < cam.far)
    assert not inside_supports(cam.position, positions, radii)
    # how far each silhouette reaches towards the nearest side, in units of the half-width
    sec = np.sqrt(1 + np.array([cam.tan_x, cam.tan_y]) ** 2)
    reach = (np.abs(view[:, :2]) + radii[:, None] * sec) / (view[:, 2:3] *
                                                             np.array([cam.tan_x, cam.tan_y]))
    assert 1.0 / FRAME_MARGIN - 1e-6 <= reach.max() <= 1.0


def test_the_default_camera_inside_the_data_is_seen_as_inside():
    positions, radii = cloud()
    eye = positions[0] + 0.5 * radii[0]
    assert inside_supports(eye, positions, radii)
    assert not inside_supports(eye + 100.0, positions, radii)


def test_an_orthographic_window_spans_the_supports():
    positions, radii = cloud()
    start = Camera.look_at((0.0, -20.0, 5.0), (7.0, -6.0, 5.0), aspect=1.5,
                           ortho_height=1.0)
    f = frame_supports(start.rotation, 0, 0, positions, radii, ortho_aspect=1.5)
    cam = Camera(f.eye, start.rotation, 1.0, 1.5, f.clip_start, f.clip_end,
                 ortho_height=f.ortho_scale / 1.5)
    view = cam.to_view(positions)
    assert in_frustum(cam, view, radii).all()
    assert np.all(view[:, 2] - radii > cam.near)
    width = (view[:, 0] + radii).max() - (view[:, 0] - radii).min()
    assert width == pytest.approx(f.ortho_scale / FRAME_MARGIN, rel=1e-9)
