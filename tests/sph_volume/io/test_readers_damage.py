"""Damaged files (issue 12 items 8 and 9): truncation and wrong counts are errors, never a
silent partial read; every message is one printable line of at most 300 characters that
names the file and the field."""
from __future__ import annotations

import gzip
import struct

import numpy as np
import pytest

from tests.shared_data import shared_data
from sph_volume import ReaderError
from sph_volume.io import read

VTK = "splishsplash/double_dam_break_frame_01_4732_particles.vtk"
BGEO = "splishsplash/dam_break_frame_9_6859_particles.bgeo"


def one_line_error(path, **kw):
    with pytest.raises(ReaderError) as e:
        read(path, **kw)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg and msg.isprintable(), msg
    assert len(msg) <= 300, len(msg)
    return e.value


def test_truncated_legacy_vtk_is_an_error_at_every_cut(tmp_path):
    data = shared_data(VTK).read_bytes()
    t = tmp_path / "cut.vtk"
    for frac in np.arange(0.05, 1.0, 0.05):
        t.write_bytes(data[:int(len(data) * frac)])
        one_line_error(t, particle_radius=0.025)
    t.write_bytes(data[:int(len(data) * 0.56)])   # the case: read without fields
    assert one_line_error(t, particle_radius=0.025).field == "CELL_TYPES"
    t.write_bytes(data[:-100])                    # inside the last array
    assert one_line_error(t, particle_radius=0.025).field == "velocity"


@pytest.mark.parametrize("delta", [-1, 1])
def test_bgeo_point_count_that_disagrees_with_the_data(tmp_path, delta):
    raw = bytearray(gzip.decompress(shared_data(BGEO).read_bytes()))
    n = struct.unpack_from(">i", raw, 9)[0]
    struct.pack_into(">i", raw, 9, n + delta)
    p = tmp_path / "count.bgeo"
    p.write_bytes(bytes(raw))
    assert one_line_error(p).field in ("nPoints", "points")


def test_missing_file_and_empty_meshio_error_read_well(tmp_path):
    e = one_line_error(tmp_path / "nope.h5")
    assert "no such file" in str(e) and "Errno" not in str(e)
    bad = tmp_path / "bad.vtk"
    bad.write_bytes(b"# vtk DataFile Version 3.0\nx\nBINARY\nDATASET POLYDATA\n" + bytes(300))
    msg = str(one_line_error(bad))
    assert not msg.rstrip().endswith(":"), msg    # meshio's ReadError('') said nothing


def test_garbage_attribute_name_is_cut_to_a_printable_line(tmp_path):
    name = bytes(np.random.default_rng(2).integers(0, 256, 16000, dtype=np.uint8))
    body = [b"BgeoV", struct.pack(">i", 5), struct.pack(">8i", 1, 0, 0, 0, 1, 0, 0, 0),
            struct.pack(">h", 16000), name, struct.pack(">hi", 1, 99)]
    p = tmp_path / "garbage.bgeo"
    p.write_bytes(b"".join(body))
    e = one_line_error(p)
    assert len(e.field) <= 60
