"""Algorithm 1: the fast implementation equals the literal (scikit-learn DBSCAN) loop; tuned values checked
against scikit-learn directly (Fig. 13 minimality)."""

import math
import os
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st, HealthCheck

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

from blocks.contact import ContactModel  # noqa: E402
from sim.errors import DataError, ParameterError  # noqa: E402

RULE_MIN_SAMPLES = {"ge_others": 1, "gt_others": 2, "ge_incl_self": 0}   # sklearn min_samples = MinPts + this


def sk_check(P, eps, min_samples, res=(0.01, 0.01)):
    """(n_cluster, n_outlier) from scikit-learn on integer lattice coordinates (the test's own reference)."""
    from fractions import Fraction
    from sklearn.cluster import DBSCAN
    U = np.unique(np.rint(np.asarray(P) / np.array(res)).astype(np.int64), axis=0)
    fe, fl = Fraction(str(res[0])), Fraction(str(res[1]))
    g = Fraction(math.gcd(fe.numerator * fl.denominator, fl.numerator * fe.denominator),
                 fe.denominator * fl.denominator)
    X = (U * np.array([int(fe / g), int(fl / g)])).astype(float)
    e = float(Fraction(str(eps)) / g)
    assert e == round(e)
    lab = DBSCAN(eps=e, min_samples=max(1, min_samples), algorithm="brute").fit(X).labels_
    return np.unique(lab[lab >= 0]).size, int((lab == -1).sum())


def both(P, **kw):
    a = ContactModel(method="fast", **kw).fit(P)
    b = ContactModel(method="literal", **kw).fit(P)
    return a, b


def same(a, b):
    assert (a.eps_, a.min_pts_, a.t_eps_, a.t_min_pts_, a.n_checks_) == \
           (b.eps_, b.min_pts_, b.t_eps_, b.t_min_pts_, b.n_checks_)


def lattice_grid_points():
    # points at exactly Eps from each other: a 3-4-5 triangle pattern on the lattice and a regular grid
    base = np.array([[0, 0], [3, 4], [6, 8], [6, 0], [9, 4], [0, 5], [10, 5], [20, 5], [20, 0]]) * 0.01
    return base


DATASETS = {
    **{f"band{s}": bands.small_band(80 + 20 * s, seed=s) for s in range(6)},
    **{f"shift{s}": bands.small_band(120, seed=10 + s, shift_at=1.0) for s in range(3)},
    "duplicates": bands.small_band(100, seed=21, duplicates=60),
    "exact_eps": lattice_grid_points(),
    "grid": np.array([[i, j] for i in range(0, 50, 5) for j in range(0, 20, 5)]) * 0.01,
    "two_points": np.array([[0.0, 0.0], [0.07, 0.03]]),
    "two_far": np.array([[1.0, 2.0], [1.5, 2.0]]),
    "line": np.column_stack([np.arange(20) * 0.03, np.arange(20) * 0.01]),
    "clusters": np.vstack([bands.small_band(40, seed=4), bands.small_band(40, seed=5) + [0.0, 0.4]]),
}


@pytest.mark.parametrize("name", sorted(DATASETS))
@pytest.mark.parametrize("max_pts,fos", [(6, 1.5), (1, 1.5), (4, 0.7)])
def test_fast_equals_literal(name, max_pts, fos):
    P = DATASETS[name]
    a, b = both(P, max_pts=max_pts, fos=fos)
    same(a, b)
    assert a.t_min_pts_ >= 1


@pytest.mark.parametrize("rule", ["gt_others", "ge_incl_self"])
@pytest.mark.parametrize("name", ["band0", "band3", "shift1", "duplicates", "exact_eps", "grid", "line"])
def test_fast_equals_literal_other_rules(name, rule):
    a, b = both(DATASETS[name], max_pts=5, fos=1.2, count_rule=rule)
    same(a, b)


@pytest.mark.parametrize("res", [(0.01, 0.02), (0.02, 0.01), (0.05, 0.01)])
def test_unequal_resolution(res):
    P = bands.small_band(100, seed=7)
    a, b = both(P, max_pts=5, fos=1.5, resolution=res)
    same(a, b)
    assert math.isclose(a.delta_eps_, max(res))


@pytest.mark.parametrize("name", ["band1", "shift0", "duplicates", "exact_eps", "two_points", "line"])
def test_tuned_values_are_minimal_by_sklearn(name):
    """Fig. 13: 1 cluster, 0 outliers at (Eps, MinPts); no m passes at Eps - DeltaEps; MinPts + 1 fails."""
    P = DATASETS[name]
    max_pts = 6
    m = ContactModel(max_pts=max_pts, fos=1.0).fit(P)
    eps = m.eps_
    assert sk_check(P, eps, m.min_pts_ + 1) == (1, 0)
    if eps > 0.01 + 1e-12:
        below = round(eps - 0.01, 10)
        for mm in range(1, max_pts + 1):
            assert sk_check(P, below, mm + 1) != (1, 0)
    if m.min_pts_ < max_pts:
        assert sk_check(P, eps, m.min_pts_ + 2) != (1, 0)


def test_rounding_and_fos_split():
    P = DATASETS["band2"]
    base = ContactModel(max_pts=6, fos=1.0).fit(P)
    k, mp = base.eps_k_, base.min_pts_
    m = ContactModel(max_pts=6, fos=1.1).fit(P)        # 1.1 read as 11/10: no float drift in the ceiling
    assert m.t_eps_k_ == -(-k * 11 // 10)
    assert m.t_min_pts_ == max(1, mp * 11 // 10)
    s = ContactModel(max_pts=6, fos_eps=1.5, fos_pts=0.5).fit(P)
    assert s.t_eps_k_ == -(-k * 3 // 2)
    assert s.t_min_pts_ == max(1, mp // 2)
    one = ContactModel(max_pts=1, fos=0.5).fit(P)
    assert one.min_pts_ == 1 and one.t_min_pts_ == 1      # clamp: floor(0.5) would be 0


def test_max_pts_one_is_mst_scan():
    P = DATASETS["band4"]
    from scipy.sparse.csgraph import minimum_spanning_tree
    from scipy.spatial.distance import cdist
    U = np.unique(np.rint(P / 0.01).astype(np.int64), axis=0)
    d2 = cdist(U, U, "sqeuclidean")
    longest = minimum_spanning_tree(d2).data.max()
    m = ContactModel(max_pts=1, fos=1.0).fit(P)
    assert m.eps_k_ == max(1, math.ceil(math.sqrt(longest) - 1e-12))


def test_two_points_terminates_and_rules():
    P = np.array([[0.0, 0.0], [0.3, 0.4]])
    a, b = both(P, max_pts=3, fos=1.0)
    same(a, b)
    assert a.eps_ == pytest.approx(0.5) and a.min_pts_ == 1 and a.n_checks_ == 49 * 3 + 3
    with pytest.raises(DataError, match="at least 3 distinct points"):
        ContactModel(count_rule="gt_others").fit(P)


def test_eps_guard():
    P = np.array([[0.0, 0.0], [5.0, 0.0], [5.01, 0.0]])
    for method in ("fast", "literal"):
        with pytest.raises(DataError, match="eps_max"):
            ContactModel(max_pts=2, eps_max=0.5, method=method).fit(P)


@pytest.mark.parametrize("kw,msg", [
    ({"max_pts": 0}, "max_pts must be >= 1"), ({"fos": 0}, "fos must be > 0"), ({"fos": float("nan")}, "finite"),
    ({"resolution": (0.0, 0.01)}, "resolution"), ({"resolution": (0.01, -1)}, "resolution"),
    ({"resolution": 0.01}, "two numbers"), ({"count_rule": "ge_other"}, "did you mean"),
    ({"method": "slow"}, "method"), ({"fos_pts": -1}, "fos_pts"),
])
def test_parameter_validation(kw, msg):
    with pytest.raises(ParameterError, match=msg):
        ContactModel(**kw)


@pytest.mark.parametrize("P,msg", [
    (np.array([[0.0, 0.0]]), "at least 2 distinct"), (np.array([[0.0, 0.0], [0.001, 0.002]]), "at least 2 distinct"),
    (np.array([[0.0, np.nan], [1.0, 1.0]]), "not finite"), (np.zeros((3, 3)), r"\(n, 2\)"),
])
def test_bad_points(P, msg):
    with pytest.raises(DataError, match=msg):
        ContactModel().fit(P)


coords = st.lists(st.tuples(st.integers(0, 25), st.integers(0, 12)), min_size=2, max_size=30, unique=True)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(pts=coords, max_pts=st.integers(1, 6), fos=st.sampled_from([0.5, 1.0, 1.3, 1.5, 2.0]),
       dup=st.integers(0, 3))
def test_property_fast_equals_literal(pts, max_pts, fos, dup):
    P = np.array(pts, dtype=float) * 0.01
    if dup:
        P = np.vstack([P, P[:dup]])
    a, b = both(P, max_pts=max_pts, fos=fos)
    same(a, b)
    assert a.t_min_pts_ >= 1 and a.t_eps_ >= a.delta_eps_ - 1e-12


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(pts=coords, rule=st.sampled_from(["gt_others", "ge_incl_self"]), max_pts=st.integers(1, 4))
def test_property_other_rules(pts, rule, max_pts):
    assume(rule != "gt_others" or len(pts) >= 3)      # gt_others needs 3 points for a cluster
    P = np.array(pts, dtype=float) * 0.01
    a, b = both(P, max_pts=max_pts, fos=1.0, count_rule=rule)
    same(a, b)


@pytest.fixture(scope="module")
def band20():
    d = bands.make_bands(2, seed=5, e_max=20.0)
    return bands.points(d)


def test_fast_equals_literal_on_bend_data(band20):
    """A reduced D from the band generator (2 bends, a few thousand points)."""
    a, b = both(band20, max_pts=8, fos=1.5)
    same(a, b)
    assert a.n_evals_ < a.n_checks_
