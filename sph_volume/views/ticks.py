"""Ticks and their labels for a colour bar, linear or logarithmic.

Linear ticks are the multiples of a step 1, 2 or 5 x 10^k: the smallest such step that
leaves at most ``max_ticks`` of them in [lo, hi]. Logarithmic ticks are the powers of ten
in [lo, hi]; over more decades than ``max_ticks`` only the powers whose exponent is a
multiple of a nice step (1, 2, 3, 5 x 10^k decades; where that leaves one, every n-th from
the lowest); over less than two decades also
2 x 10^k and 5 x 10^k where they fit; and where that leaves fewer than two ticks (a range
inside one decade), the linear ticks. Each value is the double nearest to its decimal
(k x step is formed in integers and divided by the power of ten once), so its label, the
shortest decimal that reads back to it, is short too.
"""
from __future__ import annotations

import math
from decimal import Decimal

#: Steps between the shown decades of a log axis (nice numbers of decades).
_DECADE_STEPS = (1, 2, 3, 5)


def _decimal(k, mantissa, exponent):
    """The double nearest to k x mantissa x 10^exponent (Python int arithmetic)."""
    n = k * mantissa
    try:
        return float(n * 10 ** exponent) if exponent >= 0 else n / 10 ** (-exponent)
    except OverflowError:   # past the largest double: outside any finite range
        return math.copysign(math.inf, n)


def _power(e):
    return _decimal(1, 1, e)


def _check(lo, hi, max_ticks):
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise ValueError(f"lo and hi must be numbers, got {lo!r}, {hi!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"lo and hi must be finite, got {lo!r}, {hi!r}")
    if lo > hi:
        raise ValueError(f"lo must not exceed hi, got lo = {lo!r} > hi = {hi!r}")
    if isinstance(max_ticks, bool) or not isinstance(max_ticks, int) or max_ticks < 2:
        raise ValueError(f"max_ticks must be an integer >= 2, got {max_ticks!r}")
    return lo, hi


def _linear(lo, hi, max_ticks):
    half_span = 0.5 * hi - 0.5 * lo   # hi - lo may overflow; halves may underflow
    log_span = math.log10(half_span) + math.log10(2.0) if half_span > 0 else \
        math.log10(hi - lo)
    e = math.floor(log_span - math.log10(max_ticks)) - 1
    while True:
        for mantissa in (1, 2, 5):
            step = mantissa * 10.0 ** e
            if step == 0.0:   # below the smallest double
                continue
            first, last = math.ceil(lo / step), math.floor(hi / step)
            if last - first + 1 > max_ticks + 2:
                continue
            ticks = [_decimal(k, mantissa, e) for k in range(first - 1, last + 2)]
            ticks = [t for t in ticks if lo <= t <= hi]
            if len(ticks) <= max_ticks:
                return ticks or [lo]
        e += 1


def _log(lo, hi, max_ticks):
    e_lo = math.ceil(math.log10(lo))
    while _power(e_lo - 1) >= lo:
        e_lo -= 1
    while _power(e_lo) < lo:
        e_lo += 1
    e_hi = math.floor(math.log10(hi))
    while _power(e_hi + 1) <= hi:
        e_hi += 1
    while _power(e_hi) > hi:
        e_hi -= 1
    if math.log10(hi) - math.log10(lo) < 2.0:
        ticks = sorted(t for e in range(e_lo - 1, e_hi + 2) for m in (1, 2, 5)
                       if lo <= (t := _decimal(1, m, e)) <= hi)
        if 2 <= len(ticks) <= max_ticks:
            return ticks
    scale = 1
    while True:
        for step in (s * scale for s in _DECADE_STEPS):
            exponents = [e for e in range(e_lo, e_hi + 1) if e % step == 0]
            if len(exponents) <= max_ticks:
                if len(exponents) < 2 and e_hi > e_lo:
                    # few ticks allowed over many decades: evenly from the lowest power
                    step = -(-(e_hi - e_lo) // (max_ticks - 1))
                    exponents = list(range(e_lo, e_hi + 1, step))
                ticks = [_power(e) for e in exponents]
                return ticks if len(ticks) >= 2 else _linear(lo, hi, max_ticks)
        scale *= 10


def nice_ticks(lo, hi, scale="linear", max_ticks=7):
    """Tick values for a colour bar over [lo, hi].

    Parameters
    ----------
    lo, hi : float
        The bar's range, lo <= hi (finite; lo > 0 for ``scale="log"``).
    scale : {"linear", "log"}
        Linear: multiples of 1, 2 or 5 x 10^k. Log: powers of ten (thinned to every n-th
        decade over many decades, with 2 and 5 x 10^k over less than two decades).
    max_ticks : int
        At most this many ticks (>= 2).

    Returns
    -------
    list of float
        Increasing values inside [lo, hi]; one tick, lo, when lo == hi.

    Raises
    ------
    ValueError
        Naming the argument: lo, hi (not finite, lo > hi, lo <= 0 on a log scale), scale,
        max_ticks.
    """
    lo, hi = _check(lo, hi, max_ticks)
    if scale not in ("linear", "log"):
        raise ValueError(f"scale must be 'linear' or 'log', got {scale!r}")
    if scale == "log" and lo <= 0.0:
        raise ValueError(f"lo must be > 0 on a log scale, got lo = {lo!r}")
    if lo == hi:
        return [lo]
    return _linear(lo, hi, max_ticks) if scale == "linear" else _log(lo, hi, max_ticks)


def tick_label(value):
    """A short label for a tick: the shortest decimal that reads back as ``value``, in
    positional form ("0.5", "250", "1.00000002") when that is at most 6 characters or no
    longer than the exponent form, else the exponent form ("2e-12", "1e+30", "1.5e+6").

    Parameters
    ----------
    value : float
        A finite number.

    Returns
    -------
    str
        The label; ``float(label) == value``.

    Raises
    ------
    ValueError
        If ``value`` is not finite.
    """
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"value must be finite, got {value!r}")
    if value == 0.0:
        return "0"
    d = Decimal(repr(value)).normalize()
    fixed = format(d, "f")
    sign, digits, exponent = d.as_tuple()
    power = len(digits) - 1 + exponent
    mantissa = str(digits[0]) + ("." + "".join(map(str, digits[1:])) if len(digits) > 1
                                 else "")
    sci = f"{'-' if sign else ''}{mantissa}e{'+' if power >= 0 else '-'}{abs(power)}"
    return fixed if len(fixed) <= max(len(sci), 6) else sci
