"""Colour bars (layout, ticks, pixels), the field's units and the snapshot's time, and the
1D cut: pure NumPy, no GPU.

The bar's colours are checked by inverting the colour map independently (least squares
on each segment of the table, below) and mapping the t found back to a value."""
import math

import h5py
import numpy as np
import pytest

from sph_volume import Particles
from sph_volume.io import read
from sph_volume.transfer import TransferFunction
from sph_volume.views import line_cut
from sph_volume.views.colour_bar import (bar_pixels, colour_bar_layout, over, place_right,
                                        row_positions, row_values, tick_rows)
from sph_volume.views.units import YEAR_S, field_units, time_label
from tests.shared_data import shared_data

#: Half an ulp of float32 for values in [0, 1]: the most a float32 pixel is off its colour.
FLOAT32_HALF_ULP = 2.0 ** -24


def invert_colours(lut, rgb):
    """t in [0, 1] of each RGB (…, 3) under the table's linear interpolation: on every
    segment [k, k+1] the least-squares position along it, clamped; the segment nearest in
    colour wins."""
    lut = np.asarray(lut, np.float64)[:, :3]
    rgb = np.asarray(rgb, np.float64).reshape(-1, 3)
    a, d = lut[:-1], lut[1:] - lut[:-1]                                 # (S, 3)
    dd = np.maximum((d * d).sum(1), 1e-300)
    f = np.clip(((rgb[:, None, :] - a) * d).sum(2) / dd, 0.0, 1.0)      # (P, S)
    miss = ((a + f[..., None] * d - rgb[:, None, :]) ** 2).sum(2)
    k = np.argmin(miss, axis=1)
    return (k + f[np.arange(len(k)), k]) / (len(lut) - 1)


def position_bound(lut, colour_error):
    """The most t can be off when each channel is off by ``colour_error``: a colour off by
    at most sqrt(3) colour_error moves the least-squares position along a segment by that
    over the segment's length in colour, and a segment is 1 / (N - 1) in t."""
    d = np.linalg.norm(np.diff(np.asarray(lut, np.float64)[:, :3], axis=0), axis=1)
    return math.sqrt(3.0) * colour_error / (d.min() * (len(lut) - 1))


def position_rounding(tf):
    """float64 rounding of t = v scale + offset: a few ulps of the larger end over the
    range (1e5 .. 1e5 + 3 puts vmin at t = -7e-12)."""
    ends = (math.log10(tf.vmin), math.log10(tf.vmax)) if tf.scaling == "log" \
        else (tf.vmin, tf.vmax)
    return 4 * 2.0 ** -52 * max(map(abs, ends)) / (ends[1] - ends[0])


def value_of(tf, t):
    if tf.scaling == "log":
        lo, hi = math.log10(tf.vmin), math.log10(tf.vmax)
        return 10.0 ** (lo + t * (hi - lo))
    return tf.vmin + t * (tf.vmax - tf.vmin)


RANGES = [("log", 1e-10, 1e20), ("log", 3.7e-13, 2.2e17), ("log", 2e-3, 0.7),
          ("linear", -3.3, 7.1), ("linear", 1e5, 1e5 + 3.0)]


@pytest.mark.parametrize("scaling, lo, hi", RANGES)
@pytest.mark.parametrize("preset", ["fire", "ocean"])
def test_bar_pixels_read_back_to_the_values_they_stand_for(scaling, lo, hi, preset):
    tf = TransferFunction.preset(preset, lo, hi, scaling)
    layout = colour_bar_layout(tf, 300, "density [g cm^-3]", "t = 1 s")
    pixels = bar_pixels(tf, layout)
    assert pixels.dtype == np.float32 and pixels.shape == (layout.bar_rows, layout.bar_cols, 4)
    assert np.all(pixels[..., 3] == 1.0)
    assert np.all(pixels == pixels[:, :1])          # every column of a row alike
    t = invert_colours(tf.lut, pixels[:, 0, :3])
    bound = position_bound(tf.lut, FLOAT32_HALF_ULP)
    # measured 9.3e-9 (fire) / 2.4e-8 (ocean) of the range against bounds 3.4e-8 / 1.0e-7
    assert np.abs(t - row_positions(layout)).max() <= bound
    values = row_values(tf, layout)
    np.testing.assert_allclose(value_of(tf, t), values,
                               rtol=2 * bound * math.log(10) * math.log10(hi / lo)
                               if scaling == "log" else 0,
                               atol=0 if scaling == "log" else 2 * bound * (hi - lo))
    # each tick: the row its mark is drawn in shows a colour that reads back within half a
    # row (the row's centre) plus the colour's float32 rounding of the tick's value
    half_row = 0.5 / layout.bar_rows
    for tick, row in zip(layout.ticks, tick_rows(layout)):
        assert abs(float(tf.position(tick.code_value)) - row_positions(layout)[row]) \
            <= half_row + position_rounding(tf)
        assert abs(t[row] - float(tf.position(tick.code_value))) \
            <= half_row + bound + position_rounding(tf)


def test_ticks_over_30_decades():
    for lo, hi in ((1e-10, 1e20), (3.7e-13, 2.2e17), (1e-40, 1e-10)):
        tf = TransferFunction.preset("fire", lo, hi, "log")
        layout = colour_bar_layout(tf, 400, max_ticks=7)
        ticks = layout.ticks
        exps = [round(math.log10(t.value)) for t in ticks]
        assert 2 <= len(ticks) <= 7
        assert all(t.value == float(f"1e{e}") for t, e in zip(ticks, exps))
        assert len(set(np.diff(exps))) == 1 and np.diff(exps)[0] in (5, 10)
        assert all(lo <= t.value <= hi and float(t.label) == t.value for t in ticks)
        x0, y0, x1, y1 = layout.bar
        for t in ticks:   # at its value's height on the log axis
            frac = (math.log10(t.value) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
            assert abs(t.y - (y0 + frac * (y1 - y0))) <= 1e-9 * (y1 - y0)
    # shown in other units: nice in those, at the transfer function's own values
    tf = TransferFunction.preset("fire", 1e-10, 1e20, "log")
    layout = colour_bar_layout(tf, 400, factor=6.77e-23)
    assert all(t.value == float(f"1e{round(math.log10(t.value))}") for t in layout.ticks)
    for t in layout.ticks:
        assert t.code_value == t.value / 6.77e-23
        assert 1e-10 <= t.code_value * (1 + 1e-15) and t.code_value <= 1e20 * (1 + 1e-15)


def test_layout_fits_its_text_and_rejects_bad_arguments():
    tf = TransferFunction.preset("fire", 1e-3, 1e3, "log")
    widths = {}

    def measure(text):
        widths[text] = 7.5 * len(text)
        return widths[text]
    layout = colour_bar_layout(tf, 200, "a long title for the bar", "t = 3 Myr",
                               measure=measure)
    assert layout.width >= layout.title_xy[0] + widths["a long title for the bar"]
    for t in layout.ticks:
        assert layout.width >= layout.label_x + widths[t.label]
    assert layout.title_xy[1] > layout.bar[3] and layout.time_xy[1] < layout.bar[1]
    for kwargs, name in (({"height": 10}, "height"), ({"height": 0}, "height"),
                         ({"factor": 0.0}, "factor"), ({"factor": math.nan}, "factor"),
                         ({"font_size": 0}, "font_size"), ({"bar_width": 1.5}, "bar_width"),
                         ({"factor": 1e306}, "factor")):
        args = {"height": 200, **kwargs}
        with pytest.raises(ValueError, match=name):
            colour_bar_layout(tf, args.pop("height"), **args)


def test_place_right_and_over():
    a = np.zeros((4, 3, 4), np.float32)
    a[0] = (1, 0, 0, 1)                      # bottom row red
    canvas = place_right([a], 10, 8, margin=1)
    assert canvas.shape == (8, 10, 4)
    assert np.all(canvas[5, 6:9] == (1, 0, 0, 1)) and canvas[..., 3].sum() == 3  # top-down
    half = np.array([0.2, 0.1, 0.0, 0.5], np.float32)
    np.testing.assert_allclose(over(half, np.array([0.0, 0.0, 1.0, 1.0])),
                               [0.2, 0.1, 0.5, 1.0])
    assert place_right([np.ones((20, 20, 4))], 5, 5, margin=0).sum() == 100   # cut to the canvas


# -- units and time --------------------------------------------------------------------------

def test_phantom_units_are_the_cgs_combination_of_its_header():
    path = shared_data("phantom/adiabatic_00000.h5")
    p = read(path)
    with h5py.File(path) as f:   # the header itself, not the reader's copy of it
        udist, umass, utime = (float(f["header"][k][()]) for k in ("udist", "umass", "utime"))
    density = field_units(p.attributes, "density")
    # (to rounding: the module multiplies powers, m udist^-3, in its own order)
    assert math.isclose(density.factor, umass / udist ** 3, rel_tol=1e-15)
    assert density.unit == "g cm^-3"
    assert density.label == "density [g cm^-3]"
    assert math.isclose(field_units(p.attributes, "u").factor, (udist / utime) ** 2,
                        rel_tol=1e-15)
    assert field_units(p.attributes, "vx").unit == "cm s^-1"
    column = field_units(p.attributes, "density", "column")
    assert math.isclose(column.factor, umass / udist ** 2, rel_tol=1e-15)
    assert column.label == "column density [g cm^-2]"
    assert field_units(p.attributes, "alpha").label == "alpha"
    assert time_label(p.attributes) == f"t = {p.attributes['time'] * utime:.4g} s"
    # the same snapshot in astronomical units: au, solar mass, yr / 2 pi
    attrs = dict(p.attributes, time=12.5,
                 units={"udist": 1.496e13, "umass": 1.989e33, "utime": 5.0226e6})
    assert math.isclose(field_units(attrs, "density").factor, 1.989e33 / 1.496e13 ** 3,
                        rel_tol=1e-15)
    assert field_units(attrs, "smoothing_length", "column").unit == "cm^2"
    assert time_label(attrs) == f"t = {12.5 * 5.0226e6 / YEAR_S:.4g} yr"


def test_gadget_units_from_the_unit_block_and_code_units_without_one(tmp_path):
    from tests.sph_volume.io.test_readers_formats import write_gadget_hdf5
    path = tmp_path / "snap.hdf5"
    write_gadget_hdf5(path, "gadget4")
    length, mass, velocity = 3.085678e21, 1.989e43, 1e5
    with h5py.File(path, "a") as f:
        units = f.create_group("Units")
        units.attrs.update({"UnitLength_in_cm": length, "UnitMass_in_g": mass,
                            "UnitVelocity_in_cm_per_s": velocity})
        f["PartType0/Density"].attrs.update({"a_scaling": -3.0, "h_scaling": 2.0})
    p = read(path)
    density = field_units(p.attributes, "density")
    assert math.isclose(density.factor, mass / length ** 3, rel_tol=1e-15)
    assert density.unit == "g cm^-3 a^-3 h^2"          # comoving, as stored
    assert field_units(read(path, physical=True).attributes, "density").unit == "g cm^-3"
    assert math.isclose(field_units(p.attributes, "u").factor, velocity ** 2,  # (L/(L/V))^2
                        rel_tol=1e-15)
    assert time_label(p.attributes) == "a = 0.5 (z = 1)"
    # a file without units: code units, and the time in them
    bare = {"code": "GADGET", "time": 0.25}
    assert field_units(bare, "density").label == "density (code units)"
    assert field_units(bare, "density").factor is None
    assert time_label(bare) == "t = 0.25 (code units)" and time_label({}) == ""
    with pytest.raises(ValueError, match="kind"):
        field_units(bare, "density", "sum")


# -- the 1D cut ------------------------------------------------------------------------------

def brute_cut(particles, points, name):
    """Every particle at every point, in float64, with the cubic spline written out."""
    r = np.linalg.norm(points[:, None, :] - particles.positions[None], axis=2)
    h = particles.smoothing_length
    q = r / h
    w = np.where(q < 1, 1 - 1.5 * q ** 2 + 0.75 * q ** 3,
                 np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0)) / (np.pi * h ** 3)
    weight = particles.mass if name == "density" else \
        particles.scalar(name) * particles.mass / particles.density
    return (w * weight).sum(1)


def test_line_cut_against_a_brute_force_sum():
    rng = np.random.default_rng(4)
    n = 400
    p = Particles(rng.normal(size=(n, 3)), rng.uniform(0.2, 0.6, n), rng.uniform(0.5, 2, n),
                  rng.uniform(0.5, 3, n), {"u": rng.uniform(1, 5, n)})
    start, end = np.array([-2.0, -1.0, 0.3]), np.array([2.0, 1.5, -0.2])
    distance, points, values = line_cut(p, start, end, 57, ("density", "u"))
    np.testing.assert_allclose(points[[0, -1]], [start, end], rtol=0, atol=1e-15)
    np.testing.assert_allclose(distance[-1], np.linalg.norm(end - start), rtol=1e-15)
    for name in ("density", "u"):
        ref = brute_cut(p, points, name)
        # float64 sums in different orders: measured 4.3e-16 of the peak
        assert np.abs(values[name] - ref).max() <= 1e-13 * ref.max()
    for kwargs, name in (({"samples": 1}, "samples"), ({"start": (0, 0)}, "start"),
                         ({"fields": ()}, "fields"), ({"fields": ("nope",)}, "nope")):
        args = {"start": start, "end": end, "samples": 5, "fields": ("density",), **kwargs}
        with pytest.raises(ValueError, match=name):
            line_cut(p, args["start"], args["end"], args["samples"], args["fields"])
