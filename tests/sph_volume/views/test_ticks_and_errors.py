"""Colour-bar ticks and labels, and the ValueErrors of bad arguments."""
import math
from fractions import Fraction

import numpy as np
import pytest

from sph_volume import Particles
from sph_volume.views import cross_section, nice_ticks, projection, tick_label


def is_power_of_ten(v):
    e = round(math.log10(v))
    return v == float(f"1e{e}")


def as_float(x):
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def check_common(ticks, lo, hi, max_ticks):
    assert 1 <= len(ticks) <= max_ticks
    assert all(lo <= t <= hi for t in ticks)
    assert all(a < b for a, b in zip(ticks[:-1], ticks[1:]))
    for t in ticks:
        assert abs(float(tick_label(t)) - t) <= 1e-12 * abs(t)


@pytest.mark.parametrize("max_ticks", [2, 5, 7, 10])
@pytest.mark.parametrize("lo, hi", [(1e-15, 1e15), (3e-14, 7e16), (1e-300, 1e300),
                                    (2.2e-9, 1.1e-5), (1.0, 1e30)])
def test_log_ticks_over_many_decades_are_powers_of_ten(lo, hi, max_ticks):
    ticks = nice_ticks(lo, hi, "log", max_ticks)
    check_common(ticks, lo, hi, max_ticks)
    assert len(ticks) >= 2
    assert all(is_power_of_ten(t) for t in ticks)
    exps = [round(math.log10(t)) for t in ticks]
    steps = {b - a for a, b in zip(exps[:-1], exps[1:])}
    assert len(steps) == 1     # evenly thinned decades
    step = steps.pop()         # ... across the whole range
    assert exps[0] - math.log10(lo) < step + 1 and math.log10(hi) - exps[-1] < step + 1


def test_log_ticks_over_30_decades():
    ticks = nice_ticks(1e-15, 1e15, "log", 7)
    assert ticks == [1e-15, 1e-10, 1e-5, 1.0, 1e5, 1e10, 1e15]
    assert [tick_label(t) for t in ticks] == ["1e-15", "1e-10", "1e-5", "1", "100000", "1e+10",
                                              "1e+15"]


def test_log_ticks_over_few_decades_add_2_and_5():
    assert nice_ticks(1.0, 50.0, "log") == [1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
    assert nice_ticks(0.013, 0.98, "log") == [0.02, 0.05, 0.1, 0.2, 0.5]
    ticks = nice_ticks(3.0, 4.0, "log")      # inside one decade: linear ticks
    check_common(ticks, 3.0, 4.0, 7)
    assert len(ticks) >= 2


@pytest.mark.parametrize("max_ticks", [2, 4, 7, 11])
@pytest.mark.parametrize("lo, hi", [(0.0, 1.0), (-3.7, -1.2), (-1e-12, 3e-12),
                                    (1.0, 1.0000001), (-1e15, 1e15), (1e-15, 1e15),
                                    (17.3, 9214.0), (-1.7e308, 1.7e308), (123.456, 123.457)])
def test_linear_ticks_are_multiples_of_a_nice_step(lo, hi, max_ticks):
    ticks = nice_ticks(lo, hi, "linear", max_ticks)
    check_common(ticks, lo, hi, max_ticks)
    if len(ticks) == 1:     # max_ticks = 2 may leave one: the next step would give 3
        assert max_ticks == 2
        return
    step = ticks[1] - ticks[0]
    e = math.floor(math.log10(step))
    mantissa = step / 10.0 ** e
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6
    nice = round(mantissa) * 10.0 ** e
    for t in ticks:
        k = t / nice
        assert abs(k - round(k)) < 1e-6 * max(1.0, abs(k))
    # the step is the smallest nice one: the next smaller would give too many ticks
    # (counted as the doubles nearest to k x step that lie in [lo, hi], as ticks are)
    smaller = {1: Fraction(1, 2), 2: 1, 5: 2, 10: 5}[round(mantissa)] * Fraction(10) ** e
    first, last = math.ceil(Fraction(lo) / smaller), math.floor(Fraction(hi) / smaller)
    count = sum(lo <= as_float(k * smaller) <= hi for k in range(first - 2, last + 3))
    assert count > max_ticks


def test_tiny_and_negative_ranges_and_one_tick():
    assert nice_ticks(1.0, 1.0000001) == [1.0, 1.00000002, 1.00000004, 1.00000006,
                                          1.00000008, 1.0000001]
    assert nice_ticks(-3.7, -1.2) == [-3.5, -3.0, -2.5, -2.0, -1.5]
    assert nice_ticks(2.5, 2.5) == [2.5]
    assert nice_ticks(2.5, 2.5, "log") == [2.5]


def test_labels():
    assert tick_label(0.5) == "0.5"
    assert tick_label(2e-12) == "2e-12"
    assert tick_label(1e30) == "1e+30"
    assert tick_label(-2.5e-7) == "-2.5e-7"
    assert tick_label(0.0) == "0"
    assert tick_label(-0.0) == "0"
    assert tick_label(250.0) == "250"
    assert tick_label(1.00000002) == "1.00000002"
    for v in np.random.default_rng(0).uniform(-30, 30, 200):
        x = 10.0 ** v
        assert float(tick_label(x)) == x


@pytest.mark.parametrize("args, kwargs, name", [
    ((2.0, 1.0), {}, "lo"), ((float("nan"), 1.0), {}, "lo"), ((0.0, 1.0, "log"), {}, "lo"),
    ((-1.0, 1.0, "log"), {}, "lo"), ((0.0, 1.0, "sqrt"), {}, "scale"),
    ((0.0, 1.0), {"max_ticks": 1}, "max_ticks"), ((0.0, 1.0), {"max_ticks": 2.5}, "max_ticks"),
    ((0.0, float("inf")), {}, "hi")])
def test_bad_tick_arguments(args, kwargs, name):
    with pytest.raises(ValueError, match=name):
        nice_ticks(*args, **kwargs)
    with pytest.raises(ValueError, match="value"):
        tick_label(float("nan"))


def particles():
    rng = np.random.default_rng(0)
    return Particles(rng.uniform(0, 1, (20, 3)), np.full(20, 0.2), np.ones(20), np.ones(20),
                     {"u": rng.uniform(1, 2, 20)})


PLANE = ([0, 0, 0.5], [1, 0, 0], [0, 1, 0], (8, 8))


@pytest.mark.parametrize("f", [cross_section, projection])
@pytest.mark.parametrize("change, name", [
    ({"shape": (0, 8)}, "shape"), ({"shape": (8, -3)}, "shape"), ({"shape": (8, 2.5)}, "shape"),
    ({"shape": (8,)}, "shape"), ({"shape": "ab"}, "shape"),
    ({"origin": [0, 0]}, "origin"), ({"origin": [0, np.nan, 0]}, "origin"),
    ({"axis_u": [0, 0, 0]}, "axis_u"), ({"axis_v": [1, 1, 0]}, "axis_u and axis_v"),
    ({"axis_v": [1e-3, 2, 0]}, "orthogonal"),
    ({"field": "temperature"}, "field"), ({"kernel": "gaussian"}, "kernel")])
def test_bad_map_arguments_name_the_argument(f, change, name):
    args = dict(zip(("origin", "axis_u", "axis_v", "shape"), PLANE))
    args.update(change)
    with pytest.raises(ValueError, match=name) as err:
        f(particles(), **args)
    if name == "field":      # and lists the ones there are
        assert "available: density, mass, smoothing_length, u" in str(err.value)


@pytest.mark.parametrize("f", [cross_section, projection])
@pytest.mark.parametrize("array", ["positions", "smoothing_length", "mass", "density", "u"])
def test_particles_with_nan_are_refused(f, array):
    p = particles()
    target = p.fields["u"] if array == "u" else getattr(p, array)
    target.reshape(len(p), -1)[3, 0] = np.nan     # after construction's own checks
    with pytest.raises(ValueError, match=f"particles: '{array}'.*index 3"):
        f(p, *PLANE, field="u")


def test_orthogonal_axes_of_any_length_are_fine():
    got = cross_section(particles(), [0, 0, 0.5], [3, 0, 0], [0, 0.01, 0], (4, 5))
    assert got.shape == (4, 5) and got.dtype == np.float64
