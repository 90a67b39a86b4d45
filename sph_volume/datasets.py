"""Several datasets in one frame: what each one brings, and how it reaches the common space.

A frame is rendered from one camera in one space (the *common* space: Blender's world, or
the file's own space when there is a single dataset). A dataset whose particles live in
another frame of reference carries ``to_world`` = (rotation R, uniform scale s, shift t),
x_common = s R x + t. Its level of detail is chosen in its own space (the camera mapped
there, so a cached hierarchy is reused as it is), then only the selected particles are
moved: positions and h scale by s, the volume m / rho by s^3 (m scaled, rho kept) so the
field A(r) = sum A_j V_j W(r, h_j) is unchanged, and the transfer function's opacity length
scales by s. The field values travel under a private name (mass, density and h are
rewritten by the move, the rendered field must not be).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from .errors import SPHVolumeError

#: Datasets one frame can mix (the ray caster keeps two column sums per render target).
MAX_DATASETS = 4
#: Name under which a moved dataset carries its rendered field.
MOVED_FIELD = "__layer_field__"
#: Stop depths at or beyond this mean "no surface" (Blender's Z pass holds 1e10 there).
NO_SURFACE = 1e9


@dataclass
class Dataset:
    """One dataset of a frame: its particles, its settings (field, transfer function,
    mode, kernel, ...), an optional prebuilt LOD hierarchy of ``particles`` and a name."""

    particles: object
    settings: object = None                 # RenderSettings; None = defaults
    hierarchy: object = None
    name: str = ""
    to_world: Optional[tuple] = None        # (R, s, t) or None: already in the common space


def camera_in_dataset(camera, to_world):
    """The common-space camera seen from a dataset's own space: x = R^T (x_c - t) / s.
    Its view coordinates are the common ones divided by s (same angles, depths / s)."""
    if to_world is None:
        return camera
    rot, scale, shift = to_world
    return camera.moved(rot.T @ (camera.position - shift) / scale, rot.T @ camera.rotation,
                        scale)


def moved(particles, field, to_world):
    """``particles`` carried into the common space (see the module notes)."""
    if to_world is None:
        return particles
    from .particles import Particles
    rot, scale, shift = to_world
    return Particles(particles.positions @ (scale * rot).T + shift,
                     particles.smoothing_length * scale, particles.mass * scale ** 3,
                     particles.density, {MOVED_FIELD: particles.scalar(field)},
                     source=particles.source, attributes=particles.attributes)


def moved_settings(settings, tf, to_world):
    """(settings, transfer function) for a moved dataset: the field under its private name,
    the opacity length in common-space units."""
    if to_world is None:
        return settings, tf
    scale = to_world[1]
    tf = replace(tf, unit_length=tf.unit_length * scale)
    return replace(settings, field=MOVED_FIELD, transfer=tf), tf


def check_datasets(layers):
    """Raise SPHVolumeError unless a frame has 1 to MAX_DATASETS layers and, when it has
    more than one, every layer is in "dvr" mode (iso and hybrid render one dataset)."""
    if not 1 <= len(layers) <= MAX_DATASETS:
        raise SPHVolumeError(f"a frame mixes 1 to {MAX_DATASETS} datasets, got {len(layers)}")
    if len(layers) > 1 and any(getattr(l.settings, "mode", "dvr") != "dvr" for l in layers):
        names = [l.name or str(i) for i, l in enumerate(layers)
                 if getattr(l.settings, "mode", "dvr") != "dvr"]
        raise SPHVolumeError(f"iso and hybrid modes render one dataset at a time; "
                             f"{', '.join(names)} set one beside other datasets")


def stop_depths(stop_depth, width, height):
    """A (height, width) top-down stop-depth array checked and made float64, with every
    "no surface" value (>= NO_SURFACE or +inf) as +inf; None stays None."""
    if stop_depth is None:
        return None
    z = np.asarray(stop_depth, dtype=np.float64)
    if z.shape != (int(height), int(width)):
        raise SPHVolumeError(f"stop_depth must have shape ({height}, {width}) (rows, columns), "
                             f"got {z.shape}")
    if np.isnan(z).any() or (z < 0).any():
        raise SPHVolumeError("stop_depth holds NaN or negative depths; give camera-space "
                             "distances along the view axis (>= 0, inf for no surface)")
    return np.where(z >= NO_SURFACE, np.inf, z)
