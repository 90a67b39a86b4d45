"""Render settings: every knob a user turns, with what it costs and buys (tooltips reuse these)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Sequence, Tuple

from .transfer import TransferFunction

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .particles import Particles

TOOLTIPS = {
    "field": "Scalar field to render, summed as A(r) = sum A_j m_j/rho_j W(|r - r_j|, h_j)",
    "kernel": "SPH kernel used to resample the particles (use the one the simulation used)",
    "grid_scale": "Grid columns per image pixel. 1 = one grid column per pixel (exact at pixel "
                  "centres); 0.5 = 4x fewer columns and about 4x faster resampling, values "
                  "between columns are interpolated bilinearly",
    "depth_scale": "Depth of a voxel relative to its width. 0 = automatic (default): "
                   "thinner slices (down to 1/4) where the smallest 5% of the particles in "
                   "view are under 2 voxels in h, as thin as the pair budget allows, "
                   "else cubic voxels; 1 = cubic voxels (the paper's choice); "
                   "2 = half the slices, about 2x faster, coarser along the view",
    "pair_budget": "Work budget of a frame, in particle-slice pairs (each particle is drawn "
                   "once per slice it reaches; the GPU time follows them). Under it "
                   "nothing is merged; over it the automatic slices are thickened to "
                   "cubic first, then particles are merged at the smallest LOD threshold "
                   "that fits (up to LOD Threshold). 0 = no budget: always merge at LOD "
                   "Threshold",
    "terminate_transmittance": "Stop a ray once this little light gets through: the rest of the "
                               "ray could change the pixel by at most this much. 0 = never stop "
                               "(exact); 1e-4 (default) is below 8-bit and half-float precision",
    "memory_budget_mb": "GPU memory for the reused slab texture (8 bytes per voxel). Less "
                        "memory means more, thinner depth slabs: the same image, a little "
                        "more overhead per slab",
    "cull_every": "Slabs between updates of the opacity map used for occlusion culling "
                  "(fewer = culls sooner, more read-backs)",
    "occlusion_transmittance": "A pixel counts as opaque once less than this much light gets "
                               "through; particles seen only through opaque pixels are not "
                               "resampled. The image changes by less than this value "
                               "(0 = culling off, exact)",
    "lod_threshold": "Coarsest level of detail, in voxels: particles smaller than this may "
                     "be replaced by merged ones (mass and volume kept), only when the frame "
                     "is over its pair budget, and then at the smallest threshold that fits. "
                     "0 = never merge (exact); 1 = the paper's rule (default); larger = "
                     "faster and coarser on frames far over the budget",
    "footprint": "How a particle reaches a voxel. Voxel average (default): the kernel "
                 "averaged over the voxel's depth along the pixel's ray, so each pixel's "
                 "column is the kernel's exact column; particles under 0.4 pixel are drawn "
                 "as their mass in the pixel, so none falls between pixel centres or "
                 "flickers as it moves. Point: the kernel at the voxel centre (the "
                 "paper's), 3-8x closer to the true pixel-centre image under a non-linear "
                 "transfer function (log scaling, colour ramps), but particles under a "
                 "pixel can vanish between pixel centres. Voxel average, pixel area: pixel "
                 "masses up to 2 pixels, the mass exact at every size (one ray per pixel "
                 "holds it only to the kernel's lattice sum, 30% off at 0.5 pixel), the "
                 "box-filtered picture; slower where particles are 1-2 pixels wide. "
                 "Voxel average, centre rays: the voxel average at every size, no pixel "
                 "masses: the image of one ray through each pixel's centre, which the "
                 "continuous reference integrates (the exact picture to compare with); "
                 "particles under a pixel can fall between the rays and flicker",
    "min_footprint_voxels": "Smallest kernel, in voxels: smaller particles are widened to this "
                            "size (mass kept, shape changed). Only with point sampling, "
                            "which loses sub-voxel particles between voxel centres (voxel "
                            "averaging keeps them itself); 0 = off (default)",
    "preintegrate": "Pre-integrated transfer function (default; volume with a voxel-average "
                    "footprint): each slice's field is taken linear, its mean the slice's "
                    "value and its slope from the neighbouring slices, and the table "
                    "integrated over it (Engel et al. 2001), so a slice's colour follows "
                    "the field's change inside it: 5-7x closer to the true image on a "
                    "fluid frame, cubic voxels as close as half-voxel slices without it. "
                    "Under a log-scaled table the field is taken exponential across the "
                    "slice instead (its log slope from the neighbours). With the centre-"
                    "rays footprint each slice's profile is its own, from the depth moment "
                    "the resampler sums with the field (on a clumpy cloud at cubic voxels "
                    "2.3x closer, for 14-24% more time). A slice thicker than optical depth "
                    "0.1 is composited in pieces, front to back. "
                    "Off: the table at each slice's value (the paper's)",
    "normalise": "Shepard normalisation: divide the field by the kernel-weight sum "
                 "(sum m/rho W). Removes the fall-off at free surfaces and sparse edges, "
                 "changes the values inside where the weights do not sum to 1. Off = the "
                 "plain SPH sum",
    "mode": "DVR: the field as a glowing, absorbing volume. Iso: opaque or translucent "
            "surfaces where the field equals the iso values, shaded by its gradient. Hybrid: "
            "both, each surface inside the volume in depth order",
    "max_slices": "Upper bound on the number of depth slices (GPU memory); above it the slices "
                  "get deeper than wide",
}


#: Exact mode, the benchmarks' baseline: nothing merged (LOD), culled or terminated, no
#: widened footprints, the full grid, the automatic depth scale (slices thin enough for the
#: small particles in view, within the pair budget).
EXACT_MODE = dict(lod_threshold=0.0, occlusion_transmittance=0.0, min_footprint_voxels=0.0,
                  terminate_transmittance=0.0, grid_scale=1.0, depth_scale=0.0)

#: Particle-slice pairs a frame may draw before its slices thicken and LOD merges: on
#: llvmpipe (2 cores) about 1 us a pair, so about 2 s of resampling.
DEFAULT_PAIR_BUDGET = 2_000_000

#: The knobs that trade speed for accuracy: a quality preset sets every one of them.
QUALITY_KNOBS = ("grid_scale", "depth_scale", "lod_threshold", "pair_budget",
                 "occlusion_transmittance", "terminate_transmittance", "footprint",
                 "min_footprint_voxels", "preintegrate")

#: Quality presets (the panel's Quality buttons): name -> (label, tooltip, changes on top of
#: the defaults). The tooltips quote benchmarks/results/bench_scale_2026-12-24_presets.md
#: (1M clustered particles, llvmpipe, times as ratios from one run; error as RGB RMS / max
#: of the peak against the continuous reference along pixel-centre rays).
QUALITY_PRESETS = {
    "default": ("Default", "Merge particles and thicken slices only where the frame would "
                "pass the pair budget; cull hidden particles, stop rays at 1e-4 light. "
                "1M particles at 256x256: 0.4% / 12%, most of it the sub-pixel particles' "
                "pixel-area picture", {}),
    "exact": ("Exact", "Nothing merged, culled or stopped; one ray per pixel centre with "
              "each slice's depth moment (the Centre Rays footprint); slices cubic where the "
              "budget needs. 1M particles: 1.7x the default's time at 256x256 (0.05% / "
              "1.2%), 1.6x at 512x512 (0.06% / 2.3%). Particles under a pixel fall between "
              "the rays: panned by eighths of a pixel, that cloud's flux moves 3.5% "
              "(the default's 0.12%)", dict(EXACT_MODE, footprint="ray")),
    "thin_slices": ("Exact, Thin Slices", "As Exact, and slices as thin as the small "
                    "particles in view need whatever the pairs (no pair budget). 1M "
                    "particles: 4.2x the default's time at 256x256 (0.014% / 0.4%), 3.6x "
                    "at 512x512 (0.017% / 0.6%); a large frame can take minutes",
                    dict(EXACT_MODE, footprint="ray", pair_budget=0)),
}


def quality_knobs(preset: str) -> dict:
    """Every QUALITY_KNOBS value as ``preset`` (a QUALITY_PRESETS name) sets it."""
    defaults = RenderSettings()
    changes = QUALITY_PRESETS[preset][2]
    return {k: changes.get(k, getattr(defaults, k)) for k in QUALITY_KNOBS}


def matching_preset(knobs: dict) -> Optional[str]:
    """The QUALITY_PRESETS name whose knobs are ``knobs`` (name -> value, floats to 1e-6
    relative: the panel keeps them in float32), or None for a mix of one's own."""
    def same(a, b):
        return a == b if isinstance(b, (str, bool)) else abs(a - b) <= 1e-6 * max(abs(b), 1e-30)
    for name in QUALITY_PRESETS:
        if all(same(knobs[k], v) for k, v in quality_knobs(name).items()):
            return name
    return None


MODES = ("dvr", "iso", "hybrid")
FOOTPRINTS = ("average", "point", "area", "ray")
MAX_ISO = 4


@dataclass
class RenderSettings:
    """Every knob of one render (``TOOLTIPS`` says what each costs and buys), checked on
    construction: ValueError for an unknown mode or footprint, a negative depth scale or
    pair budget, or iso values and colours that do not fit the mode."""

    field: str = "density"
    kernel: str = "cubic_spline"
    grid_scale: float = 1.0
    depth_scale: float = 0.0               # 0 = automatic (frame_budget.choose_detail)
    max_slices: Optional[int] = 1024
    memory_budget_mb: float = 256.0
    cull_every: int = 1
    occlusion_transmittance: float = 1e-3
    terminate_transmittance: float = 1e-4
    lod_threshold: float = 1.0             # the coarsest merging the budget may use
    pair_budget: float = DEFAULT_PAIR_BUDGET   # 0 = none: always merge at lod_threshold
    footprint: str = "average"             # "average" (voxel-averaged), "point", "area", "ray"
    min_footprint_voxels: float = 0.0
    normalise: bool = False
    preintegrate: bool = True              # DVR: the table integrated over linear segments
    mode: str = "dvr"                      # "dvr", "iso" or "hybrid"
    iso_values: Sequence[float] = ()       # field values of the surfaces (up to MAX_ISO)
    iso_colours: Sequence[Tuple[float, float, float, float]] = ()   # RGBA per surface

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not self.depth_scale >= 0:
            raise ValueError(f"depth_scale must be 0 (automatic) or positive, "
                             f"got {self.depth_scale}")
        if not self.pair_budget >= 0:
            raise ValueError(f"pair_budget must be 0 (none) or positive, got {self.pair_budget}")
        if self.footprint not in FOOTPRINTS:
            raise ValueError(f"footprint must be one of {FOOTPRINTS}, got {self.footprint!r}")
        if self.mode != "dvr" and not 0 < len(self.iso_values) <= MAX_ISO:
            raise ValueError(f"iso and hybrid modes need 1 to {MAX_ISO} iso values")
        if self.iso_colours and len(self.iso_colours) != len(self.iso_values):
            raise ValueError("give one RGBA colour per iso value")

    def iso_table(self) -> tuple[list[float], list[tuple[float, ...]]]:
        """(values ascending, RGBA colours) of the surfaces to draw (none in DVR mode)."""
        if self.mode == "dvr":
            return [], []
        colours = list(self.iso_colours) or [(0.8, 0.8, 0.85, 1.0)] * len(self.iso_values)
        pairs = sorted(zip(self.iso_values, colours), key=lambda p: p[0])
        return [float(v) for v, _ in pairs], [tuple(map(float, c)) for _, c in pairs]
    transfer: Optional[TransferFunction] = None   # None: chosen from the data (auto_transfer)


def data_extent(particles: Particles, support: float = 2.0) -> float:
    """Diameter of the sphere about the centroid that holds every particle's support.

    Unlike a bounding box's diagonal it does not change when the data is rotated, so the
    automatic opacity length of a dataset is the same however its object is turned."""
    import numpy as np

    if len(particles) == 0:
        return 1.0
    p = particles.positions
    r = np.linalg.norm(p - p.mean(axis=0), axis=1) + support * particles.smoothing_length
    return float(2.0 * r.max())


def auto_transfer(values: ArrayLike, positive_fraction: float = 0.999, preset: str = "fire",
                  unit_length: Optional[float] = None, scaling: str = "log",
                  extent: float = 1.0) -> TransferFunction:
    """A transfer function fitted to the field's particle values.

    Log scaling over [vmin, vmax] = the 0.1 and 99.9 percentiles of the positive values;
    unit_length defaults to 1/10 of the data extent so a typical cloud is semi-opaque."""
    import numpy as np

    v = np.asarray(values, dtype=np.float64)
    pos = v[v > 0]
    if scaling == "log" and len(pos):
        lo, hi = np.quantile(pos, [1 - positive_fraction, positive_fraction])
        if not hi > lo:
            lo, hi = pos.min() * 0.5, pos.max() * 2.0
    else:
        lo, hi = (float(v.min()), float(v.max())) if len(v) else (0.0, 1.0)
        if not hi > lo:
            lo, hi = lo - 0.5, lo + 0.5
        scaling = "linear"
    return TransferFunction.preset(preset, float(lo), float(hi), scaling,
                                   unit_length or extent / 10.0)


