"""The approach and the reachable set (docs/grasp.md, "Approach and reach"): the reach geometry against an
independent root-find and the plant's own first contact, the PhaseLogic's end of an attempt against a hand-written
reference on both backends, the approach time to contact over the stroke, and an unreachable object reported by
``graspsim run`` / ``graspsim check`` / summary.json / the report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import sim
from blocks.grasp import PhaseLogic
from blocks.hand import nominal
from blocks.hand.reach import contact_positions, reachable
from sim.testing import assert_backends_agree, drive_block

ROOT = Path(__file__).resolve().parents[1]
GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
TIP = 8.0                                   # mm, the plant's default fingertip radius


# ---------------------------------------------------------------------- the reach geometry
@pytest.mark.parametrize("R,x,y", [(30.0, 0.0, 0.0), (12.0, 0.0, 5.0), (20.0, 3.0, -4.0), (36.0, -5.0, 5.0)])
def test_contact_positions_match_a_root_find_of_the_tip_distance(R, x, y):
    """E_i solves |X_i(E) - c| = R + r_t (brentq on the continuous nominal fingertip, not the 0.01-mm grid)."""
    got = contact_positions(R, x, y)
    for i in (1, 2, 3):
        gap = lambda E: float(np.hypot(*(nominal.fingertip(i, E)[:2] - (x, y)))) - (R + TIP)  # noqa: E731
        ref = brentq(gap, 0.0, 60.0, xtol=1e-9) if gap(0.0) > 0 > gap(60.0) else math.nan
        assert got[i - 1] == pytest.approx(ref, abs=2e-4), (i, got, ref)


def test_reach_of_the_documented_objects():
    """The screw positions docs/grasp.md quotes, and the set's edges."""
    np.testing.assert_allclose(contact_positions(30.0), [41.26, 33.02, 41.26], atol=0.01)
    assert reachable(30.0) and reachable(12.0, 0.0, 5.0) and not reachable(12.0)
    assert reachable(21.0, 5.0, -5.0) and not reachable(20.0, 5.0, -5.0)
    assert reachable(16.0, 5.0, -5.0, P_approach=57.0) and not reachable(16.0, 5.0, -5.0)
    assert np.isnan(contact_positions(5.0, 40.0, 0.0)[1])            # finger 2's line misses it
    with pytest.raises(ValueError, match="radius"):
        contact_positions(-1.0)
    with pytest.raises(ValueError, match="finite"):
        contact_positions(10.0, math.nan)


# ---------------------------------------------------------------------- PhaseLogic's end of an attempt
def reference_failure(C, E, R, reach, n):
    """Failed finger and phases per tick, written from the docstring's transitions (no resets used here)."""
    at, lat, phase, failed, in3, out = [0, 0, 0], [False] * 3, [1.0] * 3, 0, False, []
    for c, e in zip(C, E):
        enter2 = [False] * 3
        if not (in3 or failed):
            for i in range(3):
                if lat[i]:
                    continue
                if c[i]:
                    lat[i], phase[i], enter2[i], at[i] = True, 2.0, True, 0
                    continue
                at[i] = at[i] + 1 if e[i] >= reach else 0
                if at[i] >= n and not failed:
                    failed = i + 1
            if failed:
                for i in range(3):
                    if not lat[i]:
                        phase[i], enter2[i] = 2.0, True
            elif all(lat):
                phase, in3 = [3.0] * 3, True
        out.append((list(phase), enter2, failed))
    return out


def test_a_finger_at_P_approach_without_contact_ends_the_attempt():
    dt, P, tol, hold = 1e-3, 52.0, 0.3, 0.005                   # 5 samples
    K = 40
    E = [(min(40.0 + k, 60.0), min(30.0 + 0.2 * k, 52.0), min(35.0 + k, 60.0)) for k in range(K)]
    C = [(k >= 6, False, False) for k in range(K)]            # finger 1 touches at tick 6; 3 runs on to 52
    ticks = [(*c, *e, False) for c, e in zip(C, E)]
    block = PhaseLogic(P_approach=P, reach_tol=tol, reach_hold=hold)
    out = assert_backends_agree(block, ticks, dt=dt)
    ref = reference_failure(C, E, [False] * K, P - tol, 5)
    for k, (o, (ph, e2, failed)) in enumerate(zip(out, ref)):
        assert list(o[0:3]) == ph and list(o[9:12]) == e2 and o[13] == failed and not o[12], k
    k3 = next(k for k, e in enumerate(E) if e[2] >= P - tol)      # finger 3 reaches 51.7 mm at tick 17
    assert out[k3 + 3][13] == 0.0 and out[k3 + 4][13] == 3.0      # 5 samples there, counting the first
    assert out[k3 + 4][0:3] == (2.0, 2.0, 2.0) and out[k3 + 4][10] and out[k3 + 4][11] and not out[k3 + 4][9]
    assert all(o[13] == 3.0 and not any(o[9:13]) for o in out[k3 + 5:])      # held; no Phase 3, no pulses


def test_a_contact_within_the_hold_wins_and_the_default_never_fails():
    E = [(51.9, 20.0, 20.0)] * 10
    C = [(False, k == 2, k == 2) for k in range(10)]
    C[4] = (True, False, False)                                  # finger 1 touches at its 5th sample there
    ticks = [(*c, *e, False) for c, e in zip(C, E)]
    out, _ = drive_block(PhaseLogic(P_approach=52.0, reach_tol=0.3, reach_hold=0.005), ticks)
    assert out[4][12] and all(o[13] == 0.0 for o in out)           # Phase 3, nothing failed
    out, _ = drive_block(PhaseLogic(), [(False,) * 3 + (59.0,) * 3 + (False,)] * 500)
    assert all(o[13] == 0.0 and o[0] == 1.0 for o in out)
    # a reset clears the failure
    ticks = [(False,) * 3 + (52.0,) * 3 + (False,)] * 6 + [(False,) * 3 + (10.0,) * 3 + (True,)]
    out, x = drive_block(PhaseLogic(P_approach=52.0, reach_hold=0.005), ticks)
    assert out[4][13] == 1.0 and out[5][13] == 1.0 and out[6][13] == 0.0 and out[6][0] == 1.0


@pytest.mark.parametrize("kwargs,match", [({"P_approach": -1.0}, "P_approach"), ({"reach_tol": -0.1}, "reach_tol"),
                                          ({"reach_hold": math.nan}, "reach_hold"),
                                          ({"P_approach": "far"}, "P_approach")])
def test_bad_phase_logic_parameters_are_named(kwargs, match):
    with pytest.raises(sim.ParameterError, match=match):
        PhaseLogic(**kwargs)


# ---------------------------------------------------------------------- the approach and the whole grasp
@pytest.fixture(scope="module")
def approach_runs():
    """The shipped grasp on four reachable objects at the centre (no pose spread), compiled, 6 s each."""
    out = {}
    for R in (36.0, 30.0, 24.0, 20.0):
        d = sim.load(GRASP, overrides=[f"params.R_o={R}", "blocks.hand.object.spread=0.0"])
        out[R] = sim.run(d, duration=6.0, backend="compiled")
    return out


def test_the_approach_meets_a_contact_anywhere_in_the_stroke_at_a_predictable_time(approach_runs):
    """Contact at E comes at 0.2 s + E / (10 mm/s) (+- 0.1 s), wherever E lies in the stroke."""
    for R, r in approach_runs.items():
        t = np.asarray(r.t)
        E_ref = contact_positions(R)
        for i in (1, 2, 3):
            k = int(np.flatnonzero(np.asarray(r[f"hand.fn{i}"]) > 0)[0])
            assert float(r[f"hand.E{i}"][k]) == pytest.approx(E_ref[i - 1], abs=0.35), (R, i)
            assert t[k] == pytest.approx(0.2 + E_ref[i - 1] / 10.0, abs=0.1), (R, i, t[k])


def test_an_unreachable_object_is_reported_not_waited_for(run_cli, tmp_path):
    """A 12 mm object at (0, -5) is beyond finger 1's and 3's reach at P_approach 52 mm: run exits 0 with the
    reason (summary, summary.json, the report); check fails `reached`."""
    sets = ["--set", "params.R_o=12", "--set", "blocks.hand.object.position=[0.0,-5.0]",
            "--set", "blocks.hand.object.spread=0.0"]
    assert not reachable(12.0, 0.0, -5.0)
    code, out, err = run_cli("run", GRASP, *sets, "--duration", "6.5", "--out", tmp_path / "run")
    assert code == 0, err
    assert "attempt ended: finger 1 reached P_approach" in out and "object beyond reach" in out
    grasp = json.loads((tmp_path / "run" / "summary.json").read_text())["grasp"]
    assert grasp["failed"] == 1 and grasp["held"] is False and "beyond reach" in grasp["reason"]
    code, out, err = run_cli("check", GRASP, *sets, "--set", "duration=6.5")
    assert code == 1 and "FAIL reached" in out, (code, out, err)
    code, out, err = run_cli("report", "grasp", tmp_path / "run", "--out", tmp_path / "report")
    assert code == 0, err
    assert "object beyond reach" in (tmp_path / "report" / "index.html").read_text()
