"""ForceEstimator (Algorithm 3) and KalmanForceEstimator against independent references.

- Algorithm 3: a plain re-implementation of the corrected pseudo-code (a Python list shifted oldest-first, the
  weighted average of its slots g+1 .. g+N computed from scratch every tick), for every weights / guard / start /
  latch / shift option, on random contact patterns with resets.
- ``shift: literal``: the printed lines 9-12 leave every slot equal to the newest L.
- Kalman: a pure random-walk level (finger at rest) converges to the scalar Riccati gain; a noise-free linear trend
  in E is predicted exactly during contact; filterpy's KalmanFilter step by step equals the kernel's inlined
  predict/update, and a whole estimator built on filterpy (delay line, latch, reset, drag) gives the kernel's
  outputs.
- ``statics: nominal`` equals the plant's own contact gain Lcontact/Ftip with nominal parameters; the kernels'
  K^(E) is its table on the encoder lattice (same bits) and a ``math`` evaluation off it.
- One state layout (named slots) in every mode; the interpreted and compiled backends agree bit for bit over
  every option; in a diagram an ensemble equals its members run alone; bad parameters give one located line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import sim
from blocks import force
from blocks.force import ForceEstimator, KalmanForceEstimator, nominal_contact_gain
from sim.errors import ParameterError, UserError
from sim.testing import assert_backends_agree, drive_block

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


def rows(contact, L, E, reset):
    """One member's inputs as per-tick tuples (Python bools and floats), for sim.testing."""
    return list(zip(contact.tolist(), L.tolist(), E.tolist(), reset.tolist()))


def run_member(block, contact, L, E, reset, backend="interpreted"):
    """One member through the block's kernels (sim.testing.drive_block): the outputs as arrays, one per port."""
    outs, _ = drive_block(block, rows(contact, L, E, reset), backend=backend)
    return [np.array(col) for col in zip(*outs)]


class Stepper:
    """A block's kernels with its params bound and one member's state row (a list, as the interpreted engine
    holds it), for tests that feed samples by hand."""

    def __init__(self, block):
        block.configure(1e-3)
        self.block, self.p = block, block.params()
        self.x = block.init(1)[0].tolist()

    def output(self, contact, L, E, reset=False):
        return self.block.output_kernel(0.0, self.x, self.p, contact, L, E, reset)

    def update(self, contact, L, E, reset=False):
        self.block.update_kernel(0.0, self.x, self.p, contact, L, E, reset)


def reference_alg3(contact, L, E, reset, *, N, weights, decay, guard, start, latch, shift, K, drag=0.0, window=10):
    """The corrected pseudo-code, plainly: buf[0] is L_{T-1}; the window is buf[guard:guard+N]. With ``drag`` b:
    the buffer learns L - b v and L_ch adds b v, v_k = (E_k - E_{k-window}) / (window * 1 ms), E before 0 = 0."""
    E_hist = [0.0] * window + list(E)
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
    for k, (c, l_raw, e, r) in enumerate(zip(contact, L, E, reset)):
        v = (e - E_hist[k]) / (window * 1e-3)
        l = l_raw - drag * v
        if k == 0 and start == "first":
            buf = [l] * size          # T = 1: every slot holds the first L
            pushed = size
        active = bool(c) or (latch and latched and not r)
        win = buf[guard:guard + N]
        if start == "count_aware":
            n = min(N, pushed - guard)
            lch = sum(wi * b for wi, b in zip(w[:n], win[:n])) / sum(w[:n]) if n > 0 else 0.0
        else:
            lch = sum(wi * b for wi, b in zip(w, win)) / sum(w)
        lch += drag * v
        F.append((l_raw - lch) / K(e) if active else 0.0)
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
#: linkage-drag compensation (N per mm/s, speed window in ticks)
DRAG_OPTIONS = [dict(weights=w, guard=3, start=s, latch=True, shift="fifo", drag=0.02, window=4)
                for w in ("uniform", "exponential") for s in ("zero", "count_aware")]


# ------------------------------------------------------------------------------------------------ Algorithm 3
@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_alg3_matches_plain_reimplementation(opts):
    N, decay = 6, 0.7
    block = ForceEstimator(N=N, decay=decay, statics=K_CONST, **opts)
    contact, L, E, reset = random_inputs(T=1200, n=4, seed=hash(tuple(opts.values())) % 1000)
    for m in range(contact.shape[0]):
        F, Lch, act = run_member(block, contact[m], L[m], E[m], reset[m])
        rF, rL, rA = reference_alg3(contact[m], L[m], E[m], reset[m], N=N, decay=decay, K=lambda e: K_CONST,
                                    **opts)
        assert np.array_equal(act, rA)
        assert act.any() and (~act).any()
        np.testing.assert_allclose(Lch, rL, rtol=0, atol=1e-12)
        np.testing.assert_allclose(F, rF, rtol=0, atol=1e-12)
        assert np.all(F[~act] == 0.0)


@pytest.mark.parametrize("opts", DRAG_OPTIONS, ids=str)
def test_alg3_drag_compensation_matches_plain_reimplementation(opts):
    opts = dict(opts)
    window = opts.pop("window")
    block = ForceEstimator(N=6, statics=K_CONST, speed_window=window, **opts)
    contact, L, E, reset = random_inputs(T=900, n=3, seed=21)
    for m in range(3):
        F, Lch, act = run_member(block, contact[m], L[m], E[m], reset[m])
        rF, rL, rA = reference_alg3(contact[m], L[m], E[m], reset[m], N=6, decay=0.8, K=lambda e: K_CONST,
                                    window=window, **opts)
        assert np.array_equal(act, rA)
        np.testing.assert_allclose(Lch, rL, rtol=0, atol=1e-10)
        np.testing.assert_allclose(F, rF, rtol=0, atol=1e-10)


#: every branch of the kernels: the three weightings, starts and shifts, latch on/off, guard 0, drag, constant and
#: nominal statics (the inputs' E is off the encoder lattice for the last member: the math evaluation of K^)
BACKEND_OPTIONS = [
    dict(weights="uniform", guard=20, start="zero", latch=True, shift="fifo", statics="nominal"),
    dict(weights="linear", guard=3, start="first", latch=False, shift="fifo", drag="nominal", speed_window=5),
    dict(weights="exponential", guard=0, start="count_aware", latch=True, shift="fifo", statics=K_CONST),
    dict(weights="exponential", guard=4, start="first", latch=True, shift="literal", drag=0.03, speed_window=1),
    dict(weights="linear", guard=2, start="count_aware", latch=False, shift="literal"),
]


@pytest.mark.parametrize("opts", BACKEND_OPTIONS, ids=str)
def test_alg3_backends_agree_bit_for_bit(opts):
    block = ForceEstimator(N=7, **opts)
    contact, L, E, reset = random_inputs(T=900, n=3, seed=3)
    E[2] = E[2] + 1e-7                                # off the 0.01-mm lattice
    for m in range(3):
        out = assert_backends_agree(block, rows(contact[m], L[m], E[m], reset[m]))
        assert any(o[2] for o in out) and not all(o[2] for o in out)


def test_alg3_long_run_sums_do_not_drift():
    """The running sums are re-summed exactly every N + g pushes: after 200k ticks L_ch equals a fresh average."""
    rng = np.random.default_rng(5)
    T = 200_000
    L = (rng.normal(0.0, 1.0, T).cumsum() * 0.05 + 7.0).tolist()
    for weights in ("uniform", "linear", "exponential"):
        s = Stepper(ForceEstimator(N=10, guard=3, weights=weights, statics=1.0))
        for lv in L:
            s.update(False, lv, 0.0)
        _, lch, _ = s.output(True, 0.0, 0.0)
        window = L[::-1][3:13]
        w = {"uniform": [1.0] * 10, "linear": [10.0 - i for i in range(10)],
             "exponential": [0.8 ** i for i in range(10)]}[weights]
        ref = math.fsum(wi * v for wi, v in zip(w, window)) / math.fsum(w)
        assert abs(lch - ref) < 1e-12 * max(1.0, abs(ref)), (weights, lch, ref)


def test_literal_shift_fills_every_slot_with_the_newest_sample():
    """The printed lines 9-12 (L_{T-1} := L first, then L_{T-2} := L_{T-1}, ...) leave an all-equal buffer, so the
    'average' is the single newest (most contact-contaminated) sample; the FIFO keeps the history."""
    seq = [0.10, 0.20, 0.35, 0.50, 0.80]
    lit = Stepper(ForceEstimator(N=4, guard=0, shift="literal", statics=1.0))
    fifo = Stepper(ForceEstimator(N=4, guard=0, shift="fifo", statics=1.0))
    for v in seq:
        lit.update(False, v, 10.0)
        fifo.update(False, v, 10.0)
        assert lit.block.buffer(lit.x) == [v] * 4
    assert fifo.block.buffer(fifo.x) == [0.80, 0.50, 0.35, 0.20]
    _, lch_lit, _ = lit.output(True, 1.0, 10.0)
    _, lch_fifo, _ = fifo.output(True, 1.0, 10.0)
    assert lch_lit == pytest.approx(0.80, abs=1e-15)
    assert lch_fifo == pytest.approx((0.80 + 0.50 + 0.35 + 0.20) / 4, abs=1e-15)


def test_guard_skips_the_newest_samples_and_latch_holds():
    s = Stepper(ForceEstimator(N=3, guard=2, statics=2.0))
    for v in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        s.update(False, v, 0.0)
    F, lch, act = s.output(True, 10.0, 0.0)
    assert act and lch == pytest.approx((4.0 + 3.0 + 2.0) / 3) and F == pytest.approx((10.0 - 3.0) / 2.0)
    s.update(True, 10.0, 0.0)
    # contact drops: latched, still active with the same L_ch; reset releases it
    assert s.output(False, 9.0, 0.0)[1:] == (lch, True)
    s.update(False, 9.0, 0.0)
    assert s.output(False, 9.0, 0.0, True) == (0.0, lch, False)


# ------------------------------------------------------------------------------------------------ state layout
LAYOUT_BLOCKS = [ForceEstimator(N=4, guard=3), ForceEstimator(N=2, guard=0, drag=0.02, speed_window=3),
                 KalmanForceEstimator(guard=5), KalmanForceEstimator(guard=0, drag=0.02, speed_window=4)]


@pytest.mark.parametrize("block", LAYOUT_BLOCKS, ids=["alg3", "alg3-drag", "kalman", "kalman-drag"])
def test_one_named_state_layout_in_every_mode(block):
    """The slots are named (module constants index them), and a member's state row is the same whatever the
    ensemble size: init(n) stacks n copies of init(1)."""
    names = block.state_names
    assert len(set(names)) == len(names)
    one, many = block.init(1), block.init(6)
    assert one.shape == (1, len(names)) and many.shape == (6, len(names)) and one.dtype == np.float64
    assert np.array_equal(many, np.repeat(one, 6, axis=0))
    p = block.params()
    if isinstance(block, ForceEstimator):
        assert names[force.LATCHED] == "latched" and names[force.POS] == "pos" and names[force.GAIN] == "gain"
        assert names[force.RING] == "ring[0]" and names[force.RING + block.M - 1] == f"ring[{block.M - 1}]"
    else:
        assert names[force.KF_LEVEL] == "level" and names[force.KF_P22] == "P22" and names[force.KF_AGE] == "age"
        g = block.guard
        assert names[force.KF_DELAY:force.KF_DELAY + 2 * g] == tuple(f"delay_E[{i}]" for i in range(g)) + tuple(
            f"delay_L[{i}]" for i in range(g))
        assert one[0, force.KF_P11] == block.level_sd0 ** 2
    if p.drag:
        assert names[p.speed0:] == tuple(f"speed_E[{i}]" for i in range(p.m))
    else:
        assert not any(n.startswith("speed_E[") for n in names)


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
        assert b.gain(e) == nominal_contact_gain(np.array([e]), 1)[0]
    # the figures the estimator relies on: ~1.5-1.6 before the lock, ~1.6 just after, falling towards the stop
    k = nominal_contact_gain(np.array([10.0, 25.0, 46.0, 55.0]), 1)
    assert 1.5 < k[0] < 1.65 and 1.5 < k[1] < 1.6 and 1.55 < k[2] < 1.7 and k[3] < 0.8


def test_kernel_gain_is_the_nominal_curve():
    """The kernels' K^(E) (:func:`blocks.force.contact_gain`): on the 0.01-mm encoder lattice as the plant's encoder
    writes it (rint(s/0.01)*0.01) the very bits of nominal_contact_gain (its table); off the lattice and outside
    the travel (clipped) the ``math`` evaluation, within an ulp or two of numpy's (whose tanh differs from
    math.tanh in the last bit); a constant statics is that constant."""
    b = ForceEstimator(statics="nominal", finger=2)
    rng = np.random.default_rng(1)
    lattice = np.rint(rng.uniform(-1.0, 61.0, 5000) * 100.0) * 0.01
    other = np.concatenate([np.round(rng.uniform(0.0, 60.0, 2000), 2), rng.uniform(-2.0, 62.0, 2000),
                            rng.uniform(44.0, 46.0, 2000)])
    direct = nominal_contact_gain(lattice, 2)
    assert np.array_equal([b.gain(float(e)) for e in lattice], direct)
    got = np.array([b.gain(float(e)) for e in other])
    np.testing.assert_allclose(got, nominal_contact_gain(other, 2), rtol=1e-15, atol=0)
    assert b.gain(-3.0) == nominal_contact_gain(np.array([0.0]), 2)[0]
    assert b.gain(70.0) == nominal_contact_gain(np.array([60.0]), 2)[0]
    assert ForceEstimator(statics=K_CONST).gain(33.3) == K_CONST == KalmanForceEstimator(statics=K_CONST).gain(1.0)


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
    (ForceEstimator, {"drag": -0.02}, "drag must be >= 0"),
    (KalmanForceEstimator, {"drag": "nomnal"}, "did you mean 'nominal'"),
    (ForceEstimator, {"speed_window": 0}, "speed_window must be >= 1"),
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


# ------------------------------------------------------------------------------------------------ Kalman
TREND = slice(force.KF_LEVEL, force.KF_P22 + 1)          # level, slope, P11, P12, P22


def _filter_steps(block, E, L):
    """Feed (E, L) with no contact through the kernels; returns the state after each tick (l, b, P11, P12, P22)."""
    s = Stepper(block)
    states = []
    for e, l in zip(E, L):
        s.update(False, float(l), float(e))
        states.append(tuple(s.x[TREND]))
    return s.x, np.array(states)


def test_kalman_random_walk_level_gain_is_the_scalar_riccati_solution():
    """Finger at rest (E constant): the trend's process noise is the drift alone, so the level is a scalar random
    walk observed in white noise; its gain converges to K = P/(P + r), P = (q + sqrt(q^2 + 4 q r))/2, and the
    slope decouples (no cross-covariance)."""
    block = KalmanForceEstimator(guard=0, statics=1.0, drift_sd=2e-3, meas_sd=0.03)
    q, r = 2e-3 ** 2, 0.03 ** 2
    rng = np.random.default_rng(11)
    T = 4000
    level = np.cumsum(rng.normal(0.0, 2e-3, T))
    L = level + rng.normal(0.0, 0.03, T)
    E = np.zeros(T)                                      # at rest where the filter starts (E = 0)
    x, st = _filter_steps(block, E, L)
    P_prior = (q + math.sqrt(q * q + 4.0 * q * r)) / 2.0
    K_ss = P_prior / (P_prior + r)
    gain = st[:, 2] / r                                  # posterior P11 = k1 r
    assert abs(gain[-1] - K_ss) < 1e-12 and abs(gain[200] - K_ss) < 1e-6, (gain[-1], K_ss)
    assert np.all(st[:, 3] == 0.0)
    # the level equals a scalar Kalman filter written out here (same prior)
    m, P = 0.0, block.level_sd0 ** 2
    ref = []
    for z in L:
        P = P + q
        k = P / (P + r)
        m = m + k * (z - m)
        P = (1.0 - k) * P
        ref.append(m)
    np.testing.assert_allclose(st[:, 0], ref, rtol=0, atol=1e-12)


def test_kalman_noise_free_linear_trend_is_predicted_exactly():
    """L = a + b E, noise-free, while the finger bends; then contact with the finger still moving (both directions):
    L_ch follows a + b E and F is exact."""
    a, slope, K = 0.12, 0.031, 1.5
    block = KalmanForceEstimator(guard=3, statics=K)
    T = 6000
    E = np.concatenate([np.linspace(0.0, 30.0, T), 30.0 + 4.0 * np.sin(np.linspace(0.0, 6.0, 2000))])
    Ftrue = np.concatenate([np.zeros(T), 1.0 + 0.5 * np.sin(np.linspace(0.0, 9.0, 2000))])
    L = a + slope * E + K * Ftrue
    contact = Ftrue > 0
    F, Lch, act, Fstd = run_member(block, contact, L, E, np.zeros_like(contact))
    assert np.array_equal(act, contact)
    np.testing.assert_allclose(Lch[contact], a + slope * E[contact], rtol=0, atol=1e-9)
    np.testing.assert_allclose(F[contact], Ftrue[contact], rtol=0, atol=1e-9)
    # the uncertainty grows with the distance from the last learned posture
    d = np.abs(E[contact] - E[T - 4])
    assert np.all(Fstd[contact] > 0) and np.corrcoef(d, Fstd[contact])[0, 1] > 0.9


def test_kalman_kernel_equals_filterpy_step_by_step():
    """The kernel's inlined predict/update against filterpy's KalmanFilter.predict/update with F and Q built here
    from the documented equations, at every tick of a bend with noise, pauses and encoder reversals."""
    from filterpy.kalman import KalmanFilter
    block = KalmanForceEstimator(guard=0, statics=1.0)
    rng = np.random.default_rng(4)
    T = 3000
    E = np.round(np.cumsum(np.where(rng.random(T) < 0.3, 0.0, rng.normal(0.01, 0.01, T))), 2)
    L = np.round(0.02 * E + 0.001 * E ** 2 + rng.normal(0.0, 0.03, T), 2)
    _, st = _filter_steps(block, E, L)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.zeros((2, 1))
    kf.P = np.diag([block.level_sd0 ** 2, block.slope_sd0 ** 2])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[block.meas_sd ** 2]])
    q, qd, Ep = block.slope_q, block.drift_sd ** 2, 0.0
    for k in range(T):
        d = E[k] - Ep
        a = abs(d)
        F = np.array([[1.0, d], [0.0, 1.0]])
        Q = np.array([[q * a ** 3 / 3 + qd, q * d * a / 2], [q * d * a / 2, q * a]])
        kf.predict(F=F, Q=Q)
        kf.update(L[k])
        Ep = E[k]
        got = st[k]
        want = (kf.x[0, 0], kf.x[1, 0], kf.P[0, 0], kf.P[0, 1], kf.P[1, 1])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15, err_msg=f"tick {k}")
        assert abs(kf.P[0, 1] - kf.P[1, 0]) < 1e-18


def filterpy_estimator(block, contact, L, E, reset, dt=1e-3):
    """KalmanForceEstimator written plainly around filterpy's KalmanFilter (``block.make_filter()``,
    ``block.transition(d)``): the guard's delay line a Python list of the samples pushed while not active, the
    latch, the drag's encoder speed from the history of E (E before 0 = 0), K^ from nominal_contact_gain. Returns
    F, L_ch, active, F_std as arrays."""
    kf = block.make_filter()
    g, m, bd = block.guard, block.speed_window, block.drag
    E_hist = [0.0] * m + list(E)
    delay = []
    Ef, age, latched = 0.0, 0, False
    out = []
    for k, (c, l, e, r) in enumerate(zip(contact, L, E, reset)):
        v = (e - E_hist[k]) / (m * dt)
        active = bool(c) or (block.latch and latched and not r)
        D = e - Ef
        lch = kf.x[0, 0] + kf.x[1, 0] * D + bd * v
        if active:
            K = block.statics if not isinstance(block.statics, str) else nominal_contact_gain(np.array([e]),
                                                                                            block.finger)[0]
            h = np.array([[1.0, D]])
            var = (h @ kf.P @ h.T)[0, 0] + block.slope_q * abs(D) ** 3 / 3.0 + block.drift_sd ** 2 * age + block.r
            out.append(((l - lch) / K, lch, True, math.sqrt(var) / K))
        else:
            out.append((0.0, lch, False, 0.0))
        latched = active
        if active:
            age += 1
            continue
        delay.append((e, l - bd * v))
        if len(delay) <= g:
            age += 1
            continue
        e_old, l_old = delay.pop(0)
        F, Q = block.transition(e_old - Ef)
        kf.predict(F=F, Q=Q)
        kf.update(l_old)
        Ef, age = e_old, g + 1
    return [np.array(col) for col in zip(*out)]


@pytest.mark.parametrize("kw", [dict(guard=0), dict(guard=4), dict(guard=4, latch=False),
                                dict(guard=3, drag=0.02, speed_window=5), dict(guard=2, statics=K_CONST)], ids=str)
def test_kalman_estimator_equals_one_built_on_filterpy(kw):
    """The whole estimator (delay line, latch, reset, drag, K^, F_std) against the same estimator written around
    filterpy's KalmanFilter, on random contacts and resets."""
    contact, L, E, reset = random_inputs(T=700, n=2, seed=8)
    block = KalmanForceEstimator(**kw)
    for m in range(2):
        got = run_member(block, contact[m], L[m], E[m], reset[m])
        want = filterpy_estimator(block, contact[m], L[m], E[m], reset[m])
        assert np.array_equal(got[2], want[2]) and want[2].any() and not want[2].all()
        for name, u, v in zip(("F", "L_ch", "active", "F_std"), got, want):
            np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("kw", [dict(guard=0, latch=True), dict(guard=5, latch=True, statics=K_CONST),
                                dict(guard=3, latch=False), dict(guard=5, drag=0.02, speed_window=7),
                                dict(guard=1, drag="nominal", speed_window=1, latch=False)], ids=str)
def test_kalman_backends_agree_bit_for_bit(kw):
    block = KalmanForceEstimator(**kw)
    contact, L, E, reset = random_inputs(T=900, n=3, seed=13)
    E[2] = E[2] + 1e-7                                # off the 0.01-mm lattice
    for m in range(3):
        assert_backends_agree(block, rows(contact[m], L[m], E[m], reset[m]))


def test_estimators_in_a_diagram_ensemble_equals_members_alone(tmp_path):
    """Through the engine with a real detector: an ensemble of 8 equals each member run alone, and the compiled
    ensemble the interpreted one, bit for bit."""
    from blocks.contact import ContactModel
    e = np.arange(0.0, 8.0, 0.01)
    band = np.column_stack([np.repeat(e, 5), np.repeat(0.02 * e, 5) + np.tile([-0.02, -0.01, 0, 0.01, 0.02], e.size)])
    model = tmp_path / "band.npz"
    ContactModel(max_pts=5, fos=1.5, resolution=(0.01, 0.01)).fit(band).save(model)
    text = f"""
dt: 1.0e-3
duration: 0.6
blocks:
  ramp: {{type: Ramp, slope: 10.0}}
  jitter: {{type: Noise, std: 0.002}}
  E: {{type: Sum, signs: '++'}}
  grav: {{type: Gain, k: 0.02}}
  noise: {{type: Noise, std: 0.005}}
  touch: {{type: Pulse, amplitude: 0.6, pulse_period: 0.25, width: 0.05, delay: 0.1}}
  L: {{type: Sum, signs: '+++'}}
  q: {{type: Quantizer, interval: 0.01}}
  det: {{type: ContactDetector, model: {model}}}
  a3: {{type: ForceEstimator, weights: linear, guard: 3, latch: false}}
  kf: {{type: KalmanForceEstimator, guard: 3, latch: true}}
wires:
  - ramp.y -> E.u1
  - jitter.y -> E.u2
  - E.y -> grav.u
  - grav.y -> L.u1
  - noise.y -> L.u2
  - touch.y -> L.u3
  - L.y -> q.u
  - E.y -> det.E
  - q.y -> det.L
  - det.contact -> a3.contact
  - det.contact -> kf.contact
  - q.y -> a3.L
  - E.y -> a3.E
  - q.y -> kf.L
  - E.y -> kf.E
"""
    d = sim.loader.loads(text)
    names = ("a3.F", "a3.L_ch", "a3.active", "kf.F", "kf.L_ch", "kf.F_std", "kf.active")
    ens = sim.run(d, ensemble=8, seed=3, backend="interpreted")
    for m in (0, 7):
        one = sim.run(d, members=[m], seed=3, backend="interpreted")
        for name in names:
            assert np.array_equal(np.asarray(ens[name])[m], np.asarray(one[name]).reshape(-1)), name
    comp = sim.run(d, ensemble=8, seed=3, backend="compiled")
    for name in names:
        assert np.array_equal(np.asarray(comp[name]), np.asarray(ens[name])), name
    act = np.asarray(ens["a3.active"])
    assert act.any() and not act.all() and np.abs(np.asarray(ens["kf.F"])).max() > 0.2
