"""Sine, Chirp, DisturbanceStep, Product, Lookup1D, DiscreteIntegrator, DiscreteDerivative and TransportDelay
against closed forms (numpy, scipy.signal.chirp, numpy.interp, python-control), their limits, resets and refused
parameters, feedback loops through them, and one diagram of all of them on both backends, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sim
from blocks.discrete import DiscreteDerivative, DiscreteIntegrator, TransportDelay
from blocks.tables import Lookup1D, Product
from blocks.waveforms import Chirp, DisturbanceStep, Sine
from sim.errors import DiagramError, ParameterError, SimulationError
from sim.loader import loads
from sim.testing import bits, drive_block

control = pytest.importorskip("control")


def source(block, dt, K):
    return drive_block(block, [()] * K, dt)[0]


def drive(block, *inputs, dt=1e-3):
    """Outputs of ``block`` (interpreted kernels), one tick per entry of the input lists (one list per port)."""
    return drive_block(block, list(zip(*inputs)), dt)[0]


def lti_response(num, den, dt, u):
    """python-control's response of the discrete transfer function num/den (sample time dt) to u from rest."""
    sys_ = control.tf(num, den, dt)
    return control.forced_response(sys_, T=np.arange(len(u)) * dt, U=np.asarray(u)).outputs


RNG = np.random.default_rng(11)
U = RNG.normal(size=400)


# ---------------------------------------------------------------------- Sine, Chirp, DisturbanceStep
def test_waveforms_are_sources_without_state():
    for b in (Sine(), Chirp(), DisturbanceStep(), DisturbanceStep(stop=1.0)):
        assert b.inputs == {} and list(b.outputs) == ["y"] and b.outputs["y"].feedthrough == ()
        assert b.is_kernel_block() and b.is_stateless()


def test_sine_against_numpy():
    dt, K = 1e-3, 3000
    y = source(Sine(amplitude=2.0, frequency=3.5, phase=0.4, bias=-1.0), dt, K)
    assert all(type(v) is float for v in y)
    t = np.arange(K) * dt
    np.testing.assert_allclose(y, -1.0 + 2.0 * np.sin(2 * np.pi * 3.5 * t + 0.4), rtol=0, atol=1e-12)
    w = 2 * math.pi * 3.5                                    # the documented evaluation, to the bit
    assert y == [-1.0 + 2.0 * math.sin(w * (k * dt) + 0.4) for k in range(K)]
    assert source(Sine(frequency=0.0, phase=math.pi / 2, bias=1.0), dt, 3) == [2.0, 2.0, 2.0]


def test_chirp_against_numpy_and_scipy():
    signal = pytest.importorskip("scipy.signal")
    dt, K = 1e-3, 2500
    f0, f1, T, t0, A, b = 0.5, 30.0, 1.5, 0.4, 0.7, 0.2
    y = np.array(source(Chirp(f0=f0, f1=f1, duration=T, start_time=t0, amplitude=A, bias=b), dt, K))
    t = np.arange(K) * dt
    tau = t - t0
    inside = (np.arange(K) >= 400) & (np.arange(K) < 1900)           # [t0, t0 + T) in ticks
    phi = 2 * np.pi * (f0 * tau + (f1 - f0) / (2 * T) * tau ** 2)
    ref = np.where(inside, b + A * np.sin(phi), b)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-11)
    # scipy's linear chirp is cos(2*pi*(f0*tau + (f1 - f0)/(2*T)*tau**2) + phi): phi = -90 degrees is our sine
    sc = b + A * signal.chirp(tau, f0=f0, t1=T, f1=f1, method="linear", phi=-90.0)
    np.testing.assert_allclose(y[inside], sc[inside], rtol=0, atol=1e-9)
    assert y[400] == b                                           # the sweep starts at phase 0
    # the instantaneous frequency rises linearly: count zero crossings of the first and last 0.25 s
    z = np.flatnonzero(np.diff(np.signbit(y[inside] - b)))
    assert len(z) == pytest.approx(2 * (f0 * T + (f1 - f0) * T / 2), abs=2)


@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.1])
def test_disturbance_step_edges_at_their_ticks(dt):
    K = 300
    for k0, k1 in ((0, 5), (7, 8), (13, 200), (3, 299)):
        y = source(DisturbanceStep(start=k0 * dt, size=-2.5, stop=k1 * dt), dt, K)
        assert y == [-2.5 if k0 <= k < k1 else 0.0 for k in range(K)], (k0, k1)
    assert source(DisturbanceStep(start=10 * dt, size=3.0), dt, K) == [0.0] * 10 + [3.0] * (K - 10)
    assert source(DisturbanceStep(start=10.5 * dt, size=1.0, stop=12.5 * dt), dt, 15) == \
        [0.0] * 11 + [1.0] * 2 + [0.0] * 2                       # between ticks: the first tick after each edge


def test_waveform_parameters_refused():
    cases = [
        (lambda: Sine(amplitude=float("nan")), "Sine: amplitude must be finite, got nan"),
        (lambda: Sine(frequency=-1.0), "Sine: frequency must be >= 0, got -1.0"),
        (lambda: Sine(phase="zero"), "Sine: phase must be a number, got 'zero'"),
        (lambda: Sine(bias=float("inf")), "Sine: bias must be finite, got inf"),
        (lambda: Chirp(duration=0.0), "Chirp: duration must be > 0, got 0.0"),
        (lambda: Chirp(f1=-3), "Chirp: f1 must be >= 0, got -3.0"),
        (lambda: Chirp(start_time=None), "Chirp: start_time must be a number, got None"),
        (lambda: DisturbanceStep(start=1.0, stop=1.0), "DisturbanceStep: stop must be > start"),
        (lambda: DisturbanceStep(size=True), "DisturbanceStep: size must be a number, got True"),
        (lambda: DisturbanceStep(stop=float("nan")), "DisturbanceStep: stop must be finite, got nan"),
    ]
    for make, message in cases:
        with pytest.raises(ParameterError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
            make()


# ---------------------------------------------------------------------- Product
def test_product_multiplies_and_divides_left_to_right():
    a, b, c = RNG.normal(size=50), RNG.normal(size=50), RNG.normal(size=50)
    assert drive(Product("*/"), a, b) == (a / b).tolist()
    assert drive(Product(), a, b) == (a * b).tolist()
    assert drive(Product("/"), a) == (1.0 / a).tolist()
    assert drive(Product("/*"), a, b) == ((1.0 / a) * b).tolist()
    assert drive(Product("**/"), a, b, c) == (a * b / c).tolist()
    assert drive(Product(3), a, b, c) == (a * b * c).tolist()
    p = Product("*/*")
    assert list(p.inputs) == ["u1", "u2", "u3"] and p.outputs["y"].feedthrough == ("u1", "u2", "u3")


def test_product_division_by_zero_is_ieee():
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.array([1.0, -1.0, 1.0, -2.0, 0.0, -0.0, np.inf, np.nan, 3.0])
        d = np.array([0.0, 0.0, -0.0, -0.0, 0.0, 0.0, 0.0, 0.0, np.inf])
        ref = n / d
    for block in (Product("*/"), Product("**/")):
        args = (n, d) if len(block.inputs) == 2 else (n, np.ones_like(n), d)
        y = drive(block, *args)
        assert np.array_equal(y, ref, equal_nan=True)
        assert [math.copysign(1, v) for v in y[:4]] == [1, -1, -1, 1]
    assert drive(Product("/"), [0.0, -0.0]) == [math.inf, -math.inf]


def test_product_division_by_zero_stops_a_run_naming_the_block():
    d = loads("duration: 0.005\nblocks:\n  one: {type: Constant, value: 1.0}\n  zero: {type: Step, step_time: 0.002, "
              "initial: 1.0, final: 0.0}\n  q: {type: Product, ops: '*/'}\nwires: [one.y -> q.u1, zero.y -> q.u2]\n")
    with pytest.raises(SimulationError, match=r"q\.y") as e:
        sim.run(d, backend="interpreted")
    assert e.value.result["q.y"].tolist() == [1.0, 1.0, math.inf]


@pytest.mark.parametrize("ops, message", [("*+", "Product: ops must be a non-empty string of '\\*' and '/'"),
                                          ("", "Product: ops must be a non-empty string"),
                                          (0, "Product: ops must be >= 1, got 0"),
                                          (True, "Product: ops must be a non-empty string"),
                                          (None, "Product: ops must be a non-empty string")])
def test_product_bad_ops(ops, message):
    with pytest.raises(ParameterError, match=message):
        Product(ops)


# ---------------------------------------------------------------------- Lookup1D
BP = [-2.0, -0.5, 0.0, 0.3, 1.0, 4.0]
VAL = [3.0, -1.0, 0.25, 0.25, 2.0, -6.0]


def test_lookup_inside_and_clamped_equals_numpy_interp():
    u = np.concatenate([RNG.uniform(-3.0, 5.0, 2000), BP, [-1e300, 1e300, -0.0]])
    y = drive(Lookup1D(breakpoints=BP, values=VAL), u)
    assert all(type(v) is float for v in y)
    assert bits(y) == bits(np.interp(u, BP, VAL).tolist())


def test_lookup_linear_extrapolation():
    u = np.array([-5.0, -2.5, -2.0, 0.1, 4.0, 4.5, 10.0])
    y = np.array(drive(Lookup1D(breakpoints=BP, values=VAL, extrapolation="linear"), u))
    s0 = (VAL[1] - VAL[0]) / (BP[1] - BP[0])
    s1 = (VAL[-1] - VAL[-2]) / (BP[-1] - BP[-2])
    inside = (u >= BP[0]) & (u <= BP[-1])
    assert np.array_equal(y[inside], np.interp(u[inside], BP, VAL))
    assert y[0] == s0 * (-5.0 - BP[0]) + VAL[0] and y[1] == s0 * (-2.5 - BP[0]) + VAL[0]
    assert y[5] == s1 * (4.5 - BP[-2]) + VAL[-2] and y[6] == s1 * (10.0 - BP[-2]) + VAL[-2]
    assert math.isnan(drive(Lookup1D(breakpoints=BP, values=VAL), [math.nan])[0])


@pytest.mark.parametrize("kwargs, message", [
    (dict(breakpoints=[0, 1, 1, 2], values=[0, 1, 2, 3]),
     r"Lookup1D: breakpoints must be strictly increasing, got breakpoints\[1\] = 1 >= breakpoints\[2\] = 1"),
    (dict(breakpoints=[0, 2, 1], values=[0, 1, 2]), r"Lookup1D: breakpoints must be strictly increasing"),
    (dict(breakpoints=[0, 1, 2], values=[0, 1]), r"Lookup1D: values must hold as many numbers as breakpoints \(3\)"),
    (dict(breakpoints=[1.0], values=[2.0]), "Lookup1D: breakpoints must hold at least 2 numbers, got 1"),
    (dict(breakpoints=[0, float("nan")], values=[0, 1]), "Lookup1D: breakpoints must be finite"),
    (dict(breakpoints=[0, 1], values=[0, float("inf")]), "Lookup1D: values must be finite"),
    (dict(breakpoints="abc", values=[0, 1]), "Lookup1D: breakpoints must be a list of numbers"),
    (dict(breakpoints=[0, 1e-300], values=[-1e300, 1e300]), r"Lookup1D: the slope between breakpoints\[0\] and"),
    (dict(extrapolation="nearest"), "Lookup1D: extrapolation must be one of 'clamp', 'linear'"),
])
def test_lookup_bad_tables(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        Lookup1D(**kwargs)


# ---------------------------------------------------------------------- DiscreteIntegrator
METHOD_TF = {"forward_euler": ([1.0], [1.0, -1.0]), "backward_euler": ([1.0, 0.0], [1.0, -1.0]),
             "trapezoidal": ([0.5, 0.5], [1.0, -1.0])}


@pytest.mark.parametrize("method", list(METHOD_TF))
def test_integrator_against_python_control(method):
    dt, K, x0 = 0.01, 2.5, 0.75
    num, den = METHOD_TF[method]
    ref = lti_response([K * dt * c for c in num], den, dt, U)
    y = drive(DiscreteIntegrator(method=method, gain=K), U, [False] * len(U), dt=dt)
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12)
    # the initial condition is the state's: a constant offset of the response in the linear regime
    y0 = drive(DiscreteIntegrator(method=method, gain=K, initial=x0), U, [False] * len(U), dt=dt)
    np.testing.assert_allclose(y0, ref + x0, rtol=1e-12, atol=1e-12)
    # dt is the block's own sample time: period 4 integrates with 4 base steps
    slow = DiscreteIntegrator(method=method, gain=K)
    slow.period = 4
    np.testing.assert_array_equal(drive(slow, U, [False] * len(U), dt=dt / 4), y)


def test_integrator_feedthrough():
    assert DiscreteIntegrator().outputs["y"].feedthrough == ("reset",)
    for m in ("backward_euler", "trapezoidal"):
        assert DiscreteIntegrator(method=m).outputs["y"].feedthrough == ("u", "reset")
    assert DiscreteIntegrator().inputs["reset"].default is False


@pytest.mark.parametrize("method", list(METHOD_TF))
def test_integrator_limits_clamp_the_state(method):
    dt = 0.1
    u = [1.0] * 20 + [-1.0] * 5                   # up into the upper limit, then straight back
    y = drive(DiscreteIntegrator(method=method, lower=-0.25, upper=0.5), u, [False] * len(u), dt=dt)
    assert max(y) == 0.5 and min(y) >= -0.25
    # no windup: the output leaves the limit on the first sample that sees the reversed input (forward Euler's
    # output sees u one sample late)
    k, step = {"forward_euler": (21, 0.1), "backward_euler": (20, 0.1), "trapezoidal": (20, 0.05)}[method]
    assert y[k - 1] == 0.5 and y[k] == 0.5 - step
    k_hit = y.index(0.5)
    assert y[k_hit:20] == [0.5] * (20 - k_hit)
    y = drive(DiscreteIntegrator(method=method, lower=-0.25, upper=0.5), [-1.0] * 10, [False] * 10, dt=dt)
    assert y[-1] == -0.25


@pytest.mark.parametrize("method", list(METHOD_TF))
def test_integrator_reset_restarts_from_the_initial_condition(method):
    dt, k = 0.01, 150
    reset = [False] * len(U)
    reset[k] = True
    block = dict(method=method, gain=2.0, initial=0.3)
    y = drive(DiscreteIntegrator(**block), U, reset, dt=dt)
    fresh = drive(DiscreteIntegrator(**block), U[k:], [False] * (len(U) - k), dt=dt)
    assert y[k:] == fresh                        # from the reset tick on: a run started at that tick
    plain = drive(DiscreteIntegrator(**block), U, [False] * len(U), dt=dt)
    assert y[:k] == plain[:k]
    if method == "forward_euler":
        assert y[k] == 0.3


@pytest.mark.parametrize("kwargs, message", [
    (dict(method="euler"), "DiscreteIntegrator: method must be one of 'forward_euler', 'backward_euler', "
                           "'trapezoidal', got 'euler'"),
    (dict(gain=float("nan")), "DiscreteIntegrator: gain must be finite, got nan"),
    (dict(gain="2"), "DiscreteIntegrator: gain must be a number, got '2'"),
    (dict(initial=float("inf")), "DiscreteIntegrator: initial must be finite, got inf"),
    (dict(lower=1.0, upper=-1.0, initial=0.0), "DiscreteIntegrator: lower must be <= upper, got lower=1 > upper=-1"),
    (dict(lower=0.0, upper=1.0, initial=2.0), r"DiscreteIntegrator: initial must lie within \[lower, upper\] = "
                                              r"\[0, 1\], got 2"),
    (dict(upper=float("nan")), "DiscreteIntegrator: upper must be finite, got nan"),
])
def test_integrator_bad_parameters(kwargs, message):
    with pytest.raises(ParameterError, match="^" + message):
        DiscreteIntegrator(**kwargs)


# ---------------------------------------------------------------------- DiscreteDerivative
def test_derivative_against_numpy_diff():
    dt, gain = 0.02, 1.5
    y = drive(DiscreteDerivative(gain=gain), U, dt=dt)
    assert y[0] == 0.0                                            # u_{-1} = u_0: no kick
    assert y[1:] == (gain * np.diff(U) / dt).tolist()
    y = drive(DiscreteDerivative(gain=gain, initial_input=2.0), U, dt=dt)
    assert y[0] == gain * (U[0] - 2.0) / dt and y[1:] == (gain * np.diff(U) / dt).tolist()
    ref = lti_response([gain / dt, -gain / dt], [1.0, 0.0], dt, U)      # gain*(z - 1)/(dt*z) from u_{-1} = 0
    np.testing.assert_allclose(drive(DiscreteDerivative(gain=gain, initial_input=0.0), U, dt=dt), ref,
                               rtol=1e-12, atol=1e-9)


def test_derivative_bad_parameters():
    with pytest.raises(ParameterError, match="^DiscreteDerivative: gain must be finite, got inf"):
        DiscreteDerivative(gain=math.inf)
    with pytest.raises(ParameterError, match="^DiscreteDerivative: initial_input must be a number, got 'x'"):
        DiscreteDerivative(initial_input="x")


# ---------------------------------------------------------------------- TransportDelay
@pytest.mark.parametrize("d", [0, 1, 2, 7])
def test_transport_delay_is_z_to_the_minus_d(d):
    y = drive(TransportDelay(delay_samples=d, initial=0.0), U)
    assert y == [0.0] * d + U[:len(U) - d].tolist()
    np.testing.assert_array_equal(y, lti_response([1.0], [1.0] + [0.0] * d, 1e-3, U))
    assert drive(TransportDelay(delay_samples=d, initial=-4.0), U)[:d] == [-4.0] * d


def test_transport_delay_feedthrough_and_state():
    assert TransportDelay(delay_samples=0).outputs["y"].feedthrough == ("u",)
    assert TransportDelay(delay=0.0).outputs["y"].feedthrough == ("u",)
    assert TransportDelay(delay_samples=0).is_stateless()
    for b in (TransportDelay(delay_samples=3), TransportDelay(delay=0.01)):
        assert b.outputs["y"].feedthrough == ()
    b = TransportDelay(delay_samples=3)
    assert b.state_names == ("pos", "out", "ring[0]", "ring[1]", "ring[2]")


@pytest.mark.parametrize("delay, dt, d", [(0.0025, 1e-3, 3), (0.0024, 1e-3, 2), (0.003, 1e-3, 3),
                                          (0.0005, 1e-3, 1), (0.3, 0.1, 3), (1.0, 0.01, 100)])
def test_transport_delay_in_seconds_rounds_to_samples(delay, dt, d):
    b = TransportDelay(delay=delay, initial=1.0)
    y = drive(b, U, dt=dt)
    assert b.samples == d and len(b.state_names) == d + 2
    assert y == [1.0] * d + U[:len(U) - d].tolist()


def test_transport_delay_bad_parameters():
    with pytest.raises(ParameterError, match="^TransportDelay: give exactly one of delay_samples"):
        TransportDelay()
    with pytest.raises(ParameterError, match="^TransportDelay: give exactly one of delay_samples"):
        TransportDelay(delay_samples=2, delay=0.1)
    with pytest.raises(ParameterError, match="^TransportDelay: delay_samples must be >= 0, got -1"):
        TransportDelay(delay_samples=-1)
    with pytest.raises(ParameterError, match="^TransportDelay: delay_samples must be an integer, got 1.5"):
        TransportDelay(delay_samples=1.5)
    with pytest.raises(ParameterError, match="^TransportDelay: delay must be finite, got nan"):
        TransportDelay(delay=float("nan"))
    with pytest.raises(ParameterError, match="^TransportDelay: delay must be >= 0, got -0.1"):
        TransportDelay(delay=-0.1)
    with pytest.raises(ParameterError, match="^TransportDelay: initial must be finite, got inf"):
        TransportDelay(delay_samples=1, initial=math.inf)
    with pytest.raises(ParameterError, match="^TransportDelay: delay 0.0004 s rounds to 0 samples at the sample "
                                             "time 0.001 s"):
        drive(TransportDelay(delay=0.0004), [(0.0,)])


# ---------------------------------------------------------------------- linearization (sim.linearize)
LIN = """
duration: 0.01
blocks:
  c: {{type: Constant, value: 1.0}}
  g: {{type: Gain, k: 1.0}}
  b: {{{block}}}
wires: [c.y -> g.u, g.y -> b.u]
"""


@pytest.mark.parametrize("block, num, den", [
    ("type: TransportDelay, delay_samples: 3", [1.0], [1.0, 0.0, 0.0, 0.0]),
    ("type: TransportDelay, delay_samples: 100", [1.0], [1.0] + [0.0] * 100),        # a ring of 100 values
    ("type: TransportDelay, delay: 0.002", [1.0], [1.0, 0.0, 0.0]),
    ("type: TransportDelay, delay_samples: 0", [1.0], [1.0]),
    ("type: DiscreteDerivative, gain: 0.5", [500.0, -500.0], [1.0, 0.0]),           # 0.5*(z - 1)/(dt*z)
    ("type: DiscreteIntegrator, method: trapezoidal, gain: 2.0", [1e-3, 1e-3], [1.0, -1.0]),
])
@pytest.mark.parametrize("t", [0.0, 0.005])
def test_linearization_is_the_blocks_transfer_function(block, num, den, t):
    from sim.linearize import linearize
    model = linearize(loads(LIN.format(block=block)), inputs=["b.u"], outputs=["b.y"], t=t)
    u = U[:120]
    np.testing.assert_allclose(control.forced_response(model, T=np.arange(len(u)) * 1e-3, U=u).outputs,
                               lti_response(num, den, 1e-3, u), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------- loops
LOOP = """
duration: 0.05
blocks:
  r: {{type: Constant, value: 1.0}}
  e: {{type: Sum, signs: "+-"}}
  i: {{type: DiscreteIntegrator, method: {method}, gain: 50.0}}
  d: {{type: TransportDelay, {delay}}}
wires: [r.y -> e.u1, e.y -> i.u, i.y -> d.u, d.y -> e.u2]
"""


def test_feedback_loops_through_the_delays_are_not_algebraic():
    r = sim.run(loads(LOOP.format(method="backward_euler", delay="delay_samples: 2")), backend="interpreted")
    assert r["d.y"][:3].tolist() == [0.0, 0.0, r["i.y"][0]]
    r = sim.run(loads(LOOP.format(method="forward_euler", delay="delay_samples: 0")), backend="interpreted")
    k = np.arange(50)                               # the integrator's own loop, no delay: y_k = 1 - (1 - K*dt)^k
    np.testing.assert_allclose(r["i.y"], 1.0 - (1.0 - 50.0 * 1e-3) ** k, rtol=0, atol=1e-12)
    r = sim.run(loads(LOOP.format(method="trapezoidal", delay="delay: 0.001")), backend="interpreted")
    assert r["d.y"][1] == r["i.y"][0]
    with pytest.raises(DiagramError, match="algebraic loop"):
        loads(LOOP.format(method="backward_euler", delay="delay_samples: 0")).flatten()


# ---------------------------------------------------------------------- both backends
DIAGRAM = """
name: new-blocks
dt: 0.001
duration: 0.4
blocks:
  sine:   {type: Sine, amplitude: 2.6, frequency: 5.0, phase: 0.3, bias: 0.5}
  chirp:  {type: Chirp, f0: 1.0, f1: 40.0, duration: 0.25, start_time: 0.05, amplitude: 0.8}
  load:   {type: DisturbanceStep, start: 0.1, size: -0.5, stop: 0.3}
  table:  {type: Lookup1D, breakpoints: [-2, -1, 0, 1, 2], values: [1, 2, 2.5, 3, 5], extrapolation: linear}
  ratio:  {type: Product, ops: "*/"}
  prod3:  {type: Product, ops: "**/"}
  err:    {type: Sum, signs: "++-"}
  ctrl:   {type: DiscreteIntegrator, method: backward_euler, gain: 20.0, lower: -0.4, upper: 0.25}
  fe:     {type: DiscreteIntegrator, gain: 3.0, initial: 0.2}
  tr:     {type: DiscreteIntegrator, method: trapezoidal, gain: 30.0, lower: -0.3, upper: 0.3}
  lag:    {type: TransportDelay, delay: 0.0025, initial: 0.1}
  short:  {type: TransportDelay, delay_samples: 1}
  wire:   {type: TransportDelay, delay_samples: 0}
  rate:   {type: DiscreteDerivative, gain: 0.01}
  rate0:  {type: DiscreteDerivative, initial_input: 1.0}
  pulse:  {type: Pulse, pulse_period: 0.1, width: 0.002, delay: 0.05}
  kick:   {type: OnDelay, delay: 0.0, threshold: 0.5, latch: false}
wires:
  - sine.y -> table.u
  - sine.y -> ratio.u1
  - table.y -> ratio.u2
  - sine.y -> prod3.u1
  - chirp.y -> prod3.u2
  - table.y -> prod3.u3
  - chirp.y -> err.u1
  - load.y -> err.u2
  - lag.y -> err.u3
  - err.y -> ctrl.u
  - ctrl.y -> wire.u
  - wire.y -> lag.u
  - ctrl.y -> rate.u
  - ratio.y -> fe.u
  - pulse.y -> kick.u
  - kick.y -> fe.reset
  - kick.y -> tr.reset
  - prod3.y -> tr.u
  - tr.y -> short.u
  - short.y -> rate0.u
log: ["*"]
"""


def test_a_diagram_of_the_new_blocks_gives_the_same_bits_on_both_backends():
    pytest.importorskip("numba")
    d = loads(DIAGRAM)
    a = sim.run(d, backend="interpreted")
    b = sim.run(d, backend="compiled")
    assert b.info["backend"] == "compiled" and a.names == b.names
    for name in a.names:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name
    # the run exercised what it should: limits reached, resets taken, the delay in the loop
    assert a["ctrl.y"].max() == 0.25 and a["ctrl.y"].min() == -0.4
    assert a["tr.y"].max() == 0.3 and a["kick.y"].sum() >= 6
    assert np.array_equal(a["lag.y"][3:], a["ctrl.y"][:-3]) and a["lag.y"][:3].tolist() == [0.1] * 3
    assert a["table.y"].min() < 1.0 and a["table.y"].max() > 5.0                    # both extrapolations
