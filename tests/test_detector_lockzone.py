"""The detector in the self-lock zone (issue 19, item 3): the ``e_slack`` option against a brute-force reference, and
the chosen setting (e_slack 0.1 mm, confirm 2) on held-out touch runs of diagrams/approach_touch.yaml.

The reference decisions come from tests/bands.py's brute-force neighbour count, not from the code under test. The
held-out figures are those of bench/detector_lockzone.py (120 runs there, a subset here: the runs of seed 2 that the
detector without the options flags falsely, and the first runs).
"""

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
import bands  # noqa: E402
import detector_lockzone as bench  # noqa: E402

import sim  # noqa: E402
from blocks.contact import ContactDetector  # noqa: E402
from sim.errors import ParameterError  # noqa: E402
from sim.testing import assert_backends_agree, drive_block  # noqa: E402

CHOSEN = {"e_slack": 0.1, "confirm": 2}


def brute_slack(m, qE, qL, w, above):
    """contact of lattice queries with the band widened by w E steps, by brute force: outside the box of D widened
    by w along E: contact; else contact iff every (qE + d, qL), |d| <= w, inside the box of D, is contact by the
    brute-force count, and (``above``) the reading is not below the floor: the smallest iL of the D points with
    |iE_D - qE| <= R + w (A = 1)."""
    b_lo, b_hi, l_lo, l_hi = m.box_
    R = round(m.t_eps_ / 0.01)
    inside = (qE >= b_lo - w) & (qE <= b_hi + w) & (qL >= l_lo) & (qL <= l_hi)
    nonc = np.zeros(qE.shape, dtype=bool)
    for d in range(-w, w + 1):
        e = qE + d
        ok = (e >= b_lo) & (e <= b_hi)
        nonc |= ok & ~bands.brute_contact(m, e, qL)
    c = ~nonc
    if above:
        D = m.U_
        for j in np.flatnonzero(c & inside):
            strip = D[np.abs(D[:, 0] - qE[j]) <= R + w]
            if strip.size and qL[j] < strip[:, 1].min():
                c[j] = False
    return c | ~inside


def _lock_band_model():
    """Algorithm 1 on six synthetic bends through the lock zone (tests/bands.py, seed 12, E to 50 mm, lock at
    45 +- 0.8 mm; MaxPts 20, FoS 1.5)."""
    from blocks.contact import ContactModel
    raw = bands.points(bands.make_bands(6, seed=12, e_max=50.0))
    return ContactModel(max_pts=20, fos=1.5).fit(raw), raw


@pytest.fixture(scope="module")
def band_model(expensive):
    return expensive("lock_band_model", _lock_band_model)


@pytest.fixture(scope="module")
def queries(band_model):
    """Lattice queries near the band: D points moved by up to +-0.3 mm and +-0.6 N, a third of them in the lock
    zone (E 43-47 mm), some beyond the box's E ends."""
    m, raw = band_model
    rng = np.random.default_rng(7)
    D = m.U_
    lock = D[(D[:, 0] > 4300) & (D[:, 0] < 4700)]
    base = np.vstack([D[rng.integers(0, len(D), 160)], lock[rng.integers(0, len(lock), 80)]])
    q = base + np.column_stack([rng.integers(-30, 31, len(base)), rng.integers(-60, 61, len(base))])
    b_lo, b_hi = m.box_[:2]
    ends = np.array([[b_lo - 12, D[0, 1]], [b_lo - 3, D[0, 1]], [b_hi + 3, D[-1, 1]], [b_hi + 12, D[-1, 1]]])
    q = np.vstack([q, ends])
    return m, q[:, 0].astype(np.int64), q[:, 1].astype(np.int64)


# ---------------------------------------------------------------------- e_slack against the reference
@pytest.mark.parametrize("index", ["table", "grid"])
@pytest.mark.parametrize("side", ["both", "above"])
@pytest.mark.parametrize("e_slack", [0.03, 0.08])
def test_e_slack_is_the_band_widened_along_E(queries, index, side, e_slack):
    m, qE, qL = queries
    det = ContactDetector(model=m, index=index, side=side, e_slack=e_slack)
    w = round(e_slack / 0.01)
    assert det.e_slack_steps == w
    want = brute_slack(m, qE, qL, w, side == "above")
    got = det.decide(qE * 0.01, qL * 0.01)
    assert got.tolist() == want.tolist()
    assert 0 < want.sum() < len(want)
    # the widening only removes flags: every reading it decides non-contact the plain detector may flag
    plain = ContactDetector(model=m, index=index, side=side).decide(qE * 0.01, qL * 0.01)
    inbox = (qE >= m.box_[0]) & (qE <= m.box_[1])
    assert not (got & ~plain & inbox).any() and (plain & ~got).any()


def test_e_slack_0_is_the_block_without_it(band_model):
    m, raw = band_model
    for side in ("both", "above"):
        old, new = ContactDetector(model=m, side=side), ContactDetector(model=m, side=side, e_slack=0)
        assert new.params() is old.params() and new.e_slack_steps == 0
        assert (new.output_kernel, new.state_names) == (old.output_kernel, old.state_names)


@pytest.mark.parametrize("value, steps", [(0.0, 0), (0.009, 0), (0.01, 1), (0.1, 10), (0.0999, 9), (0.3, 30)])
def test_e_slack_rounds_down_to_the_E_step(band_model, value, steps):
    assert ContactDetector(model=band_model[0], e_slack=value).e_slack_steps == steps


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "0.1", True, None, 1e5])
def test_bad_e_slack_is_refused_naming_it(band_model, bad):
    with pytest.raises(ParameterError) as e:
        ContactDetector(model=band_model[0], e_slack=bad)
    msg = str(e.value)
    assert msg.startswith("ContactDetector: e_slack must") and "\n" not in msg


def test_e_slack_with_confirm_and_latch_agrees_on_both_backends(band_model):
    m, raw = band_model
    E, L, f = bands.bend_run(np.random.default_rng(21), e_max=50.0, touches=((15.0, 2.5), (45.0, 2.5)))
    rng = np.random.default_rng(3)
    reset = (rng.random(len(E)) < 0.003).tolist()
    blk = ContactDetector(model=m, side="above", latch=True, **CHOSEN)
    got = assert_backends_agree(blk, list(zip(E.tolist(), L.tolist(), reset)))
    free = ContactDetector(model=m, side="above", **CHOSEN)
    assert drive_block(free, list(zip(E.tolist(), L.tolist())))[0] == free.decide(E, L).tolist()
    assert any(got)


# ---------------------------------------------------------------------- held-out touch runs
#: seed 2's runs that the detector without the options (e_slack 0, confirm 1) flags falsely (bench/detector_
#: lockzone.py --where), and the first runs
FALSE_RUNS = [5, 39, 43, 52, 55, 65, 69, 111]
MEMBERS = sorted(set(FALSE_RUNS) | set(range(8)))        # 15 runs


def held_out(e_slack, lock_zone=False):
    d = sim.load(bench.DIAGRAM, overrides=[f"params.e_slack={e_slack!r}"] + (
        ["blocks.hand.touches=[{finger: 1, at: %r, peak: $touch_N, duration: $touch_s}]" % bench.LOCK_TOUCH]
        if lock_zone else []))
    r = sim.run(d, ensemble=120, members=MEMBERS, seed=2, log=bench.LOG, backend="auto")
    return {k: np.atleast_2d(np.asarray(r[k])) for k in bench.LOG}


@pytest.fixture(scope="module")
def runs():
    return held_out(0.0), held_out(CHOSEN["e_slack"])


def test_the_plain_detector_flags_these_runs_falsely(runs):
    plain = bench.score(runs[0], 1)
    assert plain["false"] == len(FALSE_RUNS)
    assert all(43.5 <= E <= 46.5 for m, i, E in plain["where"] if not (MEMBERS[m] == 69 and i == 1))


def test_the_chosen_setting_on_held_out_touch_runs(runs):
    plain, chosen = runs
    r = bench.score(chosen, CHOSEN["confirm"])
    assert r["false"] == 0 and r["miss"] == 0
    assert np.median(r["pre"]) <= 10 and np.median(r["post"]) <= 60 and max(r["post"]) <= 60
    # what it costs on these runs: confirm 2 adds one sample, e_slack next to nothing before the lock (the band is
    # flat there) and a sample or two after it (bench: the lock-zone touch's latency, 1-2 samples); over all 120
    # runs the pre-lock median goes from 8 to 9, on these 15 from 7 to 9
    p = bench.score(plain, 1)
    assert np.median(r["pre"]) <= np.median(p["pre"]) + 2 and np.median(r["post"]) <= np.median(p["post"]) + 3


def test_the_diagrams_detectors_confirm_as_offline(runs):
    """confirm in the diagram's detectors gives the offline confirmation of their unconfirmed decisions."""
    d = sim.load(bench.DIAGRAM, overrides=[f"params.e_slack={CHOSEN['e_slack']!r}",
                                           f"params.confirm={CHOSEN['confirm']}"])
    r = sim.run(d, ensemble=120, members=MEMBERS[:2], seed=2, log=["det2.contact", "det1.contact"],
                backend="auto")
    from blocks.contact.detector import confirm_runs
    for i in (1, 2):
        want = confirm_runs(runs[1][f"det{i}.contact"][:2].astype(bool), CHOSEN["confirm"])
        assert np.array_equal(np.asarray(r[f"det{i}.contact"]), want)
