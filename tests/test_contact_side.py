"""The contact detector's ``side`` option: ``above`` ignores a reading below the band of D, ``both`` is the paper's.

The reference is the test's own: neighbour counts by brute force over every point of D (integer squared distances),
and "below the band" from plain Python loops over D: a reading (iE, iL) lies below the band iff at least one D point
has A |iE_D - iE| <= R (its E within tEps) and every such point has iL_D > iL. ``above`` is contact iff ``both`` is
and the reading is not below the band; readings outside the box of D (tEps around D's bounding box) and non-finite
readings are contact in both modes. R, T, A, B come from the model's tuned tEps/tMinPts and resolution, not from
its index.
"""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

from blocks.contact import ContactDetector, ContactModel  # noqa: E402
from sim.errors import ParameterError  # noqa: E402
from sim.cli import main  # noqa: E402
from sim.testing import drive_block  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ---------------------------------------------------------------------- the test's own reference
def params(m):
    """(A, B, R, T) from the model's tuned tEps/tMinPts (resolutions here are multiples of 0.01; ge_others rule)."""
    dE, dL = m.resolution
    A, B = round(dE / 0.01), round(dL / 0.01)
    return A, B, round(m.t_eps_ / 0.01), m.t_min_pts_


def brute_counts(A, B, R, D, Q):
    """#{p in D : A^2 dIE^2 + B^2 dIL^2 <= R^2} for each query (int64 arithmetic over all of D)."""
    out = []
    for s in range(0, len(Q), 500):
        d0 = D[None, :, 0] - Q[s:s + 500, None, 0]
        d1 = D[None, :, 1] - Q[s:s + 500, None, 1]
        out.append(((A * A * d0 * d0 + B * B * d1 * d1) <= R * R).sum(axis=1))
    return np.concatenate(out)


class Below:
    """"Below the band" by plain loops over D: column minima of iL, then the minimum over the tEps strip in E."""

    def __init__(self, A, R, D):
        self.A, self.R = A, R
        self.col = {}
        for e, l in D.tolist():
            if e not in self.col or l < self.col[e]:
                self.col[e] = l

    def floor(self, qe):
        """The smallest iL of the D points whose E lies within tEps of qe (None: there is none)."""
        best = None
        r = self.R // self.A
        for e in range(qe - r, qe + r + 1):
            assert self.A * abs(e - qe) <= self.R
            l = self.col.get(e)
            if l is not None and (best is None or l < best):
                best = l
        assert self.col.get(qe - r - 1) is None or self.A * (r + 1) > self.R
        return best

    def __call__(self, qe, ql):
        f = self.floor(qe)
        return f is not None and ql < f


def in_box(A, B, R, D, Q):
    lo = D.min(axis=0) - np.array([R // A, R // B])
    hi = D.max(axis=0) + np.array([R // A, R // B])
    return ((Q >= lo) & (Q <= hi)).all(axis=1)


def reference(m, D, Q):
    """(both, above) decisions for integer lattice queries Q (n, 2)."""
    A, B, R, T = params(m)
    both = (brute_counts(A, B, R, D, Q) < T) | ~in_box(A, B, R, D, Q)
    below = Below(A, R, D)
    above = np.array([b and (not ok or not below(qe, ql)) for b, ok, (qe, ql)
                      in zip(both.tolist(), in_box(A, B, R, D, Q).tolist(), Q.tolist())])
    return both, above


def ring(R):
    """All integer offsets at exactly distance R (A = B = 1)."""
    out = []
    for x in range(-R, R + 1):
        y = math.isqrt(R * R - x * x)
        if y * y == R * R - x * x:
            out += [(x, y), (x, -y)]
    return np.unique(np.array(out), axis=0)


def make_queries(m, D, n, rng):
    """Near the band, uniform around the box, exactly at tEps from D points, and just below / at the floor."""
    A, B, R, T = params(m)
    near = D[rng.integers(0, len(D), n)] + rng.integers(-2 * R, 2 * R + 1, (n, 2))
    lo, hi = D.min(axis=0) - 3 * R, D.max(axis=0) + 3 * R
    uni = np.column_stack([rng.integers(lo[0], hi[0], n), rng.integers(lo[1], hi[1], n)])
    rg = ring(R)
    at = D[rng.integers(0, len(D), n)] + rg[rng.integers(0, len(rg), n)]
    below = Below(A, R, D)
    qe = D[rng.integers(0, len(D), n), 0] + rng.integers(-(R // A), R // A + 1, n)
    fl = np.array([below.floor(int(e)) for e in qe])
    step = rng.choice(np.array([0, 1, 1, 1, 2, 3, R - 1, R, R + 1, 2 * R, 4 * R]), n)
    under = np.column_stack([qe, fl - step])                         # step 0: at the floor (not below)
    return np.vstack([near, uni, at, under]).astype(np.int64)


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def fitted(band_model):
    m, raw = band_model                       # fitted once per session (conftest.py; test_contact_alg2 uses it too)
    D = np.unique(np.rint(raw / 0.01).astype(np.int64), axis=0)
    Q = make_queries(m, D, 3000, np.random.default_rng(0))
    both, above = reference(m, D, Q)
    return m, D, Q, both, above


def detectors(m, **kw):
    return {(index, side): ContactDetector(model=m, index=index, side=side, **kw)
            for index in ("table", "grid") for side in ("both", "above")}


def test_queries_cover_the_cases(fitted):
    m, D, Q, both, above = fitted
    A, B, R, T = params(m)
    assert len(Q) >= 10_000
    below_flags = both & ~above
    assert 0.05 < both.mean() < 0.95
    assert below_flags.sum() >= 1000                      # many readings only the paper's form flags
    assert (above & ~both).sum() == 0                     # ``above`` never adds a flag
    # exactly at tEps: a neighbour (no float flicker), and the floor itself is not below the band
    below = Below(A, R, D)
    under = Q[-3000:]
    assert sum(below.floor(int(e)) == l for e, l in under.tolist()) >= 100
    assert sum(below(int(e), int(l)) and below.floor(int(e)) == l + 1 for e, l in under.tolist()) >= 100


@pytest.mark.parametrize("index", ["table", "grid"])
@pytest.mark.parametrize("side", ["both", "above"])
def test_scalar_and_ensemble_paths_equal_reference(fitted, index, side):
    m, D, Q, both, above = fitted
    ref = both if side == "both" else above
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.01
    blk = ContactDetector(model=m, index=index, side=side)
    assert blk.side == side
    out1, upd1 = blk.kernels(1)
    assert upd1 is None
    scalar = np.array([out1(0.0, [], e, l) for e, l in zip(E.tolist(), L.tolist())])
    assert np.array_equal(scalar, ref)
    # the compiled kernel (numba) decides as the interpreted one (tests/test_contact_kernels.py: bit for bit)
    outs, _ = drive_block(blk, list(zip(E[::5].tolist(), L[::5].tolist())), backend="compiled")
    assert outs == ref[::5].tolist()
    # the offline batch helper, also with one input a float
    ens = blk.decide(E, L)
    assert ens.dtype == bool and np.array_equal(ens, ref)
    assert np.array_equal(blk.decide(E[:50], float(L[0])), ref_one_L(m, D, Q[:50, 0], Q[0, 1], side))


def ref_one_L(m, D, qE, ql, side):
    Q = np.column_stack([qE, np.full(len(qE), ql)])
    both, above = reference(m, D, Q)
    return both if side == "both" else above


def test_both_is_the_paper_form_unchanged(fitted):
    """``side: both`` (and no side given) decides as the model's own Algorithm 2, point by point."""
    m, D, Q, both, above = fitted
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.01
    assert np.array_equal(m.is_contact(E, L), both)
    default = ContactDetector(model=m)
    assert default.side == "both"
    out = default.kernels(1)[0]
    assert [out(0.0, [], e, l) for e, l in zip(E.tolist(), L.tolist())] == both.tolist()
    assert np.array_equal(default.decide(E, L), both)


@pytest.mark.parametrize("index", ["table", "grid"])
@pytest.mark.parametrize("side", ["both", "above"])
def test_latch_scalar_and_ensemble(fitted, index, side):
    """Latched: contact_k = raw_k or (contact_{k-1} and not reset_k), interpreted and compiled."""
    m, D, Q, both, above = fitted
    raw = both if side == "both" else above
    rng = np.random.default_rng(5)
    n, K = 4, 1500
    pick = rng.integers(0, len(Q), (n, K))
    reset = rng.random((n, K)) < 0.02
    ref = np.zeros((n, K), dtype=bool)
    for i in range(n):
        x = False
        for k in range(K):
            x = bool(raw[pick[i, k]]) or (x and not reset[i, k])
            ref[i, k] = x
    E, L = Q[pick, 0] * 0.01, Q[pick, 1] * 0.01
    blk = ContactDetector(model=m, index=index, side=side, latch=True)
    out, upd = blk.kernels(1)
    for i in range(n):
        x = blk.init(1, None)[0].tolist()
        got = []
        for k in range(K):
            e, l, r = float(E[i, k]), float(L[i, k]), bool(reset[i, k])
            got.append(out(0.0, x, e, l, r))
            x = upd(0.0, x, e, l, r)
        assert got == ref[i].tolist()
    inputs = list(zip(E[0].tolist(), L[0].tolist(), reset[0].tolist()))
    assert drive_block(blk, inputs, backend="compiled")[0] == ref[0].tolist()


def test_fail_safe_readings_stay_contact(fitted):
    m, D, Q, both, above = fitted
    e, l = (D[len(D) // 2] * 0.01).tolist()
    for blk in detectors(m).values():
        out = blk.kernels(1)[0]
        for E, L in ((math.nan, l), (e, math.nan), (math.inf, l), (e, -math.inf), (e, -1e9), (e, 1e9), (1e9, l)):
            assert out(0.0, [], E, L) is True
            assert blk.decide(np.array([E, e]), np.array([L, l]))[0]


def test_fail_safe_far_from_the_origin():
    """D far from E = 0 (lattice indices 10000+): non-finite and far readings in an ensemble are contact."""
    P = bands.small_band(200, seed=2) + np.array([100.0, 0.0])
    m = ContactModel(max_pts=4, fos=1.5).fit(P)
    e, l = P[50].tolist()
    E = np.array([math.nan, e, 0.0, e, math.inf])
    L = np.array([l, math.nan, l, -1e9, l])
    for blk in detectors(m).values():
        assert blk.decide(E, L).all()
        out = blk.kernels(1)[0]
        assert all(out(0.0, [], e, l) for e, l in zip(E.tolist(), L.tolist()))


def test_a_low_sample_on_a_shipped_model():
    """Finger 2's shipped model: a sample 0.23 N below the band floor at E = 16.7 mm is contact only for ``both``;
    the same sample 0.23 N above the band's top is contact for both sides."""
    m = ContactModel.load(os.path.join(ROOT, "diagrams/models/finger2.npz"))
    D = m.U_.copy()
    A, B, R, T = params(m)
    below = Below(A, R, D)
    qe = 1670
    lo = below.floor(qe)
    hi = max(l for e, l in D.tolist() if A * abs(e - qe) <= R)
    Q = np.array([[qe, lo - 23], [qe, hi + 23], [qe, lo], [qe, lo - 1]])
    both, above = reference(m, D, Q)
    assert both.tolist()[:2] == [True, True] and above.tolist()[:2] == [False, True]
    for (index, side), blk in detectors(m).items():
        ref = both if side == "both" else above
        out = blk.kernels(1)[0]
        assert [out(0.0, [], e * 0.01, l * 0.01) for e, l in Q.tolist()] == ref.tolist(), (index, side)
        assert np.array_equal(blk.decide(Q[:, 0] * 0.01, Q[:, 1] * 0.01), ref), (index, side)


def test_unequal_resolution_against_reference():
    P = bands.small_band(300, seed=3, width=0.08)
    m = ContactModel(max_pts=6, fos=1.5, resolution=(0.01, 0.02)).fit(P)
    D = np.unique(np.column_stack([np.rint(P[:, 0] / 0.01), np.rint(P[:, 1] / 0.02)]).astype(np.int64), axis=0)
    A, B, R, T = params(m)
    assert (A, B) == (1, 2)
    rng = np.random.default_rng(4)
    Q = D[rng.integers(0, len(D), 3000)] + rng.integers(-2 * R, R + 1, (3000, 2))
    both, above = reference(m, D, Q)
    assert (both & ~above).sum() > 100
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.02
    for (index, side), blk in detectors(m).items():
        ref = both if side == "both" else above
        out = blk.kernels(1)[0]
        assert [out(0.0, [], e, l) for e, l in zip(E.tolist(), L.tolist())] == ref.tolist(), (index, side)
        assert np.array_equal(blk.decide(E, L), ref), (index, side)


# ---------------------------------------------------------------------- bad values
@pytest.mark.parametrize("bad", ["abov", "below", "", None, 1, True])
def test_bad_side_is_a_clear_error(fitted, bad):
    m = fitted[0]
    with pytest.raises(ParameterError) as e:
        ContactDetector(model=m, side=bad)
    msg = str(e.value)
    assert msg.startswith("ContactDetector: side must be one of 'both', 'above', got") and "\n" not in msg
    if bad == "abov":
        assert "did you mean 'above'?" in msg


def test_bad_side_in_a_diagram_one_line_exit_2(tmp_path, capsys):
    m = ContactModel(max_pts=2, fos=1.0).fit(np.array([[i * 0.01, 0.0] for i in range(50)]))
    m.save(tmp_path / "m.npz")
    text = """dt: 1.0e-3
duration: 0.01
blocks:
  E:   {type: Constant, value: 0.2}
  L:   {type: Constant, value: 0.0}
  det: {type: ContactDetector, model: m.npz, side: SIDE}
wires: [E.y -> det.E, L.y -> det.L]
"""
    (tmp_path / "ok.yaml").write_text(text.replace("SIDE", "above"))
    (tmp_path / "bad.yaml").write_text(text.replace("SIDE", "upward"))
    assert main(["validate", str(tmp_path / "ok.yaml")]) == 0
    capsys.readouterr()
    assert main(["validate", str(tmp_path / "bad.yaml")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "side must be one of 'both', 'above'" in err and "upward" in err
