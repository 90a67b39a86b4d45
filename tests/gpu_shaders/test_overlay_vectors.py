"""Arrows and streamlines drawn with Blender's gpu module (gpu_shaders/overlay/vectors.py),
into an offscreen read back: 2D region pixels as a POST_PIXEL handler draws them, and world
points on the plane as a POST_VIEW handler does, with matrices that map the plane onto the
offscreen so both land on the same pixels."""
import numpy as np
import pytest

from tests.gpu_helpers import bpy  # noqa: F401  (the GPU context)

from mathutils import Matrix

from sph_volume_render.gpu_shaders.device.textures import draw_into_offscreen
from sph_volume_render.gpu_shaders.overlay.vectors import draw_lines, line_batch, line_vertices
from sph_volume_render.sph_volume.views.vectors import pixel_to_world

ROWS, COLS = 48, 64
SEGMENT = np.array([[6.3, 10.7], [55.2, 37.1]])
PLANE = ([0.5, -1.0, 2.0], [2.0, 0.0, 0.0], [0.0, 1.5, 0.0])


def ortho(x0, x1, y0, y1):
    """The projection taking [x0, x1] x [y0, y1] onto the whole offscreen (z kept)."""
    m = np.identity(4)
    m[0, 0], m[0, 3] = 2 / (x1 - x0), -(x1 + x0) / (x1 - x0)
    m[1, 1], m[1, 3] = 2 / (y1 - y0), -(y1 + y0) / (y1 - y0)
    m[2, 2], m[2, 3] = -0.1, 0.0
    return Matrix(m.tolist())


def draw(polylines, view, projection, width):
    """The lines drawn into a cleared offscreen; rows bottom-up: row j is pixel y in
    [j, j + 1]."""
    image, _ = draw_into_offscreen(COLS, ROWS, lambda: draw_lines(
        line_batch(polylines), (1.0, 0.5, 0.25, 1.0), width), view, projection)
    return image


def distance_to_segment(a, b):
    """Each pixel centre's distance to the segment, and where along it its foot lies (0 to 1
    from a to b, clipped)."""
    y, x = np.mgrid[0:ROWS, 0:COLS] + 0.5
    d = b - a
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / (d @ d), 0, 1)
    return np.hypot(x - a[0] - t * d[0], y - a[1] - t * d[1]), t


def check_ink(img, width):
    d, t = distance_to_segment(*SEGMENT)
    alpha = img[..., 3]
    ends = 1.5 / np.linalg.norm(SEGMENT[1] - SEGMENT[0])   # the GPU's line ends are square
    on = (d <= max(0.25, 0.5 * width - 0.5)) & (t > ends) & (t < 1 - ends)
    assert on.sum() > 20
    assert alpha[on].min() >= 0.5                # the line's own pixels, its width, are inked
    # and none past its edge's one-pixel ramp (measured: ink reaches w/2 + 0.5 - 0.007)
    assert alpha[d >= 0.5 * width + 0.75].max() == 0.0
    # its ink: width x length, to the ramp's rounding at the square ends (measured 0.8%
    # and 0.3%)
    assert alpha.sum() == pytest.approx(width * np.linalg.norm(SEGMENT[1] - SEGMENT[0]),
                                        rel=0.05)
    # blended over transparent: colour x alpha, read back in float32 (measured exact)
    assert np.allclose(img[on][:, :3] / alpha[on, None], [1.0, 0.5, 0.25], atol=1e-5)


@pytest.mark.parametrize("width", [1.0, 3.0])
def test_region_pixels_as_post_pixel(width):
    img = draw([SEGMENT], Matrix.Identity(4), ortho(0, COLS, 0, ROWS), width)
    check_ink(img, width)


def test_world_points_on_the_plane_as_post_view():
    origin, u, v = (np.array(a) for a in PLANE)
    world = pixel_to_world(SEGMENT, origin, u, v, (ROWS, COLS))
    # a view that moves the plane's corner to 0, then the plane's extent onto the offscreen
    view = Matrix.Translation((-origin).tolist())
    img = draw([world], view, ortho(0, 2.0, 0, 1.5), 2.0)
    check_ink(img, 2.0)
    flat = draw([SEGMENT], Matrix.Identity(4), ortho(0, COLS, 0, ROWS), 2.0)
    # the same pixels, to float32 rounding of the two transforms (measured 6.7e-6)
    assert np.abs(img[..., 3] - flat[..., 3]).max() <= 1e-4


def test_vertices_and_empty_batches():
    v = line_vertices([np.zeros((3, 2)), np.ones((1, 2)), np.arange(4.0).reshape(2, 2)])
    assert v.shape == (6, 2) and v.dtype == np.float32       # 2 + 0 + 1 segments
    assert line_batch([])[1] is None
    draw_lines([], (1, 1, 1))                                 # draws nothing, no error
    with pytest.raises(ValueError, match="2D .* or all 3D"):
        line_vertices([np.zeros((2, 2)), np.zeros((2, 3))])
