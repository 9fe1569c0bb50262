"""``graspsim report force``: the figures of merit against hand-computed values, the report files, and bad input
(one line, exit code 2). A report on real plant runs is in tests/test_force_plant.py."""

from __future__ import annotations

import numpy as np
import pytest

from reports.force import detection, touch_figures
from sim.results import RunResult

T = 3000


def synthetic_results(members=2):
    """A results object shaped like diagrams/force_touch.yaml's, with known errors: the touch starts at tick 1000
    and is detected at 1006; L_ch is off the true L_challenges by 0.05 N (member 0) and 0.15 N (member 1)."""
    t = np.arange(T) * 1e-3
    n = members
    ftip = np.zeros((n, T))
    ftip[:, 1000:1400] = 2.0
    contact = np.zeros((n, T), dtype=bool)
    contact[:, 1006:] = True
    grav = np.tile(np.linspace(0.0, 0.6, T), (n, 1))
    zero = np.zeros((n, T))
    Lcontact = 1.5 * ftip
    L = grav + Lcontact
    off = np.array([0.05, 0.15])[:n, None]
    Lch = np.where(contact, grav[:, [1006]] + off, grav)
    F = np.where(contact, ftip + 0.1, 0.0)          # |F - Ftip| = 0.1 N over the whole window
    sig = {"hand.E1": np.tile(np.linspace(0, 30, T), (n, 1)), "hand.L1": L, "hand.Ftip1": ftip,
           "hand.Lgrav1": grav, "hand.Llock1": zero, "hand.Ldrag1": zero, "hand.Lcontact1": Lcontact,
           "hand.Lnoise1": zero, "det.contact": contact, "alg3.F": F, "alg3.L_ch": Lch, "alg3.active": contact}
    cfg = {"wires": ["hand.L1 -> alg3.L", "hand.E1 -> alg3.E", "det.contact -> alg3.contact"]}
    return RunResult(t, sig, {"n_members": n}, cfg)


def test_touch_figures_against_hand_computed_values():
    r = synthetic_results()
    s = r.signals
    ref = s["hand.Lgrav1"]
    f = touch_figures(s["hand.Ftip1"], ref, s["det.contact"], s["alg3.F"], s["alg3.L_ch"], window=2000)
    assert f["n"] == 2 and f["lag"] == (6, 6, 6)
    assert f["within"] == 0.5 and f["median"] == pytest.approx(0.10) and f["F_mean"] == pytest.approx(0.1)
    assert f["F_bias"] == pytest.approx(0.1) and f["early"] == 0 and f["missed"] == 0
    # kinds: a flag before the touch, a touch never detected, nothing at all
    c, ft = np.zeros(10, bool), np.zeros(10)
    assert detection(c, ft) == (None, None, "none")
    ft[5:] = 1.0
    assert detection(c, ft) == (None, 5, "missed")
    c[3:] = True
    assert detection(c, ft) == (3, 5, "early")


def test_report_force_writes_the_page(tmp_path, run_cli):
    res = tmp_path / "run"
    synthetic_results().save(res)
    code, out, err = run_cli("report", "force", str(res), "--out", str(tmp_path / "rep"), "--member", "1")
    assert code == 0, err
    assert "wrote" in out
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "| alg3 | 2 | 50.0 % |" in md and "detected 6 samples later" in md
    for png in ("fig15_decomposition.png", "fig16_weighted_average.png", "force.png"):
        assert (tmp_path / "rep" / png).stat().st_size > 1000
    assert (tmp_path / "rep" / "index.html").read_text().startswith("<!DOCTYPE html>")


@pytest.mark.parametrize("drop, extra, expect", [
    (["alg3.F"], [], "no force estimator in the results"),
    (["hand.Lgrav1", "hand.Ftip1"], [], "the results lack hand.Ftip1, hand.Lgrav1 (finger 1)"),
    (["det.contact"], [], "no contact signal in the results"),
    ([], ["--member", "5"], "--member 5 is out of range"),
    ([], ["--finger", "2"], "the results lack hand.L2"),
])
def test_report_force_bad_input_is_one_line(tmp_path, run_cli, drop, extra, expect):
    r = synthetic_results()
    for k in drop:
        del r.signals[k]
    res = tmp_path / "run"
    r.save(res)
    code, out, err = run_cli("report", "force", str(res), "--out", str(tmp_path / "rep"), *extra)
    assert code == 2 and expect in err and err.count("\n") == 1 and "Traceback" not in err, err


def test_report_force_missing_folder(tmp_path, run_cli):
    code, _, err = run_cli("report", "force", str(tmp_path / "nope"), "--out", str(tmp_path / "rep"))
    assert code == 2 and "no such results folder" in err and err.count("\n") == 1
