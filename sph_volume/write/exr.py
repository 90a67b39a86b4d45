"""Write and read the renderer's EXR files with the OpenEXR module (3.x API).

Channels: R, G, B, A (premultiplied), Z (view depth where transmittance first drops
below 1/2, 1e10 for background), T (transmittance), and any extra (H, W) channels such as
ColumnDensity.<dataset>. float32, rows top-down, as EXR stores.
"""
from __future__ import annotations

import os

import numpy as np


def write_exr(path, image, compression="ZIP", extra_header=None, extra_channels=None):
    """Write ``image`` (rgba, depth, transmittance) to the EXR file ``path``.

    Parameters
    ----------
    path : str or path-like
        The file to write; written under a temporary name, then renamed, so an interrupted
        write never leaves a half file.
    image : Image
        Its ``rgba`` (H, W, 4), ``depth`` and ``transmittance`` (H, W) become the R, G, B,
        A, Z and T channels (float32).
    compression : str
        ``"ZIP"`` or ``"NONE"``.
    extra_header : dict, optional
        Header entries added to (or replacing) the compression and image type.
    extra_channels : dict, optional
        {channel name: (H, W) array} written beside the others (e.g. column densities).
    """
    rgba = np.asarray(image.rgba, dtype=np.float32)
    channels = {c: np.ascontiguousarray(rgba[..., i]) for i, c in enumerate("RGBA")}
    channels["Z"] = np.ascontiguousarray(image.depth, dtype=np.float32)
    channels["T"] = np.ascontiguousarray(image.transmittance, dtype=np.float32)
    channels.update(extra_channels or {})
    write_channels(path, channels, compression, extra_header)


def write_channels(path, channels, compression="ZIP", extra_header=None):
    """Write {channel name: (H, W) array} to the EXR file ``path`` as float32 (rows
    top-down), under a temporary name and then renamed (see write_exr)."""
    import OpenEXR  # bundled wheel; imported here so sph_volume loads without it

    channels = {name: np.ascontiguousarray(values, dtype=np.float32)
                for name, values in channels.items()}
    shapes = {v.shape for v in channels.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"channels must all be (H, W) arrays of one shape, got "
                         f"{sorted(map(str, shapes))}")
    comp = {"ZIP": OpenEXR.ZIP_COMPRESSION, "NONE": OpenEXR.NO_COMPRESSION}[compression]
    header = {"compression": comp, "type": OpenEXR.scanlineimage}
    header.update(extra_header or {})
    # a temporary name and a rename: an interrupted write never leaves a half file
    tmp = f"{path}.part{os.getpid()}"
    try:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)
        os.replace(tmp, path)
    except BaseException:   # a failed write (disk full, Ctrl+C) leaves no half file either
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


def read_exr(path):
    """{channel name: (H, W) float32 array} of an EXR file, every part of a multi-part one
    (Blender 5's multilayer EXRs put each pass in a part of its own)."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(ch.pixels)
                for part in f.parts for name, ch in part.channels.items()}
