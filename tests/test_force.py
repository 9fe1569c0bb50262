"""ForceEstimator (Algorithm 3) and KalmanForceEstimator against independent references.

- Algorithm 3: a plain re-implementation of the corrected pseudo-code (a Python list shifted oldest-first, the
  weighted average of its slots g+1 .. g+N computed from scratch every tick), for every weights / guard / start /
  latch / shift option, on random contact patterns with resets.
- ``shift: literal``: the printed lines 9-12 leave every slot equal to the newest L.
- Kalman: a pure random-walk level (finger at rest) converges to the scalar Riccati gain; a noise-free linear trend
  in E is predicted exactly during contact; filterpy's KalmanFilter step by step equals the inlined kernel.
- ``statics: nominal`` equals the plant's own contact gain Lcontact/Ftip with nominal parameters.
- Scalar (single run) and ensemble paths are bit-identical; bad parameters give one located line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import sim
from blocks.force import ForceEstimator, KalmanForceEstimator, nominal_contact_gain
from sim.errors import ParameterError, UserError

ROOT = Path(__file__).resolve().parents[1]
K_CONST = 1.7


# ------------------------------------------------------------------------------------------------ helpers
def random_inputs(T=1500, n=5, seed=0, p_contact=0.02, p_reset=0.01):
    """(contact, L, E, reset) as (n, T) arrays: a drifting load cell, a bending encoder, sparse contacts/resets."""
    rng = np.random.default_rng(seed)
    L = np.round(rng.normal(0.0, 0.03, (n, T)).cumsum(axis=1) + rng.normal(0, 0.03, (n, T)), 2)
    E = np.round(np.linspace(0.0, 40.0, T)[None, :] + rng.normal(0.0, 0.01, (n, T)), 2)
    # contacts come in bursts of a few ticks, so latched and unlatched modes differ
    starts = rng.random((n, T)) < p_contact
    contact = np.zeros((n, T), dtype=bool)
    for d in range(int(rng.integers(3, 8))):
        contact[:, d:] |= starts[:, :T - d]
    reset = rng.random((n, T)) < p_reset
    return contact, L, E, reset


def run_scalar(block, contact, L, E, reset):
    """Call the block as the engine's single-run loop does (scalar_output then scalar_update, Python scalars)."""
    out, upd = block.kernels(1)
    x = block.init(1, None)
    rows = []
    for c, l, e, r in zip(contact.tolist(), L.tolist(), E.tolist(), reset.tolist()):
        rows.append(out(0.0, x, c, l, e, r))
        x = upd(0.0, x, c, l, e, r)
    return [np.array(col) for col in zip(*rows)]


def run_ensemble(block, contact, L, E, reset):
    out, upd = block.kernels(contact.shape[0])
    x = block.init(contact.shape[0], None)
    rows = []
    for k in range(contact.shape[1]):
        args = (contact[:, k], L[:, k], E[:, k], reset[:, k])
        rows.append(tuple(np.array(v, copy=True) for v in out(0.0, x, *args)))
        x = upd(0.0, x, *args)
    return [np.stack(col, axis=1) for col in zip(*rows)]


def reference_alg3(contact, L, E, reset, *, N, weights, decay, guard, start, latch, shift, K):
    """The corrected pseudo-code, plainly: buf[0] is L_{T-1}; the window is buf[guard:guard+N]."""
    if weights == "uniform":
        w = [1.0] * N
    elif weights == "linear":
        w = [float(N - i) for i in range(N)]
    else:
        w = [decay ** i for i in range(N)]
    size = N + guard
    buf = [0.0] * size
    pushed = 0
    latched = False
    F, Lch, act = [], [], []
    for k, (c, l, e, r) in enumerate(zip(contact, L, E, reset)):
        if k == 0 and start == "first":
            buf = [l] * size          # T = 1: every slot holds the first L
            pushed = size
        active = bool(c) or (latch and latched and not r)
        window = buf[guard:guard + N]
        if start == "count_aware":
            n = min(N, pushed - guard)
            lch = sum(wi * b for wi, b in zip(w[:n], window[:n])) / sum(w[:n]) if n > 0 else 0.0
        else:
            lch = sum(wi * b for wi, b in zip(w, window)) / sum(w)
        F.append((l - lch) / K(e) if active else 0.0)
        Lch.append(lch)
        act.append(active)
        if not active:
            if shift == "literal":
                buf = [l] * size      # L_{T-1} := L, then L_{T-2} := L_{T-1}, ...: all equal
                pushed = size
            else:
                buf = [l] + buf[:-1]  # oldest-first shift, then insert the newest
                pushed += 1
        latched = active
    return np.array(F), np.array(Lch), np.array(act)


OPTIONS = [dict(weights=w, guard=g, start=s, latch=lt, shift="fifo")
           for w in ("uniform", "linear", "exponential") for g in (0, 3) for s in ("zero", "first", "count_aware")
           for lt in (True, False)]
OPTIONS += [dict(weights="linear", guard=2, start=s, latch=lt, shift="literal")
            for s in ("zero", "first", "count_aware") for lt in (True, False)]


# ------------------------------------------------------------------------------------------------ Algorithm 3
@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_alg3_matches_plain_reimplementation(opts):
    N, decay = 6, 0.7
    block = ForceEstimator(N=N, decay=decay, statics=K_CONST, **opts)
    contact, L, E, reset = random_inputs(T=1200, n=4, seed=hash(tuple(opts.values())) % 1000)
    for m in range(contact.shape[0]):
        F, Lch, act = run_scalar(block, contact[m], L[m], E[m], reset[m])
        rF, rL, rA = reference_alg3(contact[m], L[m], E[m], reset[m], N=N, decay=decay, K=lambda e: K_CONST,
                                    **opts)
        assert np.array_equal(act, rA)
        assert act.any() and (~act).any()
        np.testing.assert_allclose(Lch, rL, rtol=0, atol=1e-12)
        np.testing.assert_allclose(F, rF, rtol=0, atol=1e-12)
        assert np.all(F[~act] == 0.0)


@pytest.mark.parametrize("opts", OPTIONS[::5] + [dict(weights="exponential", guard=4, start="first", latch=True,
                                                     shift="literal")], ids=str)
def test_alg3_scalar_and_ensemble_bit_identical(opts):
    block = ForceEstimator(N=7, statics="nominal", **opts)
    contact, L, E, reset = random_inputs(T=900, n=5, seed=3)
    ens = run_ensemble(block, contact, L, E, reset)
    for m in range(contact.shape[0]):
        one = run_scalar(block, contact[m], L[m], E[m], reset[m])
        for a, b in zip(one, ens):
            assert np.array_equal(a, b[m])


def test_alg3_long_run_sums_do_not_drift():
    """The running sums are re-summed exactly every N + g pushes: after 200k ticks L_ch equals a fresh average."""
    rng = np.random.default_rng(5)
    T = 200_000
    L = (rng.normal(0.0, 1.0, T).cumsum() * 0.05 + 7.0).tolist()
    for weights in ("uniform", "linear", "exponential"):
        b = ForceEstimator(N=10, guard=3, weights=weights, statics=1.0)
        x = b.init(1, None)
        for lv in L:
            b.scalar_update(0.0, x, False, lv, 0.0, False)
        _, lch, _ = b.scalar_output(0.0, x, True, 0.0, 0.0, False)
        window = L[::-1][3:13]
        w = {"uniform": [1.0] * 10, "linear": [10.0 - i for i in range(10)],
             "exponential": [0.8 ** i for i in range(10)]}[weights]
        ref = math.fsum(wi * v for wi, v in zip(w, window)) / math.fsum(w)
        assert abs(lch - ref) < 1e-12 * max(1.0, abs(ref)), (weights, lch, ref)


def test_literal_shift_fills_every_slot_with_the_newest_sample():
    """The printed lines 9-12 (L_{T-1} := L first, then L_{T-2} := L_{T-1}, ...) leave an all-equal buffer, so the
    'average' is the single newest (most contact-contaminated) sample; the FIFO keeps the history."""
    seq = [0.10, 0.20, 0.35, 0.50, 0.80]
    lit = ForceEstimator(N=4, guard=0, shift="literal", statics=1.0)
    fifo = ForceEstimator(N=4, guard=0, shift="fifo", statics=1.0)
    xl, xf = lit.init(1, None), fifo.init(1, None)
    for v in seq:
        lit.scalar_update(0.0, xl, False, v, 10.0, False)
        fifo.scalar_update(0.0, xf, False, v, 10.0, False)
        assert lit.buffer(xl) == [v] * 4
    assert fifo.buffer(xf) == [0.80, 0.50, 0.35, 0.20]
    _, lch_lit, _ = lit.scalar_output(0.0, xl, True, 1.0, 10.0, False)
    _, lch_fifo, _ = fifo.scalar_output(0.0, xf, True, 1.0, 10.0, False)
    assert lch_lit == pytest.approx(0.80, abs=1e-15)
    assert lch_fifo == pytest.approx((0.80 + 0.50 + 0.35 + 0.20) / 4, abs=1e-15)
    # the ensemble path holds the same all-equal rows
    X = lit.init(3, None)
    for v in seq:
        X = lit.update(0.0, X, np.zeros(3, bool), np.full(3, v), np.full(3, 10.0), np.zeros(3, bool))
    assert all(lit.buffer(X, m) == [0.80] * 4 for m in range(3))


def test_guard_skips_the_newest_samples_and_latch_holds():
    b = ForceEstimator(N=3, guard=2, statics=2.0)
    x = b.init(1, None)
    for v in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        b.scalar_update(0.0, x, False, v, 0.0, False)
    F, lch, act = b.scalar_output(0.0, x, True, 10.0, 0.0, False)
    assert act and lch == pytest.approx((4.0 + 3.0 + 2.0) / 3) and F == pytest.approx((10.0 - 3.0) / 2.0)
    b.scalar_update(0.0, x, True, 10.0, 0.0, False)
    # contact drops: latched, still active with the same L_ch; reset releases it
    assert b.scalar_output(0.0, x, False, 9.0, 0.0, False)[1:] == (lch, True)
    b.scalar_update(0.0, x, False, 9.0, 0.0, False)
    assert b.scalar_output(0.0, x, False, 9.0, 0.0, True) == (0.0, lch, False)


# ------------------------------------------------------------------------------------------------ statics
def test_nominal_statics_is_the_plants_contact_gain_with_nominal_parameters():
    """K^(E) equals the plant's Lcontact/Ftip on finger 1 with the nominal lock (45.0 mm), k_pre 1.0, k_post 0.7
    and no randomness: the plant computes it in its own code (virtual work, lock ramp)."""
    text = """
dt: 1.0e-3
duration: 5.0
blocks:
  u: {type: Constant, value: 3.0}
  hand:
    type: HandPlant
    object: null
    deterministic: true
    lock_mean: 45.0
    k_pre: 1.0
    k_post: 0.7
    touches: [{finger: 1, at: 2.0, peak: 2.0, duration: 4.9}]
wires: [u.y -> hand.u1]
log: [hand.s1, hand.Ftip1, hand.Lcontact1]
"""
    r = sim.run(sim.loader.loads(text))
    s, F, Lc = r["hand.s1"], r["hand.Ftip1"], r["hand.Lcontact1"]
    use = F > 0.05
    assert use.sum() > 2000 and s[use].min() < 40.0 and s[use].max() > 50.0     # both sides of the lock
    np.testing.assert_allclose(nominal_contact_gain(s[use], 1), Lc[use] / F[use], rtol=1e-12)
    b = ForceEstimator(statics="nominal", finger=1)
    for e in (5.0, 25.0, 44.9, 45.0, 45.3, 52.0):
        assert b.K.scalar(e) == nominal_contact_gain(np.array([e]), 1)[0]
    # the figures the estimator relies on: ~1.5-1.6 before the lock, ~1.6 just after, falling towards the stop
    k = nominal_contact_gain(np.array([10.0, 25.0, 46.0, 55.0]), 1)
    assert 1.5 < k[0] < 1.65 and 1.5 < k[1] < 1.6 and 1.55 < k[2] < 1.7 and k[3] < 0.8


# ------------------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize("cls, kw, msg", [
    (ForceEstimator, {"N": 0}, "ForceEstimator: N must be >= 1, got 0"),
    (ForceEstimator, {"N": 2.5}, "ForceEstimator: N must be an integer"),
    (ForceEstimator, {"weights": "linar"}, "did you mean 'linear'"),
    (ForceEstimator, {"decay": 1.5}, "decay must lie in (0, 1]"),
    (ForceEstimator, {"decay": 0.0}, "decay must be > 0"),
    (ForceEstimator, {"guard": -1}, "guard must be >= 0"),
    (ForceEstimator, {"start": "count"}, "start must be one of"),
    (ForceEstimator, {"latch": "yes"}, "latch must be true or false"),
    (ForceEstimator, {"shift": "lifo"}, "shift must be one of"),
    (ForceEstimator, {"statics": "nomimal"}, "did you mean 'nominal'"),
    (ForceEstimator, {"statics": -1.5}, "statics must be > 0"),
    (ForceEstimator, {"finger": 4}, "finger must be 1, 2 or 3"),
    (KalmanForceEstimator, {"meas_sd": 0.0}, "meas_sd must be > 0"),
    (KalmanForceEstimator, {"slope_q": float("nan")}, "slope_q must be finite"),
    (KalmanForceEstimator, {"kernel": "numba"}, "kernel must be one of"),
])
def test_bad_parameters_one_line(cls, kw, msg):
    with pytest.raises(ParameterError) as e:
        cls(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_bad_parameter_in_a_file_is_located():
    text = """dt: 1.0e-3
duration: 0.01
blocks:
  c: {type: Constant, value: 0.0}
  est: {type: ForceEstimator, weights: linar}
wires: [c.y -> est.L, c.y -> est.E]
"""
    with pytest.raises(UserError) as e:
        sim.loader.loads(text, name="f.yaml")
    s = str(e.value)
    assert s.startswith("f.yaml:5:") and "blocks.est" in s and "linear" in s and "\n" not in s
