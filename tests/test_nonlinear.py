"""Nonlinear blocks against hand-written expressions; their kernels interpreted against compiled, bit for bit."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blocks.nonlinear import Abs, DeadZone, MinMax, Quantizer, RateLimiter, Saturation, Switch
from sim.errors import ParameterError
from sim.testing import bits, drive_block

GRID = [-1e9, -7.5, -5.0, -1.0, -0.5, -0.25, -0.0, 0.0, 0.1, 0.5, 0.999, 1.0, 2.0, 5.0, 5.0000001, 1e12]
floats = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


def both(block, *inputs):
    """(interpreted outputs, compiled outputs) of a stateless block, one tick per entry; inputs are lists of equal
    length, one per input port."""
    ticks = list(zip(*inputs))
    return drive_block(block, ticks)[0], drive_block(block, ticks, backend="compiled")[0]


def assert_identical(scal, comp):
    assert all(type(v) is float for v in scal)
    assert bits(scal) == bits(comp)


def test_saturation():
    s = Saturation(lower=-1.0, upper=2.0)
    scal, arr = both(s, GRID)
    assert scal == [min(max(u, -1.0), 2.0) for u in GRID]
    assert_identical(scal, arr)
    assert both(Saturation(lower=float("-inf"), upper=0.0), [-1e300, 3.0])[0] == [-1e300, 0.0]


def test_saturation_errors():
    with pytest.raises(ParameterError, match=r"^Saturation: lower must be <= upper, got 5 > -5$"):
        Saturation(lower=5, upper=-5)
    with pytest.raises(ParameterError, match="Saturation: upper must be a number"):
        Saturation(upper="high")
    with pytest.raises(ParameterError, match="Saturation: lower must be a number"):
        Saturation(lower=None)


@given(st.lists(floats, min_size=1, max_size=20), floats, floats)
@settings(max_examples=60, deadline=None, derandomize=True)
def test_saturation_property(us, a, b):
    lo, hi = min(a, b), max(a, b)
    scal, arr = both(Saturation(lower=lo, upper=hi), us)
    assert all(lo <= y <= hi for y in scal)
    assert all(y == u for y, u in zip(scal, us) if lo <= u <= hi)
    assert_identical(scal, arr)


def _round_half_away(fr: Fraction) -> int:
    """Exact round-half-away-from-zero of a rational."""
    q = abs(fr)
    n = int(q)                       # floor of |fr|
    if q - n >= Fraction(1, 2):
        n += 1
    return n if fr >= 0 else -n


def test_quantizer_exact_grid_and_ties():
    q = Quantizer(interval=0.5)
    us = [0.25, -0.25, 0.75, -0.75, 0.2, 0.3, 1.0, -1.1, 0.0, 3.74, 3.76]
    scal, arr = both(q, us)
    # interval 0.5 is exact, so (u - origin)/interval is exact and the reference can be computed in rationals
    assert scal == [0.5 * _round_half_away(Fraction(u) / Fraction(0.5)) for u in us]
    assert scal[:4] == [0.5, -0.5, 1.0, -1.0]           # ties go away from zero
    assert_identical(scal, arr)
    scal, arr = both(Quantizer(interval=2.0, origin=0.5), [0.5, 1.4, 1.6, -0.6, -0.4])
    assert scal == [0.5, 0.5, 2.5, -1.5, 0.5]
    assert_identical(scal, arr)


@given(st.lists(floats, min_size=1, max_size=20), st.floats(min_value=1e-3, max_value=10.0))
@settings(max_examples=60, deadline=None, derandomize=True)
def test_quantizer_property(us, interval):
    scal, arr = both(Quantizer(interval=interval), us)
    assert_identical(scal, arr)
    for u, y in zip(us, scal):
        assert abs(y - u) <= interval / 2 * (1 + 1e-9) + 1e-9 * abs(u)
        j = y / interval
        assert abs(j - round(j)) < 1e-6                 # on the grid


def test_quantizer_passes_non_finite_through_and_keeps_huge_values():
    q = Quantizer(interval=0.1)
    us = [float("inf"), float("-inf"), float("nan"), 0.0, 1e300, -3e17, 2.0 ** 60 + 0.25 * 2 ** 9]
    scal, comp = both(q, us)
    assert scal[:2] == [float("inf"), float("-inf")] and math.isnan(scal[2]) and scal[3] == 0.0
    assert bits(scal) == bits(comp)
    # |u/interval| >= 2**52 is an integer already: y = origin + interval*(u/interval), as the exact floor gives
    assert scal[4:] == [0.1 * (u / 0.1) for u in us[4:]]
    scal, comp = both(Quantizer(interval=1e-310), [1.0, -2.5])          # (u - origin)/interval overflows: u
    assert scal == [1.0, -2.5] and bits(scal) == bits(comp)


def test_quantizer_errors():
    with pytest.raises(ParameterError, match="Quantizer: interval must be > 0, got 0.0"):
        Quantizer(interval=0)


def test_dead_zone():
    d = DeadZone(lower=-1.0, upper=0.5)
    scal, arr = both(d, GRID)
    assert scal == [u - 0.5 if u > 0.5 else (u + 1.0 if u < -1.0 else 0.0) for u in GRID]
    assert_identical(scal, arr)
    with pytest.raises(ParameterError, match="DeadZone: lower must be <= upper, got 1 > 0"):
        DeadZone(lower=1, upper=0)


def rate_limit_run(block, us, backend="interpreted"):
    return drive_block(block, [(u,) for u in us], dt=0.01, backend=backend)[0]


def test_rate_limiter_against_hand_loop():
    us = [0.0, 1.0, 1.0, 1.0, 1.0, -3.0, -3.0, -3.0, 0.3, 0.31, 0.5, 0.5]
    ys = rate_limit_run(RateLimiter(rising=20.0, falling=-50.0, initial=0.1), us)
    prev, ref = 0.1, []
    for u in us:
        d = u - prev
        y = prev + 0.2 if d > 0.2 else (prev - 0.5 if d < -0.5 else u)   # 20*0.01, -50*0.01
        ref.append(y)
        prev = y
    assert ys == ref
    assert ys[:2] == [0.0, pytest.approx(0.2)] and ys[4] == pytest.approx(0.8) and ys[5] == pytest.approx(0.3)
    # the compiled kernels give the same bits, and so does the state the update leaves
    U = [float(v) for v in np.random.default_rng(0).normal(size=200)]
    b = RateLimiter(rising=20.0, falling=-50.0, initial=0.1)
    assert b.state_names == ("y_prev",)
    ys, x = drive_block(b, [(u,) for u in U], dt=0.01)
    yc, xc = drive_block(b, [(u,) for u in U], dt=0.01, backend="compiled")
    assert bits(ys) == bits(yc) and x.tobytes() == xc.tobytes() and x[0] == ys[-1]


def test_rate_limiter_errors_and_unlimited():
    for backend in ("interpreted", "compiled"):
        assert rate_limit_run(RateLimiter(rising=float("inf"), falling=float("-inf")), [5.0, -5.0],
                              backend) == [5.0, -5.0]
    with pytest.raises(ParameterError, match=r"RateLimiter: falling must be <= 0 \(a negative slew rate"):
        RateLimiter(falling=2)
    with pytest.raises(ParameterError, match="RateLimiter: rising must be >= 0, got -1"):
        RateLimiter(rising=-1)


@pytest.mark.parametrize("criterion,passes", [
    ("control >= threshold", lambda c: c >= 0.5),
    ("control > threshold", lambda c: c > 0.5),
    ("control != 0", lambda c: c != 0),
])
def test_switch(criterion, passes):
    s = Switch(threshold=0.5, criterion=criterion)
    assert list(s.inputs) == ["u1", "control", "u2"]
    cs = [0.0, 0.2, 0.5, 0.7, -1.0]
    u1, u2 = [1.0, 2.0, 3.0, 4.0, 5.0], [-1.0, -2.0, -3.0, -4.0, -5.0]
    scal, arr = both(s, u1, cs, u2)
    assert scal == [a if passes(c) else b for a, c, b in zip(u1, cs, u2)]
    assert_identical(scal, arr)
    for backend in ("interpreted", "compiled"):                                           # a bool control
        assert drive_block(s, [(1.0, True, 2.0)], backend=backend)[0] == [1.0 if passes(1.0) else 2.0]


def test_switch_errors():
    with pytest.raises(ParameterError, match="Switch: criterion must be one of .*did you mean 'control > threshold'"):
        Switch(criterion="control > treshold")


def test_abs_and_minmax():
    scal, arr = both(Abs(), GRID)
    assert scal == [abs(u) for u in GRID]
    assert_identical(scal, arr)
    a, b, c = [1.0, -2.0, 3.0], [0.5, 4.0, 3.0], [2.0, -3.0, -1.0]
    m = MinMax(function="min", n_inputs=3)
    assert list(m.inputs) == ["u1", "u2", "u3"]
    scal, arr = both(m, a, b, c)
    assert scal == [min(x) for x in zip(a, b, c)]
    assert_identical(scal, arr)
    scal, arr = both(MinMax(function="max", n_inputs=3), a, b, c)
    assert scal == [max(x) for x in zip(a, b, c)]
    assert_identical(scal, arr)
    for f, ref in (("min", min), ("max", max)):
        for n, cols in ((1, [a]), (2, [a, b]), (4, [a, b, c, b])):          # the two-input kernel and *u
            scal, arr = both(MinMax(function=f, n_inputs=n), *cols)
            assert scal == [ref(x) for x in zip(*cols)]
            assert_identical(scal, arr)
    with pytest.raises(ParameterError, match="MinMax: function must be one of 'min', 'max', got 'mean'"):
        MinMax(function="mean")


def test_every_block_is_a_kernel_block():
    for b in (Saturation(), Quantizer(), DeadZone(), Switch(), Abs(), MinMax()):
        assert b.is_kernel_block() and b.is_stateless() and b.state_names == ()
    r = RateLimiter()
    assert r.is_kernel_block() and not r.is_stateless()


def test_docstrings_document_parameters():
    for cls in (Saturation, Quantizer, DeadZone, RateLimiter, Switch, MinMax):
        docs = cls.parameter_docs()
        assert set(docs) == set(cls.parameters()), cls
        assert all(docs.values()), cls
