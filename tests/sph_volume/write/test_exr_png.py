import struct
import zlib

import numpy as np
import pytest

from sph_volume.write.exr import read_exr, write_exr
from sph_volume.write.png import to_srgb8, write_png
from sph_volume.reference import Image

pytest.importorskip("OpenEXR")


@pytest.mark.parametrize("compression", ["ZIP", "NONE"])
def test_exr_round_trip_is_exact_and_top_down(tmp_path, compression):
    rng = np.random.default_rng(0)
    h, w = 7, 11
    rgba = rng.uniform(0, 1, (h, w, 4)).astype(np.float32)
    rgba[0, 0] = [1e-30, 3e38, 0.0, 1.0]          # extremes of float32 survive
    image = Image(rgba, rng.uniform(0, 1e10, (h, w)).astype(np.float32),
                  rng.uniform(0, 1, (h, w)).astype(np.float32))
    path = tmp_path / "x.exr"
    write_exr(path, image, compression=compression)
    ch = read_exr(path)
    assert sorted(ch) == sorted("RGBAZT")
    for i, c in enumerate("RGBA"):
        assert ch[c].dtype == np.float32 and np.array_equal(ch[c], rgba[..., i])
    assert np.array_equal(ch["Z"], image.depth) and np.array_equal(ch["T"], image.transmittance)
    assert not list(tmp_path.glob("*.part*")), "temporary file left behind"


def test_png_preview_decodes_to_what_was_written(tmp_path):
    rgba = np.zeros((3, 4, 4))
    rgba[0, 0] = [0.5, 0.25, 0, 0.5]   # premultiplied: straight colour (1, .5, 0)
    px = to_srgb8(rgba)
    assert px[0, 0].tolist() == [255, 188, 0, 128]
    write_png(tmp_path / "p.png", px)
    data = (tmp_path / "p.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    idat = data[data.index(b"IDAT") + 4:data.index(b"IEND") - 8]
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 4 * w)
    assert (w, h) == (4, 3) and np.array_equal(raw[:, 1:].reshape(h, w, 4), px)


def test_png_preview_over_a_background_is_opaque():
    rgba = np.array([[[0.25, 0.0, 0.0, 0.5], [0, 0, 0, 0]]])
    px = to_srgb8(rgba, background=(0.0, 0.0, 1.0))
    assert px[0, 0].tolist() == [137, 0, 188, 255] and px[0, 1].tolist() == [0, 0, 255, 255]
