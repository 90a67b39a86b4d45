"""A minimal 8-bit RGBA PNG writer (zlib + struct) for previews; no imaging library needed."""
from __future__ import annotations

import struct
import zlib

import numpy as np


def to_srgb8(rgba_linear, background=None):
    """Premultiplied linear RGBA floats -> 8-bit sRGB RGBA: transparent where the volume is,
    or, with ``background`` (linear RGB), composited over it and opaque."""
    rgba = np.clip(np.asarray(rgba_linear, dtype=np.float64), 0.0, 1.0)
    if background is not None:
        a = rgba[..., 3:4]
        rgba = np.concatenate([rgba[..., :3] + (1 - a) * np.asarray(background, float),
                               np.ones_like(a)], -1)
    a = rgba[..., 3:4]
    with np.errstate(invalid="ignore", divide="ignore"):
        straight = np.where(a > 0, rgba[..., :3] / np.where(a > 0, a, 1), 0.0)
    c = np.clip(straight, 0, 1)
    srgb = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.round(np.concatenate([srgb, a], -1) * 255).astype(np.uint8)


def write_png(path, rgba8):
    """Write an (H, W, 4) uint8 RGBA array (rows top-down, e.g. from :func:`to_srgb8`) to
    ``path`` as an 8-bit RGBA PNG."""
    rgba8 = np.ascontiguousarray(rgba8, dtype=np.uint8)
    h, w, _ = rgba8.shape
    raw = b"".join(b"\x00" + rgba8[r].tobytes() for r in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
