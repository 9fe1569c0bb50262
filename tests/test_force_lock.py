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


# ---------------------------------------------------------------------- the weight tare at the lift (tare)
def _tare_trace(n=1500, edge=700, seed=0):
    """A synthetic contact: L at rest, a contact step at 300, lift rising at ``edge``, a 0.7 N load-cell step at
    800 (inside a 0.2 s window), E far below the lock zone."""
    rng = np.random.default_rng(seed)
    L = np.round(0.3 + 0.02 * rng.normal(size=n), 2)
    L[300:] += 5.0
    L[800:] += 0.7
    E = np.full(n, 30.0)
    contact = np.zeros(n, bool)
    contact[300:] = True
    lift = np.zeros(n, bool)
    lift[edge:] = True
    return [(bool(contact[k]), float(L[k]), float(E[k]), False, bool(lift[k])) for k in range(n)], L


@pytest.mark.parametrize("lock", ["none", "detect"])
@pytest.mark.parametrize("hold", [True, False])
def test_tare_arithmetic_against_a_hand_written_reference(lock, hold):
    rows, L = _tare_trace()
    edge, n, nm = 700, 200, 100                     # tare 0.2 s at 1 ms: 200 samples, the last 100 averaged
    b = ForceEstimator(lock=lock, guard=GUARD, N=WINDOW, tare=0.2, tare_hold=hold)
    out, x = drive_block(b, rows)
    F = np.array([y[0] for y in out])
    lch = np.array([y[1] for y in out])
    ref, _ = drive_block(ForceEstimator(lock=lock, guard=GUARD, N=WINDOW), [r[:4] for r in rows])
    F0 = np.array([y[0] for y in ref])
    lch0 = np.array([y[1] for y in ref])
    K = b.gain(30.0)
    # the reference: a one-pole mean of L over the active ticks (a = 2/(nm+1), started at the last L before
    # contact), L_pre its value before the edge; the window is the n ticks after the edge
    a, m = 2.0 / (nm + 1.0), L[299]
    for k in range(300, edge):
        m = m + a * (L[k] - m)
    off = L[edge + n - nm + 1:edge + n + 1].mean() - m
    assert np.array_equal(F[:edge], F0[:edge]) and np.array_equal(lch[:edge + n + 1], lch0[:edge + n + 1])
    win = slice(edge, edge + n + 1)                 # the edge tick to the window's last tick
    if hold:
        np.testing.assert_allclose(F[win], (m - lch0[win]) / K, rtol=0, atol=1e-12)
    else:
        assert np.array_equal(F[win], F0[win])
    after = slice(edge + n + 1, None)
    np.testing.assert_allclose(lch[after], lch0[after] + off, rtol=0, atol=1e-12)
    np.testing.assert_allclose(F[after], (L[after] - lch0[after] - off) / K, rtol=0, atol=1e-12)
    est = b.tare_estimate(x)
    assert est["phase"] == 2 and abs(est["offset"] - off) < 1e-12 and abs(est["L_pre"] - m) < 1e-12
    assert abs(off - 0.7) < 0.02                    # the step inside the window is what is tared


@pytest.mark.parametrize("lock", ["none", "detect"])
def test_unwired_lift_is_bit_identical(bends, lock):
    E, L = bends["hand.E1"][0], bends["hand.L1"][0]
    contact = np.zeros(len(E), bool)
    contact[3000:] = True
    rows = _rows(E, L, contact)                     # 4 inputs: lift at its default
    ref, xr = drive_block(ForceEstimator(guard=GUARD, N=WINDOW, lock=lock), rows)
    for kw in ({}, {"tare": 0.0}, {"tare": None}, {"tare": 0.2}, {"tare": 0.2, "tare_hold": False}):
        b = ForceEstimator(guard=GUARD, N=WINDOW, lock=lock, **kw)
        for r in (rows, [u + (False,) for u in rows]):
            out, x = drive_block(b, r)
            assert np.array(out).tobytes() == np.array(ref).tobytes(), kw
            assert x[:len(xr)].tobytes() == xr.tobytes()
        if not kw.get("tare"):
            assert b.state_names == ForceEstimator(guard=GUARD, N=WINDOW, lock=lock).state_names


@pytest.mark.parametrize("kw", [
    {"lock": "none"},
    {"lock": "detect"},
    {"lock": "detect", "tare_hold": False, "drag": "nominal"},
    {"lock": "none", "latch": False, "weights": "linear", "tare": 0.05},
])
def test_tare_backends_agree_bit_for_bit(bends, kw):
    kw = {"guard": GUARD, "N": WINDOW, "tare": 0.2, **kw}
    E, L, lam = bends["hand.E1"][2], bends["hand.L1"][2], bends["hand.lam1"][2]
    k = int(np.argmax(lam >= 0.2)) - 2000          # a contact before the lock zone; the second one past the lock
    contact = np.zeros(len(E), bool)
    contact[k:k + 900] = True
    contact[k + 1200:] = True                       # a second contact after a reset
    lift = np.zeros(len(E), bool)
    lift[k + 300:k + 1000] = True                   # rising in contact; again in the second contact
    lift[k + 1500:] = True
    reset = np.zeros(len(E), bool)
    reset[k + 1100] = True
    rows = [(bool(contact[j]), float(L[j]), float(E[j]), bool(reset[j]), bool(lift[j])) for j in range(len(E))]
    assert_backends_agree(ForceEstimator(**kw), rows)


@pytest.mark.parametrize("kw, msg", [
    ({"tare": -0.1}, "tare must be >= 0, got -0.1"),
    ({"tare": float("nan")}, "tare must be finite, got nan"),
    ({"tare": "long"}, "tare must be"),
    ({"tare_hold": 1}, "tare_hold must be true or false, got 1"),
])
def test_bad_tare_parameters_one_line(kw, msg):
    with pytest.raises(ParameterError) as e:
        ForceEstimator(**kw)
    text = str(e.value)
    assert "\n" not in text and text.startswith("ForceEstimator") and msg in text, text


def test_tare_shorter_than_a_sample_is_refused_in_one_line():
    b = ForceEstimator(tare=1e-4)
    with pytest.raises(ParameterError) as e:
        b.configure(1e-3)
    assert str(e.value) == "ForceEstimator: tare must be 0 (off) or at least one sample (0.001 s), got 0.0001 s"


TARE_RADII = (15.0, 18.0)       # small objects: the fingers bent past the lock, the vertical term largest
TARE_MEMBERS = 6


def _tare_grasps(tmp):
    """Small-object grasps (the grasp's estimators, lock: detect) with the tare off and on (0.2 s, hold), on the
    bench's patched copy of diagrams/; per radius the reachable members' signals."""
    sys_path = str(ROOT / "bench")
    import sys
    if sys_path not in sys.path:
        sys.path.insert(0, sys_path)
    from force_lock import LOG, grade, patched_diagrams
    out = {}
    for tare in (0.0, 0.2):
        path = patched_diagrams("detect", Path(tmp), tare, True)
        for R in TARE_RADII:
            d = sim.load(path, overrides=[f"params.R_o={R:g}"])
            r = sim.run(d, ensemble=TARE_MEMBERS, seed=0, backend="compiled", log=LOG + ["finger*.L_ch"],
                        duration=max(11.0, d.duration))
            g = grade(r, R, float(d.blocks["phase"].P_approach))
            lch = np.stack([np.atleast_2d(np.asarray(r[f"finger{i}.L_ch"])) for i in (1, 2, 3)], axis=1)
            lift = np.atleast_2d(np.asarray(r["lift.y"])) > 0.5
            g["tare_offset"] = np.array([[lch[m, i, int(np.argmax(lift[m])) + 400] - lch[m, i, int(np.argmax(lift[m]))
                                          - 1] if lift[m].any() else np.nan for i in range(3)]
                                        for m in range(lch.shape[0])])
            out[(tare, R)] = g
    return out


def test_tare_on_small_object_grasps(expensive, tmp_path_factory):
    """Small objects (docs/force.md, "The weight at the lift"): with the tare (0.2 s, F held) the reachable
    fingers' true force error (mean over 2-3 s into Phase 3) is smaller than without, by about a tenth of it."""
    runs = expensive(("force_lock_tare_grasps", TARE_RADII, TARE_MEMBERS),
                     lambda: _tare_grasps(tmp_path_factory.mktemp("tare")))
    errs = {0.0: [], 0.2: []}
    offs = []
    for (tare, R), g in runs.items():
        sel = g["reach"] & g["has"]
        errs[tare].append(np.abs(g["err"][sel]).ravel())
        if tare:
            offs.append(np.abs(g["tare_offset"][sel]).ravel())
    e0, e1 = np.concatenate(errs[0.0]), np.concatenate(errs[0.2])
    offs = np.concatenate(offs)
    print(f"\nsmall-object grasps ({len(e0)} reachable fingers): mean |true force error| tare off {e0.mean():.4f}, "
          f"on {e1.mean():.4f}; |tare offset| median {np.median(offs):.3f} N, max {offs.max():.3f} N")
    assert len(e0) >= 12 and len(e0) == len(e1)
    assert e0.mean() > 0.08                         # the error the tare is meant to reduce is there
    assert e1.mean() < e0.mean()
    assert np.median(offs) < 0.2


# ---------------------------------------------------------------------- the vertical friction in the statics
def _numpy_vertical_gain(E, finger, kappa, s_lock=45.0):
    """split (dr/ds + kappa dz/ds) with blocks/hand/nominal.py's kinematics, the estimator's nominal split
    (k_pre 1.0, k_post 0.7, the lock at ``s_lock``), s = clip(E, 0, stroke)."""
    from blocks.hand.kinematics import finger_kinematics
    from blocks.hand.nominal import finger_geometry
    from blocks.hand.params import HandParams
    g = finger_geometry(finger)
    s = np.clip(np.asarray(E, dtype=float), 0.0, HandParams().stroke)
    _, _, drds, dzds, *_ = finger_kinematics(s, s_lock, g["L1"], g["L2"], g["k1"], g["k2"], g["w"])
    lam = 0.5 + 0.5 * np.tanh((s - s_lock) / g["w_L"])
    return (1.0 + (0.7 - 1.0) * lam) * (drds + kappa * dzds)


@pytest.mark.parametrize("finger", [1, 2, 3])
@pytest.mark.parametrize("kappa", [-0.17, 0.6])
def test_vertical_gain_against_numpy(finger, kappa):
    from blocks.force import lock_gain
    E = np.concatenate([np.arange(0, 5800, 37) * 0.01, [12.3456, 44.987, 45.0031, 51.111]])
    for lock in ("none", "detect"):
        b = ForceEstimator(finger=finger, vertical=kappa, lock=lock)
        K = np.array([b.gain(e) for e in E])
        np.testing.assert_allclose(K, _numpy_vertical_gain(E, finger, kappa), rtol=1e-12, atol=1e-13)
    geom = ForceEstimator(finger=finger, vertical=kappa, lock="detect").params().geom
    for sl in (43.9, 45.6):                         # the K^ of lock: detect, shifted to a detected lock
        K = np.array([lock_gain(float(e), sl, geom) for e in E])
        np.testing.assert_allclose(K, _numpy_vertical_gain(E, finger, kappa, sl), rtol=1e-12, atol=1e-13)
    K0 = np.array([lock_gain(float(e), sl, ForceEstimator(finger=finger).params().geom) for e in E])
    assert np.all(np.abs(K - K0)[E > 1.0] > 1e-6)   # the term is really there (dz/ds = 0 only at E = 0)


@pytest.mark.parametrize("lock", ["none", "detect"])
def test_vertical_zero_is_bit_identical(bends, lock):
    E, L = bends["hand.E1"][0], bends["hand.L1"][0]
    contact = np.zeros(len(E), bool)
    contact[3000:] = True
    rows = _rows(E, L, contact)
    ref, xr = drive_block(ForceEstimator(guard=GUARD, N=WINDOW, lock=lock), rows)
    b = ForceEstimator(guard=GUARD, N=WINDOW, lock=lock, vertical=0.0)
    out, x = drive_block(b, rows)
    assert np.array(out).tobytes() == np.array(ref).tobytes() and x.tobytes() == xr.tobytes()
    assert b.state_names == ForceEstimator(guard=GUARD, N=WINDOW, lock=lock).state_names
    bv = ForceEstimator(guard=GUARD, N=WINDOW, lock=lock, vertical=-0.17)
    outv, _ = drive_block(bv, rows)
    F, Fv = np.array([y[0] for y in out]), np.array([y[0] for y in outv])
    k = np.flatnonzero(contact)
    if lock == "none":                              # the same L - L_ch, another K^
        np.testing.assert_allclose(Fv[k] * np.array([bv.gain(E[j]) for j in k]),
                                   F[k] * np.array([b.gain(E[j]) for j in k]), rtol=1e-12, atol=1e-12)
    assert not np.array_equal(F[k], Fv[k])


@pytest.mark.parametrize("kw", [{"lock": "none"}, {"lock": "detect"}, {"lock": "detect", "tare": 0.2}])
def test_vertical_backends_agree_bit_for_bit(bends, kw):
    E, L, lam = bends["hand.E1"][1], bends["hand.L1"][1], bends["hand.lam1"][1]
    k = int(np.argmax(lam >= 0.2))
    contact = np.zeros(len(E), bool)
    contact[k:k + 150] = True
    contact[k + 400:k + 500] = True
    reset = np.zeros(len(E), bool)
    reset[k + 250] = True
    rows = [(bool(contact[j]), float(L[j]), float(E[j]), bool(reset[j]), bool(j > k + 420)) for j in range(len(E))]
    assert_backends_agree(ForceEstimator(guard=GUARD, N=WINDOW, vertical=-0.17, **kw), rows)


@pytest.mark.parametrize("kw, msg", [
    ({"vertical": "yes"}, "vertical must be a number, got 'yes'"),
    ({"vertical": float("nan")}, "vertical must lie in [-2, 2]"),
    ({"vertical": 3.0}, "vertical must lie in [-2, 2]"),
    ({"vertical": -0.17, "statics": 1.2}, "vertical needs statics: nominal"),
])
def test_bad_vertical_one_line(kw, msg):
    with pytest.raises(ParameterError) as e:
        ForceEstimator(**kw)
    text = str(e.value)
    assert "\n" not in text and text.startswith("ForceEstimator") and msg in text, text
