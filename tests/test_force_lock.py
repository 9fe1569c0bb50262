"""Lock-aware force estimation (ForceEstimator ``lock: detect``, docs/force.md "Lock-aware estimation").

References are the plant's ground truth, never the estimator: the lock position s_L of the bend (hand.lock1..3),
its step dL_lock (hand.lockstep1..3), the engagement lam (hand.lam1..3) and the true tip force (hand.Ftip1).

- Detection on held-out bends: diagrams/finger_approach.yaml (the grasp's approach, no object; the shipped models
  were learned from its seed 1) run with seed 3, every finger; the estimator sees only E and L (never in contact):
  it detects every bend's lock, at the true s_L to within 0.1 mm, with the step to within 15 %.
- During contact: the same bends with a contact flag raised where lam reaches 0.7 (the ramp begun; the detector's
  sample, the window's oldest, is at lam ~0.3): the position the estimator holds is the true one to within 0.15 mm.
- Default mode: ``lock: none`` is Algorithm 3 unchanged (its kernels, state layout and params; the outputs of
  Algorithm 3's own tests in tests/test_force.py), bit for bit against the default constructor.
- Both backends agree bit for bit (plant traces, with contact, reset, drag and the weightings).
- Force error on lock-zone touches (diagrams/force_touch.yaml, finger 1 touched near its lock and bending on, so
  the lock engages during the contact; replayed offline): smaller than Algorithm 3's.
- Bad parameter values: one clear line each.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim
from blocks.force import LOCK_SLOTS, ForceEstimator, alg3_output, alg3_update
from sim.errors import ParameterError
from sim.testing import assert_backends_agree, drive_block

ROOT = Path(__file__).resolve().parents[1]
HELD_OUT_SEED = 3                # the shipped models come from finger_approach.yaml seed 1
BENDS = 6                        # members (bends) per finger
GUARD, WINDOW = 5, 10            # the grasp's estimator (lib/grasp.yaml)


def _bends():
    d = sim.load(ROOT / "diagrams/finger_approach.yaml")
    r = sim.run(d, ensemble=BENDS, seed=HELD_OUT_SEED, duration=5.2, log=["hand.E*", "hand.L*", "hand.lock*",
                                                                          "hand.lockstep*", "hand.lam*"])
    return {k: np.atleast_2d(np.asarray(r[k])) for k in r.names}


@pytest.fixture(scope="module")
def bends(expensive):
    return expensive(("finger_approach", HELD_OUT_SEED, BENDS), _bends)


def _rows(E, L, contact=None):
    c = np.zeros(len(E), bool) if contact is None else contact
    return [(bool(c[k]), float(L[k]), float(E[k]), False) for k in range(len(E))]


def test_detects_the_lock_of_held_out_bends(bends):
    errs, steps = [], []
    for i in (1, 2, 3):
        for m in range(BENDS):
            E, L = bends[f"hand.E{i}"][m], bends[f"hand.L{i}"][m]
            sL, D = bends[f"hand.lock{i}"][m, -1], bends[f"hand.lockstep{i}"][m, -1]
            b = ForceEstimator(lock="detect", finger=i, guard=GUARD, N=WINDOW)
            _, x = drive_block(b, _rows(E, L))
            est = b.lock_estimate(x)
            assert est["detected"] and est["state"] == 3, (i, m, est)
            errs.append(est["s"] - sL)
            steps.append(est["D"] / D - 1.0)
    errs, steps = np.array(errs), np.array(steps)
    print(f"\nlock position error mm: mean {errs.mean():+.3f}, max |.| {np.abs(errs).max():.3f}; step error: mean "
          f"{steps.mean():+.3f}, max |.| {np.abs(steps).max():.3f}")
    assert np.abs(errs).max() <= 0.1
    assert np.abs(steps).max() <= 0.15


def test_a_contact_on_the_ramp_holds_the_true_lock(bends):
    errs = []
    for i in (1, 2, 3):
        for m in range(BENDS):
            E, L, lam = bends[f"hand.E{i}"][m], bends[f"hand.L{i}"][m], bends[f"hand.lam{i}"][m]
            sL = bends[f"hand.lock{i}"][m, -1]
            # contact flagged on the ramp (lam 0.7; the detector's sample, the window's oldest, is 15 ticks and
            # the smoothing older: lam about 0.3 there), held from there
            k = int(np.argmax(lam >= 0.7))
            contact = np.zeros(len(E), bool)
            contact[k:] = True
            b = ForceEstimator(lock="detect", finger=i, guard=GUARD, N=WINDOW)
            _, x = drive_block(b, _rows(E[:k + 200], L[:k + 200], contact[:k + 200]))
            est = b.lock_estimate(x)
            assert not est["detected"], (i, m, est)  # seen only as a ramp begun
            errs.append(est["s"] - sL)
    errs = np.array(errs)
    print(f"\nlock position held from a contact on the ramp, error mm: mean {errs.mean():+.3f}, max |.| "
          f"{np.abs(errs).max():.3f}")
    assert np.abs(errs).max() <= 0.15


def test_default_is_algorithm_3_unchanged(bends):
    for kw in ({}, {"lock": "none"}, {"lock": "none", "lock_step": 2.0}):
        b = ForceEstimator(guard=GUARD, N=WINDOW, **kw)
        assert b.output_kernel is alg3_output and b.update_kernel is alg3_update
        assert not set(LOCK_SLOTS) & set(b.state_names)
        assert type(b.params()).__name__ == "ForceEstimatorParams"
    E, L = bends["hand.E1"][0], bends["hand.L1"][0]
    contact = np.zeros(len(E), bool)
    contact[3000:] = True
    rows = _rows(E, L, contact)
    ref, xr = drive_block(ForceEstimator(guard=GUARD, N=WINDOW), rows)
    out, xo = drive_block(ForceEstimator(guard=GUARD, N=WINDOW, lock="none"), rows)
    assert np.array(out).tobytes() == np.array(ref).tobytes() and xo.tobytes() == xr.tobytes()


@pytest.mark.parametrize("kw", [
    {},
    {"drag": "nominal", "weights": "linear"},
    {"weights": "exponential", "start": "count_aware", "latch": False},
    {"start": "first", "guard": 20, "finger": 2},
])
def test_backends_agree_bit_for_bit(bends, kw):
    kw = {"guard": GUARD, "N": WINDOW, **kw}
    f = kw.get("finger", 1)
    E, L = bends[f"hand.E{f}"][1], bends[f"hand.L{f}"][1]
    lam = bends[f"hand.lam{f}"][1]
    k = int(np.argmax(lam >= 0.2))
    contact = np.zeros(len(E), bool)
    contact[k:k + 150] = True                       # a contact on the ramp
    contact[k + 400:k + 500] = True                 # one after the lock (4 mm on)
    reset = np.zeros(len(E), bool)
    reset[k + 250] = True
    rows = [(bool(contact[j]), float(L[j]), float(E[j]), bool(reset[j])) for j in range(len(E))]
    assert_backends_agree(ForceEstimator(lock="detect", **kw), rows)


def _touches():
    """force_touch.yaml (finger 1 touched, bending on through the contact) at two screw positions near the lock."""
    out = []
    for at in (44.2, 44.7):
        d = sim.load(ROOT / "diagrams/force_touch.yaml", overrides=[f"params.touch_at={at}", "params.stop=0"])
        r = sim.run(d, ensemble=4, seed=11, duration=5.0,
                    log=["hand.E1", "hand.L1", "hand.Ftip1", "hand.lam1", "det.contact"])
        out.append({k: np.atleast_2d(np.asarray(r[k])) for k in r.names})
    return out


def test_lock_zone_touches_estimate_better_than_algorithm_3(expensive):
    runs = expensive(("force_lock_touches", 11, 4), _touches)
    err = {"none": [], "detect": []}
    for r in runs:
        for m in range(r["hand.E1"].shape[0]):
            c = r["det.contact"][m].astype(bool)
            if not c.any():
                continue
            kc = int(np.argmax(c))
            w = slice(kc, kc + 400)                 # the 0.4 s touch
            F = r["hand.Ftip1"][m, w]
            rows = _rows(r["hand.E1"][m, :w.stop], r["hand.L1"][m, :w.stop], c[:w.stop])
            for mode in err:
                o, _ = drive_block(ForceEstimator(lock=mode, guard=20), rows)
                Fe = np.array([y[0] for y in o])[w]
                err[mode].append(np.mean(np.abs(Fe - F)))
    a, b = np.mean(err["none"]), np.mean(err["detect"])
    print(f"\nmean |F - Ftip| over lock-zone touches ({len(err['none'])}): Algorithm 3 {a:.3f} N, detect {b:.3f} N")
    assert len(err["none"]) >= 6
    assert b < 0.6 * a


@pytest.mark.parametrize("kw, msg", [
    ({"lock": "detector"}, "lock must be one of 'none', 'detect', got 'detector'; did you mean 'detect'?"),
    ({"lock": "detect", "lock_step": -1.0}, "lock_step must be > 0, got -1.0"),
    ({"lock": "detect", "lock_step": "nom"}, "lock_step must be one of 'nominal', got 'nom'"),
    ({"lock": "detect", "lock_step": float("nan")}, "lock_step must be finite, got nan"),
    ({"lock": "detect", "statics": 1.2}, "lock: detect needs statics: nominal"),
    ({"lock": "detect", "shift": "literal"}, "lock: detect needs shift: fifo"),
    ({"lock": True}, "lock must be one of 'none', 'detect', got True"),
])
def test_bad_parameters_one_line(kw, msg):
    with pytest.raises(ParameterError) as e:
        ForceEstimator(**kw)
    text = str(e.value)
    assert "\n" not in text and text.startswith("ForceEstimator") and msg in text, text
