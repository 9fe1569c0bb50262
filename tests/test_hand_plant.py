"""HandPlant (docs/model.md) called directly: integrator against solve_ivp, energy and force balances, self-lock,
determinism, lock draws, parameter errors.

References are computed independently of blocks/hand (tests/hand_reference.py): the kinematics re-derived with
finite differences, scipy's solve_ivp at tight tolerances, hand-computed thresholds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

from blocks.hand import HandPlant
from sim.errors import ParameterError

from hand_reference import (BEMF, DEG, FC0, G, GF, IN, MEQ, MU, QUIET, drds, fgrav, make, member, per_finger, potential,
                            simulate, smin, tip_rz)


# ---------------------------------------------------------------------- integrator against solve_ivp
def _screw_rhs(u, sl, finger=0):
    def f(t, y):
        s, v = y
        Fg = fgrav(s, sl, finger)
        return [v, (GF * u - BEMF * v - Fg - (MU * abs(Fg) + FC0)) / MEQ]   # sliding forward (v > 0)
    return f


@pytest.mark.parametrize("s0, u", [(10.0, 2.0), (43.0, 2.0)])   # pre-lock; a segment through the lock ramp
def test_screw_matches_solve_ivp(s0, u):
    T = 0.6
    ticks = int(T / 1e-3)
    res = {}
    for sub in (10, 40):
        p, x = make(s0=s0, substeps=sub, **QUIET)
        sl = float(x.get("d", "sL_0")[0])
        res[sub], _ = simulate(p, x, ticks + 1, inputs=lambda k, t: {"u1": u})
    t = np.arange(ticks + 1) * 1e-3
    ref = solve_ivp(_screw_rhs(u, sl), (0, T), [s0, 0.0], method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t)
    assert ref.success
    s_ref, v_ref = ref.y
    assert np.all(v_ref[1:] > 0)                       # stays on the smooth (sliding) branch
    if s0 > 40:
        assert s_ref[-1] > sl + 1.0                    # crossed the lock
    err10 = np.max(np.abs(res[10]["s1"] - s_ref))
    err40 = np.max(np.abs(res[40]["s1"] - s_ref))
    verr = np.max(np.abs(res[10]["v1"] - v_ref))
    assert err10 < 2e-3, err10                         # < E's resolution / 5
    assert verr < 0.2, verr                            # mm/s (the start transient has tau = 40 ms)
    assert err40 < err10 / 3                           # first-order convergence in the sub-step


def test_contact_spring_matches_solve_ivp():
    """Finger 2 pushing a free object (no support, no friction) through the contact spring: screw + object."""
    R, rt, m_o = 30.0, 8.0, 0.3e-3
    kc, cc = 5.0, 0.02
    u = 0.5
    # no support and a floor and height out of reach: the object falls freely while it is pushed sideways
    p, x = make(s0=0.0, **{**QUIET, "object": {"radius": R, "position": [0.0, 0.0], "spread": 0.0, "mass": 0.3,
                                                 "height": 1e6, "floor": 1e6},
                           "support": None, "contact": {"mu": 0.0}})
    sl = float(x.get("d", "sL_1")[0])
    # start just touching: object placed so the contact begins at s = 33 mm; run the screw there first
    s_start = 33.0
    r0 = tip_rz(s_start, sl, 1)[0]
    x.set("q", "yo", -90.0 + r0 + R + rt)
    x.set("q", "s_1", s_start)
    x.set("q", "v_1", 0.0)
    x.refresh()
    T = 0.3
    ticks = int(T / 1e-3)
    y0 = float(x.get("q", "yo")[0])
    out, _ = simulate(p, x, ticks + 1, inputs=lambda k, t: {"u2": u}, outs=("s2", "v2", "fn2", "obj"))

    def f(t, y):
        s, v, yo, vy = y
        r = tip_rz(s, sl, 1)[0]
        J = drds(s, sl, 1)
        delta = R + rt - (yo - (-90.0 + r))
        fn = max(0.0, kc * delta + cc * (J * v - vy)) if delta > 0 else 0.0
        Fload = fgrav(s, sl, 1) + J * fn
        a = (GF * u - BEMF * v - Fload - (MU * abs(Fload) + FC0)) / MEQ
        return [v, a, vy, fn / m_o]
    t = np.arange(ticks + 1) * 1e-3
    ref = solve_ivp(f, (0, T), [s_start, 0.0, y0, 0.0], method="Radau", rtol=1e-10,
                    atol=1e-12, t_eval=t, max_step=1e-4)
    assert ref.success
    assert ref.y[1][5:].min() > 0 and np.max([f(tt, yy)[3] for tt, yy in zip(t, ref.y.T)]) > 0   # in contact
    fn_ref = np.array([max(0.0, kc * (R + rt - (yo + 90 - tip_rz(s, sl, 1)[0]))
                           + cc * (drds(s, sl, 1) * v - vy)) for s, v, yo, vy in ref.y.T])
    assert np.max(np.abs(out["s2"] - ref.y[0])) < 2e-3
    assert np.max(np.abs(out["obj"][:, 1] - ref.y[2])) < 5e-3
    assert np.max(np.abs(out["fn2"][20:] - fn_ref[20:])) < 0.05 * fn_ref.max() + 0.02


def test_rotation_joint_matches_analytic():
    """J w' = k u - b w (free joint, no contact): phi(t) = phi0 + (k u/b)(t - tau (1 - exp(-t/tau)))."""
    J, b, k, u = 2e-3, 0.6, 0.2, 1.5
    p, x = make(**QUIET)
    out, _ = simulate(p, x, 800, inputs=lambda kk, t: {"ur1": u, "ur3": -u}, outs=("phi1", "phi3"))
    t = np.arange(800) * 1e-3
    tau = J / b
    ref = 20.0 + (k * u / b) * (t - tau * (1 - np.exp(-t / tau))) / DEG
    assert np.max(np.abs(out["phi1"] - ref)) < 0.02          # deg (0.1 ms sub-steps of a 3.3 ms time constant)
    assert np.max(np.abs(out["phi3"] - np.maximum(0.0, 40.0 - ref))) < 0.02   # symmetric, then the 0-deg stop
    assert out["phi3"].min() == 0.0


# ---------------------------------------------------------------------- energy and force balances
def test_energy_balance_of_the_screw():
    """Motor work = kinetic + potential energy + back-EMF and friction losses (sub-step resolution)."""
    h = 1e-4
    p, x = make(dt=h, substeps=1, **QUIET)
    sl = float(x.get("d", "sL_0")[0])
    ticks = 40000                                   # 4 s: 0 -> ~46 mm, across the lock
    u = lambda k, t: {"u1": 3.0 if t < 3.9 else 1.0}  # noqa: E731
    out, _ = simulate(p, x, ticks + 1, dt=h, inputs=u)
    s, v = out["s1"], out["v1"]
    uu = np.where(np.arange(ticks) * h < 3.9, 3.0, 1.0)
    vp = v[1:]                                       # v+ of each sub-step
    assert vp.min() > 0 and s[-1] > sl + 0.5
    Fg = fgrav(s[:-1], sl)
    W_in = np.sum(GF * uu * vp * h)
    losses = np.sum((BEMF * vp + MU * np.abs(Fg) + FC0) * vp * h)
    dKE = 0.5 * MEQ * (v[-1] ** 2 - v[0] ** 2)
    dPE = potential(s[-1], sl) - potential(s[0], sl)
    assert abs(W_in - losses - dKE - dPE) < 1e-3 * W_in, (W_in, losses, dKE, dPE)
    assert dPE > 0.5 * 0.6 * 30                      # the links were lifted (F_grav ~ 0.6 N over ~45 mm)


def test_load_cell_terms_match_virtual_work():
    """Gravity term = g_i dPE/ds; contact term = K_c F_tip with K_c = (dr/ds)(k_pre (1-lam) + k_post lam);
    L = Q(sum of the terms); lock term = lam (dL + k_sp (s - s_L)+)."""
    p, x = make(**{**QUIET, "s0": [20.0, 45.4, 50.0]})
    out, x = simulate(p, x, 3, inputs=lambda k, t: {"touch1": 2.0, "touch2": 1.5, "touch3": 3.0},
                      outs=tuple(f"{n}{i}" for n in ("L", "s", "Lgrav", "Llock", "Ldrag", "Lcontact", "Lnoise",
                                                      "Ftip", "lock") for i in (1, 2, 3)))
    gains, steps, ksp = (1.00, 1.06, 0.95), (1.5, 1.8, 1.3), (0.05, 0.06, 0.045)
    kpre, kpost = (1.00, 1.03, 0.97), (0.70, 0.66, 0.73)
    for i in range(3):
        f = i + 1
        s, sl = out[f"s{f}"][-1], out[f"lock{f}"][-1]
        assert sl == (44.6, 45.4, 45.0)[i]
        lam = 0.5 * (1 + math.tanh((s - sl) / 0.25))
        assert out[f"Lgrav{f}"][-1] == pytest.approx(gains[i] * fgrav(s, sl, i), rel=1e-6)
        assert out[f"Llock{f}"][-1] == pytest.approx(lam * (steps[i] + ksp[i] * (s - smin(s, sl))), rel=1e-9)
        assert out[f"Ftip{f}"][-1] == (2.0, 1.5, 3.0)[i]
        Kc = drds(s, sl, i) * (kpre[i] * (1 - lam) + kpost[i] * lam)
        assert out[f"Lcontact{f}"][-1] == pytest.approx(Kc * out[f"Ftip{f}"][-1], rel=1e-6)
        total = sum(out[f"{n}{f}"][-1] for n in ("Lgrav", "Llock", "Ldrag", "Lcontact", "Lnoise"))
        assert abs(out[f"L{f}"][-1] - total) <= 0.005 + 1e-12
    # the plant's own contact gain K_c = Lcontact / Ftip: ~1.6 before the lock, ~1.67 just after it (the formula's
    # value: dr/ds rises as the distal link takes over), ~0.4 by 58 mm; and the nominal model agrees with it
    from blocks.hand import nominal
    p, x = make(**{**QUIET, "s0": [20.0, 45.6, 58.0], "lock_mean": 45.0})
    out, _ = simulate(p, x, 2, inputs=lambda k, t: {"touch1": 1.0, "touch2": 1.0, "touch3": 1.0},
                      outs=("Lcontact1", "Lcontact2", "Lcontact3", "Ftip1"))
    Kc = [out[f"Lcontact{i}"][-1] / out["Ftip1"][-1] for i in (1, 2, 3)]
    assert 1.5 < Kc[0] < 1.65 and 1.45 < Kc[1] < 1.75 and 0.3 < Kc[2] < 0.5, Kc
    for i, s in enumerate((20.0, 45.6, 58.0)):
        assert nominal.contact_gain(s, lock=45.0, finger=i + 1) == pytest.approx(Kc[i], rel=1e-9)


def test_support_friction_holds_a_light_push():
    """One finger touching alone: below mu_tab m_o g (0.88 N) the object stays; above it, it slides."""
    R, rt = 30.0, 8.0
    base = {**QUIET, "object": {"radius": R, "spread": 0.0}, "contact": {"k": 5.0, "mu": 0.0}}
    res = {}
    for u in (0.0, 0.30):   # a light pre-load held by the self-lock; and a clear push
        p, x = make(s0=[0.0, 32.0, 0.0], **base)
        sl = float(x.get("d", "sL_1")[0])
        x.set("q", "yo", -90.0 + tip_rz(32.0, sl, 1)[0] + R + rt - 0.1)    # 0.1 mm pre-load: 0.5 N
        x.refresh()
        out, _ = simulate(p, x, 1000, inputs=lambda k, t, u=u: {"u2": u}, outs=("fn2", "obj", "s2"))
        res[u] = out
    weight_friction = 0.3 * 0.3 * G
    light, hard = res[0.0], res[0.30]
    assert np.all(light["fn2"] == pytest.approx(0.5, abs=1e-6)) and 0.5 < weight_friction
    assert np.ptp(light["obj"][:, 1]) == 0.0               # static friction holds it exactly
    assert np.ptp(hard["obj"][:, 1]) > 1.0                 # pushed away
    sliding = hard["fn2"][400:]                            # steady sliding (no fingertip friction here):
    assert abs(sliding.mean() - weight_friction) < 0.01 and np.ptp(sliding) < 0.1   # push = support friction


def test_hanging_object_vertical_balance():
    """Squeezed by three fingers, support removed: the weight hangs on the bristles, sum k_t xi = m g."""
    p, x = make(**{**QUIET, "object": {"radius": 30.0, "spread": 0.0}, "support": {"remove_at": 1.0}},
                s0=[41.1, 32.8, 41.1])
    squeeze = lambda k, t: {f"u{i}": (0.6 if t < 0.9 else 0.0) for i in (1, 2, 3)}  # noqa: E731
    out, x = simulate(p, x, 1300, inputs=squeeze,
                      outs=("obj", "fn1", "fn2", "fn3"))
    fn = np.array([out[f"fn{i}"][-1] for i in (1, 2, 3)])
    assert fn.min() > 3.0 and 0.6 * fn.sum() > 0.3 * G           # inside the friction cones
    z = out["obj"][:, 2]
    assert abs(z[-1] - z[-200]) < 0.02                       # settled
    # vertical friction holds the weight: sum over fingers of f_z = m g, and stays inside the cones
    fz = 2.0 * per_finger(x, "q", "xiz")[0]                    # k_t = 2 N/mm
    # force on the object from finger i is -k_t xi_z,i (z down): sum_i k_t xi_z,i = m_o g
    assert np.sum(fz) == pytest.approx(0.3 * G, rel=0.02)


# ---------------------------------------------------------------------- self-lock
def test_self_lock_holds_under_load_with_zero_command():
    p, x = make(s0=30.0, **QUIET)
    out, _ = simulate(p, x, 1000, inputs=lambda k, t: {"touch1": 40.0, "touch2": 80.0, "touch3": 150.0},
                      outs=("s1", "s2", "s3", "v1", "v2", "v3"))
    for i in (1, 2, 3):
        assert np.all(out[f"s{i}"] == 30.0)
        assert np.all(out[f"v{i}"] == 0.0)


def test_retracting_under_load_needs_the_stiction_voltage():
    """At rest under load F, -G_F u must exceed (mu_sl - 1) F_load + F_c0 to move the screw back."""
    F = 30.0
    sl = 44.6
    Fload = fgrav(30.0, sl) + drds(30.0, sl) * F
    u_star = ((MU - 1) * Fload + FC0) / GF
    moved = {}
    for frac in (0.97, 1.03):
        p, x = make(s0=30.0, **QUIET)
        out, _ = simulate(p, x, 200, inputs=lambda k, t, f=frac: {"touch1": F, "u1": -f * u_star})
        moved[frac] = out["s1"][-1] - 30.0
    assert moved[0.97] == 0.0
    assert moved[1.03] < -1e-4
    # forward the threshold is (mu_sl + 1) F_load + F_c0 (the driving efficiency < 1/2)
    u_fwd = ((MU + 1) * Fload + FC0) / GF
    for frac, moves in ((0.97, False), (1.03, True)):
        p, x = make(s0=30.0, **QUIET)
        out, _ = simulate(p, x, 200, inputs=lambda k, t, f=frac: {"touch1": F, "u1": f * u_fwd})
        assert (out["s1"][-1] > 30.0) == moves


# ---------------------------------------------------------------------- determinism and draws
def test_same_seed_same_bits_and_member_alone():
    kw = dict(object={"radius": 30.0, "spread": 5.0}, s0=[36.0, 28.0, 36.0], touches=[{"finger": 2, "at": 28.5}])
    ports = ("E1", "E2", "E3", "L1", "L2", "L3", "fn1", "fn2", "fn3", "obj", "A1", "A3")
    drive = lambda k, t: {"u1": 2.0, "u2": 2.0, "u3": 2.0, "ur1": 0.3 if t > 0.2 else 0.0}  # noqa: E731
    p, x = make(n=4, seed=11, **kw)
    a, _ = simulate(p, x, 700, inputs=drive, outs=ports)
    p, x = make(n=4, seed=11, **kw)
    b, _ = simulate(p, x, 700, inputs=drive, outs=ports)
    for o in ports:
        assert np.array_equal(a[o], b[o])
    assert np.any(a["fn1"] > 0) and np.any(a["fn1"] == 0)     # contact starts at different ticks per member
    p = HandPlant(**kw)
    p.name = "hand"
    p.configure(1e-3)
    for k in (0, 3):
        alone, _ = simulate(p, member(p, 11, k), 700, inputs=drive, outs=ports)
        for o in ports:
            assert np.array_equal(alone[o], a[o][:, k]), (k, o)


def test_compiled_ensemble_equals_members_alone_interpreted_while_grasping_and_pushed():
    """The compiled kernels give the interpreted bits, and member k of an ensemble is member k alone: three
    fingers squeezing, the object pushed off its support and rotating, rotation motors driven, a touch, the
    self-locking joint option, the support removed."""
    kw = dict(object={"radius": 30.0, "spread": 2.0}, s0=[40.8, 32.5, 40.8], rotation_self_lock=True,
              disturbance={"force": 12.0, "start": 0.3, "stop": 0.5}, touches=[{"finger": 2, "at": 33.0}],
              support={"remove_at": 0.45})
    ports = ("E1", "E2", "E3", "L1", "L2", "L3", "fn1", "fn2", "fn3", "obj", "A1", "A3", "X1", "push_angle", "slip",
             "touching2", "Ftip2")
    drive = lambda k, t: {"u1": 1.5, "u2": 1.5, "u3": 1.5, "ur1": -0.5, "ur3": 0.4}  # noqa: E731
    p, x = make(n=3, seed=4, **kw)
    ens, _ = simulate(p, x, 600, inputs=drive, outs=ports, backend="compiled")
    assert (ens["fn2"] > 1.0).any(axis=0).all()                 # every member is really in contact
    assert np.ptp(ens["obj"][:, :, 0], axis=0).max() > 0.1      # and its object really moves
    assert (ens["slip"][-1] != 0.0).all() and ens["Ftip2"].max() > 1.0
    for k in range(3):
        p, _ = make(n=1, **kw)
        alone, _ = simulate(p, member(p, 4, k), 600, inputs=drive, outs=ports)
        for o in ports:
            a, b = alone[o], ens[o][:, k]
            assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b)), (k, o)


def test_push_angle_is_the_direction_the_object_is_pushed():
    """``push_angle`` (deg from +y, positive toward -x) is the direction the object really moves under the push on a
    frictionless support, fingers away; constant over the run, uniform within +-direction_spread, and 0 without
    a disturbance."""
    kw = dict(object={"radius": 30.0, "spread": 0.0}, support={"mu": 0.0}, s0=[0.0, 0.0, 0.0],
              disturbance={"force": 12.0, "start": 0.0, "stop": 1.0, "ramp": 0.0, "direction_spread": 20.0})
    p, x = make(n=200, seed=5, **kw)
    out, _ = simulate(p, x, 50, outs=("push_angle", "obj"))
    ang = out["push_angle"]
    assert np.all(ang == ang[0])                                   # constant over the run
    assert ang[0].min() >= -20.0 and ang[0].max() <= 20.0 and np.ptp(ang[0]) > 30.0
    assert stats.kstest(ang[0], stats.uniform(-20.0, 40.0).cdf).pvalue > 0.01
    dx, dy = (out["obj"][-1, :, j] - out["obj"][0, :, j] for j in (0, 1))
    moved = np.degrees(np.arctan2(-dx, dy))                        # the direction it went, from +y toward -x
    assert np.hypot(dx, dy).min() > 1.0
    assert np.abs(moved - ang[0]).max() < 1e-6
    p, x = make(n=1, seed=5, **{**kw, "disturbance": {**kw["disturbance"], "direction": 100.0, "direction_spread": 0}})
    assert simulate(p, x, 2, outs=("push_angle",))[0]["push_angle"].tolist() == [10.0, 10.0]
    p, x = make(n=1, **{k: v for k, v in kw.items() if k != "disturbance"})
    assert simulate(p, x, 2, outs=("push_angle",))[0]["push_angle"].tolist() == [0.0, 0.0]


def test_lock_draws_truncated_and_redrawn_per_bend():
    p, x = make(n=2000, seed=3, object=None)
    sl = per_finger(x, "d", "sL")
    for i, mu in enumerate((44.6, 45.4, 45.0)):
        assert np.all(np.abs(sl[:, i] - mu) <= 0.8)
        assert 0.3 < sl[:, i].std() < 0.42                     # truncated N(0, 0.4^2) at +-2 sd: sd ~ 0.35
        assert abs(sl[:, i].mean() - mu) < 0.03
    # one member: bend past 5 mm, retract below it, bend again: a new lock; no new lock without a retract
    p, x = make(n=1, seed=3, object=None)
    first = per_finger(x, "d", "sL")
    prof = lambda k, t: {"u1": 3.0 if t < 1.0 else (-3.0 if t < 2.0 else 3.0)}  # noqa: E731
    out, x = simulate(p, x, 2600, inputs=prof, outs=("lock1", "lock2", "s1"))
    assert out["s1"][1000] > 10 and out["s1"][1990] < 1 and out["s1"][-1] > 5
    assert np.all(out["lock1"][:1990] == first[0, 0])
    assert out["lock1"][-1] != first[0, 0] and abs(out["lock1"][-1] - 44.6) <= 0.8
    assert np.all(out["lock2"] == first[0, 1])               # finger 2 never moved


def test_deterministic_mode_and_quantization():
    p, x = make(**QUIET, s0=12.346)
    out, _ = simulate(p, x, 3, outs=("E1", "L1", "Lnoise1", "A1"))
    assert out["E1"][0] == pytest.approx(12.35)
    assert np.all(out["Lnoise1"] == 0.0)
    assert out["A1"][0] == pytest.approx(20.0)
    assert np.all(np.abs(out["L1"] / 0.01 - np.rint(out["L1"] / 0.01)) < 1e-9)


def test_outputs_have_no_feedthrough_and_floats_for_single_runs():
    p, x = make()
    assert all(port.feedthrough == () for port in p.outputs.values())
    y = p.output_kernel(0.0, x.rows[0].tolist(), p.params(), [0.0] * p.draws_per_tick, *([0.0] * len(IN)))
    assert len(y) == len(p.outputs)
    assert all(type(v) is float for v in y[:8])
    assert y[list(p.outputs).index("X2")].shape == (3,)
    assert all(type(y[k]) is bool for k, port in enumerate(p.outputs.values()) if port.dtype is bool)


def test_parameters_are_data_one_kernel_for_every_configuration():
    """Every numeric parameter reaches the kernels through params(): plants that differ in any parameter, object
    size, friction, touch list or option share one kernel source and one params type (so one compilation)."""
    import numba
    configs = [{}, {"object": {"radius": 12.0, "mass": 0.1}, "contact": {"mu": 0.2}, "lock_mean": 44.0},
               {"object": {"radius": 35.0}, "rotation_self_lock": True, "substeps": 5, "deterministic": True,
                "touches": [{"finger": 2, "at": 30.0}, {"finger": 1}], "support": None,
                "disturbance": {"force": 3.0}, "kappa1": 0.8, "link_lengths": [[60, 40], [61, 41], [62, 42]]}]
    plants = [HandPlant(**kw) for kw in configs]
    for p in plants:
        p.configure(1e-3)
    assert len({(p.output_kernel, p.update_kernel) for p in plants}) == 1
    assert len({str(numba.typeof(p.params())) for p in plants}) == 1
    src = "".join(plants[0].generated_source.values())
    for value in ("0.6", "30.0", "44.6", "125.66"):              # no parameter value is written into the source
        assert value not in src


# ---------------------------------------------------------------------- parameter errors
@pytest.mark.parametrize("kw, msg", [
    ({"substeps": 0}, "substeps must be >= 1"),
    ({"link_lengths": [[70, 50], [71, 49]]}, "link_lengths must be three"),
    ({"lock_mean": [44.6, 45.4]}, "lock_mean must be a number or 3 numbers, got [44.6, 45.4]"),
    ({"lock_sd": -0.1}, "lock_sd must be >= 0"),
    ({"mu_sl": float("nan")}, "mu_sl must be finite"),
    ({"object": {"radus": 30}}, "object.radus: unknown key; did you mean 'radius'?"),
    ({"object": {"radius": -3}}, "object.radius must be > 0"),
    ({"disturbance": {"force": 12, "start": 3.0, "stop": 2.0}}, "disturbance.stop"),
    ({"touches": [{"finger": 4}]}, "touches[0].finger must be <= 3, got 4"),
    ({"object": {"height": 0}}, "object.height must be > 0, got 0"),
    ({"rotation_self_lock": 1}, "rotation_self_lock must be true or false, got 1"),
    ({"lock_step_clip": 1.5}, "lock_step_clip must be < 1, got 1.5"),
    ({"kappa1": "fast"}, "kappa1 must be a number, got 'fast'"),
    ({"touches": [{"finger": 1, "peek": 2}]}, "did you mean 'peak'?"),
    ({"deterministic": "yes"}, "deterministic must be true or false"),
    ({"s0": 70.0}, "s0 must lie in [0, stroke=60.0]"),
    ({"rotation": {"lower": 50, "upper": 10}}, "rotation.lower must be < rotation.upper"),
    ({"support": "table"}, "support must be a mapping"),
])
def test_bad_parameters_get_clear_errors(kw, msg):
    with pytest.raises(ParameterError) as e:
        HandPlant(**kw)
    assert str(e.value).startswith("HandPlant: ")
    assert msg in str(e.value)


# ---------------------------------------------------------------------- accuracy at the default sub-steps
def test_default_substeps_are_accurate_against_solve_ivp():
    """At the default sub-steps (2 per 1 ms tick) every scenario of the accuracy study stays within a tenth of the
    encoder resolution for the screws, and within 0.05 mm (lift: 0.04 mm of a ~1 mm transient) for the object;
    halving the sub-step halves the error (first order), so the error is the integrator's, not a modelling
    difference."""
    from hand_reference import SCENARIOS
    assert HandPlant.parameters()["substeps"].default == 2
    short = {"squeeze": 0.05, "push": 0.15}          # s: their solve_ivp references are the costly ones
    errs = {name: f(2, T=short[name]) if name in short else f(2) for name, f in SCENARIOS.items()}
    finer = {name: f(4, T=short[name]) if name in short else f(4) for name, f in SCENARIOS.items()}
    for name in SCENARIOS:
        for key, e in errs[name].items():
            limit = 1e-3 if key.startswith("s ") else 0.05
            assert e < limit, (name, key, e)
            assert 0.4 < finer[name][key] / e < 0.6, (name, key, e, finer[name][key])
