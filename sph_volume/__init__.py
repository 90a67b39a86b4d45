"""sph_volume: pure Python/NumPy core of the SPH volume renderer (no bpy, no gpu).

Readers -> Particles -> (hierarchy) -> camera and perspective grid -> GPU resampling and
ray casting (gpu_shaders/) -> EXR. reference.py is the exact CPU yardstick for all of it.
"""
from .errors import ParticleDataError, ReaderError, SPHVolumeError
from .particles import Particles
from .kernels import get_kernel, KERNELS
from .frustum.camera import Camera, fit_near_far
from .frustum.perspective_grid import PerspectiveGrid
from .transfer import TransferFunction

__all__ = ["ParticleDataError", "ReaderError", "SPHVolumeError", "Particles", "get_kernel",
           "KERNELS", "Camera", "fit_near_far", "PerspectiveGrid", "TransferFunction"]
