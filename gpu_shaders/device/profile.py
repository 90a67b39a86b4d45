"""The device profile: the drawing paths made for a software rasteriser, behind one name.

Some paths exist only because of how Mesa's llvmpipe and lavapipe run a draw: they execute
an instanced draw's vertex stage one instance at a time, and pay about the same for a quad
whatever it writes. For the pixel-mass rule's sub-pixel particles (about 7 thin slices
each in exact mode) the "software" profile therefore draws one point sprite per particle
and block of six slices (six colour targets into a scratch, then added into the slab),
from a point list, with each block's depth shares from a fragment pass
(gpu_shaders/resample/mass_blocks_plan.py); the ray rules that average along a pixel's
ray (the column and Gauss rules) are drawn in the same blocks where a particle is at most
resampler.RAY_BLOCK_MAX_BOX pixels wide, each fragment averaging its ray over every slice
of the block. A hardware GPU runs vertices in wide batches
and has no use for any of that, and its point sprites have limits llvmpipe never shows (a
size limit; a point whose centre leaves the clip volume may be dropped). The "hardware"
profile, the plain path, draws one instanced quad per (particle, slice) pair straight into
the slab's layer, its share in depth computed in the vertex stage, like every other rule.

Both profiles draw the same contributions; only the order of the float32 sums differs, so
their grids agree to float32 rounding (tests/gpu_shaders/resample/test_device_profile.py),
and benchmarks/bench_device_profile.py times one against the other.

The profile follows the capability self-test (capabilities.software: the device reports
itself a software rasteriser); SPH_VOLUME_DEVICE_PROFILE=software|hardware in the
environment, or ``use_profile`` (tests, benchmarks), overrides it."""
from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass

from ...sph_volume.plan import footprint

ENVIRONMENT = "SPH_VOLUME_DEVICE_PROFILE"


@dataclass(frozen=True)
class DeviceProfile:
    """Which drawing paths a device gets."""

    name: str
    #: pixel-mass pairs as blocks of six slices per point sprite (a point list, a shares
    #: pass, a scratch added into the slab); False: an instanced quad per pair
    pixel_mass_blocks: bool
    #: the ray rules (footprint.SEGMENT_RULES) whose pairs are drawn the same way (each
    #: fragment averages w along its ray over every slice of the block); the others an
    #: instanced quad per pair
    ray_block_rules: frozenset = frozenset()

    def describe(self):
        """One line for the panel and logs."""
        path = "six-slice point-sprite blocks" if self.pixel_mass_blocks else \
            "a quad per pair"
        rays = ", ".join(footprint.RULE_NAMES[r] for r in sorted(self.ray_block_rules))
        return f"{self.name} profile (pixel masses: {path}; " + \
            (f"{rays} rules in blocks)" if rays else "ray rules: a quad per pair)")


PROFILES = {"software": DeviceProfile("software", pixel_mass_blocks=True,
                                      ray_block_rules=frozenset(footprint.SEGMENT_RULES)),
            "hardware": DeviceProfile("hardware", pixel_mass_blocks=False)}

_override = None


def profile_for(software):
    """The profile of a device that is (``software`` True) or is not a software rasteriser,
    unless the environment or ``use_profile`` names one."""
    name = _override or os.environ.get(ENVIRONMENT, "").strip().lower()
    if name and name not in PROFILES:
        raise ValueError(f"{ENVIRONMENT}={name!r}: expected one of {', '.join(PROFILES)}")
    return PROFILES[name or ("software" if software else "hardware")]


def device_profile():
    """This process's profile (needs a GPU context: the self-test runs on first use)."""
    from .capabilities import capabilities
    return profile_for(capabilities().software)


@contextmanager
def use_profile(name):
    """Draw with the profile ``name`` inside the block, whatever the device."""
    global _override
    if name not in PROFILES:
        raise ValueError(f"unknown device profile {name!r}: expected one of "
                         f"{', '.join(PROFILES)}")
    before, _override = _override, name
    try:
        yield PROFILES[name]
    finally:
        _override = before
