"""HandPlant's object (a finite cylinder that can slip, drop and fall to a floor), its truncated random draws and the
self-locking rotation option.

References are written here: the friction-cone condition of a quasi-static three-finger hold, the planar force
balance and the fingertip kinematics of tests/test_hand_plant.py, scipy's truncated normal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from hand_reference import DEG, QUIET, make, per_finger, simulate, tip_rz

G = 9.81
R, RT, M = 30.0, 8.0, 0.3               # object radius mm, tip radius mm, object mass kg
LOCKS = (44.6, 45.4, 45.0)
PHI = 20.0 * DEG


def _tip(finger, s):
    """Fingertip centre (x, y) in the palm plane for screw position s (nominal lock, phi = 20 deg)."""
    r = float(tip_rz(s, LOCKS[finger], finger)[0])
    if finger == 1:
        return np.array([0.0, -90.0 + r])
    b = np.array([-45.0, 90.0]) if finger == 0 else np.array([45.0, 90.0])
    h = np.array([math.sin(PHI), -math.cos(PHI)]) if finger == 0 else np.array([-math.sin(PHI), -math.cos(PHI)])
    return b + r * h


def _solve_s(finger, depth):
    """Screw position at which fingertip ``finger`` presses ``depth`` mm into the object at the origin."""
    lo, hi = 20.0, 58.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if R + RT - np.linalg.norm(_tip(finger, mid)) < depth:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def balanced_squeeze(depth13=0.5, k=5.0):
    """Screw positions of a balanced three-finger squeeze on the object at the origin, and the normal forces.

    Fingers 1 and 3 press ``depth13`` mm; finger 2 presses so that the three normal forces add up to zero in the
    plane (k_c delta along the normals, no friction loaded yet)."""
    s1 = _solve_s(0, depth13)
    X1 = _tip(0, s1)
    n1 = -X1 / np.linalg.norm(X1)                   # direction of finger 1's push on the object
    f1 = k * depth13
    f2 = -2.0 * f1 * n1[1]                          # finger 2 pushes along +y: balance the y components
    s2 = _solve_s(1, f2 / k)
    return [s1, s2, s1], np.array([f1, f2, f1])


def hold(mu, depth13):
    """The object squeezed at balanced forces, support gone from the start, motors off (self-locking joints)."""
    s0, fn = balanced_squeeze(depth13)
    p, x = make(**{**QUIET, "object": {"radius": R, "spread": 0.0, "mass": M}, "support": None,
                   "contact": {"mu": mu}, "rotation_self_lock": True}, s0=s0)
    out, x = simulate(p, x, 600, outs=("fn1", "fn2", "fn3", "slip", "dropped", "obj", "touching1"))
    return fn, out


@pytest.mark.parametrize("margin, holds", [(1.2, True), (0.8, False)])
def test_friction_cone_decides_the_hold(margin, holds):
    """Quasi-static hold: the weight m g hangs on the vertical friction of three fingertips, each at most mu f_n,i.
    It holds iff mu sum f_n >= m g: 20 % above that it hangs still, 20 % below it slides out and is dropped."""
    _, fn = balanced_squeeze(0.5)
    mu = margin * M * G / fn.sum()                  # the friction-cone threshold computed here
    fn_ref, out = hold(mu, 0.5)
    got = np.array([out[f"fn{i}"][1] for i in (1, 2, 3)])
    assert got == pytest.approx(fn_ref, rel=0.01, abs=0.01)          # the squeeze is the one computed here
    assert np.abs(out["obj"][:100, :2]).max() < 0.05                  # and balanced in the plane
    if holds:
        assert out["slip"][-1] < 1.0 and out["slip"][-1] == pytest.approx(out["slip"][-100], abs=1e-3)
        assert not out["dropped"].any() and out["touching1"].all()
    else:
        assert out["slip"][-1] > 40.0 and out["dropped"][-1] and not out["touching1"][-1]


def test_fingertip_touches_only_within_the_height():
    """The same squeeze with the cylinder's centre 50 mm below the fingertips (height 80 mm): no contact."""
    s0, _ = balanced_squeeze(0.5)
    res = {}
    for below in (0.0, 50.0):
        p, x = make(**{**QUIET, "object": {"radius": R, "spread": 0.0, "height": 80.0, "level": None},
                       "rotation_self_lock": True}, s0=s0)
        zt = float(np.mean(per_finger(x, "kin", "z")[0]))
        p, x = make(**{**QUIET, "object": {"radius": R, "spread": 0.0, "height": 80.0, "level": zt + below},
                       "rotation_self_lock": True}, s0=s0)
        res[below], _ = simulate(p, x, 50, outs=("fn1", "fn2", "touching2"))
    assert res[0.0]["fn2"][1] > 1.0 and res[0.0]["touching2"].all()
    assert np.all(res[50.0]["fn2"] == 0.0) and not res[50.0]["touching2"].any()


def test_dropped_object_falls_to_the_floor_and_rests():
    """No fingertip, support removed at 0.1 s: free fall z = g t^2 / 2 to the floor (100 mm below), then rest."""
    p, x = make(**{**QUIET, "object": {"radius": R, "spread": 0.0, "floor": 100.0}, "support": {"remove_at": 0.1}})
    out, _ = simulate(p, x, 400, outs=("obj", "slip", "dropped"))
    t = np.arange(400) * 1e-3
    z = out["obj"][:, 2]
    assert np.all(z[:100] == 0.0) and not out["dropped"][:100].any()
    fall = (t > 0.1) & (z < 99.0)
    ref = 0.5 * G * 1e3 * (t[fall] - 0.1) ** 2           # mm
    assert np.max(np.abs(z[fall] - ref)) < 0.02 * ref.max()
    assert np.all(z[-50:] == 100.0) and np.all(out["slip"][-50:] == 100.0) and out["dropped"][-1]


@pytest.mark.parametrize("self_lock", [True, False])
def test_rotation_self_lock_holds_under_a_contact_torque(self_lock):
    """A squeezed object pushed 8 N sideways with every motor off: the contact torque backdrives a free rotation
    joint (the object is pushed out); a self-locking one holds its angle exactly."""
    p, x = make(**{**QUIET, "object": {"radius": 30.0, "spread": 0.0}, "rotation_self_lock": self_lock},
                s0=[40.8, 32.5, 40.8])
    drive = lambda k, t: {**{f"u{i}": (0.6 if t < 0.5 else 0.0) for i in (1, 2, 3)},  # noqa: E731
                          "Fx": (8.0 if t > 0.6 else 0.0)}
    out, _ = simulate(p, x, 1200, inputs=drive, outs=("phi1", "phi3", "fn3"))
    assert out["fn3"][590] > 1.0                                     # squeezed before the push
    if self_lock:
        assert np.all(out["phi1"] == 20.0) and np.all(out["phi3"] == 20.0)
        assert out["fn3"][-1] > 1.0
    else:
        assert out["phi3"][-1] < 15.0 and out["fn3"][-1] == 0.0


def test_lock_positions_are_a_true_truncated_normal():
    """Lock positions: N(mu_L, 0.4^2) truncated to +-0.8 mm by resampling: a KS test against scipy's truncnorm and
    no pile-up at the bounds; lock steps within +-20 %; other per-run draws within +-3 sd."""
    p, x = make(n=3000, seed=3, object=None)
    for i, mu in enumerate(LOCKS):
        sl = per_finger(x, "d", "sL")[:, i]
        assert np.all(np.abs(sl - mu) <= 0.8)
        assert stats.kstest(sl, stats.truncnorm(-2.0, 2.0, loc=mu, scale=0.4).cdf).pvalue > 0.01
        # no pile-up: the truncated density puts ~0.3 % in the last 0.01 mm, clipping would put ~4.6 % at 0.8
        assert np.mean(np.abs(sl - mu) > 0.79) < 0.01
    step = per_finger(x, "d", "lockf") / np.array([1.5, 1.8, 1.3])
    assert np.all(np.abs(step - 1.0) <= 0.2 + 1e-12)
    assert stats.kstest((step[:, 0] - 1.0) / 0.1, stats.truncnorm(-2.0, 2.0).cdf).pvalue > 0.01
    o_run, s_home = per_finger(x, "d", "o_run"), per_finger(x, "d", "s_home")
    assert np.all(np.abs(o_run) <= 3 * 0.03 + 1e-12) and np.all(np.abs(s_home) <= 3 * 0.02 + 1e-12)
    assert 0.028 < o_run.std() < 0.031                               # truncated at 3 sd: sd 0.986 * 0.03
    gg = per_finger(x, "d", "ggain") / np.array([1.00, 1.06, 0.95])
    assert np.all(np.abs(gg - 1.0) <= 3 * 0.03 + 1e-12)


def test_squeeze_lift_diagram_holds_and_drops():
    """diagrams/squeeze_lift.yaml: the 0.6 V squeeze holds the 30 mm cylinder after the lift (slip < 5 mm, the
    acceptance limit); with fingertip friction 0.1 the same squeeze lets it slip out, drop and lie on the floor."""
    from pathlib import Path

    import sim
    path = Path(__file__).resolve().parents[1] / "diagrams" / "squeeze_lift.yaml"
    log = ["log=[hand.fn*, hand.slip, hand.dropped, hand.obj]"]
    held = sim.run(sim.load(path, overrides=log))
    fn = sum(held[f"hand.fn{i}"][2400] for i in (1, 2, 3))
    assert 0.6 * fn > M * G and abs(held["hand.slip"][-1]) < 5.0 and not held["hand.dropped"].any()
    slid = sim.run(sim.load(path, overrides=log + ["blocks.hand.contact={mu: 0.1}"]))
    assert (slid["hand.dropped"][-1] and slid["hand.slip"][-1] == 100.0
            and np.asarray(slid["hand.obj"])[2, -1] == 100.0)   # hand.obj: (x, y, z, theta) by time
    assert not slid["hand.dropped"][:2500].any()                     # held by the support until the lift


def test_lock_draws_made_at_init_equal_drawing_at_each_bend():
    """The kernels cannot draw, so the lock draws of the next re-bends are made at init: the same values, in the
    same order, as drawing from the finger's lock stream at each bend (heavy truncation: many redraws)."""
    from blocks.hand.draws import per_bend_draws, rebend_draws
    from blocks.hand.params import parse
    p = parse({"lock_sd": 0.6, "lock_clip": 0.5, "lock_step_sd": 0.3, "lock_step_clip": 0.1})
    sl, lf = rebend_draws(p, 1, np.random.default_rng(9), 40)
    g = np.random.default_rng(9)
    for k in range(40):
        a, b = per_bend_draws(p, 1, [g])
        assert (sl[k], lf[k]) == (a[0], b[0]), k
    assert len(set(sl)) == 40 and max(abs(v - 45.4) for v in sl) <= 0.5
