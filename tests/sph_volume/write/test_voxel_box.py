"""The bake's world box (sph_volume/write/voxel_box.py): whole voxels on the world's lattice,
a clear refusal of absurd sizes, and the part of the data a camera needs."""
import numpy as np
import pytest

from sph_volume.errors import SPHVolumeError
from sph_volume.frustum.camera import Camera
from sph_volume.write.voxel_box import MAX_VOXELS, camera_view, default_voxel_size, voxel_box


def test_the_box_holds_the_asked_box_on_the_world_lattice():
    lo, hi = np.array([-0.33, 0.12, 1.01]), np.array([0.41, 0.5, 1.37])
    box = voxel_box(lo, hi, 0.05)
    assert np.all(box.lo <= lo) and np.all(box.hi >= hi)
    assert np.all(box.lo > lo - 0.05) and np.all(box.hi < hi + 0.05)     # the smallest
    # voxel (i, j, k) is centred at (first + (i, j, k)) x voxel: lattice points of the world
    assert np.allclose(box.centres(0)[0], box.first[0] * 0.05)
    assert np.allclose((box.lo + 0.025) / 0.05, np.round((box.lo + 0.025) / 0.05))


def test_an_absurd_voxel_size_is_refused_with_the_count():
    with pytest.raises(SPHVolumeError, match="voxels"):
        voxel_box([0, 0, 0], [1, 1, 1], 1.0 / (MAX_VOXELS ** (1 / 3) * 2))
    with pytest.raises(SPHVolumeError, match="positive"):
        voxel_box([0, 0, 0], [1, 1, 1], float("nan"))


def test_the_default_voxel_follows_the_pixel_but_caps_the_count():
    assert default_voxel_size([0, 0, 0], [1, 1, 1], 0.05) == 0.05
    assert default_voxel_size([0, 0, 0], [1, 1, 1], 1e-6, max_voxels=100 ** 3) == \
        pytest.approx(0.01)


def test_a_camera_that_sees_a_corner_bakes_that_corner():
    """A 10-unit block of particles, a camera 3 units from one corner looking at it: the box
    is the view's part of the data plus a quarter of the view's size each side, far smaller
    than the data; the pixel is the camera's at the nearest visible support (seen failing
    with the box the whole data and with the pixel at the far plane)."""
    rng = np.random.default_rng(1)
    positions = rng.uniform(0, 10, (20000, 3))
    radii = np.full(len(positions), 0.2)
    camera = Camera.look_at((-3.0, -3.0, 5.0), (1.0, 1.0, 5.0), fov_y=np.radians(30),
                            aspect=1.5, near=0.1, far=6.0)
    lo, hi, pixel = camera_view(camera, positions, radii, res_y=200)
    assert np.all(lo >= positions.min(0) - 0.2) and np.all(hi <= positions.max(0) + 0.2)
    assert np.prod(hi - lo) < 0.25 * 10 ** 3
    view = camera.to_view(positions)
    inside = (np.abs(view[:, 0]) < camera.tan_x * view[:, 2]) & \
        (np.abs(view[:, 1]) < camera.tan_y * view[:, 2]) & (view[:, 2] > 0.1) & \
        (view[:, 2] < 6.0)
    seen = positions[inside]
    assert np.all(seen >= lo - 1e-9) and np.all(seen <= hi + 1e-9)   # nothing seen is cut
    # the nearest support in view: at most that of the centres inside, and a support whose
    # centre is just outside the frame may reach in a few radii nearer
    nearest = (view[inside, 2] - 0.2).min()
    pixel_at = lambda depth: 2 * camera.tan_y * depth / 200   # noqa: E731
    assert pixel_at(nearest - 5 * 0.2) <= pixel <= pixel_at(nearest) * (1 + 1e-9)
    assert camera_view(camera, positions + 100.0, radii, 200) is None
