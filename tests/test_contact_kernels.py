"""The ContactDetector on the compiled contract: its kernels agree bit for bit interpreted and compiled (numba), for
every index, side and latch, on the dense table and on the searched tiles / cells (a model whose box is too large
for the dense arrays), and equal the brute-force reference. Compiles each kernel once per test run."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import bands  # noqa: E402

import blocks.contact.index as index_mod  # noqa: E402
from blocks.contact import ContactDetector, ContactModel, round_bounds  # noqa: E402
from sim.testing import assert_backends_agree, drive_block  # noqa: E402

CONFIGS = [(index, side, latch) for index in ("table", "grid") for side in ("both", "above") for latch in (False, True)]


def below_band(m, qE, qL):
    """The test's own ``above`` rule: some D point has |iE_D - iE| <= R and every such point has iL_D > iL."""
    R = round(m.t_eps_ / 0.01)
    out = []
    for e, l in zip(qE.tolist(), qL.tolist()):
        near = m.U_[np.abs(m.U_[:, 0] - e) <= R, 1]
        out.append(near.size > 0 and bool(l < near.min()))
    return np.array(out, dtype=bool)


def make_model():
    return ContactModel(max_pts=6, fos=1.5).fit(bands.small_band(400, seed=5))


@pytest.fixture(scope="module", params=[False, True], ids=["dense", "searched"])
def case(request):
    if request.param:
        saved = index_mod.DENSE_LIMIT
        index_mod.DENSE_LIMIT = 64          # as for a D with far outliers: every query searches the tiles / cells
        try:
            m = make_model()
            dets = {c: ContactDetector(model=m, index=c[0], side=c[1], latch=c[2]) for c in CONFIGS}
        finally:
            index_mod.DENSE_LIMIT = saved
        assert not dets["table", "both", False].params().dense and not dets["grid", "both", False].params().dense
    else:
        m = make_model()
        dets = {c: ContactDetector(model=m, index=c[0], side=c[1], latch=c[2]) for c in CONFIGS}
        assert dets["table", "both", False].params().dense and dets["grid", "both", False].params().dense
    rng = np.random.default_rng(1)
    U = m.U_
    R = round(m.t_eps_ / 0.01)
    Q = np.vstack([U[rng.integers(0, len(U), 1500)] + rng.integers(-2 * R, 2 * R + 1, (1500, 2)),
                   U[rng.integers(0, len(U), 300)] - np.column_stack([np.zeros(300, int),
                                                                      rng.integers(1, 3 * R, 300)])])
    E, L = (Q[:, 0] * 0.01).tolist(), (Q[:, 1] * 0.01).tolist()
    odd = [(math.nan, 0.1), (0.2, math.inf), (-math.inf, 0.0), (1e300, 1e300), (-1e12, 0.0), (0.3, 4e9)]
    E += [e for e, _ in odd]
    L += [l for _, l in odd]
    inside = np.array([True] * len(Q) + [False] * len(odd))
    qE = np.concatenate([Q[:, 0], np.zeros(len(odd), int)])
    qL = np.concatenate([Q[:, 1], np.zeros(len(odd), int)])
    both = bands.brute_contact(m, qE, qL) | ~inside
    above = both & ~(below_band(m, qE, qL) & inside)
    # keep the box check honest: the reference's box is tEps around D's bounding box
    lo, hi = U.min(axis=0) - R, U.max(axis=0) + R
    box = (qE >= lo[0]) & (qE <= hi[0]) & (qL >= lo[1]) & (qL <= hi[1]) & inside
    both, above = both | ~box, above | ~box
    return m, dets, E, L, both, above


@pytest.mark.parametrize("config", CONFIGS, ids=["-".join(map(str, c)) for c in CONFIGS])
def test_kernels_agree_compiled_and_equal_the_reference(case, config):
    m, dets, E, L, both, above = case
    blk = dets[config]
    ref = both if config[1] == "both" else above
    assert 0.05 < ref.mean() < 0.95 and (both & ~above).sum() > 20
    if config[2]:           # latched: reset every 7th tick, so the latch opens and closes many times
        reset = [k % 7 == 0 for k in range(len(E))]
        inputs = list(zip(E, L, reset))
        want, x = [], False
        for r, k in zip(ref.tolist(), reset):
            x = r or (x and not k)
            want.append(x)
    else:
        inputs = list(zip(E, L))
        want = ref.tolist()
    got = assert_backends_agree(blk, inputs)
    assert [type(v) for v in got] == [bool] * len(got)
    assert got == want
    if not config[2]:
        assert blk.decide(np.array(E), np.array(L)).tolist() == want


def test_model_one_point_queries_are_the_kernels(case):
    m, dets, E, L, both, above = case
    assert [m.is_contact(e, l) for e, l in zip(E, L)] == both.tolist()
    assert [m.is_contact(e, l, index="grid") for e, l in zip(E[::5], L[::5])] == both[::5].tolist()
    assert [m.contact_scalar(e, l) for e, l in zip(E, L)] == both.tolist()
    assert np.array_equal(m.is_contact(np.array(E), np.array(L)), both)


def test_state_slots_and_params_are_data():
    m = make_model()
    blk = ContactDetector(model=m, latch=True)
    assert blk.state_names == ("latched", "next_latched") and not blk.is_stateless()
    assert blk.init(3, None).shape == (3, 2)
    free = ContactDetector(model=m)
    assert free.state_names == () and free.is_stateless() and free.update_kernel is None
    p = free.params()
    for name, v in zip(p._fields, p):
        assert isinstance(v, (bool, int, float, np.ndarray)), name
        if isinstance(v, np.ndarray):
            assert v.flags.c_contiguous, name
    # two detectors of one model share the query arrays (made once per index and side)
    assert ContactDetector(model=m).params() is p
    outs, x = drive_block(blk, [(0.0, 100.0, False), (m.points()[0, 0], m.points()[0, 1], False),
                                (m.points()[0, 0], m.points()[0, 1], True)])
    assert outs == [True, True, m.is_contact(*m.points()[0].tolist())]


def test_round_bounds_are_exact():
    """f_lo <= f <= f_hi iff lo <= round(f) <= hi, at and next to every half-integer boundary."""
    for lo in (-7, -6, -1, 0, 1, 2, 5, 2 ** 30 - 1, 2 ** 30, -(2 ** 30) - 1):
        for hi in (lo, lo + 1, lo + 2, lo + 3):
            f_lo, f_hi = round_bounds(lo, hi)
            for c in (lo - 0.5, hi + 0.5, lo, hi, lo - 1, hi + 1):
                for f in (c, math.nextafter(c, math.inf), math.nextafter(c, -math.inf)):
                    assert (f_lo <= f <= f_hi) == (lo <= round(f) <= hi), (lo, hi, f)
            assert not (f_lo <= math.nan <= f_hi)
