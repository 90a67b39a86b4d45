"""Pinhole camera and the fitting of its near/far planes to the particles in view.

View space follows Blender: the camera looks down its local -Z axis, +X right, +Y up.
"Depth" z below is the positive distance along the view axis (z = -z_view).
All maths is float64; only camera-relative coordinates are ever handed to float32.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Camera:
    position: np.ndarray           # (3,) world position of the eye
    rotation: np.ndarray           # (3, 3) camera-to-world; columns are right, up, backward
    fov_y: float                   # full vertical field of view, radians
    aspect: float                  # width / height of the image
    near: float = 0.1
    far: float = 100.0

    def __post_init__(self):
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))
        if not (0.0 < self.fov_y < np.pi):
            raise ValueError(f"fov_y must be in (0, pi), got {self.fov_y}")
        if not (0.0 < self.near < self.far):
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")

    @property
    def tan_y(self):
        return float(np.tan(0.5 * self.fov_y))

    @property
    def tan_x(self):
        return self.tan_y * self.aspect

    def to_view(self, points):
        """World points (N, 3) to view coordinates (x, y, depth) with depth > 0 in front."""
        v = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation
        v[:, 2] *= -1.0
        return v

    def to_world(self, view):
        v = np.array(view, dtype=np.float64, copy=True).reshape(-1, 3)
        v[:, 2] *= -1.0
        return v @ self.rotation.T + self.position

    def with_clip(self, near, far):
        return replace(self, near=float(near), far=float(far))

    @staticmethod
    def look_at(eye, target, up=(0.0, 0.0, 1.0), fov_y=np.radians(40.0), aspect=1.0,
                near=0.1, far=100.0):
        eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        if np.linalg.norm(right) < 1e-12:  # looking along "up": pick any perpendicular
            right = np.cross((1.0, 0.0, 0.0) if abs(back[0]) < 0.9 else (0.0, 1.0, 0.0), back)
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        return Camera(eye, np.column_stack([right, true_up, back]), float(fov_y), float(aspect),
                      near, far)


def in_frustum(camera, view, radius):
    """Mask of spheres (view-space centres, radii) that touch the infinite view pyramid."""
    x, y, z = view[:, 0], view[:, 1], view[:, 2]
    # distance to each side plane through the eye; the plane normals are unit vectors
    cx, cy = 1.0 / np.hypot(1.0, camera.tan_x), 1.0 / np.hypot(1.0, camera.tan_y)
    inside = z + radius > 0.0
    inside &= (x - z * camera.tan_x) * cx < radius
    inside &= (-x - z * camera.tan_x) * cx < radius
    inside &= (y - z * camera.tan_y) * cy < radius
    inside &= (-y - z * camera.tan_y) * cy < radius
    return inside


def fit_near_far(camera, positions, support_radius, min_near_ratio=1e-6):
    """Camera with near/far hugging the supports of the particles in view.

    The camera's own near/far (Blender's clip start/end) bound the fit: near = the smallest
    depth any visible support reaches, but no closer than camera.near nor than
    ``min_near_ratio`` x far (which keeps ln(f/n) finite when the eye sits inside the
    data); far = the largest depth any visible support reaches, at most camera.far.
    Returns (camera, mask of particles in view); unchanged when nothing is in view.
    """
    view = camera.to_view(positions)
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


def fov_y_from_lens(lens, sensor_width, sensor_height, sensor_fit, width, height):
    """Vertical field of view of a Blender camera (perspective, square pixels).

    sensor_fit 'AUTO' fits sensor_width to the larger image side, 'HORIZONTAL' to the
    width, 'VERTICAL' fits sensor_height to the height (as Blender does)."""
    aspect = float(width) / float(height)
    if sensor_fit == "VERTICAL":
        tan_y = sensor_height / (2.0 * lens)
    elif sensor_fit == "HORIZONTAL" or (sensor_fit == "AUTO" and width >= height):
        tan_y = sensor_width / (2.0 * lens) / aspect
    elif sensor_fit == "AUTO":
        tan_y = sensor_width / (2.0 * lens)
    else:
        raise ValueError(f"unknown sensor fit {sensor_fit!r}")
    return 2.0 * float(np.arctan(tan_y))
