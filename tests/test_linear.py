"""Linear blocks against independent references: python-control's own simulation of the discretized system,
closed-form responses, hand-written difference equations and the published numbers of the reference PID loop; every
kernel interpreted against compiled, bit for bit."""

from __future__ import annotations

import copy
import math
import pickle

import control
import numpy as np
import pytest

from blocks.linear import LTI, Gain, Sum, UnitDelay, ZeroOrderHold
from sim.errors import ParameterError
from sim.testing import assert_backends_agree, bits, drive_block


def simulate(block, dt, inputs, backend="interpreted"):
    """Run a block alone: ``inputs`` is a list (one entry per input port) of per-tick sequences."""
    return drive_block(block, list(zip(*inputs)), dt, backend)[0]


def reference(sysd, u, x0=None):
    """python-control's simulation of a discrete system (an independent loop over its matrices)."""
    T = np.arange(len(u)) * sysd.dt
    return control.forced_response(sysd, T, np.asarray(u, dtype=float).T, X0=0 if x0 is None else x0).outputs


RNG = np.random.default_rng(1)
U = RNG.normal(size=400)


# ---------------------------------------------------------------------- LTI: continuous systems, every method
CONT = [([1.0], [1.0, 2.0, 1.0]),                    # the reference loop's plant, strictly proper
        ([2.0, 3.0], [1.0, 0.7, 4.0]),               # a zero, lightly damped
        ([0.5, 1.0, 2.0, 1.0], [1.0, 3.0, 3.5, 2.0])]  # biproper, third order


@pytest.mark.parametrize("method", ["zoh", "foh", "tustin", "bilinear", "euler", "backward_diff"])
@pytest.mark.parametrize("num,den", CONT)
def test_lti_continuous_matches_python_control(method, num, den):
    dt = 0.01
    b = LTI(sys={"tf": [num, den], "dt": None}, method=method)
    y = np.array(simulate(b, dt, [U]))
    sysd = control.c2d(control.ss(control.tf(num, den)), dt, "bilinear" if method == "tustin" else method)
    np.testing.assert_allclose(y, reference(sysd, U), rtol=0, atol=1e-10)


def test_lti_python_control_objects():
    dt = 0.005
    P = control.tf([1.0, 1.0], [1.0, 5.0, 6.0])
    for sys in (P, control.ss(P)):
        y = np.array(simulate(LTI(sys=sys), dt, [U]))
        np.testing.assert_allclose(y, reference(control.c2d(control.ss(P), dt), U), atol=1e-10)


def test_zoh_first_order_step_is_exact_exponential():
    # ZOH is exact for a step input: y(k dt) = 1 - exp(-k dt) for 1/(s+1)
    dt = 0.01
    y = simulate(LTI(sys={"tf": [[1], [1, 1]]}), dt, [[1.0] * 300])
    expected = [1 - math.exp(-k * dt) for k in range(300)]
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-13)


def test_euler_and_tustin_by_hand():
    # 1/(s+a): euler x+ = x + dt(-a x + u), y = x; tustin y_k = c1 y_{k-1} + c2 (u_k + u_{k-1})
    a, dt = 3.0, 0.02
    y = simulate(LTI(sys={"tf": [[1], [1, a]]}, method="euler"), dt, [U])
    x, ref = 0.0, []
    for u in U:
        ref.append(x)
        x = x + dt * (-a * x + u)
    np.testing.assert_allclose(y, ref, atol=1e-13)

    y = simulate(LTI(sys={"tf": [[1], [1, a]]}, method="tustin"), dt, [U])
    c1, c2 = (1 - a * dt / 2) / (1 + a * dt / 2), (dt / 2) / (1 + a * dt / 2)
    yp, up, ref = 0.0, 0.0, []
    for u in U:
        yp = c1 * yp + c2 * (u + up)
        up = u
        ref.append(yp)
    np.testing.assert_allclose(y, ref, atol=1e-12)


def test_zpk_and_ss_forms():
    dt = 0.01
    ref = reference(control.c2d(control.ss(control.tf([2, 6], [1, 2, 5])), dt), U)
    y = simulate(LTI(sys={"zpk": [[-3], ["-1+2j", "-1-2j"], 2]}), dt, [U])
    np.testing.assert_allclose(y, ref, atol=1e-10)
    A, B, C, D = [[0, 1], [-5, -2]], [[0], [1]], [[6, 2]], [[0]]
    y = simulate(LTI(sys={"ss": [A, B, C, D]}), dt, [U])
    np.testing.assert_allclose(y, ref, atol=1e-10)
    y = simulate(LTI(sys={"ss": [A, [0, 1], [6, 2], 0]}), dt, [U])        # flat B, C and scalar D
    np.testing.assert_allclose(y, ref, atol=1e-10)


def test_initial_state():
    dt = 0.01
    A, B, C, D = [[0, 1], [-5, -2]], [[0], [1]], [[6, 2]], [[0.5]]
    b = LTI(sys={"ss": [A, B, C, D]}, x0=[1.0, -2.0])
    y = simulate(b, dt, [U])
    sysd = control.c2d(control.ss(A, B, C, D), dt)
    np.testing.assert_allclose(y, reference(sysd, U, x0=[1.0, -2.0]), atol=1e-10)


# ---------------------------------------------------------------------- LTI: discrete systems given directly
def test_lti_discrete_given_directly():
    num, den, dt = [0.1, 0.05], [1.0, -1.3, 0.45], 0.002
    sysd = control.ss(control.tf(num, den, dt))
    for sys in ({"tf": [num, den], "dt": dt}, control.tf(num, den, dt), sysd):
        y = simulate(LTI(sys=sys), dt, [U])
        np.testing.assert_allclose(y, reference(sysd, U), atol=1e-10)
    # dt: true means "at the block's own sample time"
    y = simulate(LTI(sys={"tf": [num, den], "dt": True}), 0.5, [U])
    np.testing.assert_allclose(y, reference(control.ss(control.tf(num, den, 0.5)), U), atol=1e-10)
    # by hand: y_k = 1.3 y_{k-1} - 0.45 y_{k-2} + 0.1 u_{k-1} + 0.05 u_{k-2}
    ref, y1, y2, u1, u2 = [], 0.0, 0.0, 0.0, 0.0
    for u in U:
        yk = 1.3 * y1 - 0.45 * y2 + 0.1 * u1 + 0.05 * u2
        ref.append(yk)
        y2, y1, u2, u1 = y1, yk, u1, u
    np.testing.assert_allclose(simulate(LTI(sys={"tf": [num, den], "dt": dt}), dt, [U]), ref, atol=1e-12)


def test_discrete_dt_mismatch_is_a_clear_error():
    b = LTI(sys={"tf": [[1], [1, -0.5]], "dt": 0.002})
    b.name = "plant"
    with pytest.raises(ParameterError, match=r"LTI: block plant: the discrete system has dt = 0.002 s but the "
                                             r"block runs every 0.001 s"):
        b.configure(0.001)
    b.configure(0.002)   # equal: fine


# ---------------------------------------------------------------------- the reference loop
def test_reference_plant_coefficients():
    b = LTI(sys={"tf": [[1], [1, 2, 1]]})
    b.configure(1e-3)
    tf = control.ss2tf(b.sysd)
    num, den = tf.num[0][0], tf.den[0][0]
    num, den = num / den[0], den / den[0]
    # the numerator is b1 z + b2 (ss2tf may or may not carry the zero leading coefficient; if it does, it is 0)
    assert len(num) in (2, 3) and (len(num) == 2 or abs(num[0]) < 1e-20), num
    np.testing.assert_allclose(num[-2:], [4.996667921641773e-07, 4.993337908709705e-07], rtol=1e-9)
    np.testing.assert_allclose(den, [1.0, -1.9980009996667505, 0.9980019986673335], rtol=1e-12)


def test_reference_pid_loop_through_the_block():
    """The reference loop: the linear PID loop, with the plant as an LTI block and the PID by hand."""
    Ts, Kp, Ki, Kd, N = 1e-3, 2.0, 1.0, 0.05, 100.0
    plant = LTI(sys={"tf": [[1], [1, 2, 1]]})
    plant.configure(Ts)
    xp = plant.init(1)[0].tolist()
    out, upd = plant.kernels()
    xi = xf = 0.0
    ys = []
    for k in range(10000):
        y = out(k * Ts, xp, None)                 # no feedthrough: the input is not read
        ys.append(y)
        e = 1.0 - y
        d = N * (Kd * e - xf)
        u = Kp * e + xi + d
        xi += Ki * Ts * e
        xf += Ts * d
        xp = upd(k * Ts, xp, u)
    for k, v in [(1, 3.497667541e-06), (10, 2.887189197e-04), (100, 1.359758573e-02), (1000, 0.5501727561),
                 (9999, 0.997412984841)]:
        assert ys[k] == pytest.approx(v, rel=1e-8), k
    assert max(ys) == pytest.approx(1.05408, rel=1e-5)
    assert ys.index(max(ys)) * Ts == pytest.approx(2.569, abs=1e-3)


# ---------------------------------------------------------------------- LTI: bit-identity, feedthrough, kernels
@pytest.mark.parametrize("sys", [
    {"tf": [[1], [1, 2, 1]]},
    {"tf": [[0.5, 1.0, 2.0, 1.0], [1.0, 3.0, 3.5, 2.0]]},
    {"ss": [[[-1, 2, 0], [0, -3, 1], [1, 0, -2]], [[1], [0], [0.5]], [[1, -1, 2]], [[0.25]]]},
    {"tf": [[0.5, 1.0, 2.0, 1.0, 3.0], [1.0, 4.0, 6.0, 4.0, 1.0]]},
])
@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_lti_kernels_agree_on_both_backends(sys, method):
    # orders 2 and 3 (written-out kernels) and 4 (the row-table kernels), with and without feedthrough
    inputs = [(float(v),) for v in RNG.normal(size=300)]
    single = assert_backends_agree(LTI(sys=sys, method=method), inputs, dt=1e-3)
    assert all(type(v) is float for v in single)


def test_written_out_kernels_equal_the_row_table_kernels():
    """The order-1 to 3 kernels take every coefficient, the row table only the non-zero ones: the same values (a zero
    coefficient's term changes at most the sign of a zero result), and both agree with the old generated code."""
    import blocks.linear as lin
    for sys, method in (({"tf": [[1], [1, 2, 1]]}, "zoh"), ({"tf": [[2, 3], [1, 0.7, 4]]}, "tustin"),
                        ({"tf": [[1], [1, 3]]}, "foh"), ({"ss": [[[0, 1], [-5, -2]], [[0], [1]], [[6, 0]], 0]}, "zoh"),
                        ({"tf": [[0.5, 1.0, 2.0, 1.0], [1.0, 3.0, 3.5, 2.0]]}, "zoh"),
                        ({"ss": [[[-1, 2, 0], [0, -3, 1], [1, 0, -2]], [[1], [0], [0.5]], [[1, 0, 2]], 0]}, "euler")):
        b = LTI(sys=sys, method=method)
        b.configure(1e-2)
        table = lin._lti_table(b.Ad, b.Bd, b.Cd, b.Dd)
        x, xt = b.init(1)[0].tolist(), b.init(1)[0].tolist() * 2
        for u in U[:200]:
            assert b.output_kernel(0.0, x, b.params(), u) == lin.lti_output_ss(0.0, xt, table, u)
            b.update_kernel(0.0, x, b.params(), u)
            lin.lti_update_s(0.0, xt, table, u)
            assert x == xt[:len(x)]
    # the reference plant, against its old generated kernels (coefficients as literals, zero terms left out)
    b = LTI(sys={"tf": [[1], [1, 2, 1]]})
    b.configure(1e-3)
    assert np.count_nonzero(b.Cd) == 1 and b.Cd[0, 1] == 1.0 and np.all(b.Ad != 0.0) and np.all(b.Bd != 0.0)
    (a00, a01), (a10, a11) = b.Ad.tolist()
    b0, b1 = b.Bd[:, 0].tolist()
    x0 = x1 = 0.0
    ys = []
    for u in U:
        ys.append(1.0 * x1)
        x0, x1 = a00 * x0 + a01 * x1 + b0 * u, a10 * x0 + a11 * x1 + b1 * u
    assert bits(simulate(b, 1e-3, [U])) == bits(ys)


def test_mimo_matches_python_control_and_is_bit_identical():
    A = [[0, 1], [-2, -0.5]]
    B = [[0, 1], [1, 0.5]]
    C = [[1, 0], [0.5, 1], [0, 0]]
    D = [[0, 0], [0, 0], [0, 0]]
    dt, K = 0.01, 200
    u = RNG.normal(size=(K, 2))
    b = LTI(sys={"ss": [A, B, C, D]})
    assert b.inputs["u"].shape == (2,) and b.outputs["y"].shape == (3,) and b.outputs["y"].feedthrough == ()
    y = np.array(simulate(b, dt, [list(u)]))
    ref = reference(control.c2d(control.ss(A, B, C, D), dt), u)
    np.testing.assert_allclose(y, ref.T, atol=1e-10)
    assert bits(simulate(b, dt, [list(u)], "compiled")) == bits(simulate(b, dt, [list(u)]))
    # one input, three outputs (with feedthrough), and two inputs, one output
    for sys, ins in (({"ss": [A, [[0], [1]], C, [[0], [0], [1]]]}, [(float(r[0]),) for r in u]),
                     ({"ss": [A, B, [[1, 0]], [[0, 0.5]]]}, [(r,) for r in u])):
        blk = LTI(sys=sys)
        ys = assert_backends_agree(blk, ins, dt)
        ref = reference(control.c2d(control.ss(*sys["ss"]), dt), np.array([v[0] for v in ins]))
        np.testing.assert_allclose(np.array(ys).reshape(K, -1).T, np.atleast_2d(ref), atol=1e-10)


def test_feedthrough_declared_from_d():
    assert LTI(sys={"tf": [[1], [1, 2, 1]]}).outputs["y"].feedthrough == ()
    assert LTI(sys={"tf": [[1], [1, 2, 1]]}, method="euler").outputs["y"].feedthrough == ()
    assert LTI(sys={"tf": [[1, 0], [1, 1]]}).outputs["y"].feedthrough == ("u",)
    # tustin, foh and backward_diff give a discrete D != 0 even for a strictly proper plant
    for m in ("tustin", "foh", "backward_diff"):
        b = LTI(sys={"tf": [[1], [1, 2, 1]]}, method=m)
        assert b.outputs["y"].feedthrough == ("u",)
        b.configure(1e-3)
        assert b.Dd[0, 0] != 0.0
    # a discrete system is used as given
    assert LTI(sys={"tf": [[1], [1, -0.5]], "dt": 0.1}).outputs["y"].feedthrough == ()
    assert LTI(sys={"tf": [[1, 0], [1, -0.5]], "dt": 0.1}).outputs["y"].feedthrough == ("u",)


def test_lti_params_are_data_and_pickle():
    import blocks.linear as lin
    b = LTI(sys={"tf": [[1], [1, 2, 1]]})
    b.configure(1e-3)
    assert not b.is_stateless() and b.state_names == ("x0", "x1")
    assert (b.output_kernel, b.update_kernel) == (lin.lti2_output, lin.lti2_update)      # no D: y does not read u
    assert b.params() == lin.LTI2Params(*(float(v) for v in (*b.Ad.ravel(), *b.Bd.ravel(), *b.Cd.ravel(), 0.0)))
    # another system of the same structure: the same kernel functions (compiled once), other data
    c = LTI(sys={"tf": [[3], [1, 0.5, 2]]})
    c.configure(1e-3)
    assert (c.output_kernel, c.update_kernel) == (b.output_kernel, b.update_kernel) and c.params() != b.params()
    big = LTI(sys={"tf": [[0.5, 1.0, 2.0, 1.0, 3.0], [1.0, 4.0, 6.0, 4.0, 1.0]]})     # order 4: the row table
    big.configure(1e-3)
    assert big.state_names == ("x0", "x1", "x2", "x3", "next_x0", "next_x1", "next_x2", "next_x3")
    assert (big.output_kernel, big.update_kernel) == (lin.lti_output_ss, lin.lti_update_s)
    p = big.params()
    assert (p.nx, p.ny) == (4, 1) and p.ptr.dtype == np.int64 and p.coef.dtype == np.float64
    assert p.coef.size == np.count_nonzero(np.hstack([big.Ad, big.Bd])) + np.count_nonzero(np.hstack([big.Cd, big.Dd]))
    out, upd = b.kernels()
    x = b.init(1)[0].tolist()
    assert type(out(0.0, x, 1.0)) is float
    x = upd(0.0, x, 1.0)
    assert all(type(v) is float for v in x)
    for blk in (b, big):
        for clone in (pickle.loads(pickle.dumps(blk)), copy.deepcopy(blk)):
            assert clone.params() == blk.params() if blk is b else np.array_equal(clone.params().coef, p.coef)
            xa, xb = [0.1, 0.2] + [0.0] * (len(blk.state_names) - 2), [0.1, 0.2] + [0.0] * (len(blk.state_names) - 2)
            blk.kernels()[1](0.0, xa, 1.0)
            clone.kernels()[1](0.0, xb, 1.0)
            assert xa == xb


def test_static_gain_system():
    b = LTI(sys={"ss": [[], [], [], 2.5]})
    assert b.order == 0 and b.outputs["y"].feedthrough == ("u",)
    assert simulate(b, 0.1, [[1.0, -2.0]]) == [2.5, -5.0]
    assert b.is_stateless() and b.state_names == ()
    assert simulate(b, 0.1, [[1.0, -2.0]], "compiled") == [2.5, -5.0]


@pytest.mark.parametrize("kwargs,match", [
    ({}, "LTI: sys is required"),
    ({"sys": {"tf": [[1], [1, 1]]}, "method": "tustn"}, "did you mean 'tustin'"),
    ({"sys": {"tf": [[1, 2, 3], [1, 1]]}}, "must be proper"),
    ({"sys": {"tf": [[1], [0, 0]]}}, "denominator must not be zero"),
    ({"sys": {"tf": [[1], [1, float("nan")]]}}, "must be finite"),
    ({"sys": {"tff": [[1], [1, 1]]}}, "unknown key 'tff'; did you mean 'tf'"),
    ({"sys": {"tf": [[1], [1, 1]], "ss": [1, 1, 1, 0]}}, "exactly one of tf, ss, zpk"),
    ({"sys": {"ss": [[[1, 2]], [1], [1], 0]}}, "A must be square"),
    ({"sys": {"ss": [[[1, 0], [0, 1]], [[1], [1]], [[1, 0]], [[0, 0]]]}}, "shapes do not agree"),
    ({"sys": {"zpk": [[], ["-1+2j"], 1]}}, "complex-conjugate pairs"),
    ({"sys": {"tf": [[1], [1, 1]], "dt": -1}}, "sys.dt must be >= 0"),
    ({"sys": {"tf": [[1], [1, 2, 1]]}, "x0": [1.0]}, "x0 must be 2 numbers"),
    ({"sys": "1/(s+1)"}, "sys must be a mapping"),
])
def test_lti_parameter_errors(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        LTI(**kwargs)


# ---------------------------------------------------------------------- Gain, Sum, UnitDelay, ZeroOrderHold
def test_gain():
    g = Gain(k=-2.5)
    assert simulate(g, 0.1, [[1.0, 0.2, -4.0]]) == [-2.5, -2.5 * 0.2, 10.0]
    assert simulate(g, 0.1, [[1.0, 0.2, -4.0]], "compiled") == [-2.5, -2.5 * 0.2, 10.0]
    assert g.outputs["y"].feedthrough == ("u",)
    with pytest.raises(ParameterError, match="Gain: k must be finite, got inf"):
        Gain(k=float("inf"))


def test_sum():
    a, b, c = [1.0, 2.5, -3.0], [0.5, 0.25, 1.0], [10.0, 0.0, 0.1]
    s = Sum(signs="+-+")
    assert list(s.inputs) == ["u1", "u2", "u3"] and s.outputs["y"].feedthrough == ("u1", "u2", "u3")
    assert simulate(s, 1.0, [a, b, c]) == [x - y + z for x, y, z in zip(a, b, c)]
    assert simulate(Sum(signs="--"), 1.0, [a, b]) == [-x - y for x, y in zip(a, b)]
    assert simulate(Sum(signs="-"), 1.0, [a]) == [-x for x in a]
    assert simulate(Sum(signs=3), 1.0, [a, b, c]) == [x + y + z for x, y, z in zip(a, b, c)]
    assert pickle.loads(pickle.dumps(s)).kernels()[0](0, None, 1.0, 2.0, 3.0) == 2.0
    # every arity (the 1-3 input kernels and the *u one) gives the bits of "u1 or -u1, then y +/- u, left to right"
    rng = np.random.default_rng(7)
    for signs in ("+", "-", "++", "+-", "-+", "--", "+-+", "--+", "+-+-", "-+-+-", "++++++-"):
        ticks = [tuple(rng.normal(size=len(signs)) * 10.0 ** rng.integers(-3, 4, len(signs))) for _ in range(50)]
        ticks.append(tuple([-0.0] * len(signs)))
        ref = []
        for us in ticks:
            y = -us[0] if signs[0] == "-" else us[0]
            for ch, v in zip(signs[1:], us[1:]):
                y = y - v if ch == "-" else y + v
            ref.append(float(y))
        assert bits(assert_backends_agree(Sum(signs=signs), ticks)) == bits(ref), signs
    for bad in ("", "+*", "+ -", None):
        with pytest.raises(ParameterError, match="Sum: signs must be a non-empty string"):
            Sum(signs=bad)


def test_unit_delay():
    d = UnitDelay(initial=0.5)
    assert d.outputs["y"].feedthrough == () and not d.is_stateless()
    u = [1.0, 2.0, 3.0, 4.0]
    assert simulate(d, 0.1, [u]) == [0.5, 1.0, 2.0, 3.0]
    assert simulate(d, 0.1, [u], "compiled") == [0.5, 1.0, 2.0, 3.0] and d.state_names == ("x",)
    v = UnitDelay(initial=[1.0, 2.0])
    assert v.inputs["u"].shape == (2,) and v.outputs["y"].shape == (2,) and v.state_names == ("x0", "x1")
    vin = [np.array([3.0, 4.0]), np.array([5.0, 6.0]), np.array([-1.0, 0.5])]
    ys = simulate(v, 0.1, [vin])
    assert np.array_equal(ys[0], [1.0, 2.0]) and np.array_equal(ys[1], [3.0, 4.0])
    assert_backends_agree(v, [(a,) for a in vin])
    # the output handed out is a new array, never changed by the next update or by a reader
    v.configure(0.1)
    out, upd = v.kernels()
    x = v.init(1)[0].tolist()
    y0 = out(0.0, x, vin[0])
    upd(0.0, x, vin[0])
    assert np.array_equal(y0, [1.0, 2.0]) and x == [3.0, 4.0] and all(type(e) is float for e in x)
    y1 = out(0.0, x, vin[1])
    y1[0] = 99.0
    assert x == [3.0, 4.0]
    with pytest.raises(ParameterError, match="UnitDelay: initial must be finite"):
        UnitDelay(initial=float("nan"))


def test_zero_order_hold():
    z = ZeroOrderHold(period=5, offset=2)
    assert (z.period, z.offset) == (5, 2) and z.is_stateless()
    assert simulate(z, 5e-3, [[1.0, 2.0]]) == [1.0, 2.0]
    assert simulate(z, 5e-3, [[1.0, 2.0]], "compiled") == [1.0, 2.0]
    with pytest.raises(ParameterError, match="ZeroOrderHold: offset must be < period, got 5 >= 5"):
        ZeroOrderHold(period=5, offset=5)
    with pytest.raises(ParameterError, match="ZeroOrderHold: period must be >= 1"):
        ZeroOrderHold(period=0)


def test_in_a_diagram_feedback_through_strictly_proper_plant():
    """A loop through a zoh-discretized plant is not an algebraic loop; the engine's run equals the hand loop."""
    engine = pytest.importorskip("sim.engine")
    from blocks.sources import Step
    from sim.diagram import Diagram
    d = Diagram("loop", dt=1e-3, duration=0.5)
    d.add("r", Step(step_time=0.0))
    d.add("e", Sum(signs="+-"))
    d.add("k", Gain(k=4.0))
    d.add("p", LTI(sys={"tf": [[1], [1, 2, 1]]}))
    d.connect("r.y", "e.u1")
    d.connect("p.y", "e.u2")
    d.connect("e.y", "k.u")
    d.connect("k.y", "p.u")
    res = engine.run(d, log=["p.y"])
    y = np.asarray(res["p.y"]).ravel()
    sysd = control.c2d(control.ss(control.tf([1], [1, 2, 1])), 1e-3)
    closed = control.feedback(4.0 * sysd, 1)
    assert len(y) == 500
    np.testing.assert_allclose(y, reference(closed, np.ones(500)), rtol=0, atol=1e-10)


def test_docstrings_document_parameters_and_modules_export_blocks():
    import blocks.linear as lin
    from sim.block import Block
    assert set(lin.__all__) == {"Gain", "Sum", "UnitDelay", "ZeroOrderHold", "LTI"}
    for name in lin.__all__:
        cls = getattr(lin, name)
        assert issubclass(cls, Block)
        docs = cls.parameter_docs()
        assert set(docs) == set(cls.parameters()) and all(docs.values()), name


# ---------------------------------------------------------------------- foh and backward_diff in closed form
def filter_by_hand(b0, b1, a1, u):
    """y_k = a1 y_{k-1} + b0 u_k + b1 u_{k-1} from rest: a first-order discrete filter written out here."""
    yp, up, out = 0.0, 0.0, []
    for uk in u:
        yp = a1 * yp + b0 * uk + b1 * up
        up = uk
        out.append(yp)
    return out


def test_backward_diff_of_a_lag_and_an_integrator_in_closed_form():
    # s -> (z - 1)/(z Ts): 1/(s+a) gives y_k = (y_{k-1} + Ts u_k)/(1 + a Ts); 1/s gives y_k = y_{k-1} + Ts u_k
    a, dt = 3.0, 0.02
    y = simulate(LTI(sys={"tf": [[1], [1, a]]}, method="backward_diff"), dt, [U])
    np.testing.assert_allclose(y, filter_by_hand(dt / (1 + a * dt), 0.0, 1 / (1 + a * dt), U), rtol=0, atol=1e-12)
    y = simulate(LTI(sys={"tf": [[1], [1, 0]]}, method="backward_diff"), dt, [U])
    np.testing.assert_allclose(y, np.cumsum(dt * U), rtol=0, atol=1e-12)


def test_foh_of_a_lag_and_an_integrator_in_closed_form():
    # triangle hold H(z) = (z - 1)^2/(z Ts) Z{G(s)/s^2}. For G = 1/(s+a), with e = exp(-a Ts):
    # H(z) = (b0 z + b1)/(z - e), b0 = (a Ts + e - 1)/(a^2 Ts), b1 = (1 - e - a Ts e)/(a^2 Ts); for G = 1/s the
    # trapezoid, y_k = y_{k-1} + Ts/2 (u_k + u_{k-1})
    a, dt = 3.0, 0.02
    e = math.exp(-a * dt)
    b0, b1 = (a * dt + e - 1) / (a * a * dt), (1 - e - a * dt * e) / (a * a * dt)
    y = simulate(LTI(sys={"tf": [[1], [1, a]]}, method="foh"), dt, [U])
    np.testing.assert_allclose(y, filter_by_hand(b0, b1, e, U), rtol=0, atol=1e-12)
    assert (b0 + b1) / (1 - e) == pytest.approx(1 / a)          # the formula's own DC gain, 1/a as G(0)
    y = simulate(LTI(sys={"tf": [[1], [1, 0]]}, method="foh"), dt, [U])
    np.testing.assert_allclose(y, filter_by_hand(dt / 2, dt / 2, 1.0, U), rtol=0, atol=1e-12)


def test_lti_blocks_with_one_system_share_its_discretization_and_others_do_not():
    """A sweep reloads its diagram per point: the second block with the same system reuses the first one's
    discretization; a system differing in one bit, another method or another step gets its own."""
    from blocks.linear import LTI
    a = LTI(sys={"tf": [[1.0], [1.0, 2.0, 1.0]]})
    a.configure(1e-3)
    b = LTI(sys={"tf": [[1.0], [1.0, 2.0, 1.0]]})
    b.configure(1e-3)
    assert b.params() is a.params() and b.sysd is a.sysd and np.array_equal(b.Ad, a.Ad)
    for other, dt in ((LTI(sys={"tf": [[1.0], [1.0, 2.0, np.nextafter(1.0, 2.0)]]}), 1e-3),
                      (LTI(sys={"tf": [[1.0], [1.0, 2.0, 1.0]]}, method="tustin"), 1e-3),
                      (LTI(sys={"tf": [[1.0], [1.0, 2.0, 1.0]]}), 2e-3)):
        other.configure(dt)
        assert other.params() != a.params()
        ref = control.sample_system(other.sys, dt, method="bilinear" if other.method == "tustin" else "zoh")
        np.testing.assert_array_equal(other.Ad, np.asarray(ref.A))
