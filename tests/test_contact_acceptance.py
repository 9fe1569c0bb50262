"""The paper's acceptance scenarios for the contact detector (Figs. 9/13, 10, 11, 13, 14) on hand-plant data.

D is made by the plant, not by tests/bands.py: ``diagrams/finger_bend.yaml`` run as an ensemble of 200 bends
(seed 1, members 0..199), cleaned as ``graspsim export`` does, and Algorithm 1 fitted once per finger with the
defaults (MaxPts 20, FoS 1.5, resolution 0.01 x 0.01); tests/plant_data.py makes both once per test session.

Held-out data never shares a random stream with D: the plant's streams are keyed by (seed, block path, member)
(``sim.block.MemberStreams``), D uses seed 1, the contact-twice runs seed ``TOUCH_SEED`` and the no-contact
held-out runs seed ``HELD_SEED``; a test checks that none of their lock draws occurs in D.

References are independent of the code under test: the plant's ground truth (``hand.Ftip1``: the force on the
fingertip opposing its motion, i.e. the touch; ``hand.fn1`` is the object contact force and stays 0 without an
object; ``hand.lam1``: lock engagement), scikit-learn's DBSCAN, scipy's cKDTree, and thresholds read off the
paper's figures.

Size: 200 bends, as the paper (with 40-60 bends the Fig. 14 criterion is a coin toss and Fig. 11's band median
drops below 10: coverage effects of a small D). The plant's random draws are truncated by resampling (lock position
+-0.8 mm, lock step +-20 %, others +-3 sd), so no held-out bend lies outside what 200 training bends cover: the
tests below require no false flag at all, in the lock zone too. Run with ``-rP`` to see every metric.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import plant_data
import sim
from reports.hand_cli import clean_bends

ROOT = Path(__file__).resolve().parents[1]
RES = 0.01                  # mm and N: sensor quantisation and the contact model's lattice
MAX_PTS, FOS = plant_data.MAX_PTS, plant_data.FOS      # the defaults under test
N_D, D_SEED = plant_data.N_D, plant_data.D_SEED        # bends in D
HELD_SEED, N_HELD = 2, 30   # held-out no-contact runs (Fig. 14)
TOUCH_SEED, N_TOUCH = 99, 4  # held-out contact-twice runs (Figs. 10, 11)
LOCK_ZONE = (43.0, 47.0)    # mm: lock means 44.6-45.4 +- 0.8 mm truncation, plus the ramp width
FINGERS = (1, 2)            # finger 1 for everything, finger 2 for the per-finger difference (Figs. 9/13)
TIP_EPS = 1e-6              # lattice units: distances are sqrt of integers, the next one above k is >= k + 1/(2k+1)


def _rows(a):
    a = np.asarray(a, dtype=float)
    return a[None, :] if a.ndim == 1 else a


# ------------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def bends():
    return plant_data.bends()


@pytest.fixture(scope="module")
def lattice_D():
    """Per finger: D as unique integer lattice points (n, 2) [iE, iL], cleaned as ``graspsim export``."""
    return {i: plant_data.lattice(i) for i in FINGERS}


class _Models(dict):
    """Each finger's model, fitted once per session on first use."""

    def __missing__(self, i):
        m = self[i] = plant_data.model(i)
        return m


@pytest.fixture(scope="module")
def models():
    return _Models()


@pytest.fixture(scope="module")
def held():
    d = sim.load(ROOT / "diagrams/finger_bend.yaml")
    log = [f"hand.{n}{i}" for n in ("E", "L", "lock") for i in FINGERS]
    return sim.run(d, ensemble=N_HELD, seed=HELD_SEED, log=log)


@pytest.fixture(scope="module")
def touch():
    d = sim.load(ROOT / "diagrams/finger_touch.yaml")
    r = sim.run(d, ensemble=N_TOUCH, seed=TOUCH_SEED,
                log=["hand.E1", "hand.L1", "hand.Ftip1", "hand.fn1", "hand.lam1", "hand.lock1"])
    return {k: _rows(r[f"hand.{k}1"]) for k in ("E", "L", "Ftip", "fn", "lam", "lock")}


def in_lock_zone(E):
    return (E >= LOCK_ZONE[0]) & (E <= LOCK_ZONE[1])


# ------------------------------------------------------------------------------------------------ held-out
def test_held_out_runs_are_not_members_of_D(bends, held, touch):
    # no held-out run repeats a bend of D: neither its load-cell trace nor its (unclipped) lock draw
    d_L = {row.tobytes() for row in _rows(bends["hand.L1"])}
    assert len(d_L) == N_D
    h_L = {row.tobytes() for row in _rows(held["hand.L1"])}
    assert len(h_L) == N_HELD and not (d_L & h_L)
    d_locks = _rows(bends["hand.lock1"])[:, 0]
    for locks in (_rows(held["hand.lock1"])[:, 0], touch["lock"][:, 0]):
        free = np.abs(locks - 44.6) < 0.8 - 1e-9          # draws at the +-0.8 mm clip coincide by design
        assert not np.isin(locks[free], d_locks).any()
    # the touches act on finger 1 through Ftip (no object: fn stays 0), and the touch runs differ from each other
    assert np.all(touch["fn"] == 0.0) and touch["Ftip"].max() > 2.0
    assert len({row.tobytes() for row in touch["L"]}) == N_TOUCH


# ------------------------------------------------------------------------------------------------ Fig. 10
def test_fig10_contact_twice_flagged(models, touch):
    """>= 95 % of samples with Ftip >= 0.5 N (pre-lock) / >= 1.0 N (post-lock) flagged; no flag at Ftip = 0,
    outside the lock zone or in it."""
    m = models[1]
    report, failures = [], []
    for k in range(N_TOUCH):
        E, L, F, lam = touch["E"][k], touch["L"][k], touch["Ftip"][k], touch["lam"][k]
        c = m.is_contact(E, L)
        pre = (lam < 0.5) & (F >= 0.5)
        post = (lam >= 0.5) & (F >= 1.0)
        assert pre.sum() >= 100 and post.sum() >= 100, (k, pre.sum(), post.sum())   # both touches happened
        quiet = F == 0.0
        false_out = np.flatnonzero(quiet & c & ~in_lock_zone(E))
        false_in = int((quiet & c & in_lock_zone(E)).sum())
        # latency of each touch: samples from the first Ftip > 0 to the first flag, and Ftip there
        lat = []
        touched = np.flatnonzero(F > 0)
        starts = touched[np.r_[True, np.diff(touched) > 1]]
        for s0 in starts:
            j = s0 + int(np.argmax(c[s0:]))
            lat.append((int(j - s0), round(float(F[j]), 2), round(float(E[j]), 2)))
        line = (f"run {k} (lock {touch['lock'][k, 0]:.2f} mm): pre-lock {c[pre].mean():.4f} of {pre.sum()}, "
                f"post-lock {c[post].mean():.4f} of {post.sum()}; Ftip=0 flags outside the lock zone "
                f"{false_out.size} at E {np.round(E[false_out], 2).tolist()[:10]}, inside {false_in}; "
                f"latency (samples, Ftip N, E mm) {lat}")
        report.append(line)
        if c[pre].mean() < 0.95 or c[post].mean() < 0.95 or false_out.size or false_in:
            failures.append(line)
    print("\n".join(report))
    assert not failures, "\n".join(failures)


# ------------------------------------------------------------------------------------------------ Fig. 11
def test_fig11_density(lattice_D, touch):
    """0.1 mm x 0.02 N pixels: median count of the occupied band pixels of D >= 10x the median count of the pixels
    visited only by the contact excursions (Ftip > 0 samples of a contact-twice run, cleaned like D, in pixels
    that hold no point of D)."""
    D = lattice_D[1]
    pe, pl = round(0.1 / RES), round(0.02 / RES)

    def pixel(iE, iL):
        return (np.floor_divide(iE, pe) << 32) + np.floor_divide(iL, pl)

    band, band_n = np.unique(pixel(D[:, 0], D[:, 1]), return_counts=True)
    b_med = float(np.median(band_n))
    report, failures = [], []
    for k in range(N_TOUCH):
        ex = touch["Ftip"][k] > 0
        tE, tL, _ = clean_bends(touch["E"][k][None, ex], touch["L"][k][None, ex], RES, RES, "all")
        px, px_n = np.unique(pixel(tE, tL), return_counts=True)
        only = ~np.isin(px, band)
        assert only.sum() >= 100, (k, only.sum())
        e_med = float(np.median(px_n[only]))
        line = (f"run {k}: band pixels {band.size}, median {b_med:g} points; excursion-only pixels "
                f"{only.sum()} of {px.size} visited, median {e_med:g}; ratio {b_med / e_med:.1f}")
        report.append(line)
        if b_med < 10 * e_med:
            failures.append(line)
    print("\n".join(report))
    assert not failures, "\n".join(failures)


# ------------------------------------------------------------------------------------------------ Fig. 13
def _sk_dbscan(X, k, m):
    """(n_cluster, n_outlier) of scikit-learn DBSCAN at Eps = k lattice steps, MinPts = m others (ge_others)."""
    from sklearn.cluster import DBSCAN
    lab = DBSCAN(eps=k + TIP_EPS, min_samples=m + 1, n_jobs=2).fit(X).labels_
    return int(np.unique(lab[lab >= 0]).size), int((lab == -1).sum())


@pytest.mark.parametrize("finger", FINGERS)
def test_fig13_tuned_pair_by_sklearn(models, lattice_D, finger):
    """DBSCAN(D, Eps, MinPts) gives 1 cluster and 0 outliers; no m <= MaxPts passes at Eps - DeltaEps (checked at
    m = 1: by monotonicity, docs/method.md section 3, a larger m passing implies m = 1 passes); MinPts + 1 fails
    at Eps."""
    m = models[finger]
    D = lattice_D[finger]
    assert m.n_points_ == D.shape[0]
    assert np.array_equal(np.unique(m.U_, axis=0), np.unique(D, axis=0))       # the model saw exactly D
    k = round(m.eps_ / RES)
    assert abs(k * RES - m.eps_) < 1e-12 and 1 <= m.min_pts_ <= MAX_PTS
    X = D.astype(float)                      # integer lattice coordinates: 1 unit = 0.01 mm = 0.01 N
    res = {"at": _sk_dbscan(X, k, m.min_pts_), "below": _sk_dbscan(X, k - 1, 1) if k > 1 else None}
    if m.min_pts_ < MAX_PTS:
        res["more"] = _sk_dbscan(X, k, m.min_pts_ + 1)
    msg = (f"finger {finger}: |D| = {D.shape[0]}, Eps = {m.eps_:g}, MinPts = {m.min_pts_} (tEps {m.t_eps_:g}, "
           f"tMinPts {m.t_min_pts_}); sklearn (clusters, outliers): at (Eps, MinPts) {res['at']}, at "
           f"(Eps - dEps, 1) {res['below']}, at (Eps, MinPts + 1) {res.get('more')}")
    print(msg)
    assert res["at"] == (1, 0), msg
    assert res["below"] is None or res["below"] != (1, 0), msg
    assert "more" not in res or res["more"] != (1, 0), msg
    # the rounding of the thresholds (docs/method.md section 3), from the tuned pair (RoundUp on the DeltaEps
    # grid, RoundDown, >= 1)
    f = Fraction(str(FOS))
    assert round(m.t_eps_ / RES) == math.ceil(k * f) and m.t_min_pts_ == max(1, math.floor(m.min_pts_ * f)), msg


# ------------------------------------------------------------------------------------------------ Fig. 14
@pytest.mark.parametrize("finger", FINGERS)
def test_fig14_held_out_no_contact_runs(models, held, finger):
    """On 30 held-out no-contact runs (seed 2, same controller) >= 29 have zero flags; flags' E are reported."""
    m = models[finger]
    E, L = _rows(held[f"hand.E{finger}"]), _rows(held[f"hand.L{finger}"])
    assert E.shape[0] == N_HELD
    c = m.is_contact(E, L)
    flagged = np.flatnonzero(c.any(axis=1))
    where = {int(k): (round(float(E[k][c[k]].min()), 2), round(float(E[k][c[k]].max()), 2), int(c[k].sum()))
             for k in flagged}
    outside = [int(k) for k in flagged if (~in_lock_zone(E[k][c[k]])).any()]
    msg = (f"finger {finger}: {N_HELD - flagged.size}/{N_HELD} runs without a flag; flagged runs "
           f"{{member: (E min, E max, samples)}} {where}; runs with flags outside the lock zone {LOCK_ZONE}: "
           f"{outside}")
    print(msg)
    assert N_HELD - flagged.size >= 29 and not outside, msg


# ------------------------------------------------------------------------------------------------ untouched fingers
HELD_TOUCH_SEEDS = (*range(2, 10), 99)    # a subset of seeds 2-99 (each run costs ~0.2 s); 99 is the README's


@pytest.mark.parametrize("seed", HELD_TOUCH_SEEDS)
def test_untouched_fingers_never_flagged_in_held_out_touch_runs(models, seed):
    """Models learned from the 200 seed-1 bends flag no sample of the untouched fingers 2 and 3 in the held-out
    contact-twice runs (finger 1 is touched), and no sample of finger 1 while nothing touches it in seed 99."""
    r = plant_data.touch_run(seed)
    flags = {f: int(models[f].is_contact(r[f"hand.E{f}"], r[f"hand.L{f}"]).sum()) for f in (2, 3)}
    c1 = models[1].is_contact(r["hand.E1"], r["hand.L1"])
    quiet = r["hand.Ftip1"] == 0.0
    msg = (f"seed {seed}: flags on untouched fingers {flags}; finger 1 flags at Ftip = 0: {int((c1 & quiet).sum())} "
           f"at E {np.round(r['hand.E1'][c1 & quiet], 2).tolist()[:10]}; touched samples flagged "
           f"{c1[~quiet].mean():.3f}")
    print(msg)
    assert flags == {2: 0, 3: 0}, msg
    if seed == 99:
        assert not (c1 & quiet).any() and c1[~quiet].mean() > 0.5, msg


def test_fig9_per_finger_models(models, lattice_D, held):
    """Fig. 9 (one model per finger): the per-finger (tEps, tMinPts) pairs or D's differ, and the per-finger D matters:
    finger 1's model flags most of finger 2's held-out no-contact runs, finger 2's own model (nearly) none."""
    m1, m2 = models[1], models[2]
    pairs = {1: (m1.t_eps_, m1.t_min_pts_), 2: (m2.t_eps_, m2.t_min_pts_)}
    same_D = np.array_equal(lattice_D[1], lattice_D[2])
    E, L = _rows(held["hand.E2"]), _rows(held["hand.L2"])
    own = int(m2.is_contact(E, L).any(axis=1).sum())
    cross = int(m1.is_contact(E, L).any(axis=1).sum())
    msg = (f"(tEps, tMinPts) per finger {pairs}; D's equal: {same_D}; finger 2's held-out runs flagged by its "
           f"own model {own}/{N_HELD}, by finger 1's {cross}/{N_HELD}")
    print(msg)
    assert pairs[1] != pairs[2] or not same_D, msg
    assert own <= 1 and cross >= 10, msg


def test_fig14_indices_agree_on_plant_data(models, lattice_D, held):
    """>= 1e4 queries (held-out stream, near the band, exactly at tEps from D points): table, grid and a scipy
    cKDTree count give identical Contact = [#D within tEps < tMinPts]."""
    from scipy.spatial import cKDTree
    m = models[1]
    D = lattice_D[1]
    R, T = round(m.t_eps_ / RES), m.t_min_pts_
    rng = np.random.default_rng(2024)
    E, L = _rows(held["hand.E1"]).ravel(), _rows(held["hand.L1"]).ravel()
    pick = rng.integers(0, E.size, 6000)
    stream = np.column_stack([np.rint(E[pick] / RES), np.rint(L[pick] / RES)]).astype(np.int64)
    near = D[rng.integers(0, len(D), 3000)] + rng.integers(-2 * R, 2 * R + 1, (3000, 2))
    ring = np.array([(R, 0), (-R, 0), (0, R), (0, -R)])
    at = D[rng.integers(0, len(D), 3000)] + ring[rng.integers(0, 4, 3000)]
    Q = np.vstack([stream, near, at])
    ref = cKDTree(D.astype(float)).query_ball_point(Q.astype(float), R + TIP_EPS, return_length=True) < T
    qE, qL = Q[:, 0] * RES, Q[:, 1] * RES
    table = m.is_contact(qE, qL)
    grid = m.is_contact(qE, qL, index="grid")
    scalar = np.array([m.contact_scalar(float(a), float(b)) for a, b in zip(qE, qL)])
    msg = (f"{len(Q)} queries, {ref.mean():.3f} contact by the reference; disagreements: table "
           f"{int((table != ref).sum())}, grid {int((grid != ref).sum())}, scalar {int((scalar != ref).sum())}")
    print(msg)
    assert len(Q) >= 10_000 and 0.01 < ref.mean() < 0.99, msg
    assert np.array_equal(table, ref) and np.array_equal(grid, ref) and np.array_equal(scalar, ref), msg
