"""bench/ablations.py: three variants run and differ the way the ablation table of docs/workflows.md says (the
recommended grasp holds with no contact toggles and valid targets; the un-latched detector chatters when Phase 2 holds
E_stop by the position loop (the finger pulls back off the object), yet the grasp holds; the acute-angle convention
gives invalid (negative) targets in every Phase 3 sample and the object is dropped). The outcomes are re-derived here
from the logged signals, not taken from the bench's own functions."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import sim

ROOT = Path(__file__).resolve().parents[1]
DURATION = 5.6          # s: Phase 3 by ~3.7 s, the lift 1 s later, 0.9 s of holding


def _bench():
    spec = importlib.util.spec_from_file_location("ablations", ROOT / "bench" / "ablations.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def ablation_runs():
    bench = _bench()
    return {name: sim.run(bench.load_variant(name), duration=DURATION)
            for name in ("recommended", "unlatched-hold", "acute-angles")}


def toggles(r):
    n = 0
    for i in (1, 2, 3):
        c = np.asarray(r[f"finger{i}.contact"], dtype=int)
        k = int(np.argmax(c)) if c.any() else c.size
        n += int(np.sum(c[k + 1:] != c[k:-1]))
    return n


def bad_targets(r):
    ph3 = np.asarray(r["phase.phase1"]) >= 3
    neg = (np.asarray(r["vf.Fd1"]) < 0) | (np.asarray(r["vf.Fd3"]) < 0) | ~np.asarray(r["vf.valid"], dtype=bool)
    return int(np.sum(ph3 & neg)), int(np.sum(ph3))


def held(r):
    return bool((np.asarray(r["phase.phase1"]) >= 3).any() and not np.asarray(r["hand.dropped"]).any()
                and np.max(r["hand.slip"]) <= 5.0)


def test_variants_differ_as_the_table_says(ablation_runs):
    rec, unl, acu = (ablation_runs[n] for n in ("recommended", "unlatched-hold", "acute-angles"))
    print(f"\nrecommended: held {held(rec)}, toggles {toggles(rec)}, bad {bad_targets(rec)}; unlatched: held "
          f"{held(unl)}, toggles {toggles(unl)}; acute: held {held(acu)}, bad {bad_targets(acu)}")
    assert held(rec) and toggles(rec) == 0 and bad_targets(rec)[0] == 0
    assert held(unl) and toggles(unl) > 10
    bad, n3 = bad_targets(acu)
    assert n3 > 0 and bad == n3 and not held(acu)
    # the acute convention's sign trap: Eqs. 9-10 return negative magnitudes, which the checked frame refuses
    assert np.asarray(acu["vf.valid"])[np.asarray(acu["phase.phase1"]) >= 3].sum() == 0


def test_bench_outcome_matches(ablation_runs):
    """The bench's outcome() gives the same counts as the plain re-derivation above."""
    bench = _bench()
    for name, r in ablation_runs.items():
        o = bench.outcome(r)
        assert (o["held"], o["toggles"], o["bad_targets"]) == (held(r), toggles(r), bad_targets(r)[0]), name


def test_unknown_variant_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        _bench().main(["--only", "nope"])
    assert e.value.code == 2
    assert "unknown variant(s) nope" in capsys.readouterr().err


def test_the_kalman_variant_swaps_every_fingertip_estimator_through_set():
    """The Kalman row is a ``--set`` into the included fingertip controller: every finger's estimator is replaced,
    with the subsystem's own latch, guard and statics, and nothing else changes."""
    bench = _bench()
    flat = bench.load_variant("kalman").flatten()
    base = bench.load_variant("recommended").flatten()
    for i in (1, 2, 3):
        est = flat.blocks[f"finger{i}.est"]
        assert type(est).__name__ == "KalmanForceEstimator"
        assert type(base.blocks[f"finger{i}.est"]).__name__ == "ForceEstimator"
    assert set(flat.blocks) == set(base.blocks)
