"""How far each footprint's image is from the continuous reference, on real files.

The README's footprint table: RGB RMS / max over the reference's RGB peak, exact mode
(no LOD, culling or termination) on the automatic slices, 96x72, for footprint "point",
"area" and "average". The reference (sph_volume.reference.continuous) integrates along
pixel-centre rays, so it sees point sampling's picture; "area" shows each pixel's average
under 2 px (the box-filtered picture) and is further from it there by design.

    .venv-py313/bin/python benchmarks/bench_footprint_error.py [--footprints area]
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))
import load_extension  # noqa: E402

load_extension.load()

import numpy as np  # noqa: E402

from sph_volume_render.gpu_shaders.device.context import ensure_gpu_context  # noqa: E402
from sph_volume_render.sph_volume.settings import RenderSettings, data_extent  # noqa: E402
from sph_volume_render.sph_volume.transfer import TransferFunction  # noqa: E402
from tests.gpu_helpers import reference_errors  # noqa: E402
from tests.test_gpu_true_error import EXACT, H, W, view_camera  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
# Phantom: the central window of tests/gpu_shaders/test_gpu_true_error.py
WINDOW = (32, 24, 64, 48)


def cases():
    import sph_volume_render.sph_volume.io as io
    dam = io.read(SHARED / "splishsplash/dam_break_frame_9_6859_particles.bgeo")
    fire = TransferFunction.preset("fire", 100.0, 1100.0, "linear", data_extent(dam) / 3)
    for margin, label in ((0.75, "SPlisHSPlasH frame (2 voxels)"),
                          (3.0, "same, from 4x further (0.5 voxel)")):
        camera = view_camera(dam, (0.9, 0.9, 2.2), (0, 1, 0), margin=margin)
        yield label, "fire, linear 100-1100", dam, camera, fire, None
    ph = io.read(SHARED / "phantom/adiabatic_00000.h5")
    camera = view_camera(ph, (0.6, -1.0, 0.5), (0, 0, 1), margin=0.8)
    log = TransferFunction.preset("fire", float(np.quantile(ph.density, 0.01)),
                                  float(ph.density.max()), "log", data_extent(ph) / 10)
    yield "Phantom, 32x24 window (1 voxel)", "fire, log", ph, camera, log, WINDOW
    lut = np.zeros((256, 4), np.float32)
    lut[:, 0], lut[:, 1], lut[:, 3] = 1.0, 0.5, np.linspace(0.0, 0.05, 256)
    linear = TransferFunction(lut, 0.0, 3.0 * float(ph.density.max()), "linear",
                              log.unit_length / 20)
    yield "Phantom, same window", "linear opacity from 0", ph, camera, linear, WINDOW


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--footprints", nargs="+", default=("point", "area", "average"))
    footprints = tuple(ap.parse_args().footprints)
    ensure_gpu_context()
    print("| data (h) | transfer function | " + " | ".join(footprints) + " |")
    print("|---|---|" + "---|" * len(footprints))
    for label, table, particles, camera, tf, window in cases():
        cells = []
        for fp in footprints:
            settings = RenderSettings(transfer=tf, footprint=fp, **EXACT)
            rms, worst = reference_errors(particles, camera, settings, W, H, window)[:2]
            cells.append(f"{rms:.1e} / {worst:.1e}")
        print(f"| {label} | {table} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
    load_extension.exit_now()   # (bpy can hang at exit)
