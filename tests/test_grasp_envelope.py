"""The grasp envelope on a small grid (issue 19, item 4): stable grasps over object radius 12-36 mm, positions in
the reachable set, mass up to 0.6 kg, tip friction 0.4-0.8 and F2 5-15 N, judged on the plant's ground truth by
the one statement of success in bench/envelope.py (``judge``: held, slip <= 5 mm, the true and the estimated force
of every finger within 20 % of its target averaged 2-3 s into Phase 3), a few members per point; objects out of
reach must end their attempt with ``phase.failed`` and a reason, through the Python API and the command line.

The points are chosen by hand to cover the corners of the ranges (``python bench/envelope.py`` runs the sampled
envelope). Points where the controller is known to miss the target are marked ``xfail`` with the measured cause
(not tuned here: docs/envelope.md lists them with their rerun commands); their *held* part is still asserted
where it holds. Every point shares one compiled loop (the numbers are data), compiled once per test session.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

import sim

ROOT = Path(__file__).resolve().parents[1]
MEMBERS = 3
SEED = 5


def _bench():
    spec = importlib.util.spec_from_file_location("envelope", ROOT / "bench" / "envelope.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


env = _bench()


def P(radius, x, y, mass, mu, F2):
    return {"radius": float(radius), "x": float(x), "y": float(y), "mass": float(mass), "mu": float(mu),
            "F2": float(F2)}


def _id(p):
    return f"R{p['radius']:g}@({p['x']:g},{p['y']:g})-m{p['mass']:g}-mu{p['mu']:g}-F{p['F2']:g}"


#: reachable, feasible points the controller meets the target on (3 members each)
GOOD = [
    P(30, 0, 0, 0.3, 0.6, 10),          # the shipped grasp, at its nominal centre
    P(24, 0, 5, 0.05, 0.4, 5),          # light, slippery, the smallest F2
    P(20, 3, 0, 0.2, 0.7, 7),           # fingers 1 and 3 on either side of the lock
    P(36, 0, 8, 0.6, 0.8, 15),          # the largest object, the heaviest
    P(30, 3, -8, 0.4, 0.5, 12),         # toward finger 2, a little off the axis
    P(18, 0, 5, 0.6, 0.6, 12),          # every finger past its lock, the weight half of F2 (true force 10-16 % low)
]

#: reachable, feasible points where the target is missed (measured; the cause in the reason)
KNOWN = [
    pytest.param(P(18, 5, 0, 0.35, 0.6, 6), True, id="R18@(5,0)-m0.35-mu0.6-F6",
                 marks=pytest.mark.xfail(reason="held, but the true force is 33-35 % under its target on finger 1 and "
                                                "22 % on finger 2 (the estimates within 1.5 %): finger 1 touches far "
                                                "past its lock (E = 51 mm) and the weight is 0.57 F2 "
                                                "(docs/envelope.md)", strict=False)),
    pytest.param(P(14, -2.5, 4, 0.6, 0.7, 9), True, id="R14@(-2.5,4)-m0.6-mu0.7-F9",
                 marks=pytest.mark.xfail(reason="held, but the true force is 35-36 % under its target on finger 3 and "
                                                "26-27 % on finger 2 (the estimates within 1 %): every finger past its "
                                                "lock, the weight 0.65 F2 (docs/envelope.md)", strict=False)),
    pytest.param(P(12, 0, 6, 0.3, 0.8, 15), False, id="R12@(0,6)-m0.3-mu0.8-F15",
                 marks=pytest.mark.xfail(reason="the smallest object (every finger past its lock) at the largest "
                                                "F2: with the statics' vertical term (vertical -0.12) one member of "
                                                "three slips 5.5 mm after the lift, finger 2's true force 1.4 N RMS "
                                                "off; without it (vertical 0) all three are held (docs/envelope.md)",
                                         strict=False)),
    pytest.param(P(36, -12, 12, 0.3, 0.5, 8), False, id="R36@(-12,12)-m0.3-mu0.5-F8",
                 marks=pytest.mark.xfail(reason="dropped: far off the palm's axis, the squeeze pushes the object "
                                                "across the palm before the lift (docs/envelope.md)", strict=False)),
]

#: clearly unreachable objects (some finger never touches, or only beyond P_approach + 1 mm)
FAR = [
    P(12, 0, -10, 0.3, 0.6, 10),        # fingers 1 and 3 pass beside a small object near finger 2
    P(20, 15, 0, 0.3, 0.6, 10),         # finger 1 never touches
    P(12, 0, 14, 0.3, 0.6, 10),         # finger 2 would touch only at 53.2 mm
    P(30, 0, -25, 0.3, 0.6, 10),        # fingers 1 and 3 would touch at 53.8-54.0 mm
]


def grasp(p, expensive):
    """The members of point ``p`` judged (cached for the session)."""
    def build():
        d = sim.load(env.GRASP, overrides=env.overrides(p))
        r = sim.run(d, ensemble=MEMBERS, seed=SEED, backend="compiled")
        return [env.judge(r, k) for k in range(MEMBERS)]
    return expensive(("envelope", tuple(sorted(p.items()))), build)


def describe(p, js):
    return "; ".join(f"member {k}: {j['cause'] or 'success'}" for k, j in enumerate(js)) + \
        "\n  rerun: " + env.rerun_command(p, SEED, 0, MEMBERS)


@pytest.mark.parametrize("p", GOOD, ids=_id)
def test_reachable_feasible_grasp_succeeds(p, expensive):
    assert env.reach.reachable(p["radius"], p["x"], p["y"], env.P_APPROACH)
    assert env.feasible(p["mass"], p["mu"], p["F2"])
    js = grasp(p, expensive)
    for j in js:
        print(_id(p), "true", [f"{100 * e:+.1f} %" for e in j["true_err"]],
              "estimated", [f"{100 * e:+.1f} %" for e in j["est_err"]], f"slip {j['slip']:.2f} mm")
    assert all(j["success"] for j in js), describe(p, js)


@pytest.mark.parametrize("p, held", KNOWN)
def test_known_misses(p, held, expensive):
    """The measured misses, expected to fail the whole target (xfail, with the measured cause)."""
    assert env.reach.reachable(p["radius"], p["x"], p["y"], env.P_APPROACH)
    assert env.feasible(p["mass"], p["mu"], p["F2"])
    js = grasp(p, expensive)
    print(_id(p), describe(p, js))
    assert all(j["success"] for j in js), describe(p, js)


@pytest.mark.parametrize("p", [k.values[0] for k in KNOWN if k.values[1]], ids=_id)
def test_known_force_misses_are_held(p, expensive):
    """Where only the force criterion misses, the object is still held (not xfail) and the estimate tracks."""
    js = grasp(p, expensive)
    assert all(j["held"] and j["slip"] <= env.HELD_SLIP for j in js), describe(p, js)
    assert all(abs(e) <= env.TRACK_TOL for j in js for e in j["est_err"]), describe(p, js)


@pytest.mark.parametrize("p", FAR, ids=_id)
def test_unreachable_ends_with_a_reason(p, expensive):
    assert env.clearly_unreachable(p["radius"], p["x"], p["y"])
    assert not env.reach.reachable(p["radius"], p["x"], p["y"], env.P_APPROACH)
    for j in grasp(p, expensive):
        assert j["failed"] in (1, 2, 3), j
        assert "reached P_approach" in j["reason"] and "without contact" in j["reason"], j
        assert not j["success"] and j["phase3"] is None


def test_feasible_set():
    """Friction capacity mu x 2.12 F2 against 1.5 x the weight: the corners of the ranges."""
    assert env.friction_capacity(0.6, 10.0) == pytest.approx(0.6 * 2.12 * 10.0)
    assert env.feasible(0.6, 0.8, 15.0) and env.feasible(0.05, 0.4, 5.0)
    assert not env.feasible(0.6, 0.4, 5.0)         # 4.2 N of friction for 5.9 N of weight: no controller holds it
    assert not env.feasible(0.6, 0.5, 8.0)         # 8.5 N < 1.5 x 5.9 N
    # the boundary is the margin times the weight
    m = 0.4
    F2 = env.FEASIBLE_MARGIN * m * env.G / (0.6 * env.NORMAL_SUM)
    assert env.feasible(m, 0.6, F2 * 1.001) and not env.feasible(m, 0.6, F2 * 0.999)


def test_design_is_reachable_and_seeded():
    a = env.design(6, seed=3)
    assert a == env.design(6, seed=3) and a != env.design(6, seed=4)
    for p in a:
        assert env.RANGES["radius"][0] <= p["radius"] <= env.RANGES["radius"][1]
        assert env.reach.reachable(p["radius"], p["x"], p["y"], env.P_APPROACH), p
    for p in env.unreachable_points(4, seed=3):
        assert env.clearly_unreachable(p["radius"], p["x"], p["y"]), p


def test_unreachable_on_the_command_line(run_cli, tmp_path):
    """graspsim run ends cleanly (exit 0) with the reason; graspsim check fails the `reached` check (exit 1)."""
    sets = [a for o in env.overrides(FAR[0]) for a in ("--set", o)]
    code, out, err = run_cli("run", env.GRASP, *sets, "--out", tmp_path / "run", "--backend", "interpreted")
    assert code == 0, err
    assert "attempt ended: finger" in out and "without contact: object beyond reach" in out, out
    code, out, err = run_cli("check", env.GRASP, *sets, "--backend", "interpreted")
    assert code == 1, out + err
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("reached"))
    assert "FAIL" in line or "fail" in line, out
