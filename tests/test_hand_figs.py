"""The acceptance criteria for Figs. 7, 8 and 9 (targets read off the paper's figures), on the shipped diagrams
with small ensembles.

Every metric is computed here from the logged E, L and lock signals (not with reports/bends.py) and compared
with those targets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim

ROOT = Path(__file__).resolve().parents[1]
N_RUNS = 24
SIGMA_N = 0.03


@pytest.fixture(scope="module")
def bends():
    return sim.run(sim.load(ROOT / "diagrams/finger_bend.yaml"), ensemble=N_RUNS, seed=5)


@pytest.fixture(scope="module")
def single():
    d = sim.load(ROOT / "diagrams/finger_bend.yaml")
    return sim.run(d, seed=5, members=[0]), sim.run(sim.load(ROOT / "diagrams/finger_touch.yaml"), seed=5)


def approach(E):
    return int(np.argmax(E)) + 1


def near(E, L, e0, half=0.1):
    k = approach(E)
    m = np.abs(E[:k] - e0) <= half + 1e-9
    assert m.sum() >= 5
    return np.median(L[:k][m])


def test_logged_names_and_shapes(bends):
    for i in (1, 2, 3):
        for name in ("E", "L", "lock"):
            assert bends[f"hand.{name}{i}"].shape == (N_RUNS, bends.t.size)


def test_fig7_single_bend_and_two_touches(single):
    rb, rt = single
    E, L, lock = rb["hand.E1"], rb["hand.L1"], float(rb["hand.lock1"][0])
    assert 44.0 <= lock <= 46.0
    pre, post = near(E, L, lock - 0.5), near(E, L, lock + 0.5)
    assert 0.6 <= pre <= 1.0                                   # "rises smoothly to ~0.8 N"
    assert 1.0 <= post - pre <= 2.5                            # the shift, over 1 mm of E
    # L is smooth before the lock: 1-mm means rise monotonically within noise on [5, lock - 1]
    k = approach(E)
    grid = np.arange(5.0, lock - 1.0, 1.0)
    means = np.array([L[:k][np.abs(E[:k] - g) <= 0.5].mean() for g in grid])
    assert np.all(np.diff(means) > -0.03)
    # contact twice: the same bend (same seed: same lock, same noise) touched before and after the lock
    Et, Lt = rt["hand.E1"], rt["hand.L1"]
    assert float(rt["hand.lock1"][0]) == lock
    u, inv = np.unique(E[:k], return_inverse=True)
    ref = np.bincount(inv, weights=L[:k]) / np.bincount(inv)
    kt = approach(Et)
    diff = Lt[:kt] - np.interp(Et[:kt], u, ref)
    before = diff[Et[:kt] < lock - 1.0].max()
    after = diff[Et[:kt] > lock + 1.0].max()
    assert before >= 10 * SIGMA_N and after >= 10 * SIGMA_N
    # and outside the touches the two runs agree at the same E to within the noise
    quiet = (rt["hand.Ftip1"][:kt] == 0) & (Et[:kt] < lock - 2.0) & (Et[:kt] > 2.0)
    assert np.median(np.abs(diff[quiet])) < 3 * SIGMA_N


def test_fig8_two_hundred_bends_differ(bends):
    for i in (1, 2, 3):
        E, L, lock = bends[f"hand.E{i}"], bends[f"hand.L{i}"], bends[f"hand.lock{i}"][:, 0]
        assert lock.max() - lock.min() >= 1.0
        at20 = np.concatenate([L[k, :approach(E[k])][np.abs(E[k, :approach(E[k])] - 20.0) <= 0.05 + 1e-9]
                               for k in range(N_RUNS)])
        band = np.percentile(at20, 97.5) - np.percentile(at20, 2.5)
        assert 0.1 <= band <= 0.5, band
        assert len({(E[k].tobytes(), L[k].tobytes()) for k in range(N_RUNS)}) == N_RUNS
        for k in range(N_RUNS):
            shift = near(E[k], L[k], lock[k] + 0.5) - near(E[k], L[k], lock[k] - 0.5)
            assert shift >= 0.5, (i, k, shift)
        # every bend reaches the resting end near P_approach = 52 mm
        assert np.all(np.abs(E[:, -1] - 52.0) < 0.3)


def test_fig9_three_fingers_differ(bends):
    means = {i: bends[f"hand.lock{i}"][:, 0].mean() for i in (1, 2, 3)}
    for a, b in ((1, 2), (1, 3), (2, 3)):
        assert abs(means[a] - means[b]) >= 0.3
    grid = np.arange(5.0, 52.0, 0.5)
    curves = {}
    for i in (1, 2, 3):
        E, L = bends[f"hand.E{i}"], bends[f"hand.L{i}"]
        cv = []
        for k in range(N_RUNS):
            kk = approach(E[k])
            idx = np.rint((E[k, :kk] - 5.0) / 0.5).astype(int)
            ok = (idx >= 0) & (idx < grid.size)
            cv.append(np.bincount(idx[ok], L[k, :kk][ok], grid.size) / np.maximum(np.bincount(idx[ok], None,
                                                                                             grid.size), 1))
        curves[i] = np.mean(cv, axis=0)
    for a, b in ((1, 2), (1, 3), (2, 3)):
        assert np.max(np.abs(curves[a] - curves[b])) >= 0.1
    D = {i: set(zip(np.rint(bends[f"hand.E{i}"].ravel() / 0.01).astype(int),
                    np.rint(bends[f"hand.L{i}"].ravel() / 0.01).astype(int))) for i in (1, 2, 3)}
    assert D[1] != D[2] and D[1] != D[3] and D[2] != D[3]


def test_member_alone_equals_member_in_ensemble(bends):
    d = sim.load(ROOT / "diagrams/finger_bend.yaml")
    alone = sim.run(d, ensemble=N_RUNS, seed=5, members=[N_RUNS - 1], duration=2.0)
    ticks = alone.t.size
    for name in ("hand.E2", "hand.L2", "hand.lock3"):
        assert np.array_equal(alone[name], bends[name][N_RUNS - 1, :ticks])
