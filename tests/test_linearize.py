"""sim.linearize against python-control models built by hand, and against small steps on the nonlinear diagram."""

import math
from pathlib import Path

import control
import numpy as np
import pytest

import sim
from sim.errors import UserError
from sim.linearize import freqresp, linearize, operating_point, pid_state_space, plant_seen_by

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = ROOT / "diagrams" / "pid_step.yaml"
TS = 1e-3


def reference_models():
    """The reference loop (plant 1/(s+1)^2) by hand: ZOH plant and the PID's parallel forward-Euler C(z) as a
    transfer function."""
    Pd = control.c2d(control.ss(control.tf([1], [1, 2, 1])), TS, "zoh")
    z = control.tf([1, 0], [1], TS)
    Kp, Ki, Kd, N = 2.0, 1.0, 0.05, 100.0
    C = Kp + Ki * TS / (z - 1) + Kd * N / (1 + N * TS / (z - 1))
    return Pd, C


def close(a, b, tol=1e-9):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)) <= tol


W = np.logspace(-2, math.log10(0.99 * math.pi / TS), 60)


def test_loop_opened_at_the_feedback_wire_is_minus_c_times_p():
    d = sim.load(PID_STEP)
    op = operating_point(d, t=None)                      # the end of the run: inside the saturation's range
    H, how = linearize(d, open_at="plant.y -> pid.y", op=op, return_info=True)
    Pd, C = reference_models()
    L = control.ss(C) * Pd
    assert close(-freqresp(H, W), freqresp(L, W))
    # impulse responses (Markov parameters) agree too
    n = 300
    h1 = control.impulse_response(H, T=np.arange(n) * TS).outputs.ravel()
    h2 = control.impulse_response(L, T=np.arange(n) * TS).outputs.ravel()
    assert np.max(np.abs(h1 + h2)) <= 1e-9 * np.max(np.abs(h2))
    assert how == {"ref": "none", "pid": "exact", "sat": "finite differences", "plant": "exact"}


def test_plant_seen_by_the_pid_is_the_zoh_plant():
    d = sim.load(PID_STEP)
    P = plant_seen_by(d, "pid", t=None)
    Pd, _ = reference_models()
    assert close(freqresp(P, W), freqresp(Pd, W))
    assert P.nstates == 2                              # PID and source states were pruned


def test_closed_loop_model_reproduces_reference_samples():
    d = sim.load(PID_STEP)
    T = linearize(d, inputs=["pid.r"], outputs=["plant.y"], t=None)
    y = control.step_response(T, T=np.arange(10000) * TS).outputs.ravel()
    ref = {1: 3.497667541e-06, 10: 2.887189197e-04, 100: 1.359758573e-02, 1000: 0.5501727561,
           9999: 0.997412984841}
    for k, v in ref.items():
        assert y[k] == pytest.approx(v, rel=1e-9, abs=1e-15)


def test_pid_model_matches_the_reference_transfer_function():
    A, B, C, D = pid_state_space(2.0, 1.0, 0.05, 100.0, TS, inputs="e")
    zs = np.exp(1j * W * TS)
    num = 7 * zs ** 2 - 13.799 * zs + 6.7991
    den = (zs - 1) * (zs - 0.9)
    assert close(freqresp(control.ss(A, B, C, D, TS), W), num / den)


@pytest.mark.parametrize("form", ["parallel", "ideal"])
@pytest.mark.parametrize("integrator,filter_method,N", [
    ("forward_euler", "forward_euler", 100.0), ("backward_euler", "trapezoidal", 50.0),
    ("trapezoidal", "backward_euler", 300.0), ("forward_euler", "forward_euler", None)])
def test_pid_model_equals_the_block_sample_by_sample(form, integrator, filter_method, N):
    """The PID block's own difference equations (scalar kernels) against the linear model, random signals."""
    from blocks.pid import PID
    blk = PID(kp=1.3, ki=0.7, kd=0.04, N=N, form=form, integrator=integrator, filter_method=filter_method,
              b=0.8, c=0.5)
    blk.configure(TS)
    from sim.linearize import pid_model_parameters
    p = pid_model_parameters(blk)
    A, B, C, D = pid_state_space(p["kp"], p["Ki"], p["Kd"], p["N"], TS, p["integrator"], p["filter_method"],
                                 p["b"], p["c"])
    rng = np.random.default_rng(3)
    r, y = rng.normal(size=200), rng.normal(size=200)
    x = blk.init(1, None)[0].tolist()
    out, upd = blk.kernels()
    xs = np.zeros(A.shape[0])
    for k in range(200):
        u = out(k * TS, x, float(r[k]), float(y[k]), False, 0.0)
        upd(k * TS, x, float(r[k]), float(y[k]), False, 0.0)
        ul = C @ xs + D @ np.array([r[k], y[k]])
        xs = A @ xs + B @ np.array([r[k], y[k]])
        assert ul[0] == pytest.approx(u, rel=1e-12, abs=1e-12)


def test_small_step_on_the_nonlinear_diagram_matches_the_linear_prediction():
    """pid_step with a reference of 0.01: the saturation never acts, so the run is the linear model's step."""
    d = sim.load(PID_STEP, overrides=["blocks.ref.value=0.01"])
    op = operating_point(d, t=0.0)
    # the perturbation enters at the reference input; the model runs from the op's state (rest)
    T = linearize(d, inputs=["pid.r"], outputs=["plant.y"], op=op)
    y_lin = 0.01 * control.step_response(T, T=np.arange(10000) * TS).outputs.ravel()
    y = sim.run(d)["plant.y"]
    assert np.max(np.abs(y - y_lin)) <= 1e-12


HAND_OPEN = """
name: hand-open
dt: 1.0e-3
duration: 1.0
blocks:
  u:    {type: Step, step_time: 0.5, initial: 1.0, final: $final}
  hand: {type: HandPlant, object: null, deterministic: true}
wires:
  - u.y -> hand.u1
log: [hand.s1]
params:
  final: 1.0
"""


def test_finite_differences_of_the_hand_match_a_small_step_on_the_plant():
    """The hand's screw moving at a steady speed: finite differences of the plant itself (not a linear block)."""
    d = sim.loader.loads(HAND_OPEN)
    op = operating_point(d, t=0.5)
    P, how = linearize(d, inputs=["hand.u1"], outputs=["hand.s1"], op=op, return_info=True)
    assert how["hand"] == "finite differences"
    du = 0.02
    base = sim.run(d)["hand.s1"]
    stepped = sim.run(sim.loader.loads(HAND_OPEN, overrides=[f"params.final={1.0 + du}"]))["hand.s1"]
    k0 = 500
    n = 300                                                   # 0.3 s: the lever and gravity barely change
    pred = du * control.step_response(P, T=np.arange(n) * TS).outputs.ravel()
    actual = stepped[k0:k0 + n] - base[k0:k0 + n]
    assert np.max(np.abs(actual - pred)) <= 0.01 * np.max(np.abs(actual))
    # and it is the nominal position model's integrator gain G_F/B_emf (mm/s per V) at low frequency
    from sim.plant_models import hand_parameters
    p = hand_parameters()
    slope = (actual[-1] - actual[-101]) / (100 * TS) / du
    assert slope == pytest.approx(p["G_F"] / p["B_emf"], rel=0.01)


def test_errors_are_one_line_user_errors():
    d = sim.load(PID_STEP)
    with pytest.raises(UserError, match="no wire plant.y -> sat.u"):
        linearize(d, open_at="plant.y -> sat.u")
    with pytest.raises(UserError, match="a loop opening is a wire"):
        linearize(d, open_at="plant.y")
    with pytest.raises(UserError, match="neither a float block input nor a signal"):
        linearize(d, inputs=["nope.u"], outputs=["plant.y"])
    with pytest.raises(UserError, match="no block 'pdi'.*did you mean 'pid'"):
        plant_seen_by(d, "pdi")
    with pytest.raises(UserError, match="is a LTI, not a PID"):
        plant_seen_by(d, "plant")
    with pytest.raises(UserError, match="must be >= 0"):
        operating_point(d, t=-1.0)
    multi = sim.load(PID_STEP, overrides=["blocks.sat.period=2"])
    with pytest.raises(UserError, match="multi-rate"):
        operating_point(multi)
