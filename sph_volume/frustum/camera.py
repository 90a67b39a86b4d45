"""The camera (pinhole or orthographic, with an off-centre window) and the fitting of its
near/far planes to the particles in view.

View space follows Blender: the camera looks down its local -Z axis, +X right, +Y up.
"Depth" z below is the positive distance along the view axis (z = -z_view).
All maths is float64; only camera-relative coordinates are ever handed to float32.

Image-plane coordinates: a view point (x, y, z) lies at (x, y) / g(z) on the image plane,
g(z) = z for a pinhole (tan units) and g(z) = 1 for an orthographic camera (world units).
The image is the window [shift_x - tan_x, shift_x + tan_x] x [shift_y - tan_y, shift_y +
tan_y] of that plane: ``tan_x``/``tan_y`` are its half sizes (tan of the half field of
view, or half the orthographic width/height), ``shift_x``/``shift_y`` its centre (Blender's
lens shift). The pixel ray through image-plane point a is x = a g(z): through the eye for
a pinhole, parallel to the view axis for an orthographic camera.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import SPHVolumeError


@dataclass(frozen=True)
class Camera:
    """A pinhole or orthographic camera with an off-centre window and near/far planes (see
    the module docstring); position and rotation are made float64 on construction."""

    position: np.ndarray           # (3,) world position of the eye
    rotation: np.ndarray           # (3, 3) camera-to-world; columns are right, up, backward
    fov_y: float                   # full vertical field of view, radians (pinhole only)
    aspect: float                  # width / height of the image
    near: float = 0.1
    far: float = 100.0
    ortho_height: float = 0.0      # > 0: orthographic, the window's full height (world units)
    shift_x: float = 0.0           # window centre on the image plane (tan or world units)
    shift_y: float = 0.0
    clip: tuple = None             # the camera's own (start, end) once near/far are fitted

    def __post_init__(self):
        object.__setattr__(self, "position",
                           np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "rotation",
                           np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))
        if not (self.ortho_height >= 0.0 and np.isfinite(self.ortho_height)):
            raise ValueError(f"ortho_height must be >= 0 (0: perspective), got {self.ortho_height}")
        if not self.is_ortho and not (0.0 < self.fov_y < np.pi):
            raise ValueError(f"fov_y must be in (0, pi), got {self.fov_y}")
        if not (0.0 < self.near < self.far):
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")

    @property
    def is_ortho(self):
        """True for an orthographic camera (ortho_height > 0)."""
        return self.ortho_height > 0.0

    @property
    def tan_y(self):
        """Half the window's height on the image plane (tan units, or world units if ortho)."""
        if self.is_ortho:
            return 0.5 * float(self.ortho_height)
        return float(np.tan(0.5 * self.fov_y))

    @property
    def tan_x(self):
        """Half the window's width on the image plane (tan_y x aspect)."""
        return self.tan_y * self.aspect

    @property
    def shift(self):
        """(shift_x, shift_y): the window's centre on the image plane, as an array."""
        return np.array([self.shift_x, self.shift_y], dtype=np.float64)

    def plane_scale(self, depth):
        """g(z): view-space size at depth z of one image-plane unit (z, or 1 if ortho)."""
        depth = np.asarray(depth, dtype=np.float64)
        return np.ones_like(depth) if self.is_ortho else depth

    def voxel_width(self, depth, res_y):
        """Width of a pixel's column at depth z for an image res_y pixels high."""
        return 2.0 * self.tan_y * self.plane_scale(depth) / float(res_y)

    def voxel_width_at(self, points, res_y):
        """voxel_width at each world point's depth (points behind the near plane: at it),
        before any grid is fitted (a voxel is as deep as it is wide)."""
        return self.voxel_width(np.maximum(self.to_view(points)[:, 2], self.near), res_y)

    def to_view(self, points):
        """World points (N, 3) to view coordinates (x, y, depth) with depth > 0 in front."""
        d = np.asarray(points, dtype=np.float64) - self.position
        return _times_3x3(d, self.rotation * np.array([1.0, 1.0, -1.0]))

    def to_world(self, view):
        """View coordinates (x, y, depth) to world points (N, 3): the inverse of to_view."""
        v = np.asarray(view, dtype=np.float64).reshape(-1, 3)
        return _times_3x3(v, (self.rotation * np.array([1.0, 1.0, -1.0])).T) + self.position

    def to_ndc(self, view):
        """View points (N, 3) to the window's (-1..1, -1..1) coordinates (x right, y up)."""
        view = np.asarray(view, dtype=np.float64)
        plane = view[:, :2] / self.plane_scale(view[:, 2])[:, None]
        return (plane - self.shift) / np.array([self.tan_x, self.tan_y])

    def with_clip(self, near, far):
        """Near/far fitted inside the camera's clip range (which ``clip`` remembers)."""
        clip = self.clip if self.clip is not None else (self.near, self.far)
        return replace(self, near=float(near), far=float(far), clip=clip)

    def moved(self, position, rotation, scale=1.0):
        """The same lens at another pose, in a frame whose lengths are ``scale`` x smaller."""
        s = float(scale)
        return replace(self, position=position, rotation=rotation, near=self.near / s,
                       far=self.far / s, ortho_height=self.ortho_height / s,
                       clip=None if self.clip is None else tuple(c / s for c in self.clip),
                       shift_x=self.shift_x / s if self.is_ortho else self.shift_x,
                       shift_y=self.shift_y / s if self.is_ortho else self.shift_y)

    @staticmethod
    def look_at(eye, target, up=(0.0, 0.0, 1.0), fov_y=np.radians(40.0), aspect=1.0,
                near=0.1, far=100.0, **lens):
        """``lens``: ortho_height, shift_x, shift_y (see the class)."""
        eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        if np.linalg.norm(right) < 1e-12:  # looking along "up": pick any perpendicular
            right = np.cross((1.0, 0.0, 0.0) if abs(back[0]) < 0.9 else (0.0, 1.0, 0.0), back)
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        return Camera(eye, np.column_stack([right, true_up, back]), float(fov_y), float(aspect),
                      near, far, **lens)


def side_planes(camera):
    """The window's four side planes in view space (x, y, depth): unit outward normals
    (4, 3) and offsets (4,), a point v being inside where n . v - offset <= 0.

    The side x = a g(z) (a a window edge) is the plane x - a p z - a (1 - p) = 0, p = 1 for
    a pinhole (a plane through the eye) and 0 for an orthographic camera (a box side)."""
    p = 0.0 if camera.is_ortho else 1.0
    rows = []
    for axis, half, centre in ((0, camera.tan_x, camera.shift_x),
                               (1, camera.tan_y, camera.shift_y)):
        for sign in (1.0, -1.0):
            a = centre + sign * half
            n = np.zeros(3)
            n[axis], n[2] = sign, -sign * a * p
            rows.append((n, sign * a * (1.0 - p)))
    normals = np.array([n for n, _ in rows])
    norm = np.linalg.norm(normals, axis=1)
    return normals / norm[:, None], np.array([o for _, o in rows]) / norm


def _times_3x3(points, matrix):
    """points (N, 3) @ matrix (3, 3), a column at a time: numpy's matmul with an inner size
    of 3 runs a generic loop several times slower on millions of points."""
    out = np.empty((points.shape[0], 3))
    for k in range(3):
        np.multiply(points[:, 0], matrix[0, k], out=out[:, k])
        out[:, k] += points[:, 1] * matrix[1, k]
        out[:, k] += points[:, 2] * matrix[2, k]
    return out


def in_frustum(camera, view, radius):
    """Mask of spheres (view-space centres, radii) that touch the window's infinite
    pyramid (pinhole) or box (orthographic) in front of the camera."""
    normals, offsets = side_planes(camera)
    inside = view[:, 2] + radius > 0.0
    for n, o in zip(normals, offsets):
        inside &= view @ n - o < radius
    return inside


def fit_near_far(camera, positions, support_radius, min_near_ratio=1e-6, view=None):
    """Camera with near/far hugging the supports of the particles in view.

    The camera's own near/far (Blender's clip start/end) bound the fit: near = the smallest
    depth any visible support reaches, but no closer than camera.near nor than
    ``min_near_ratio`` x far (which keeps ln(f/n) finite when the eye sits inside the
    data, pinhole only); far = the largest depth any visible support reaches, at most
    camera.far. So the volume is exactly the part of the data between the clip planes, a
    support straddling one included up to the plane. Returns (camera, mask of particles in
    view); unchanged when nothing is in view.
    ``view``: camera.to_view(positions), where the caller has it already.
    """
    if camera.is_ortho:   # linear slices: no ln(f/n) to keep finite
        min_near_ratio = 0.0
    view = camera.to_view(positions) if view is None else view
    r = np.broadcast_to(np.asarray(support_radius, dtype=np.float64), (view.shape[0],))
    visible = in_frustum(camera, view, r)
    visible &= (view[:, 2] - r < camera.far) & (view[:, 2] + r > camera.near)
    if not visible.any():
        return camera, visible
    depth, rv = view[visible, 2], r[visible]
    far = min(float(np.max(depth + rv)), camera.far)
    near = max(float(np.min(depth - rv)), camera.near, far * min_near_ratio)
    if near >= far:
        near = far * 0.5
    return camera.with_clip(near, far), visible


def blender_lens(cam_type, lens, ortho_scale, sensor_width, sensor_height, sensor_fit,
                 shift_x, shift_y, width, height, name="camera"):
    """Camera keywords (fov_y, aspect, ortho_height, shift_x, shift_y) of a Blender camera
    at a width x height image of square pixels, by Blender's rules (BKE_camera_params):

    sensor_fit picks the fitted side: 'HORIZONTAL' the width, 'VERTICAL' the height,
    'AUTO' the larger side. That side spans sensor / lens tan units (sensor_width, or
    sensor_height under 'VERTICAL') for a perspective camera, ortho_scale world units for
    an orthographic one, and the lens shift is in units of that same span."""
    if cam_type == "PANO":
        raise SPHVolumeError(f"camera '{name}' is panoramic; SPH Volume renders perspective "
                             "and orthographic cameras (with lens shift) only")
    if cam_type not in ("PERSP", "ORTHO"):
        raise SPHVolumeError(f"camera '{name}' has unknown type {cam_type!r}")
    if sensor_fit not in ("AUTO", "HORIZONTAL", "VERTICAL"):
        raise SPHVolumeError(f"camera '{name}' has unknown sensor fit {sensor_fit!r}")
    width, height = float(width), float(height)
    horizontal = sensor_fit == "HORIZONTAL" or (sensor_fit == "AUTO" and width >= height)
    if cam_type == "ORTHO":
        span = float(ortho_scale)
    else:
        span = (sensor_height if sensor_fit == "VERTICAL" else sensor_width) / float(lens)
    full_height = span * (height / width if horizontal else 1.0)
    lens_kw = dict(aspect=width / height, shift_x=float(shift_x) * span,
                   shift_y=float(shift_y) * span)
    if cam_type == "ORTHO":
        return dict(fov_y=0.0, ortho_height=full_height, **lens_kw)
    return dict(fov_y=2.0 * float(np.arctan(0.5 * full_height)), **lens_kw)
