"""Algorithm 2: the detector (lattice table, grid, scalar and batch paths, the block) equals brute force."""

import math
import os
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

from blocks.contact import ContactDetector, ContactModel  # noqa: E402
from sim.errors import DataError, ParameterError  # noqa: E402
from sim.testing import drive_block  # noqa: E402


def brute(model_params, D_int, qE, qL):
    """Test's own reference: contact <=> #{p in D : A^2 dIE^2 + B^2 dIL^2 <= R^2} < T (integers, no index)."""
    A, B, R, T = model_params
    out = []
    for s in range(0, len(qE), 500):
        d0 = D_int[None, :, 0] - qE[s:s + 500, None]
        d1 = D_int[None, :, 1] - qL[s:s + 500, None]
        out.append(((A * A * d0 * d0 + B * B * d1 * d1) <= R * R).sum(axis=1) < T)
    return np.concatenate(out)


def params(m, rule_offset=0):
    """(A, B, R, T) derived from the model's *tuned* tEps/tMinPts, independently of its index."""
    dE, dL = m.resolution
    # resolutions used in these tests are 0.01 x {0.01, 0.02}: base unit 0.01
    A, B = round(dE / 0.01), round(dL / 0.01)
    R = round(m.t_eps_ / 0.01)
    return A, B, R, m.t_min_pts_ + rule_offset


def lattice_ring(R, A=1, B=1):
    """All integer offsets at exactly distance R (A^2 x^2 + B^2 y^2 = R^2)."""
    out = []
    for x in range(-(R // A), R // A + 1):
        r2 = R * R - A * A * x * x
        y = math.isqrt(r2 // (B * B)) if r2 >= 0 else -1
        if y >= 0 and B * B * y * y == r2:
            out += [(x, y), (x, -y)]
    return np.unique(np.array(out), axis=0)


@pytest.fixture(scope="module")
def fitted(band_model):
    m, raw = band_model                       # fitted once per session (conftest.py; test_contact_side uses it too)
    D_int = np.unique(np.rint(raw / 0.01).astype(np.int64), axis=0)
    return m, D_int


def queries(D_int, R, n, rng):
    """Near-band, uniform, and exactly-at-tEps lattice queries (integer lattice indices)."""
    near = D_int[rng.integers(0, len(D_int), n)] + rng.integers(-2 * R, 2 * R + 1, (n, 2))
    lo, hi = D_int.min(axis=0) - 3 * R, D_int.max(axis=0) + 3 * R
    uni = np.column_stack([rng.integers(lo[0], hi[0], n), rng.integers(lo[1], hi[1], n)])
    ring = lattice_ring(R)
    at = D_int[rng.integers(0, len(D_int), n)] + ring[rng.integers(0, len(ring), n)]
    return np.vstack([near, uni, at])


def test_table_equals_brute_force(fitted):
    m, D_int = fitted
    A, B, R, T = params(m)
    assert len(lattice_ring(R)) >= 4
    Q = queries(D_int, R, 4000, np.random.default_rng(0))
    assert len(Q) >= 10_000
    ref = brute((A, B, R, T), D_int, Q[:, 0], Q[:, 1])
    E, L = Q[:, 0] * 0.01, Q[:, 1] * 0.01
    got = m.is_contact(E, L)
    assert got.dtype == bool and got.shape == ref.shape
    assert np.array_equal(got, ref)
    assert 0.05 < ref.mean() < 0.95            # both answers well represented
    # one point per call, scalar path (as in the 1 kHz loop)
    scal = np.array([m.is_contact(float(e), float(l)) for e, l in zip(E[::3], L[::3])])
    assert np.array_equal(scal, ref[::3])


def test_exactly_at_teps_decides_both_ways(fitted):
    """A point at exactly tEps is a neighbour; one lattice step further is not (no float flicker)."""
    m, D_int = fitted
    A, B, R, T = params(m)
    ring = lattice_ring(R)
    rng = np.random.default_rng(1)
    Q = D_int[rng.integers(0, len(D_int), 3000)] + ring[rng.integers(0, len(ring), 3000)]
    ref = brute((A, B, R, T), D_int, Q[:, 0], Q[:, 1])
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), ref)
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01, index="grid"), ref)


def test_grid_index_equals_brute_force(fitted):
    m, D_int = fitted
    A, B, R, T = params(m)
    Q = queries(D_int, R, 1000, np.random.default_rng(2))
    ref = brute((A, B, R, T), D_int, Q[:, 0], Q[:, 1])
    got = np.array([m.is_contact(float(a) * 0.01, float(b) * 0.01, index="grid") for a, b in Q])
    assert np.array_equal(got, ref)


def test_kdtree_agrees(fitted):
    """Third reference: scipy's cKDTree on integer coordinates (exact for integer radius)."""
    from scipy.spatial import cKDTree
    m, D_int = fitted
    A, B, R, T = params(m)
    Q = queries(D_int, R, 1000, np.random.default_rng(3))
    n = cKDTree(D_int.astype(float)).query_ball_point(Q.astype(float), R, return_length=True)
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), n < T)


def test_offlattice_inputs_are_rounded(fitted):
    m, D_int = fitted
    e, l = D_int[100] * 0.01
    assert m.is_contact(e + 0.004, l - 0.004) == m.is_contact(e, l)
    assert m.is_contact(float("nan"), 0.0) is True
    assert m.is_contact(np.array([np.nan, e]), np.array([0.0, l]))[0]


def test_far_points_are_contact_and_D_not_modified(fitted):
    m, D_int = fitted
    n_before = m.n_points_
    for _ in range(1000):
        m.is_contact(25.0, 0.5)
    assert m.is_contact(100.0, 50.0) and m.is_contact(-3.0, -3.0)
    assert m.n_points_ == n_before and len(m.U_) == n_before


def test_unequal_resolution_against_brute_force():
    P = bands.small_band(300, seed=3, width=0.08)
    m = ContactModel(max_pts=6, fos=1.5, resolution=(0.01, 0.02)).fit(P)
    U = np.unique(np.column_stack([np.rint(P[:, 0] / 0.01), np.rint(P[:, 1] / 0.02)]).astype(np.int64), axis=0)
    A, B, R, T = params(m)
    assert (A, B) == (1, 2)
    rng = np.random.default_rng(4)
    Q = U[rng.integers(0, len(U), 3000)] + rng.integers(-R, R + 1, (3000, 2))
    ref = brute((A, B, R, T), U, Q[:, 0], Q[:, 1])
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.02), ref)


@pytest.mark.parametrize("rule,off", [("gt_others", 1), ("ge_incl_self", -1)])
def test_other_rules_against_brute_force(rule, off):
    P = bands.small_band(300, seed=8)
    m = ContactModel(max_pts=6, fos=1.5, count_rule=rule).fit(P)
    U = np.unique(np.rint(P / 0.01).astype(np.int64), axis=0)
    A, B, R, T = params(m, off)
    rng = np.random.default_rng(5)
    Q = U[rng.integers(0, len(U), 2000)] + rng.integers(-R, R + 1, (2000, 2))
    ref = brute((A, B, R, T), U, Q[:, 0], Q[:, 1])
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), ref)


def test_leave_one_out_fraction(fitted):
    m, D_int = fitted
    A, B, R, T = params(m)
    n = brute((A, B, R, T + 1), D_int, D_int[:, 0], D_int[:, 1])     # count includes self: others < T
    assert m.loo_contact_fraction_ == pytest.approx(n.mean())


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(pts=st.lists(st.tuples(st.integers(0, 60), st.integers(0, 30)), min_size=2, max_size=60, unique=True),
       qs=st.lists(st.tuples(st.integers(-20, 80), st.integers(-20, 50)), min_size=1, max_size=40),
       max_pts=st.integers(1, 5), fos=st.sampled_from([0.8, 1.0, 1.5, 2.5]))
def test_property_detector_equals_brute_force(pts, qs, max_pts, fos):
    P = np.array(pts, dtype=float) * 0.01
    m = ContactModel(max_pts=max_pts, fos=fos).fit(P)
    U = np.array(pts, dtype=np.int64)
    Q = np.array(qs, dtype=np.int64)
    ref = brute(params(m), U, Q[:, 0], Q[:, 1])
    assert np.array_equal(m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), ref)
    assert [m.is_contact(float(a) * 0.01, float(b) * 0.01) for a, b in Q] == ref.tolist()


# ---------------------------------------------------------------------- persistence
def test_save_load_roundtrip(fitted, tmp_path):
    m, D_int = fitted
    p = m.save(tmp_path / "f.npz")
    m2 = ContactModel.load(p)
    assert m2.summary() == m.summary()
    rng = np.random.default_rng(6)
    Q = D_int[rng.integers(0, len(D_int), 2000)] + rng.integers(-20, 21, (2000, 2))
    assert np.array_equal(m2.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01), m.is_contact(Q[:, 0] * 0.01, Q[:, 1] * 0.01))
    with np.load(p, allow_pickle=False) as z:      # loads without pickle
        assert "D" in z.files


def test_load_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        ContactModel.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DataError, match="not a contact model"):
        ContactModel.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    with pytest.raises(DataError, match="not a graspsim contact model"):
        ContactModel.load(other)
    with pytest.raises(ParameterError, match="not fitted"):
        ContactModel().is_contact(1.0, 1.0)


# ---------------------------------------------------------------------- the block
def test_block_ports_and_scalar_kernel(fitted, tmp_path):
    m, D_int = fitted
    blk = ContactDetector(model=m)
    assert set(blk.inputs) == {"E", "L"} and set(blk.outputs) == {"contact"}
    assert blk.outputs["contact"].dtype is bool and set(blk.outputs["contact"].feedthrough) == {"E", "L"}
    assert blk.is_stateless()
    out, upd = blk.kernels(1)
    assert upd is None
    x = blk.init(1, None)[0].tolist()
    rng = np.random.default_rng(7)
    A, B, R, T = params(m)
    Q = D_int[rng.integers(0, len(D_int), 500)] + rng.integers(-25, 26, (500, 2))
    ref = brute((A, B, R, T), D_int, Q[:, 0], Q[:, 1])
    got = [out(0.0, x, float(a) * 0.01, float(b) * 0.01) for a, b in Q]
    assert got == ref.tolist()
    # offline batches: arrays of shape (n,) in, bool array out
    arr = blk.decide(Q[:, 0] * 0.01, Q[:, 1] * 0.01)
    assert isinstance(arr, np.ndarray) and arr.dtype == bool and np.array_equal(arr, ref)
    # from a path, and the grid index
    p = m.save(tmp_path / "m.npz")
    blk2 = ContactDetector(model=str(p), index="grid")
    out2, _ = blk2.kernels(1)
    assert [out2(0.0, None, float(a) * 0.01, float(b) * 0.01) for a, b in Q[:100]] == ref[:100].tolist()


def test_block_latch_and_reset(fitted):
    m, D_int = fitted
    blk = ContactDetector(model=m, latch=True)
    assert "reset" in blk.inputs and blk.inputs["reset"].default is False and not blk.is_stateless()
    e0, l0 = D_int[len(D_int) // 2] * 0.01
    assert not m.is_contact(e0, l0) and m.is_contact(e0, l0 + 3.0)
    seq = [(l0, False, False), (l0 + 3.0, False, True), (l0, False, True), (l0, True, False), (l0, False, False)]
    out, upd = blk.kernels(1)
    x = blk.init(1, None)[0].tolist()
    for L, reset, want in seq:
        assert out(0.0, x, e0, L, reset) is want
        x = upd(0.0, x, e0, L, reset)
    for backend in ("interpreted", "compiled"):
        outs, _ = drive_block(blk, [(e0, L, reset) for L, reset, _ in seq], backend=backend)
        assert outs == [w for _, _, w in seq]


def test_block_parameter_errors(tmp_path):
    with pytest.raises(ParameterError, match="model is required"):
        ContactDetector()
    with pytest.raises(DataError, match="not found"):
        ContactDetector(model=str(tmp_path / "nope.npz"))
    with pytest.raises(ParameterError, match="index"):
        ContactDetector(model=ContactModel().fit(np.array([[0, 0], [0.01, 0]])), index="hnsw")
    with pytest.raises(ParameterError, match="latch"):
        ContactDetector(model=ContactModel().fit(np.array([[0, 0], [0.01, 0]])), latch="yes")


def test_registry_sees_block():
    import blocks.contact as bc
    assert bc.__all__ == ["ContactDetector"]
    import subprocess
    r = subprocess.run([sys.executable, "-c", "import blocks.contact, sys; print('sklearn' in sys.modules)"],
                       capture_output=True, text=True, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert r.stdout.strip() == "False"      # scikit-learn is imported lazily


def exact_contact(m, E: float, L: float) -> bool:
    """The test's own reference in Python integers (no overflow at any magnitude): contact <=> n < T, and a
    non-finite reading (or one whose lattice index E/dE overflows to inf) is contact."""
    if not (math.isfinite(E / m.resolution[0]) and math.isfinite(L / m.resolution[1])):
        return True
    A, B, R, T = params(m)
    qE, qL = round(E / m.resolution[0]), round(L / m.resolution[1])     # Python ints, exact
    n = sum(1 for e, l in m.U_.tolist() if A * A * (e - qE) ** 2 + B * B * (l - qL) ** 2 <= R * R)
    return n < T


ABSURD = [(-0.31, 1.37e9), (1e300, 0.0), (0.0, -1e300), (-1e300, 1e300), (5.0, 2.0 ** 40), (2.0 ** 36, 3.0),
          (42949672.96, 1.0), (1.0, 42949672.96), (-42949672.97, -1.0), (1.7e308, 1.7e308)]


def aliasing_reading(m):
    """A reading whose lattice tile, packed as (tile_E << 32) + tile_L, collides with the tile of D's densest
    point: one tile lower in E, 2**32 tiles higher in L (about 1.4e9 N at 0.01 N). Not contact (no neighbour)."""
    S = 1 << m._sh
    p = m.U_[int(np.argmax(m.table_.self_counts))].tolist()
    return (p[0] - S) * m.resolution[0], (p[1] + (1 << (32 + m._sh))) * m.resolution[1]


def test_absurd_finite_readings_are_contact_in_every_path(fitted, tmp_path):
    m, _ = fitted
    block = ContactDetector(model=m)
    for E, L in ABSURD + [aliasing_reading(m)]:
        assert exact_contact(m, E, L)              # far from D: no neighbour at all
        assert m.is_contact(E, L) is True and m.is_contact(E, L, index="grid") is True, (E, L)
        assert block.output_kernel(0.0, [], block.params(), E, L) is True
        assert bool(m.is_contact(np.array([E]), np.array([L]))[0])
        assert bool(m.is_contact(np.array([E]), np.array([L]), index="grid")[0])
    counts = m.neighbour_counts(np.array([e for e, _ in ABSURD]), np.array([l for _, l in ABSURD]))
    assert counts.tolist() == [0] * len(ABSURD)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(E=st.one_of(st.floats(-1e12, 1e12), st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 31.0)),
       L=st.one_of(st.floats(-1e12, 1e12), st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 12.0)))
def test_property_any_reading_matches_the_exact_reference(fitted, E, L):
    m, _ = fitted
    want = exact_contact(m, E, L)
    assert m.is_contact(E, L) is want
    assert bool(m.is_contact(np.array([E]), np.array([L]))[0]) is want
    assert m.is_contact(E, L, index="grid") is want
    if math.isfinite(E) and math.isfinite(L):
        A, B, R, T = params(m)
        assert (int(m.neighbour_counts(np.array([E]), np.array([L]))[0]) < T) is want


def test_block_decide_broadcasts_a_float_against_an_array(fitted):
    # the offline batch helper: E a float, L an array of readings
    m, D_int = fitted
    block = ContactDetector(model=m)
    E, L = 12.34, np.array([D_int[0, 1] * 0.01, 1e6, -3.0, float("nan")])
    got = block.decide(E, L)
    want = [m.is_contact(E, float(v)) for v in L]
    assert got.dtype == bool and got.tolist() == want and want[1] and want[3]
