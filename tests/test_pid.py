"""The PID block (blocks/pid.py): transfer functions, anti-windup, reset, tracking, dual form, validation."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

from blocks.pid import PID
from sim.testing import assert_backends_agree, drive_block
from sim.errors import ParameterError

TS = 1e-3
K = 200
METHODS = ("forward_euler", "backward_euler", "trapezoidal")


# ---------------------------------------------------------------------- helpers
def run(pid, r, y, reset=None, track=None, ts=TS):
    """Run the kernels as the engine does: output, then update, every tick. Returns u as an array, and x."""
    pid.configure(ts)
    n = len(y)
    r = [0.0] * n if r is None else [float(v) for v in r]
    reset = [False] * n if reset is None else [bool(v) for v in reset]
    track = [0.0] * n if track is None else [float(v) for v in track]
    out, x = drive_block(pid, list(zip(r, [float(v) for v in y], reset, track)), dt=ts)
    return np.array(out), x


def stepper(pid, ts=TS):
    """(x, step) for driving the PID by hand: ``u = step(t, r, y, reset, track)`` runs output then update."""
    pid.configure(ts)
    x = pid.init(1, None)[0].tolist()
    out, upd = pid.kernels()

    def step(t, *args):
        u = out(t, x, *args)
        upd(t, x, *args)
        return u
    return x, step


def integ_tf(method, ts):
    """The discrete integrator of each method, written down independently of the block."""
    if method == "forward_euler":
        return control.tf([ts], [1, -1], ts)
    if method == "backward_euler":
        return control.tf([ts, 0], [1, -1], ts)
    return control.tf([ts / 2, ts / 2], [1, -1], ts)


def deriv_tf(kd, N, method, ts):
    """Kd*N/(1 + N*F(z)), or the plain difference Kd*(z-1)/(Ts*z) without a filter."""
    if N is None:
        return control.tf([kd / ts, -kd / ts], [1, 0], ts)
    F = integ_tf(method, ts)
    nf, df = np.atleast_1d(F.num[0][0]), np.atleast_1d(F.den[0][0])
    # Kd*N/(1 + N*nf/df) = Kd*N*df/(df + N*nf)
    return control.tf(kd * N * df, np.polyadd(df, N * nf), ts)


def pid_tfs(kp, ki, kd, N, form, integrator, filter_method, b=1.0, c=1.0, ts=TS):
    """(C_r, C_y): u = C_r(z) r - C_y(z) y."""
    if form == "ideal":
        ki, kd = kp * ki, kp * kd
    I = ki * integ_tf(integrator, ts)
    D = deriv_tf(kd, N, filter_method, ts)
    return kp * b + I + c * D, kp + I + D


def tf_response(sys, u, ts=TS):
    T = np.arange(len(u)) * ts
    return np.asarray(control.forced_response(sys, T, u).outputs).ravel()


def impulse(n=K):
    u = np.zeros(n)
    u[0] = 1.0
    return u


LINEAR_CASES = [(form, integ, filt) for form in ("parallel", "ideal") for integ in METHODS
                for filt in METHODS + (None,)]


# ---------------------------------------------------------------------- the reference loop
def test_reference_loop_numbers():
    """the reference loop 1: the closed loop with a ZOH plant reproduces the published samples."""
    pid = PID(kp=2, ki=1, kd=0.05, N=100)
    x, step = stepper(pid)
    P = control.c2d(control.ss(control.tf([1], [1, 2, 1])), TS, "zoh")
    A, B, C = np.asarray(P.A), np.asarray(P.B).ravel(), np.asarray(P.C).ravel()
    xp = np.zeros(2)
    ys = []
    for k in range(10000):
        y = float(C @ xp)
        ys.append(y)
        u = step(k * TS, 1.0, y, False, 0.0)
        xp = A @ xp + B * u
    assert ys[1] == pytest.approx(3.497667541e-06, rel=1e-9)
    assert ys[10] == pytest.approx(2.887189197e-04, rel=1e-9)
    assert ys[100] == pytest.approx(1.359758573e-02, rel=1e-9)
    assert ys[1000] == pytest.approx(0.5501727561, rel=1e-9)
    assert ys[9999] == pytest.approx(0.997412984841, rel=1e-11)


def test_reference_difference_equations_bit_exact():
    """The block is exactly the reference loop's difference equations in that configuration."""
    rng = np.random.default_rng(1)
    r, y = rng.normal(size=K), rng.normal(size=K)
    u_blk, _ = run(PID(kp=2, ki=1, kd=0.05, N=100), r, y)
    Kp, Ki, Kd, N, Ts = 2.0, 1.0, 0.05, 100.0, TS
    xi = xf = 0.0
    u_ref = []
    for k in range(K):
        e = r[k] - y[k]
        d = N * (Kd * e - xf)
        u_ref.append(Kp * e + xi + d)
        xi = xi + Ki * Ts * e
        xf = xf + Ts * d
    assert np.array_equal(u_blk, np.array(u_ref))


def test_reference_transfer_function():
    Cr, Cy = pid_tfs(2, 1, 0.05, 100, "parallel", "forward_euler", "forward_euler")
    ref = control.tf([7, -13.799, 6.7991], np.polymul([1, -1], [1, -0.9]), TS)
    w = np.logspace(-1, math.log10(math.pi / TS) - 0.01, 50)
    assert np.allclose(Cy(np.exp(1j * w * TS)), ref(np.exp(1j * w * TS)), rtol=1e-9)


# ---------------------------------------------------------------------- linear regime vs python-control
@pytest.mark.parametrize("form,integrator,filter_method", LINEAR_CASES)
def test_linear_impulse_and_step_match_tf(form, integrator, filter_method):
    kp, ki, kd, N = 1.7, 3.1, 0.04, (None if filter_method is None else 60.0)
    kw = dict(kp=kp, ki=ki, kd=kd, N=N, form=form, integrator=integrator,
              filter_method=filter_method or "forward_euler")
    _, Cy = pid_tfs(kp, ki, kd, N, form, integrator, filter_method or "forward_euler")
    for sig in (impulse(), np.ones(K)):
        u_blk, _ = run(PID(**kw), None, -sig)          # e = r - y = sig
        u_tf = tf_response(Cy, sig)
        assert np.max(np.abs(u_blk - u_tf)) < 1e-10, (sig[:2], np.max(np.abs(u_blk - u_tf)))


@pytest.mark.parametrize("form,integrator,filter_method", LINEAR_CASES)
def test_setpoint_weights_match_two_input_tf(form, integrator, filter_method):
    rng = np.random.default_rng(7)
    kp, ki, kd, b, c = 0.9, 2.3, 0.03, 0.6, 0.25
    N = None if filter_method is None else 80.0
    fm = filter_method or "forward_euler"
    r, y = rng.normal(size=K), rng.normal(size=K)
    u_blk, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, form=form, integrator=integrator, filter_method=fm, b=b, c=c), r, y)
    Cr, Cy = pid_tfs(kp, ki, kd, N, form, integrator, fm, b=b, c=c)
    u_tf = tf_response(Cr, r) - tf_response(Cy, y)
    assert np.max(np.abs(u_blk - u_tf)) < 1e-10


def test_derivative_on_measurement_is_c_zero():
    rng = np.random.default_rng(3)
    r, y = np.repeat(rng.normal(size=10), 20), rng.normal(size=K)
    a, _ = run(PID(kp=1, ki=2, kd=0.1, derivative_on="measurement"), r, y)
    b, _ = run(PID(kp=1, ki=2, kd=0.1, c=0.0), r, y)
    assert np.array_equal(a, b)
    # no kick on a setpoint step: u jumps by kp*dr only
    u, _ = run(PID(kp=1, ki=0, kd=0.1, N=None, derivative_on="measurement"), np.r_[0.0, np.ones(5)], np.zeros(6))
    assert u[1] - u[0] == pytest.approx(1.0)


def test_infinite_N_is_no_filter():
    rng = np.random.default_rng(4)
    r, y = rng.normal(size=50), rng.normal(size=50)
    a, _ = run(PID(kp=1, ki=1, kd=0.1, N=None), r, y)
    b, _ = run(PID(kp=1, ki=1, kd=0.1, N=math.inf, filter_method="trapezoidal"), r, y)
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------- anti-windup
def first_order_plant_loop(pid, r, n, gain=4.0, reset0=True):
    """Closed loop with y+ = y + Ts*gain*u (a lead screw: position integrates the command)."""
    x, step = stepper(pid)
    y, us, ys = 0.0, [], []
    for k in range(n):
        rs = reset0 and k == 0
        u = step(k * TS, r, y, rs, 0.0)
        us.append(u)
        ys.append(y)
        y = y + TS * gain * u
    return np.array(us), np.array(ys)


def test_clamping_matches_spec_rule():
    """The paper's position loop (docs/method.md section 2), written out here, against the block with N=None and
    clamping at +-u_max."""
    Kp, Ki, Kd, umax, r, n = 0.5, 0.2, 0.02, 3.0, 52.0, 8000
    pid = PID(kp=Kp, ki=Ki, kd=Kd, N=None, lower=-umax, upper=umax, anti_windup="clamping")
    u_blk, y_blk = first_order_plant_loop(pid, r, n)

    def sign(v):
        return (v > 0) - (v < 0)

    I, e_prev, y = 0.0, None, 0.0
    us, gated = [], 0
    for k in range(n):
        e = r - y
        D = 0.0 if e_prev is None else (e - e_prev) / TS       # D = 0 on the first sample after a reset
        v = Kp * e + Ki * I + Kd * D
        u = max(-umax, min(umax, v))
        if abs(v) < umax or sign(e) != sign(v):
            I = I + e * TS
        else:
            gated += 1
        e_prev = e
        us.append(u)
        y = y + TS * 4.0 * u
    us = np.array(us)
    assert gated > 1000                                        # the rule really acted
    assert np.max(np.abs(u_blk - us)) < 1e-9
    # without anti-windup the same loop overshoots much more
    u_none, y_none = first_order_plant_loop(PID(kp=Kp, ki=Ki, kd=Kd, N=None, lower=-umax, upper=umax), r, n)
    assert y_none.max() - r > 5 * max(y_blk.max() - r, 1e-3)


@pytest.mark.parametrize("integrator", METHODS)
def test_clamping_feedthrough_methods(integrator):
    """For backward Euler / trapezoidal a clamped tick drops the current-sample share of the step as well."""
    beta = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}[integrator]
    kp, ki, lo, hi = 1.0, 40.0, -1.0, 1.0
    e = np.r_[np.full(100, 0.5), np.full(100, -0.8)]
    u_blk, _ = run(PID(kp=kp, ki=ki, kd=0.0, lower=lo, upper=hi, anti_windup="clamping", integrator=integrator),
                   None, -e)
    xi, us = 0.0, []
    for ek in e:
        ie = ki * TS * ek
        v0 = kp * ek + xi                                      # the output without this tick's step
        integ = not ((v0 >= hi and ie > 0) or (v0 <= lo and ie < 0))
        I = xi + beta * ie if integ else xi
        v = kp * ek + I
        us.append(min(max(v, lo), hi))
        xi = I + (1 - beta) * ie if integ else I
    assert np.max(np.abs(u_blk - np.array(us))) < 1e-12
    assert u_blk.max() == hi and u_blk.min() == lo


def test_back_calculation_matches_hand_equations():
    kp, ki, kd, N, kb, lo, hi = 0.8, 30.0, 0.01, 100.0, 25.0, -0.5, 2.0
    rng = np.random.default_rng(5)
    e = np.repeat(rng.normal(scale=2.0, size=20), 15)
    u_blk, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, lower=lo, upper=hi, anti_windup="back_calculation", kb=kb),
                   None, -e)
    xi = xf = 0.0
    us = []
    for ek in e:
        d = N * (kd * ek - xf)
        v = kp * ek + xi + d
        u = min(max(v, lo), hi)
        us.append(u)
        xi = xi + ki * TS * ek + kb * TS * (u - v)
        xf = xf + TS * d
    us = np.array(us)
    assert np.max(np.abs(u_blk - us)) < 1e-12
    assert np.any(u_blk == hi) and np.any(u_blk == lo)
    plain, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, lower=lo, upper=hi), None, -e)
    assert not np.allclose(plain, u_blk)


def test_limits_without_anti_windup_saturate_only():
    e = np.ones(100)
    u, _ = run(PID(kp=1, ki=100, kd=0, lower=-2, upper=2), None, -e)
    lin, _ = run(PID(kp=1, ki=100, kd=0), None, -e)
    assert np.array_equal(u, np.clip(lin, -2, 2))


# ---------------------------------------------------------------------- reset
@pytest.mark.parametrize("N", [None, 100.0])
@pytest.mark.parametrize("filter_method", METHODS)
def test_reset_zero_no_derivative_kick_and_integrator_restarts(N, filter_method):
    kp, ki, kd = 2.0, 50.0, 0.3
    n = 60
    e = np.r_[np.full(30, 1.0), np.full(30, 4.0)]          # an error step at the reset tick
    reset = np.zeros(n, bool)
    reset[30] = True
    u, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, filter_method=filter_method), None, -e, reset)
    assert u[30] == pytest.approx(kp * 4.0, abs=1e-12)      # D = 0 and I = 0 (forward Euler: I_k = x_k = 0)
    assert u[31] == pytest.approx(kp * 4.0 + ki * TS * 4.0, abs=1e-12)
    # the reset block equals a fresh block started (and reset) at tick 30
    fresh, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, filter_method=filter_method), None, -e[30:], reset[30:])
    assert np.array_equal(u[30:], fresh)
    # without the reset the error step kicks the derivative
    u_nr, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, filter_method=filter_method), None, -e)
    assert u_nr[30] - kp * 4.0 > 10.0


@pytest.mark.parametrize("integrator", METHODS)
@pytest.mark.parametrize("N", [None, 100.0])
def test_reset_bumpless_keeps_u_continuous(integrator, N):
    kp, ki, kd = 1.5, 20.0, 0.05
    n = 80
    e = np.r_[np.full(40, 0.7), 3.0 + 0.01 * np.arange(40)]
    reset = np.zeros(n, bool)
    reset[40] = True
    reset[60] = True
    pid = PID(kp=kp, ki=ki, kd=kd, N=N, integrator=integrator, reset_mode="bumpless", lower=-10, upper=10)
    u, _ = run(pid, None, -e, reset)
    assert u[40] == u[39] and u[60] == u[59]
    # after the reset the controller integrates again: the next step is kp*de + Ki*Ts*(share of e) + D
    assert abs(u[41] - u[40]) < 1.0 and abs(u[61] - u[60]) < 1.0
    # zero mode on the same signal jumps
    uz, _ = run(PID(kp=kp, ki=ki, kd=kd, N=N, integrator=integrator, lower=-10, upper=10), None, -e, reset)
    assert abs(uz[40] - uz[39]) > 2.0


def test_bumpless_when_saturated():
    pid = PID(kp=1.0, ki=100.0, kd=0.0, lower=-1.0, upper=1.0, anti_windup="clamping", reset_mode="bumpless")
    e = np.r_[np.full(50, 2.0), np.full(50, -0.5)]
    reset = np.zeros(100, bool)
    reset[50] = True
    u, _ = run(pid, None, -e, reset)
    assert u[49] == 1.0 and u[50] == 1.0
    assert u[60] < u[51] < 1.0                                # and it integrates down from there


# ---------------------------------------------------------------------- tracking
def test_tracking_follows_track_signal():
    kt = 50.0
    n = 2000
    track = np.r_[np.full(1000, 2.0), np.full(1000, -1.0)]
    u, _ = run(PID(kp=0.0, ki=0.0, kd=0.0, tracking=True, kt=kt), None, np.zeros(n), None, track)
    # hand equations: u = x; x+ = x + kt*Ts*(track - u)
    x, ref = 0.0, []
    for tr in track:
        ref.append(x)
        x = x + kt * TS * (tr - x)
    assert np.max(np.abs(u - np.array(ref))) < 1e-12
    assert u[999] == pytest.approx(2.0, abs=1e-6) and u[-1] == pytest.approx(-1.0, abs=1e-6)


def test_tracking_with_pi_and_limits():
    kp, ki, kt, lo, hi = 0.5, 10.0, 30.0, -3.0, 3.0
    rng = np.random.default_rng(2)
    e = rng.normal(size=K)
    track = np.full(K, 1.0)
    u_blk, _ = run(PID(kp=kp, ki=ki, kd=0.0, lower=lo, upper=hi, tracking=True, kt=kt), None, -e, None, track)
    xi, us = 0.0, []
    for ek, tr in zip(e, track):
        v = kp * ek + xi
        u = min(max(v, lo), hi)
        us.append(u)
        xi = xi + ki * TS * ek + kt * TS * (tr - u)
    assert np.max(np.abs(u_blk - np.array(us))) < 1e-12


def test_track_ignored_when_tracking_off():
    rng = np.random.default_rng(8)
    y = rng.normal(size=50)
    a, _ = run(PID(kp=1, ki=5, kd=0.01), None, y, None, rng.normal(size=50))
    b, _ = run(PID(kp=1, ki=5, kd=0.01), None, y)
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------- the documented equations, written again
def documented_step(p, x, r, y, reset, track, Ts):
    """The class docstring's difference equations, transcribed literally (slow, independent of the block's code)."""
    xi, xd, up = x
    Ki = p["kp"] * p["ki"] if p["form"] == "ideal" else p["ki"]
    Kd = p["kp"] * p["kd"] if p["form"] == "ideal" else p["kd"]
    bI = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}[p["integrator"]]
    bD = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}[p["filter_method"]]
    lo, hi = p["lower"], p["upper"]
    e, eP, eD = r - y, p["b"] * r - y, p["c"] * r - y
    if reset:
        xd = Kd * eD
        if p["reset_mode"] == "zero":
            xi = 0.0
    g = 1.0 / Ts if p["N"] is None else p["N"] / (1 + p["N"] * bD * Ts)
    D = g * (Kd * eD - xd)
    P = p["kp"] * eP
    I = xi + bI * Ki * Ts * e
    v = P + I + D
    v0 = P + xi + D
    if reset and p["reset_mode"] == "bumpless":
        v, I, v0 = up, up - P - D, up
    integrate = True
    if p["anti_windup"] == "clamping" and ((v0 >= hi and Ki * Ts * e > 0) or (v0 <= lo and Ki * Ts * e < 0)):
        integrate = False
        I, v = (up - P - D, up) if (reset and p["reset_mode"] == "bumpless") else (xi, v0)
    u = min(max(v, lo), hi)
    xi_n = I + ((1 - bI) * Ki * Ts * e if integrate else 0.0)
    if p["anti_windup"] == "back_calculation":
        xi_n += p["kb"] * Ts * (u - v)
    if p["tracking"]:
        xi_n += p["kt"] * Ts * (track - u)
    xd_n = (xd + Ts * D) if p["N"] is not None else Kd * eD
    return u, (xi_n, xd_n, u)


config_st = st.fixed_dictionaries({
    "kp": st.floats(-3, 3), "ki": st.floats(-50, 50), "kd": st.sampled_from([0.0, 0.02, -0.05]),
    "N": st.sampled_from([None, 50.0, 300.0]), "form": st.sampled_from(["parallel", "ideal"]),
    "integrator": st.sampled_from(METHODS), "filter_method": st.sampled_from(METHODS),
    "b": st.sampled_from([1.0, 0.5]), "c": st.sampled_from([1.0, 0.0, 0.3]),
    "lower": st.sampled_from([-math.inf, -1.0, -0.2]), "upper": st.sampled_from([math.inf, 1.5, 0.3]),
    "anti_windup": st.sampled_from(["none", "clamping", "back_calculation"]), "kb": st.sampled_from([0.0, 20.0]),
    "tracking": st.booleans(), "kt": st.sampled_from([5.0, 40.0]),
    "initial_integrator": st.sampled_from([0.0, 0.7]), "initial_derivative": st.sampled_from([0.0, -0.1]),
    "reset_mode": st.sampled_from(["zero", "bumpless"]),
})


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(p=config_st, seed=st.integers(0, 2**32 - 1))
def test_block_equals_documented_equations(p, seed):
    rng = np.random.default_rng(seed)
    n = 120
    r = np.repeat(rng.normal(size=12), 10)
    y = rng.normal(scale=0.5, size=n)
    reset = rng.random(n) < 0.05
    track = rng.normal(size=n)
    u_blk, x_blk = run(PID(**p), r, y, reset, track)
    x = (p["initial_integrator"], p["initial_derivative"], min(max(p["initial_integrator"], p["lower"]), p["upper"]))
    us = []
    for k in range(n):
        u, x = documented_step(p, x, r[k], y[k], reset[k], track[k], TS)
        us.append(u)
    scale = 1.0 + np.max(np.abs(us))
    assert np.max(np.abs(u_blk - np.array(us))) < 1e-9 * scale


# ---------------------------------------------------------------------- one source, two backends
@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(p=config_st, seed=st.integers(0, 2**32 - 1))
def test_interpreted_and_compiled_bit_identical(p, seed):
    """The kernels as Python (state a list of floats) and compiled by numba (state a float64 row) give the same
    bits, outputs and final state, for every option: one compilation serves every configuration (params are data)."""
    rng = np.random.default_rng(seed)
    nk = 80
    r = np.repeat(rng.normal(size=8), 10)
    y = rng.normal(scale=0.5, size=nk)
    reset = rng.random(nk) < 0.06
    track = rng.normal(size=nk)
    inputs = [(float(r[k]), float(y[k]), bool(reset[k]), float(track[k])) for k in range(nk)]
    assert_backends_agree(PID(**p), inputs)


def test_output_leaves_the_state_proper_unchanged():
    """output() writes only the scratch slots: calling it twice before the update changes nothing, and the update
    after it advances once."""
    rng = np.random.default_rng(9)
    r, y = rng.normal(size=40), rng.normal(size=40)
    pid = PID(kp=1, ki=20, kd=0.02, lower=-1, upper=1, anti_windup="back_calculation")
    pid.configure(TS)
    out, upd = pid.kernels()
    x = pid.init(1, None)[0].tolist()
    for k in range(40):
        args = (float(r[k]), float(y[k]), False, 0.0)
        before = x[:3]
        u1 = out(k * TS, x, *args)
        assert x[:3] == before
        assert out(k * TS, x, *args) == u1
        upd(k * TS, x, *args)
    pid = PID(kp=1, ki=20, kd=0)
    x, step = stepper(pid)
    step(0.0, 1.0, 0.0, False, 0.0)
    step(0.0, 1.0, 0.0, False, 0.0)
    assert x[0] == pytest.approx(2 * 20 * TS)


def test_kernels_and_contract():
    pid = PID()
    assert list(pid.inputs) == ["r", "y", "reset", "track"]
    assert list(pid.outputs) == ["u"]
    assert pid.inputs["y"].default is None and pid.inputs["reset"].dtype is bool
    assert pid.output_feedthrough("u") == ("r", "y", "reset", "track")
    assert not pid.is_stateless()
    assert pid.is_kernel_block() and pid.state_names[:3] == ("x_I", "x_D", "u_prev")
    assert pid.init(4, None).shape == (4, len(pid.state_names))
    docs = PID.parameter_docs()
    assert set(docs) == set(PID.parameters()), set(PID.parameters()) ^ set(docs)


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs,message", [
    (dict(kp=float("nan")), "PID: kp must be finite, got nan"),
    (dict(ki=math.inf), "PID: ki must be finite, got inf"),
    (dict(kd="0.1"), "PID: kd must be a number, got '0.1'"),
    (dict(form="paralel"), "did you mean 'parallel'?"),
    (dict(integrator="backward"), "did you mean 'backward_euler'?"),
    (dict(filter_method="trapezoid"), "did you mean 'trapezoidal'?"),
    (dict(anti_windup="clamp"), "did you mean 'clamping'?"),
    (dict(reset_mode="bumples"), "did you mean 'bumpless'?"),
    (dict(N=-5.0), "PID: N must be > 0"),
    (dict(N=0), "PID: N must be > 0"),
    (dict(lower=2.0, upper=1.0), "PID: lower must be <= upper, got lower=2.0 > upper=1.0"),
    (dict(lower=math.inf), "PID: lower must be < inf"),
    (dict(kb=-1.0), "PID: kb must be >= 0, got -1.0"),
    (dict(kt=float("nan")), "PID: kt must be finite, got nan"),
    (dict(tracking="yes"), "PID: tracking must be true or false"),
    (dict(c=0.5, derivative_on="measurement"), "contradicts derivative_on='measurement'"),
    (dict(initial_integrator=float("nan")), "PID: initial_integrator must be finite, got nan"),
])
def test_parameter_validation(kwargs, message):
    with pytest.raises(ParameterError) as ei:
        PID(**kwargs)
    assert message in str(ei.value)
    assert str(ei.value).startswith("PID: ")


def test_unstable_forward_euler_filter_rejected_at_configure():
    pid = PID(kd=0.1, N=3000.0)
    with pytest.raises(ParameterError, match="unstable for N\\*Ts >= 2"):
        pid.configure(1e-3)
    PID(kd=0.1, N=3000.0, filter_method="backward_euler").configure(1e-3)


def test_run_before_configure_is_a_clear_error():
    pid = PID()
    with pytest.raises(ParameterError, match="configure"):
        pid.params()
