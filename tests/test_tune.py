"""sim.tune and sim.identify: the tuning rules against their published formulas and worked examples, the margin
design against python-control, the analysis against numbers computed independently with python-control 0.10.2,
the fits and the relay test."""

import math
import warnings
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.optimize

import sim
from sim import identify, tune
from sim.errors import UserError
from sim.identify import discrete_model, ultimate_point
from sim.tune import Infeasible, LoopForm, analyze, design_margin, step_metrics

ROOT = Path(__file__).resolve().parent.parent
TS = 1e-3


# ---------------------------------------------------------------------- the rules
def test_zn_ultimate_on_the_third_order_lag():
    Ku, wu = ultimate_point(control.ss(control.tf([1], [1, 3, 3, 1])))     # continuous: the textbook point
    assert Ku == pytest.approx(8.0, rel=1e-9) and wu == pytest.approx(math.sqrt(3.0), rel=1e-9)
    Kud, wud = ultimate_point(discrete_model(control.tf([1], [1, 3, 3, 1]), 0.0, TS))
    assert Kud == pytest.approx(8.0, rel=0.01) and wud == pytest.approx(math.sqrt(3.0), rel=0.01)
    Tu = 2 * math.pi / wu
    # Ziegler and Nichols (1942): P 0.5 Ku; PI 0.45 Ku, Tu/1.2; PID 0.6 Ku, Tu/2, Tu/8
    assert tune.rule_zn_ultimate("P", Ku, Tu)[0] == pytest.approx(4.0)
    assert tune.rule_zn_ultimate("PI", Ku, Tu)[:2] == pytest.approx((3.6, Tu / 1.2))
    assert tune.rule_zn_ultimate("PID", Ku, Tu) == pytest.approx((4.8, math.pi / math.sqrt(3), Tu / 8))


def test_zn_step_formulas():
    K, T, L = 2.0, 10.0, 2.0                  # a = K L / T = 0.4
    assert tune.rule_zn_step("P", K, T, L)[0] == pytest.approx(2.5)
    assert tune.rule_zn_step("PI", K, T, L)[:2] == pytest.approx((2.25, 6.0))
    assert tune.rule_zn_step("PID", K, T, L) == pytest.approx((3.0, 4.0, 1.0))
    # integrating plant: a = Kv L
    assert tune.rule_zn_step("PID", 0.5, math.inf, 2.0) == pytest.approx((1.2, 4.0, 1.0))
    with pytest.raises(tune.NoRule):
        tune.rule_zn_step("PD", K, T, L)


def test_cohen_coon_formulas():
    K, T, L = 2.0, 10.0, 2.0
    r = L / T
    # Cohen and Coon (1953), in the form of Seborg et al.'s table, re-derived here with tau = L, T
    assert tune.rule_cohen_coon("P", K, T, L)[0] == pytest.approx((T / (K * L)) * (1 + L / (3 * T)))
    kp, Ti, _ = tune.rule_cohen_coon("PI", K, T, L)
    assert kp == pytest.approx(2.2916666666666665) and Ti == pytest.approx(61.2 / 13)    # by hand: 0.5*5*(0.9+1/60)
    kp, _, Td = tune.rule_cohen_coon("PD", K, T, L)
    assert kp == pytest.approx(2.5 * (1.25 + r / 6)) and Td == pytest.approx(2 * (6 - 0.4) / (22 + 0.6))
    kp, Ti, Td = tune.rule_cohen_coon("PID", K, T, L)
    assert (kp, Ti, Td) == pytest.approx((2.5 * (4 / 3 + 0.05), 2 * 33.2 / 14.6, 8 / 11.4))
    with pytest.raises(tune.NoRule):
        tune.rule_cohen_coon("PI", 1.0, math.inf, 1.0)


def test_simc_worked_example_of_skogestads_paper():
    """Skogestad (2003), Example E1: half-rule models of a sixth-order process, tau_c = theta."""
    kp, Ti, _ = tune.rule_simc("PI", 1.0, 2.5, 1.47)
    assert kp == pytest.approx(0.85, abs=0.005) and Ti == pytest.approx(2.5)
    # SOPDT: tau1 = 2, tau2 = 1.2, theta = 0.77 -> series Kc = 1.30, tauI = 2, tauD = 1.2
    kp_i, Ti_i, Td_i = tune.rule_simc("PID", 1.0, 2.0, 0.77, T2=1.2)
    kc, ti, td = 2.0 / (2 * 0.77), 2.0, 1.2
    assert kc == pytest.approx(1.30, abs=0.005)
    assert (kp_i, Ti_i, Td_i) == pytest.approx((kc * (1 + td / ti), ti + td, ti * td / (ti + td)))
    # integrating: Kc = 1/(k' (tau_c + theta)), tauI = 4 (tau_c + theta)
    assert tune.rule_simc("PI", 0.5, math.inf, 1.0)[:2] == pytest.approx((1.0, 8.0))


def test_amigo_formulas_and_their_integrating_limits():
    K, T, L = 1.0, 1.0, 1.0
    kp, Ti, _ = tune.rule_amigo("PI", K, T, L)
    assert kp == pytest.approx(0.15 + (0.35 - 0.25)) and Ti == pytest.approx(0.35 + 13 / 20)
    kp, Ti, Td = tune.rule_amigo("PID", K, T, L)
    assert (kp, Ti, Td) == pytest.approx((0.65, 1.2 / 1.1, 0.5 / 1.3))
    # Astrom and Hagglund's integrating rules are the T -> inf limits with K = Kv T
    Kv, L = 0.2, 0.5
    big = 1e7
    for kind in ("PI", "PID"):
        lim = tune.rule_amigo(kind, Kv, math.inf, L)
        far = tune.rule_amigo(kind, Kv * big, big, L)
        assert far[0] == pytest.approx(lim[0], rel=1e-5)
        assert far[1] == pytest.approx(lim[1], rel=0.01)            # 13.35 L against the published 13.4 L


def test_imc_and_tyreus_luyben_formulas():
    K, T, L, lam = 2.0, 10.0, 2.0, 3.0
    assert tune.rule_imc("PI", K, T, L, lam)[:2] == pytest.approx(((2 * T + L) / (2 * lam * K), T + L / 2))
    assert tune.rule_imc("PID", K, T, L, lam) == pytest.approx(((2 * T + L) / (2 * (lam + L) * K), 11.0,
                                                                 20.0 / 22.0))
    assert tune.rule_imc("PI", 0.5, math.inf, 1.0, 2.0)[:2] == pytest.approx((5 / (0.5 * 9), 5.0))
    assert tune.rule_tyreus_luyben("PI", 8.0, 4.0)[:2] == pytest.approx((2.5, 8.8))
    assert tune.rule_tyreus_luyben("PID", 8.8, 6.3) == pytest.approx((4.0, 13.86, 1.0))


# ------------------------------------ analysis against python-control 0.10.2 numbers, computed independently
def reference_plant():
    return control.c2d(control.ss(control.tf([1], [1, 2, 1])), TS, "zoh")


def test_analysis_reproduces_the_reference_numbers():
    form = LoopForm(TS, 100.0)
    a = analyze(reference_plant(), form, 2.0, 1.0, 0.05, horizon=10.0)
    assert a.gm_db == pytest.approx(86.6167, abs=1e-3)
    assert a.pm_deg == pytest.approx(61.8191, abs=1e-3) and a.wc == pytest.approx(1.08612, rel=1e-4)
    assert a.ms == pytest.approx(1.34976, rel=1e-4)
    assert a.delay_margin == pytest.approx(0.993393, rel=1e-4)
    assert a.step["rise_time"] == pytest.approx(1.313) and a.step["settling_time"] == pytest.approx(5.904)
    assert a.step["overshoot"] == pytest.approx(5.40832, rel=1e-5)
    assert a.stable
    poles = np.sort_complex(a.poles)
    ref = np.sort_complex(np.array([0.900048, 0.999192 + 0.00128182j, 0.999192 - 0.00128182j, 0.999565]))
    assert np.max(np.abs(poles - ref)) < 2e-6


def test_step_metrics_agree_with_python_control_step_info():
    t = np.arange(4000) * 0.005
    sys = control.tf([4.0], [1.0, 1.2, 4.0])
    y = control.step_response(sys, T=t).outputs.ravel()
    ours = step_metrics(t, y, 0.0, 1.0)
    info = control.step_info(y, t, yfinal=1.0)
    assert ours["overshoot"] == pytest.approx(info["Overshoot"], rel=1e-6)
    assert ours["settling_time"] == pytest.approx(info["SettlingTime"], abs=0.006)
    assert ours["rise_time"] == pytest.approx(info["RiseTime"], abs=0.011)


# ---------------------------------------------------------------------- margin design
PLANTS = {
    "first order": control.tf([2.0], [0.5, 1.0]),
    "second order": control.tf([1.0], [1.0, 2.0, 1.0]),
    "third order": control.tf([1.0], [1.0, 3.0, 3.0, 1.0]),
    "with delay": (control.tf([1.0], [1.0, 1.0]), 0.02),
    "integrating": control.tf([4.0], [0.04, 1.0, 0.0]),
}


def independent_margin(P, kp, Ki, Kd, N):
    """The block's documented C(z) = kp + Ki Ts/(z-1) + Kd N/(1 + N Ts/(z-1)) evaluated here, times python-control's
    frequency response of P, margins by python-control on that dense frequency response; stability from the
    poles of the closed loop built from C's polynomial coefficients."""
    om = np.logspace(-3, math.log10(math.pi / TS), 3000)[:-1]
    z = np.exp(1j * om * TS)
    C = kp + Ki * TS / (z - 1) + Kd * N / (1 + N * TS / (z - 1))
    Pr = control.frequency_response(P, om).frdata[0, 0]
    gm, pm, *_ = control.stability_margins(control.frd(C * Pr, om))
    a = N * TS - 1.0                                   # z - 1 + N Ts = z + a
    num = np.polyadd(np.polyadd(kp * np.polymul([1, -1], [1, a]), Ki * TS * np.array([1, a])),
                     Kd * N * np.polymul([1, -1], [1, -1]))
    den = np.polymul([1, -1], [1, a])
    cl = control.feedback(control.ss(control.tf(num, den, TS)) * P, 1)
    return pm, bool(np.all(np.abs(cl.poles()) < 1))


@pytest.mark.parametrize("name", list(PLANTS))
@pytest.mark.parametrize("kind", ["PI", "PID"])
def test_margin_design_meets_the_phase_margin(name, kind):
    plant = PLANTS[name]
    P = discrete_model(*plant, TS) if isinstance(plant, tuple) else discrete_model(plant, 0.0, TS)
    form = LoopForm(TS, 100.0)
    for pm in (45.0, 60.0):
        kp, Ki, Kd, wc = design_margin(P, form, kind, pm)
        pm_pc, stable = independent_margin(P, kp, Ki, Kd, 100.0)
        assert stable
        assert pm_pc == pytest.approx(pm, abs=0.5), (name, kind, kp, Ki, Kd)
    # a given crossover is met too (half the automatic one)
    wc_given = 0.5 * wc
    kp, Ki, Kd, wc = design_margin(P, form, kind, 60.0, wc=wc_given)
    assert wc == wc_given
    pm_pc, _ = independent_margin(P, kp, Ki, Kd, 100.0)
    assert pm_pc == pytest.approx(60.0, abs=0.5)


def test_p_and_pd_designs_meet_the_phase_margin():
    P = discrete_model(PLANTS["integrating"], 0.0, TS)
    form = LoopForm(TS, 100.0)
    kp, Ki, Kd, _ = design_margin(P, form, "P", 70.0)
    assert Ki == 0 and Kd == 0
    assert independent_margin(P, kp, 0, 0, 100.0)[0] == pytest.approx(70.0, abs=0.5)
    kp, Ki, Kd, _ = design_margin(P, form, "PD", 60.0)
    assert Ki == 0 and Kd > 0
    assert independent_margin(P, kp, 0, Kd, 100.0)[0] == pytest.approx(60.0, abs=0.5)


def test_unreachable_margin_reports_the_best_one():
    P = discrete_model(PLANTS["integrating"], 0.0, TS)
    form = LoopForm(TS, 100.0)
    with pytest.raises(Infeasible, match=r"cannot meet PM 95 deg.*best is (\d+) deg") as e:
        design_margin(P, form, "PI", 95.0)        # a PI on an integrator stays below 90 deg
    best = float(e.value.message.rpartition("best is ")[2].split()[0])
    assert 80 <= best < 90
    design_margin(P, form, "PI", best)            # ... and the best one is reachable
    assert e.value.exit_code == 1
    with pytest.raises(UserError, match="cannot place both"):
        design_margin(P, form, "P", 60.0, wc=1.0)


# ---------------------------------------------------------------------- identification
def synthetic(sysc, delay, amplitude=0.5, t_end=10.0, t0=1.0):
    P = discrete_model(sysc, delay, TS)
    t = np.arange(int(round(t_end / TS))) * TS
    u = np.where(t >= t0 - 1e-9, amplitude, 0.0)
    y = control.forced_response(P, T=t, U=u).outputs.ravel()
    return identify.StepExperiment(t, u, y, t0, 0.0, amplitude, "y")


def test_step_fits_recover_the_models_that_made_the_data():
    m = identify.fit_step(synthetic(control.tf([2.0], [1.5, 1.0]), 0.3))
    assert m.kind == "fopdt"
    assert (m.params["K"], m.params["T"], m.params["L"]) == pytest.approx((2.0, 1.5, 0.3), rel=0.01)
    m = identify.fit_step(synthetic(control.tf([1.0], np.polymul([2.0, 1.0], [0.5, 1.0])), 0.2))
    assert m.kind == "sopdt"
    assert (m.params["K"], m.params["T1"], m.params["T2"], m.params["L"]) == pytest.approx((1, 2, 0.5, 0.2),
                                                                                            rel=0.01)
    m = identify.fit_step(synthetic(control.tf([4.0], [0.04, 1.0, 0.0]), 0.0, t_end=2.0, t0=0.2))
    assert m.kind == "integrating"
    assert m.params["Kv"] == pytest.approx(4.0, rel=0.01) and m.params["T"] == pytest.approx(0.04, rel=0.02)


def test_unstable_step_response_is_refused():
    with pytest.raises(UserError, match="unstable"):
        identify.fit_step(synthetic(control.tf([1.0], [1.0, -1.0]), 0.0, t_end=4.0))


def test_relay_on_the_nonlinear_hand_finds_a_point_of_the_nominal_model():
    """The hand's position loop (finger 1) with a fine encoder. The relay's first harmonics give a point of the
    frequency response near -180 deg; it must be the nominal model's point at that frequency (10 % in magnitude,
    10 deg in phase), and the nominal model's phase there must be within 10 deg of -180 (an ultimate point).
    The sampled relay chooses its cycle from whole samples (20 here, 306 rad/s; the model's exact -180 deg
    crossing is at 223 rad/s), so Ku itself is not compared with the model's crossing."""
    from sim.linearize import freqresp
    from sim.plant_models import hand_loop_model
    d = sim.load(ROOT / "diagrams" / "finger_bend.yaml",
                 overrides=["blocks.hand.res_E=0.0001", "blocks.hand.deterministic=true"])
    r = identify.relay_test(d, "pid1")
    Pn = discrete_model(hand_loop_model("position"), 0.0, TS)
    g = freqresp(Pn, [r.wu])[0]
    assert r.Ku == pytest.approx(1.0 / abs(g), rel=0.10)
    assert abs(r.phase_deg + 180) < 10
    assert abs(math.degrees(np.angle(g)) % 360 - 180) < 10
    Ku, wu = ultimate_point(Pn)
    assert 0.5 * wu < r.wu < 2 * wu


def test_relay_errors():
    d = sim.load(ROOT / "diagrams" / "pid_step.yaml")
    with pytest.raises(UserError, match="relay amplitude must be > 0"):
        identify.relay_test(d, "pid", relay=-1.0)
    with pytest.raises(UserError, match="does not oscillate"):
        identify.relay_test(d, "pid", u0=0.0, duration=0.02)


def test_simc_tau_c_keeps_the_first_move_within_the_actuator_limit():
    """tau_c = theta as published when that keeps Kc * step <= u_max; else the smallest tau_c that does, so the
    series Kc = T1/(K (tau_c + theta)) of Skogestad's formula equals u_max/step exactly."""
    assert tune.simc_tau_c(1.0, 2.5, 1.47, u_max=None) == 1.47
    assert tune.simc_tau_c(1.0, 2.5, 1.47, u_max=10.0) == 1.47          # 2.5/(2*1.47) = 0.85 < 10
    K, T1, theta, u_max = 2.0, 1.0, 5e-4, 5.0
    tc = tune.simc_tau_c(K, T1, theta, u_max, step_size=2.0)
    assert T1 / (K * (tc + theta)) * 2.0 == pytest.approx(u_max)
    kv = 4.0                                                             # integrating: Kc = 1/(Kv (tau_c + theta))
    tc = tune.simc_tau_c(kv, math.inf, theta, u_max)
    assert 1.0 / (kv * (tc + theta)) == pytest.approx(u_max)


def test_simc_on_the_almost_delay_free_pid_step_plant_gives_sane_gains():
    """pid_step: 1/(s+1)^2 behind a +-5 V saturation, theta = Ts/2. The published tau_c = theta gave kp 2.5e5;
    with the input bound the series SIMC PID is Kc = 5, tauI = min(T1, 4 (tau_c + theta)), tauD = T2."""
    d = sim.load(ROOT / "diagrams" / "pid_step.yaml")
    (res,), loop, _ = tune.tune(d, "pid", methods=["simc"], kind="PID", run_nonlinear=False)
    p = loop.fopdt.params
    theta = p["L"] + 0.5 * TS
    tc = p["T1"] / (p["K"] * 5.0) - theta
    kc, ti, td = 5.0, min(p["T1"], 4 * (tc + theta)), p["T2"]
    assert (res.Kp, res.Ki, res.Kd) == pytest.approx((kc * (1 + td / ti), kc * (1 + td / ti) / (ti + td),
                                                      kc * (1 + td / ti) * ti * td / (ti + td)), rel=1e-9)
    assert res.analysis.stable and res.analysis.ms < 1.5


def test_simulate_equals_python_controls_forced_response():
    """The tuner's fast simulation of piecewise-constant inputs against python-control, sample by sample."""
    sys = control.feedback(control.c2d(control.ss(control.tf([1, 0.5], [1, 2, 3, 1])), TS) * 5, 1)
    u = np.r_[np.zeros(100), np.full(5000, 2.0), np.full(4900, -1.0)]
    ref = control.forced_response(sys, T=np.arange(u.size) * TS, U=u).outputs
    assert np.max(np.abs(tune.simulate(sys, u)[0] - ref)) < 1e-10
    noisy = np.random.default_rng(0).normal(size=300)        # many changes: the fallback
    ref = control.forced_response(sys, T=np.arange(300) * TS, U=noisy).outputs
    assert np.max(np.abs(tune.simulate(sys, noisy)[0] - ref)) < 1e-12


def test_step_test_from_an_operating_point_replays_the_run_then_steps():
    """--at T: until T the loop is the diagram's own (same u, same y, sample by sample); then u(T) + amplitude."""
    d = sim.load(ROOT / "diagrams" / "pid_step.yaml")
    own = sim.run(d)
    exp = identify.step_test(d, "pid", amplitude=0.5, at=2.0)
    k = 2000
    assert np.array_equal(exp.u[:k], np.asarray(own["pid.u"])[:k])
    assert np.array_equal(exp.y[:k + 1], np.asarray(own["plant.y"])[:k + 1])
    assert np.all(exp.u[k:] == np.asarray(own["pid.u"])[k] + 0.5) and exp.t0 == 2.0


# ---------------------------------------------------------------------- a long dead time as the factor z^-d
def _realized_and_delayed(sysc, delay):
    from sim.linearize import Delayed
    Pr = discrete_model(sysc, delay, TS)                      # the delay as shift states
    Pd = discrete_model(sysc, delay, TS, realize_up_to=0)     # the delay as the factor z^-d
    assert isinstance(Pd, Delayed) and Pd.d == round(delay / TS) and Pr.nstates == Pd.nstates
    return Pr, Pd


@pytest.mark.parametrize("kind", ["PI", "PID"])
def test_a_dead_time_as_an_exact_factor_gives_python_controls_numbers_of_its_realization(kind):
    """P(z) = R(z) z^-d analysed without its shift states against python-control on the realized loop: the
    frequency response, GM/PM and their frequencies (stability_margins 'frd' on the realization), the closed
    loop's poles (feedback of the realization), the step (forced_response), and the same margin design."""
    from sim.linearize import freqresp
    Pr, Pd = _realized_and_delayed(control.tf([2.0], [0.5, 1.0]), 0.012)
    w = np.logspace(-2, math.log10(0.99 * math.pi / TS), 200)
    ref = control.frequency_response(Pr, w).frdata[0, 0]
    assert np.max(np.abs(freqresp(Pd, w) - ref)) < 1e-10
    form = LoopForm(TS, 100.0)
    kp, Ki, Kd, wc = design_margin(Pd, form, kind, 55.0)
    assert (kp, Ki, Kd, wc) == pytest.approx(design_margin(Pr, form, kind, 55.0), rel=1e-9)
    a = analyze(Pd, form, kp, Ki, Kd, horizon=2.0)
    L = form.controller(kp, Ki, Kd) * Pr
    gm, pm, _, wpc, wgc, _ = control.stability_margins(L, method="frd")
    assert a.pm_deg == pytest.approx(pm, abs=1e-3) and a.wc == pytest.approx(wgc, rel=1e-4)
    assert a.gm_db == pytest.approx(20 * math.log10(gm), abs=1e-3) and a.w_gm == pytest.approx(wpc, rel=1e-4)
    assert a.pm_deg == pytest.approx(55.0, abs=0.5)
    cl = control.feedback(L, 1)
    assert np.max(np.abs(np.sort_complex(a.poles) - np.sort_complex(cl.poles()))) < 1e-6
    y = control.forced_response(cl, T=np.arange(2000) * TS, U=np.ones(2000)).outputs
    assert np.max(np.abs(a.y - y)) < 1e-10


def test_a_157_sample_dead_time_is_designed_and_analysed_exactly():
    """The size of the angle loop's first identified model (133.7 e^(-0.1571 s)/(2.752 s + 1) deg/V): the margin
    design's PM checked independently (C(z) written out, python-control's response of the rational part times
    e^{-j w Ts d}, python-control's margins of that), stability from python-control's closed loop of the
    158-state realization, the step against forced_response."""
    sysc = control.tf([133.7], [2.752, 1.0])
    P = discrete_model(sysc, 0.1571, TS, identify.DELAY_STATES_MAX)
    assert P.d == 157
    form = LoopForm(TS, 100.0)
    kp, Ki, Kd, wc = design_margin(P, form, "PI", 60.0)
    om = np.logspace(-3, math.log10(math.pi / TS), 4000)[:-1]
    om = np.union1d(om, np.arange(0.3, math.pi / TS, 0.3))          # the delay turns 0.047 rad per step
    z = np.exp(1j * om * TS)
    Lw = (kp + Ki * TS / (z - 1)) * control.frequency_response(P.sys, om).frdata[0, 0] * z ** -157
    _, pm, *_ = control.stability_margins(control.frd(Lw, om))
    assert pm == pytest.approx(60.0, abs=0.5)
    a = analyze(P, form, kp, Ki, Kd, horizon=3.0)
    cl = control.feedback(form.controller(kp, Ki, Kd) * P.realization(), 1)
    assert a.stable and np.all(np.abs(cl.poles()) < 1)
    y = control.forced_response(cl, T=np.arange(3000) * TS, U=np.ones(3000)).outputs
    assert np.max(np.abs(a.y - y)) < 1e-9


def test_a_step_response_that_runs_into_a_stop_is_fitted_until_the_stop():
    """An integrating plant ramping into a limit (a joint's stop at 70 % of the ramp): fitted up to the stop, it is
    the integrator it is; a settled first-order response quantized like an encoder is not cut."""
    exp = synthetic(control.tf([4.0], [0.05, 1.0, 0.0]), 0.02, amplitude=1.0, t_end=3.0, t0=0.5)
    exp.y = np.minimum(exp.y, 7.0)
    m = identify.fit_step(exp)
    assert m.kind == "integrating" and m.params["Kv"] == pytest.approx(4.0, rel=0.01)
    assert m.fit["stop"] == pytest.approx(0.5 + 0.02 + 0.05 + 7.0 / 4.0, abs=0.01)
    exp = synthetic(control.tf([2.0], [0.3, 1.0]), 0.05, amplitude=1.0, t_end=4.0, t0=0.5)
    exp.y = np.round(exp.y, 2)
    m = identify.fit_step(exp)
    assert m.kind == "fopdt" and m.fit["stop"] is None and m.params["K"] == pytest.approx(2.0, rel=0.01)


def test_an_ultimate_point_made_by_the_sampling_is_flagged():
    """1/(s+1)^2 never reaches -180 deg; sampled at 1 ms the zero-order hold's half sample puts its ultimate point
    at 63.2 rad/s, where half a sample more moves it to 44.7 rad/s (wu ~ 1/sqrt(delay): 63.2/sqrt(2) = 44.7).
    1/(s+1)^3 reaches -180 deg by itself (sqrt(3) rad/s either way) and is not flagged."""
    why = identify.sampling_made_ultimate_point(discrete_model(control.tf([1], [1, 2, 1]), 0.0, TS))
    # the references: python-control's phase crossover of the zero-order-hold model, and the continuous plant with
    # one whole sample of delay (the hold's half sample and half a sample more): 2 atan(w) + w TS = pi
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # python-control falls back to its frequency-response method here
        Ku, _, wu, _ = control.margin(control.c2d(control.tf([1], [1, 2, 1]), TS, "zoh"))
    wu_delayed = scipy.optimize.brentq(lambda w: 2 * math.atan(w) + w * TS - math.pi, 1.0, 1e3)
    assert why and f"Ku = {Ku:.0f}, wu = {wu:.2f} rad/s" in why and f"{wu_delayed:.2f} rad/s" in why
    assert identify.sampling_made_ultimate_point(discrete_model(control.tf([1], [1, 3, 3, 1]), 0.0, TS)) is None
    assert identify.sampling_made_ultimate_point(discrete_model(control.tf([1], [1, 1]), 0.0, TS)) is None


def test_delay_rules_on_a_model_without_dead_time_of_its_own_are_flagged():
    """The force loop's model (10.3/s with a 0.1 ms lag, no dead time): the 1/L rules see only the zero-order hold's
    half sample, L = 0.1 ms (the lag folded) + 0.5 ms, and AMIGO's integrating kp = 0.35/(Kv L) is 56.6 V/N. With
    the position loop's 2.5 ms dead time, or a second lag (the half rule's T2/2 = 0.5 s), nothing is flagged."""
    def loop(kind, params):
        m = identify.model_from_params(kind, params, TS)
        return tune.LoopModel(m.sysd, "step", model=m, fopdt=m)
    force = loop("integrating", {"Kv": 10.3, "T": 1e-4, "L": 0.0})
    why = tune.sampling_made_dead_time(force, TS)
    assert why and "next to no dead time" in why
    kp, Ti, _ = tune.rule_amigo("PI", 10.3, math.inf, 1e-4 + 0.5 * TS)
    assert kp == pytest.approx(0.35 / (10.3 * 6e-4)) and kp == pytest.approx(56.6, abs=0.05)
    assert tune.sampling_made_dead_time(loop("integrating", {"Kv": 3.811, "T": 0.03461, "L": 0.002537}), TS) is None
    assert tune.sampling_made_dead_time(loop("sopdt", {"K": 1.0, "T1": 1.0, "T2": 1.0, "L": 0.0}), TS) is None


# ---------------------------------------------------------------------- a fitted dead time near zero
@pytest.mark.parametrize("sysc, kind, text, kw", [
    (control.tf([2.0], [1.5, 1.0]), "fopdt", "2 / (1.5 s + 1)", {}),
    (control.tf([1.0], np.polymul([2.0, 1.0], [0.5, 1.0])), "sopdt", "1 / ((2 s + 1)(0.5 s + 1))", {}),
    (control.tf([4.0], [0.04, 1.0, 0.0]), "integrating", "4 / (s (0.04 s + 1))", {"t_end": 2.0, "t0": 0.2}),
])
def test_a_fit_of_delay_free_data_has_no_dead_time_and_prints_none(sysc, kind, text, kw):
    """Delay-free plants sampled by python-control: the fit's L was the optimizer's leftover (1e-20 to 2.1e-6 s,
    printed as e^(-2.1e-06 s)); it is exactly 0 in the model, its fits and its text, and the discrete model has
    no delay states (its order is the plant's)."""
    m = identify.fit_step(synthetic(sysc, 0.0, **kw))
    assert m.kind == kind
    assert m.params["L"] == 0.0 and m.delay == 0.0 and m.fit["fits"][kind]["params"][-1] == 0.0
    assert m.describe() == text and "e^(" not in m.describe()
    assert m.sysd.nstates == len(np.ravel(sysc.den[0][0])) - 1


def test_a_real_dead_time_still_prints():
    """Three whole samples (python-control's discrete model of the plant) and a twentieth of a sample (the
    continuous response sampled by hand, 2 (1 - e^{-(t - L)/0.3})): both recovered and printed."""
    m = identify.fit_step(synthetic(control.tf([2.0], [1.5, 1.0]), 0.003))
    assert m.params["L"] == pytest.approx(0.003, rel=1e-3) and "2 e^(-0.003 s) / (1.5 s + 1)" == m.describe()
    L = 0.05 * TS
    t = np.arange(4000) * TS
    y = 2.0 * (1.0 - np.exp(-np.clip(t - 0.5 - L, 0.0, None) / 0.3))
    m = identify.fit_step(identify.StepExperiment(t, (t >= 0.5 - 1e-9) * 1.0, y, 0.5, 0.0, 1.0, "y"))
    assert m.kind == "fopdt" and m.params["L"] == pytest.approx(L, rel=0.01) and m.delay == m.params["L"]
    assert f"e^(-{m.params['L']:.4g} s)" in m.describe() and L > identify.NEGLIGIBLE_DEAD_TIME * TS


# ---------------------------------------------------------------------- the relay cycle's validity flag
DELAY_LOOP = """name: delay-relay
dt: 1.0e-3
duration: 1.0
blocks:
  ref:   {{type: Constant, value: 1.0}}
  pid:   {{type: PID, kp: 0.1, ki: 10.0, kd: 0.0}}
  plant: {{type: LTI, sys: {{tf: [[{K}], {den}], dt: true}}}}
wires:
  - ref.y -> pid.r
  - plant.y -> pid.y
  - pid.u -> plant.u
"""


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")   # the fit's 0.1 ms lags, c2d
@pytest.mark.parametrize("d", [3, 4, 5, 8])
def test_a_relay_cycle_under_10_samples_is_flagged_and_never_recommended(tmp_path, d):
    """The plant y_k = K u_{k-d} (a pure delay of d samples, K = 2) under the relay u_k = u0 - sign(y_k - r):
    u_k = -u_{k-d}, a square wave of period 2 d samples whose first harmonics give |Y1/U1| = K, so by hand
    Tu = 2 d Ts and Ku = 1/K; python-control's margin of K z^-d says the same (GM 1/K at pi/(d Ts)). d = 3, 4
    (6 and 8 samples) are under 10: the relay row is invalid, starred, explained, "valid": false in the JSON and
    not recommended, though it would be if it were valid; d = 5 (10 samples exactly) and 8 are valid."""
    import dataclasses

    from reports.tuning_report import invalid_notes, methods_table
    K = 2.0
    f = tmp_path / f"delay{d}.yaml"
    f.write_text(DELAY_LOOP.format(K=K, den=[1.0] + [0.0] * d))
    diagram = sim.load(f)
    lm = tune.plant_model(diagram, "pid", "relay")
    gm, _, wpc, _ = control.margin(control.tf([K], [1.0] + [0.0] * d, TS))
    assert lm.relay.Tu == pytest.approx(2 * d * TS, rel=1e-9) == pytest.approx(2 * math.pi / wpc, rel=1e-9)
    assert lm.relay.Ku == pytest.approx(1.0 / K, rel=1e-6) == pytest.approx(gm, rel=1e-6)
    results, _, _ = tune.tune(diagram, "pid", methods=["margin", "zn-ultimate", "relay"], kind="PI", loop=lm)
    by = {r.method: r for r in results}
    relay = by["relay"]
    assert (relay.kp, relay.ki) == pytest.approx((1.0 / K / 3.2, 1.0 / K / 3.2 / (2.2 * 2 * d * TS)), rel=1e-6)
    assert by["zn-ultimate"].valid             # the ultimate point is the plant's: only the cycle's length flags
    short = 2 * d < 10
    assert relay.valid is (not short) and relay.as_json()["valid"] is (not short)
    _, rows = methods_table(results)
    assert [row[0] for row in rows] == ["margin", "zn-ultimate", "relay*" if short else "relay"]
    notes = invalid_notes(results)
    if short:
        assert notes == [f"* relay: not recommended, the relay's cycle lasts {2 * d} samples (Tu = {2 * d * TS:g} "
                         f"s): a cycle that short is set by the sampling and the sensor's resolution, not by the "
                         f"plant, so the relay rule is outside its validity here"]
        assert tune.recommend(results)[0].method != "relay"
        assert tune.recommend([relay])[0] is None
        assert tune.recommend([dataclasses.replace(relay, valid=True)])[0].method == "relay"
    else:
        assert notes == [] and tune.recommend([relay])[0] is relay
