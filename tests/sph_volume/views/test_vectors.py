"""Vector maps, arrows, streamlines and their rasteriser (sph_volume.views.vectors).

The references share no code with the module: a brute-force float64 SPH sum over every
particle at each point, with this file's own cubic spline, and for projections a
Gauss-Legendre column along the line (tests/sph_volume/views/test_maps.py's ref_column,
itself independent of sph_volume); bilinear interpolation and segment distances are
written here too. Measured numbers are those of bpy 5.3's numpy 2 and bpy 4.5's numpy 1.26
alike unless stated.
"""
import math

import numpy as np
import pytest

from sph_volume import Particles
from sph_volume.views import arrows, draw_segments, streamlines, vector_map
from sph_volume.views.vectors import (MAX_SPLITS, MAX_TURN, coverage, pixel_to_world,
                                      streamlines_from_map, vector_fields)
from tests.sph_volume.views.test_maps import ref_column
from tests.shared_data import shared_data


def w_cubic(q):
    q = np.asarray(q, float)
    return np.select([q < 1.0, q < 2.0],
                     [1.0 - 1.5 * q ** 2 + 0.75 * q ** 3, 0.25 * (2.0 - q) ** 3], 0.0) / np.pi


def ref_slice_vector(p, points, normalise=True):
    """sum_j w_j m_j/rho_j W(|r - r_j|, h_j) (over the same sum without w_j) at each point."""
    w = np.stack([p.fields["vx"], p.fields["vy"], p.fields["vz"]], 1)
    vol = p.mass / p.density
    out = []
    for r in points:
        q = np.linalg.norm(p.positions - r, axis=1) / p.smoothing_length
        kw = vol * w_cubic(q) / p.smoothing_length ** 3
        total = (kw[:, None] * w).sum(0)
        out.append(total / kw.sum() if normalise else total)
    return np.array(out)


def ref_projected_vector(p, points, normal):
    """sum_j w_j m_j F_j / sum_j m_j F_j along the line through each point (F_j: the
    column of W through particle j, by Gauss-Legendre)."""
    w = np.stack([p.fields["vx"], p.fields["vy"], p.fields["vz"]], 1)
    out = []
    for r in points:
        rel = p.positions - r
        b = np.linalg.norm(rel - np.outer(rel @ normal, normal), axis=1)
        mf = p.mass * ref_column("cubic_spline", b, p.smoothing_length)
        out.append((mf[:, None] * w).sum(0) / mf.sum())
    return np.array(out)


def random_particles(n=300, seed=3):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.5, 0.5, (n, 3))
    v = rng.normal(size=(n, 3))
    return Particles(pos, rng.uniform(0.1, 0.25, n), rng.uniform(0.5, 2.0, n) / n,
                     rng.uniform(0.5, 3.0, n), {"vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
                                                "temperature": rng.uniform(1, 2, n)})


def tilted_plane(seed=11, sides=(1.1, 0.8), offset=0.05):
    rng = np.random.default_rng(seed)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    u, v, n = R[:, 0] * sides[0], R[:, 1] * sides[1], R[:, 2]
    return offset * n - 0.5 * u - 0.5 * v, u, v


def world(origin, u, v, shape, px):
    rows, cols = shape
    return np.array([origin + x / cols * u + y / rows * v for x, y in px])


def in_plane(vectors, u, v):
    return np.stack([vectors @ (u / np.linalg.norm(u)), vectors @ (v / np.linalg.norm(v))], 1)


# -- arrows against the brute-force sum ---------------------------------------------------

#: float64 rounding of a 300-term sum and its ratio, relative to the largest vector: at
#: most ~N eps = 300 x 1.1e-16 (measured 1.1e-15, and 1.3e-15 unnormalised). Projections:
#: the column table's 1e-8 of F(0) per particle (maps.py), and the reference's quadrature;
#: measured 3.1e-10.
ROUNDING = 3e-14
COLUMN = 3e-9


@pytest.mark.parametrize("mode", ["slice", "projection"])
def test_arrows_match_the_sph_sum_at_their_bases(mode):
    p = random_particles()
    o, u, v = tilted_plane()
    shape = (40, 66)                     # du = 1.1/66, dv = 0.8/40: not square
    a = arrows(p, o, u, v, shape, mode=mode, spacing_px=7.0)
    assert a.grid == (5, 9) and a.base_px.shape == (45, 2)
    # the grid: centred, 7 px apart
    assert np.allclose(np.unique(a.base_px[:, 0]), (66 - 63) / 2 + 3.5 + 7 * np.arange(9))
    assert np.allclose(np.unique(a.base_px[:, 1]), (40 - 35) / 2 + 3.5 + 7 * np.arange(5))
    points = world(o, u, v, shape, a.base_px)
    if mode == "slice":
        ref = in_plane(ref_slice_vector(p, points), u, v)
        bound = ROUNDING
    else:
        ref = in_plane(ref_projected_vector(p, points, np.cross(u, v) / np.linalg.norm(
            np.cross(u, v))), u, v)
        bound = COLUMN
    peak = np.abs(ref).max()
    assert peak > 0.1
    assert np.abs(a.vector - ref).max() <= bound * peak
    # plane coordinates of the bases
    rel = points - o
    assert np.allclose(a.base_plane, in_plane(rel, u, v), atol=1e-14)
    # lengths: the longest is spacing_px, all in proportion to |w|
    speed = np.hypot(ref[:, 0], ref[:, 1])
    assert a.length_px.max() == pytest.approx(7.0, rel=1e-14)
    assert np.allclose(a.length_px, 7.0 * speed / speed.max(), rtol=0, atol=2 * bound * 7)
    # directions, in the plane: pixel steps back to world units along the unit axes
    du, dv = 1.1 / 66, 0.8 / 40
    d = (a.tip_px - a.base_px) * np.array([du, dv])
    angle = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(ref[:, 1], ref[:, 0])
    angle = np.abs((angle + np.pi) % (2 * np.pi) - np.pi)
    fast = speed > 0.01 * speed.max()
    # an error e in w turns it by at most about e / |w|
    assert np.all(angle[fast] <= 2 * bound * peak / speed[fast])
    assert np.allclose(np.hypot(*d.T) / du, a.length_px, rtol=1e-12)


def test_arrow_scale_is_kept_and_length_px_sets_the_longest():
    p = random_particles()
    o, u, v = tilted_plane()
    a = arrows(p, o, u, v, (32, 32), spacing_px=8, length_px=5.0)
    assert a.length_px.max() == pytest.approx(5.0, rel=1e-14)
    b = arrows(p, o, u, v, (32, 32), spacing_px=8, scale=2.0 * a.scale, length_px=1.0)
    assert b.scale == 2.0 * a.scale
    assert np.allclose(b.length_px, 2 * a.length_px, rtol=1e-14)
    heads = a.polylines()
    assert len(heads) == 2 * np.count_nonzero(a.length_px > 0)
    # a head's sides are 0.3 of the arrow and 25 degrees off the shaft, meeting at the tip
    shaft, head = heads[0], heads[len(heads) // 2]
    assert np.array_equal(head[1], shaft[1])
    back = shaft[0] - shaft[1]
    for side in (head[0], head[2]):
        s = side - head[1]
        assert np.linalg.norm(s) == pytest.approx(0.3 * np.linalg.norm(back), rel=1e-12)
        cos = s @ back / (np.linalg.norm(s) * np.linalg.norm(back))
        assert math.degrees(math.acos(min(cos, 1.0))) == pytest.approx(25.0, abs=1e-9)


def test_vector_map_unnormalised_slice_is_the_plain_sum():
    p = random_particles()
    o, u, v = tilted_plane()
    shape = (5, 7)
    ours = vector_map(p, o, u, v, shape, normalise=False)
    px = [(i + 0.5, j + 0.5) for j in range(5) for i in range(7)]
    ref = in_plane(ref_slice_vector(p, world(o, u, v, shape, px), normalise=False), u, v)
    peak = np.abs(ref).max()
    assert peak > 0.1
    assert np.abs(ours.reshape(2, -1).T - ref).max() <= ROUNDING * peak


# -- an analytic case: a linear field on a lattice ----------------------------------------

def lattice(n=24, hfact=1.2, layers=None):
    """A cubic lattice filling [-1/2, 1/2]^2 x [-L/2, L/2] (L = layers / n, default 1),
    rho = 1, v = (0.2 - y, x, 0.3) (a rotation and a drift), h = hfact dx."""
    g = (np.arange(n) + 0.5) / n - 0.5
    layers = n if layers is None else layers
    gz = (np.arange(layers) + 0.5 - 0.5 * layers) / n
    pos = np.stack([a.ravel() for a in np.meshgrid(g, g, gz, indexing="ij")], 1)
    dx = 1.0 / n
    ones = np.ones(len(pos))
    return Particles(pos, hfact * dx * ones, dx ** 3 * ones, ones,
                     {"vx": 0.2 - pos[:, 1], "vy": pos[:, 0], "vz": 0.3 * ones}), dx


#: The Shepard interpolant of a linear field g . r is g . r plus g . delta(r), delta the
#: kernel-weighted mean offset of the lattice points from r: periodic with the lattice and
#: 0 at its symmetry points, and independent of the field. With h = 1.2 dx (cubic spline)
#: the measured error away from the edges is 1.2e-3 and 1.8e-3 |g| dx (slices at z = 0.01
#: and z = 0.37 dx) and 1.3e-3 |g| dx (density-weighted projection).
LATTICE_BOUND = 1e-2


@pytest.mark.parametrize("mode,z", [("slice", 0.01), ("slice", 0.37 / 24),
                                    ("projection", 0.0)])
def test_linear_field_on_a_lattice(mode, z):
    p, dx = lattice()
    shape = (96, 96)
    w = vector_map(p, [-0.5, -0.5, z], [1, 0, 0], [0, 1, 0], shape, mode=mode)
    y, x = (np.mgrid[0:96, 0:96] + 0.5) / 96 - 0.5
    inner = (np.abs(x) < 0.3) & (np.abs(y) < 0.3)   # 2h = 2.4 dx = 0.1 from the edges
    err = max(np.abs(w[0] - (0.2 - y))[inner].max(), np.abs(w[1] - x)[inner].max())
    assert err <= LATTICE_BOUND * dx                  # |g| = 1
    assert err > 1e-5 * dx                            # not exact: the lattice shows


def test_unnormalised_projection_is_the_column_of_w():
    # normalise=False in projection is the column of w: for a lattice 12 layers (0.5) deep,
    # whose w does not depend on z, 0.5 w, to the lattice's ripple
    p, dx = lattice(layers=12)
    w = vector_map(p, [-0.5, -0.5, 0.0], [1, 0, 0], [0, 1, 0], (48, 48), mode="projection",
                   normalise=False)
    y, x = (np.mgrid[0:48, 0:48] + 0.5) / 48 - 0.5
    inner = (np.abs(x) < 0.3) & (np.abs(y) < 0.3)
    assert np.abs(w[1] - 0.5 * x)[inner].max() <= 3e-4        # measured 3.0e-5


# -- streamlines --------------------------------------------------------------------------

def bilinear(uv, x, y):
    """The test's own bilinear interpolation between pixel centres (held at the edges)."""
    rows, cols = uv.shape[1:]
    fx = np.clip(np.asarray(x) - 0.5, 0, cols - 1)
    fy = np.clip(np.asarray(y) - 0.5, 0, rows - 1)
    i = np.minimum(np.floor(fx).astype(int), cols - 2)
    j = np.minimum(np.floor(fy).astype(int), rows - 2)
    t, s = fx - i, fy - j
    return ((1 - s) * (1 - t) * uv[:, j, i] + (1 - s) * t * uv[:, j, i + 1]
            + s * (1 - t) * uv[:, j + 1, i] + s * t * uv[:, j + 1, i + 1])


def segment_angles(line, uv):
    """Each segment's angle to the bilinear field at its midpoint."""
    a, b = line[:-1], line[1:]
    mid = 0.5 * (a + b)
    f = bilinear(uv, mid[:, 0], mid[:, 1])
    d = (b - a).T
    return np.abs(np.arctan2(d[0] * f[1] - d[1] * f[0], d[0] * f[0] + d[1] * f[1]))


def wavy(rows=120, cols=150):
    y, x = np.mgrid[0:rows, 0:cols] + 0.5
    return np.stack([np.sin(y / 17) + 0.3, np.cos(x / 13)])


def rotation(rows=100, cols=100, centre=(47.3, 52.1)):
    y, x = np.mgrid[0:rows, 0:cols] + 0.5
    return np.stack([-(y - centre[1]), x - centre[0]])


#: Angle between a segment and the field at its midpoint. On a linear field (which bilinear
#: interpolation keeps exactly, a step away from the held edges) a chord of a circle of
#: radius r points along the field at its midpoint, and what is left is RK4's error: measured
#: up to 1.4e-4 (h / r)^4 (h the step, 0.5 px; halved where the line turns fast).
#: On other maps the bilinear interpolant's kinks at cell edges bend the curve within a
#: step, which is halved wherever its stages' directions spread more than MAX_TURN (0.05 rad):
#: the chord then lies within about 2 MAX_TURN of the field at its midpoint; measured 3.4e-3
#: rad (the wavy map) and 1.0e-2 (random particles' map, near its zeros); the bound MAX_TURN.
TANGENT_RK4 = 1e-3
TANGENT_WAVY = MAX_TURN


def test_streamlines_follow_a_rotation():
    uv = rotation()
    lines = streamlines_from_map(uv, 6.0, step_px=0.5)
    assert len(lines) > 5
    for line in lines:
        r = np.hypot(line[:, 0] - 47.3, line[:, 1] - 52.1)
        inside = (line.min(1) > 1.0) & (line[:, 0] < 99.0) & (line[:, 1] < 99.0)
        both = inside[:-1] & inside[1:]     # a step from the held edges
        angles = segment_angles(line, uv)[both]
        assert angles.max(initial=0.0) <= TANGENT_RK4 * (0.5 / r.min()) ** 4
        # circles about the centre: the radius stays put along each line
        if inside.any():
            assert np.ptp(r[inside]) <= 2e-7 * r.max()       # measured 1.6e-8


def test_streamlines_follow_the_map_and_keep_their_distance():
    uv = wavy(80, 100)
    d_sep, ratio, step = 7.0, 0.5, 0.5
    lines = streamlines_from_map(uv, d_sep, ratio, step)
    assert len(lines) > 20
    assert max(segment_angles(line, uv).max() for line in lines) <= TANGENT_WAVY
    steps = np.concatenate([np.hypot(*np.diff(line, axis=0).T) for line in lines])
    # unit speed, segments of one step or of a step halved up to MAX_SPLITS times where the
    # field turns: chords of arcs turning by at most MAX_TURN, so at least 0.9998 of them
    assert steps.max() <= step * (1 + 1e-12)
    assert steps.min() >= step / 2 ** MAX_SPLITS * (1 - 1e-3)
    d_test = ratio * d_sep
    points = np.concatenate(lines)
    owner = np.concatenate([np.full(len(line), k) for k, line in enumerate(lines)])
    # vertices of different lines: at least d_test apart (each was checked when added);
    # the lines between them: at least d_test less a step
    assert cross_line_distance(points, owner) >= d_test
    assert cross_line_distance(points, owner, lines) >= d_test - step
    # one line does not come back within d_test of itself more than 3 d_test along it
    for line in lines:
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
        d = np.hypot(*(line[:, None, :] - line[None, :, :]).transpose(2, 0, 1))
        far = np.abs(arc[:, None] - arc[None, :]) >= 3 * d_test + step
        assert d[far].min(initial=np.inf) >= d_test
    # evenly spaced: every point of the seed grid (d_sep apart) is within d_sep of a line
    gx, gy = np.meshgrid(np.arange(0.5 * d_sep, 100, d_sep), np.arange(0.5 * d_sep, 80, d_sep))
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    nearest = np.sqrt(((grid[:, None, :] - points[None, :, :]) ** 2).sum(-1)).min(1)
    assert nearest.max() <= d_sep


def test_streamlines_reach_regions_their_side_seeds_cannot():
    # a band 20 px wide where the field is 0 (no line crosses it, and side seeds d_sep from
    # a line do not jump it): the grid's seeds start lines beyond it
    uv = wavy(60, 100)
    uv[:, :, 40:60] = 0.0
    d_sep = 6.0
    lines = streamlines_from_map(uv, d_sep)
    points = np.concatenate(lines)
    assert not np.any((points[:, 0] > 40.5) & (points[:, 0] < 59.5))
    gx, gy = np.meshgrid(np.arange(0.5 * d_sep, 100, d_sep), np.arange(0.5 * d_sep, 60, d_sep))
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    grid = grid[(grid[:, 0] < 39.5) | (grid[:, 0] > 60.5)]     # where the field is not 0
    nearest = np.sqrt(((grid[:, None, :] - points[None, :, :]) ** 2).sum(-1)).min(1)
    assert nearest.max() <= d_sep


def cross_line_distance(points, owner, lines=None):
    """The least distance from a vertex to a vertex (or, given ``lines``, to a segment) of
    another line: the polylines' least distance, since it is reached at a vertex of one."""
    if lines is None:
        a = b = points
        seg_owner = owner
    else:
        a = np.concatenate([line[:-1] for line in lines])
        b = np.concatenate([line[1:] for line in lines])
        seg_owner = np.concatenate([np.full(len(line) - 1, k) for k, line in enumerate(lines)])
    d = b - a
    dd = np.maximum((d * d).sum(1), 1e-300)
    best = np.inf
    for s in range(0, len(points), 256):
        p, own = points[s:s + 256, None, :], owner[s:s + 256, None]
        t = np.clip(((p - a) * d).sum(-1) / dd, 0, 1)
        dist = np.sqrt((((p - a) - t[..., None] * d) ** 2).sum(-1))
        best = min(best, float(np.where(own != seg_owner, dist, np.inf).min()))
    return best


def test_streamlines_of_particles_are_those_of_their_map():
    p = random_particles()
    o, u, v = tilted_plane()
    shape = (40, 66)
    lines = streamlines(p, o, u, v, shape, separation_px=5.0)
    uv = vector_map(p, o, u, v, shape)
    du, dv = 1.1 / 66, 0.8 / 40
    assert [len(a) for a in lines] == [len(a) for a in streamlines_from_map(
        uv, 5.0, aspect=du / dv)]
    # tangent, in pixel coordinates, to (w_u, w_v du/dv)
    scaled = np.stack([uv[0], uv[1] * du / dv])
    assert max(segment_angles(line, scaled).max() for line in lines) <= TANGENT_WAVY


def test_zero_field_has_no_streamlines_and_no_arrow_lengths():
    assert streamlines_from_map(np.zeros((2, 10, 12))) == []


# -- drawing ------------------------------------------------------------------------------

def segment_distance(px, py, a, b):
    d = b - a
    t = np.clip(((px - a[0]) * d[0] + (py - a[1]) * d[1]) / (d @ d), 0, 1)
    return np.hypot(px - a[0] - t * d[0], py - a[1] - t * d[1])


@pytest.mark.parametrize("width", [1.0, 2.5])
def test_draw_segments_inks_the_segment_and_nothing_far(width):
    a, b = np.array([10.3, 20.7]), np.array([50.2, 35.1])
    img = np.zeros((48, 64, 4))
    img[..., :3] = (0.2, 0.4, 0.6)
    img[..., 3] = 1.0
    before = img.copy()
    draw_segments(img, [np.stack([a, b])], (1.0, 0.0, 0.0), width=width)
    y, x = np.mgrid[0:48, 0:64] + 0.5
    d = segment_distance(x, y, a, b)
    core = d <= 0.5 * width - 0.5          # fully covered (none for width 1)
    near = d <= 0.5                         # at least half covered
    far = d >= 0.5 * width + 0.5
    assert core.sum() > 35 or width == 1.0
    assert np.array_equal(img[core], np.broadcast_to([1.0, 0.0, 0.0, 1.0], img[core].shape))
    assert near.sum() > 35 and img[near][:, 0].min() >= 0.2 + 0.8 * 0.5
    assert np.array_equal(img[far], before[far])
    # ink: the red gained is the line's area, width x length plus its round caps
    ink = (img[..., 0] - 0.2) / 0.8
    area = width * np.linalg.norm(b - a) + math.pi * width ** 2 / 4
    assert ink.sum() == pytest.approx(area, rel=0.03)   # measured 0.8% and 0.35%


def test_draw_segments_alpha_and_thin_lines():
    line = [np.array([[2.0, 5.5], [30.0, 5.5]])]           # along the centres of row 5
    cov = coverage((12, 32), line, width=0.5)
    assert cov[5, 3:30].min() == 0.5 and cov[5, 3:30].max() == 0.5
    assert cov[4].max() == 0.0 and cov[6].max() == 0.0       # thin: one pixel row
    img = np.zeros((12, 32, 4))
    draw_segments(img, line, (0.0, 1.0, 0.0, 0.5), width=1.0)   # over transparent
    assert np.allclose(img[5, 10], [0, 1, 0, 0.5])            # straight colour kept
    img = np.zeros((12, 32, 4))
    img[..., 2:] = 1.0                                         # opaque blue, premultiplied
    draw_segments(img, line, (0.0, 1.0, 0.0, 0.5), premultiplied=True)
    assert np.allclose(img[5, 10], [0, 0.5, 0.5, 1.0])
    # a line along the boundary between rows shares its ink between them
    cov = coverage((12, 32), [np.array([[2.0, 5.0], [30.0, 5.0]])], width=1.0)
    assert np.allclose(cov[4, 5:28], 0.5) and np.allclose(cov[5, 5:28], 0.5)


def test_pixel_to_world_is_the_pixel_convention():
    o, u, v = tilted_plane()
    pts = np.array([[0.5, 0.5], [65.5, 39.5], [33.0, 20.0]])
    assert np.allclose(pixel_to_world(pts, o, u, v, (40, 66)), world(o, u, v, (40, 66), pts),
                       atol=1e-15)


# -- arguments ----------------------------------------------------------------------------

def test_missing_vector_is_named():
    p = random_particles()
    q = Particles(p.positions, p.smoothing_length, p.mass, p.density,
                  {"temperature": p.fields["temperature"]})
    with pytest.raises(ValueError, match=r"field 'velocity' is not a vector.*available: none"):
        vector_map(q, *tilted_plane(), (4, 4))
    with pytest.raises(ValueError, match=r"field 'B'.*velocity \(vx vy vz\)"):
        vector_map(p, *tilted_plane(), (4, 4), field="B")
    with pytest.raises(ValueError, match=r"field .*no field 'Bz'"):
        vector_map(p, *tilted_plane(), (4, 4), field=("vx", "vy", "Bz"))
    assert vector_fields(p) == {"velocity": ("vx", "vy", "vz")}


@pytest.mark.parametrize("call,match", [
    (lambda p, pl: vector_map(p, *pl, mode="column"), "mode"),
    (lambda p, pl: vector_map(p, *pl, exact=True), "exact"),
    (lambda p, pl: vector_map(p, pl[0], pl[1], pl[1], pl[3]), "orthogonal"),
    (lambda p, pl: arrows(p, *pl, spacing_px=0), "spacing_px"),
    (lambda p, pl: arrows(p, *pl, spacing_px=9), "spacing_px"),
    (lambda p, pl: arrows(p, *pl, spacing_px=2, scale=-1.0), "scale"),
    (lambda p, pl: arrows(p, *pl, spacing_px=2, scale="big"), "scale"),
    (lambda p, pl: arrows(p, *pl, spacing_px=2, length_px=float("nan")), "length_px"),
    (lambda p, pl: streamlines(p, *pl, separation_px=-1), "separation_px"),
    (lambda p, pl: streamlines(p, *pl, test_ratio=1.5), "test_ratio"),
    (lambda p, pl: streamlines_from_map(np.zeros((3, 4, 4))), "uv"),
    (lambda p, pl: draw_segments(np.zeros((4, 4, 3)), [], (1, 1, 1)), "rgba"),
    (lambda p, pl: draw_segments(np.zeros((4, 4, 4)), [np.zeros((2, 3))], (1, 1, 1)),
     r"polylines\[0\]"),
    (lambda p, pl: draw_segments(np.zeros((4, 4, 4)), [], (1, 1)), "colour"),
    (lambda p, pl: draw_segments(np.zeros((4, 4, 4)), [], (1, 1, 1), width=0), "width"),
])
def test_errors_name_the_argument(call, match):
    o, u, v = tilted_plane()
    with pytest.raises(ValueError, match=match):
        call(random_particles(20), (o, u, v, (8, 8)))


# -- the shared Phantom file --------------------------------------------------------------

def test_phantom_velocities_are_zero_so_are_its_arrows():
    from sph_volume.io import read
    p = read(shared_data("phantom/adiabatic_00000.h5"))
    assert vector_fields(p)["velocity"] == ("vx", "vy", "vz")
    plane = ([-0.4, -0.16, 0.013], [0.7, 0, 0], [0, 0.32, 0], (32, 70))
    assert not np.any(vector_map(p, *plane))      # the file is t = 0 of a shock tube
    a = arrows(p, *plane, spacing_px=8)
    assert a.scale == 0.0 and not np.any(a.length_px) and a.polylines() == []
    assert streamlines(p, *plane) == []


# -- against sarracen, on the Phantom file's particles --------------------------------------

def phantom_with_a_vector():
    """The file's particles with a vector w made of its own fields and positions (its
    velocities are all 0): w = (u sin(2 pi x / 0.35), alpha + cos(2 pi y / 0.16), u); and
    sarracen's data frame of the same arrays."""
    from tests.sph_volume.views.test_against_sarracen import sarracen_module
    sarracen = sarracen_module()
    import pandas as pd
    from sarracen.kernels import CubicSplineKernel
    from sph_volume.io import read
    p = read(shared_data("phantom/adiabatic_00000.h5"))
    x, y, z = p.positions.T
    u, alpha = p.scalar("u"), p.scalar("alpha")
    w = {"wx": u * np.sin(2 * np.pi * x / 0.35), "wy": alpha + np.cos(2 * np.pi * y / 0.16),
         "wz": u}
    q = Particles(p.positions, p.smoothing_length, p.mass, p.density, w)
    sdf = sarracen.SarracenDataFrame(
        pd.DataFrame({"x": x, "y": y, "z": z, "h": p.smoothing_length, "m": p.mass,
                      "rho": p.density, **w}), params={"hfact": float(p.attributes["hfact"])})
    sdf.kernel = CubicSplineKernel()
    sdf.backend = "cpu"
    return q, sdf


#: max |ours - sarracen| / max |sarracen| (sarracen 1.4.1 / numpy 2 and 1.3.1 / numpy 1.26):
#: slices are the same float64 sum (measured 6.8e-16); projections differ by sarracen's
#: column kernel, a 1000-point trapezoid table (measured 3.7e-7)
SARRACEN_SLICE = 1e-14
SARRACEN_PROJECTION = 3e-6


@pytest.mark.parametrize("mode", ["slice", "projection"])
def test_arrows_agree_with_sarracen(mode):
    from sarracen.interpolate import interpolate_3d_cross_vec, interpolate_3d_vec
    q, sdf = phantom_with_a_vector()
    xlim, ylim, z = (-0.4, 0.3), (-0.16, 0.16), 0.013
    shape = (64, 140)
    du, dv = 0.7 / 140, 0.32 / 64
    a = arrows(q, [xlim[0], ylim[0], z], [0.7, 0, 0], [0, 0.32, 0], shape, field="w",
               mode=mode, spacing_px=6)
    ny, nx = a.grid
    # sarracen's grid whose pixel centres are the arrows' bases
    x0, y0 = a.base_px[0] - 3.0
    theirs = dict(x_pixels=nx, y_pixels=ny, xlim=(xlim[0] + x0 * du, xlim[0] + (x0 + 6 * nx) * du),
                  ylim=(ylim[0] + y0 * dv, ylim[0] + (y0 + 6 * ny) * dv))
    if mode == "slice":
        gx, gy = interpolate_3d_cross_vec(sdf, "wx", "wy", "wz", z_slice=z, normalize=True,
                                          **theirs)
        bound = SARRACEN_SLICE
    else:
        gx, gy = interpolate_3d_vec(sdf, "wx", "wy", "wz", normalize=True, dens_weight=True,
                                    **theirs)
        bound = SARRACEN_PROJECTION
    ref = np.stack([gx.ravel(), gy.ravel()], 1)
    assert np.count_nonzero(np.hypot(*ref.T)) > 0.9 * len(ref)
    assert np.abs(a.vector - ref).max() <= bound * np.abs(ref).max()
