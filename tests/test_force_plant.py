"""The Figs. 15/16 criterion and the estimators' force errors on hand-plant data (held-out touch runs).

Setup, as tests/test_contact_acceptance.py: a contact model of finger 1 learned (Algorithm 1, MaxPts 20, FoS 1.5,
0.01 x 0.01 lattice) from ``N_D`` non-contact bends of diagrams/finger_bend.yaml (seed 1), cleaned as
``graspsim export`` does. The touch runs are diagrams/force_touch.yaml (the shipped diagram, its model set to
the one learned here) run as ensembles with another seed, one member per touch run: finger 1 is touched once
(2.5 N, 0.4 s half-sine, as finger_touch.yaml) at ``touch_at`` and, with ``stop: 1``, stops at the latched
detection as in Phase 2; with ``stop: 0`` it keeps bending through the contact.

References are the plant's ground truth, never the estimators: L_true - L_contact,true = Lgrav + Llock + Ldrag
(the load cell's true value without the contact term and without sensor errors) and the true tip force Ftip.

Criterion (gated): at the detection sample |L_ch - (L_true - L_contact,true)| <= 0.1 N in >= 90 % of pre-lock
detections, for both estimators with their defaults. Reported (run with -s): the post-lock figure, the figure for
each weighting and for the guard, and the mean / 95th percentile of |F - Ftip| over the first 2 s of contact,
pre- and post-lock, stopped and moving. The comparisons docs/force.md states are asserted too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim
from blocks.contact import ContactModel
from blocks.force import ForceEstimator, KalmanForceEstimator
from reports.force import touch_figures
from reports.hand_cli import clean_bends

ROOT = Path(__file__).resolve().parents[1]
RES, MAX_PTS, FOS = 0.01, 20, 1.5
N_D, D_SEED = 100, 1
TOUCH_SEED = 5                 # held out: D uses seed 1
WINDOW = 2000                  # ticks: the first 2 s of contact
#: scenario -> (touch_at mm, stop, members, duration s)
SCENARIOS = {
    "pre": (25.0, 1, 50, 4.5),           # stopped at detection, before the lock (E ~ 25 mm)
    "post": (49.0, 1, 50, 6.6),          # stopped at detection, after the lock (E ~ 49 mm)
    "pre-moving": (15.0, 0, 30, 3.8),    # bending on through the contact: E 15 -> ~38 mm over the window
    "post-moving": (47.0, 0, 30, 6.6),   # bending on to the end position (52 mm)
}
LOG = ["hand.E1", "hand.L1", "hand.Ftip1", "hand.Lgrav1", "hand.Llock1", "hand.Ldrag1", "hand.lam1", "det.contact",
       "alg3.F", "alg3.L_ch", "kalman.F", "kalman.L_ch", "kalman.F_std"]


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    d = sim.load(ROOT / "diagrams/finger_bend.yaml")
    r = sim.run(d, ensemble=N_D, seed=D_SEED, log=["hand.E1", "hand.L1"])
    iE, iL, _ = clean_bends(np.asarray(r["hand.E1"]), np.asarray(r["hand.L1"]), RES, RES, "all")
    model = ContactModel(max_pts=MAX_PTS, fos=FOS, resolution=(RES, RES)).fit(np.column_stack([iE, iL]) * RES)
    path = tmp_path_factory.mktemp("force") / "finger1.npz"
    model.save(path)
    return path


class _Runs(dict):
    """Each scenario's ensemble, run once on first use."""

    def __init__(self, model_path):
        super().__init__()
        self.model_path = model_path

    def __missing__(self, name):
        at, stop, n, duration = SCENARIOS[name]
        d = sim.load(ROOT / "diagrams/force_touch.yaml",
                     overrides=[f"params.model={self.model_path}", f"params.touch_at={at}", f"params.stop={stop}",
                                f"duration={duration}"])
        r = sim.run(d, ensemble=n, seed=TOUCH_SEED, log=LOG)
        self[name] = {k: np.asarray(r[k]) for k in LOG}
        return self[name]


@pytest.fixture(scope="module")
def runs(model_path):
    return _Runs(model_path)


def _offline(fo, fu, p, X, C, L, E, F, Lch):
    """Every member through an estimator's kernels (compiled), tick by tick, as the engine calls them."""
    n, T = C.shape
    for m in range(n):
        x = X[m]
        for k in range(T):
            o = fo(0.0, x, p, C[m, k], L[m, k], E[m, k], False)
            F[m, k] = o[0]
            Lch[m, k] = o[1]
            fu(0.0, x, p, C[m, k], L[m, k], E[m, k], False)


_OFFLINE = []


def estimate_offline(block, run):
    """Run an estimator over the recorded detector output and sensors, member by member: its kernels compiled by
    numba inside one loop (the compiled backend gives the interpreted one's bits: tests/test_force.py)."""
    from sim.jit import jit_kernel, numba
    if not _OFFLINE:
        _OFFLINE.append(numba().njit(_offline))
    C = np.ascontiguousarray(run["det.contact"], dtype=bool)
    L = np.ascontiguousarray(run["hand.L1"], dtype=float)
    E = np.ascontiguousarray(run["hand.E1"], dtype=float)
    n, T = C.shape
    block.configure(1e-3)
    X = block.init(n)
    F, Lch = np.empty((n, T)), np.empty((n, T))
    _OFFLINE[0](jit_kernel(block.output_kernel), jit_kernel(block.update_kernel), block.params(), X, C, L, E, F, Lch)
    return F, Lch


def figures(run, F, Lch):
    """Per touch run (reports.force.touch_figures, itself checked against hand-computed values in
    tests/test_force_cli.py): |L_ch - (Lgrav + Llock + Ldrag)| at the detection sample, the lag, and |F - Ftip|
    over the first 2 s of contact. Runs whose first detection precedes the touch are counted apart."""
    ref = run["hand.Lgrav1"] + run["hand.Llock1"] + run["hand.Ldrag1"]
    kd = np.argmax(run["det.contact"], axis=1)
    assert kd.max() + WINDOW <= run["det.contact"].shape[1], "a run ends before its 2 s window does"
    return touch_figures(run["hand.Ftip1"], ref, run["det.contact"], F, Lch, WINDOW)


def line(name, f):
    return (f"{name:34s} within 0.1 N {100 * f['within']:5.1f}% of {f['n']} (median {f['median']:.3f}, p95 "
            f"{f['p95']:.3f} N); |F - Ftip| first 2 s: mean {f['F_mean']:.3f}, p95 {f['F_p95']:.3f} N; "
            f"lag min/med/max {f['lag']} samples; early {f['early']}, missed {f['missed']}")


def in_loop(run, est):
    return figures(run, run[f"{est}.F"], run[f"{est}.L_ch"])


# ------------------------------------------------------------------------------------------------ the criterion
def test_touch_runs_are_pre_and_post_lock(runs):
    """Every touch is detected, before (after) the lock. A flag before the touch (the detector's rare false flag
    in the lock zone, which the latch then holds and which stops the finger short of the touch) happens in at most
    3 of the 50 post-lock runs (Fig. 14 allows 1 in 30 no-contact runs); those runs are left out of the figures."""
    for name in ("pre", "post"):
        r = runs[name]
        C = r["det.contact"]
        assert C.any(axis=1).all()
        kd = np.argmax(C, axis=1)
        k0 = np.argmax(r["hand.Ftip1"] > 0, axis=1)
        early = kd < k0
        early = early | ~(r["hand.Ftip1"] > 0).any(axis=1)     # stopped by a false flag before reaching the touch
        lam = r["hand.lam1"][np.arange(kd.size), kd][~early]
        print(f"{name}: {int(early.sum())} runs flagged before the touch, at E "
              f"{np.round(r['hand.E1'][np.flatnonzero(early), kd[early]], 2).tolist()}")
        assert early.sum() <= (0 if name == "pre" else 3)
        assert np.all(lam < 0.01) if name == "pre" else np.all(lam > 0.99), (name, lam.min(), lam.max())


def test_figs15_16_criterion_pre_lock(runs):
    """Both estimators, with their defaults and run inside the diagram: >= 90 % of pre-lock detections within
    0.1 N of L_true - L_contact,true, over >= 50 held-out touch runs."""
    r = runs["pre"]
    res = {est: in_loop(r, est) for est in ("alg3", "kalman")}
    print()
    for est, f in res.items():
        print(line(f"pre-lock, {est}", f))
    for est, f in res.items():
        assert f["n"] >= 50 and f["early"] == 0 and f["missed"] == 0, (est, f)   # >= 50 held-out detections
        assert f["within"] >= 0.90, line(est, f)


def test_figs15_16_post_lock_and_options_reported(runs):
    """Post-lock figure (reported; detection lags 9-34 samples there, so the guard matters most), per weighting,
    with the guard off and with the printed (literal) shift register."""
    print()
    variants = {
        "alg3 default (N 10, uniform, g 20)": ForceEstimator(),
        "alg3 linear": ForceEstimator(weights="linear"),
        "alg3 exponential (decay 0.8)": ForceEstimator(weights="exponential"),
        "alg3 guard 0 (the paper)": ForceEstimator(guard=0),
        "alg3 guard 5": ForceEstimator(guard=5),
        "alg3 literal shift": ForceEstimator(shift="literal"),
        "kalman default (g 20, q 3e-4)": KalmanForceEstimator(),
        "kalman guard 5": KalmanForceEstimator(guard=5),
    }
    table = {}
    for scen in ("pre", "post"):
        for name, block in variants.items():
            f = figures(runs[scen], *estimate_offline(block, runs[scen]))
            table[scen, name] = f
            print(line(f"{scen}: {name}", f))
    # the defaults run offline give the in-diagram figures (the engine calls the same kernels)
    assert table["pre", "alg3 default (N 10, uniform, g 20)"] == in_loop(runs["pre"], "alg3")
    assert table["post", "kalman default (g 20, q 3e-4)"] == in_loop(runs["post"], "kalman")
    # what docs/force.md states: the guard is what makes post-lock work; the literal shift defeats the average
    assert table["post", "alg3 default (N 10, uniform, g 20)"]["within"] >= 0.85
    assert table["post", "alg3 guard 5"]["within"] <= 0.3
    assert table["pre", "alg3 guard 0 (the paper)"]["within"] < table["pre", "alg3 default (N 10, uniform, g 20)"][
        "within"]
    assert table["pre", "alg3 literal shift"]["within"] < 0.5


def test_force_error_first_two_seconds(runs):
    """Mean and 95th percentile of |F - Ftip| over the first 2 s of contact for Algorithm 3 and the Kalman
    estimator, pre- and post-lock, stopped (Phase 2) and moving; the comparison docs/force.md states."""
    print()
    res = {}
    for scen in SCENARIOS:
        for est in ("alg3", "kalman"):
            res[scen, est] = in_loop(runs[scen], est)
            print(line(f"{scen}, {est}", res[scen, est]))
    # stopped: both carry the same biases (the linkage drag in L_ch vanishes when the finger stops), within 0.02 N
    for scen in ("pre", "post"):
        assert abs(res[scen, "alg3"]["F_mean"] - res[scen, "kalman"]["F_mean"]) < 0.02
        assert res[scen, "alg3"]["F_mean"] < 0.2
    # moving before the lock: the trend follows gravity's rise with E, the frozen average does not
    assert res["pre-moving", "kalman"]["F_mean"] < 0.75 * res["pre-moving", "alg3"]["F_mean"]
    # moving just after the lock: the trend's slope still carries the lock ramp, so extrapolating it is worse
    assert res["post-moving", "kalman"]["F_mean"] > res["post-moving", "alg3"]["F_mean"]


def test_report_force_on_a_plant_run(model_path, tmp_path, capsys):
    """The shipped diagram through the CLI (run, then report): the table's figures are those of the results."""
    from sim.cli import main
    from sim.results import load
    res, rep = tmp_path / "run", tmp_path / "rep"
    assert main(["run", str(ROOT / "diagrams/force_touch.yaml"), "--set", f"params.model={model_path}",
                 "--ensemble", "3", "--seed", "11", "--out", str(res)]) == 0
    assert main(["report", "force", str(res), "--out", str(rep)]) == 0
    capsys.readouterr()
    r = load(res)
    md = (rep / "report.md").read_text()
    run = {k: np.asarray(r[k]) for k in LOG if k in r}
    for est in ("alg3", "kalman"):
        f = figures(run, run[f"{est}.F"], run[f"{est}.L_ch"])
        assert f"| {est} | {f['n']} | {100 * f['within']:.1f} % | {round(f['median'], 4)} |" in md


def test_drag_compensation_removes_the_stopped_finger_bias(runs):
    """With drag: nominal (the plant's nominal linkage drag, 0.02 N per mm/s, and an encoder-speed estimate) the
    drag of the approach no longer stays in L_ch once the finger stops: the 2-s force error of the stopped
    (Phase 2) case drops well below the uncompensated one; the criterion at detection still holds. Reported for
    the moving cases too, where the drag does not change and other errors dominate."""
    print()
    res = {}
    for scen in SCENARIOS:
        for name, block in (("alg3", ForceEstimator(drag="nominal")),
                            ("kalman", KalmanForceEstimator(drag="nominal"))):
            res[scen, name] = figures(runs[scen], *estimate_offline(block, runs[scen]))
            print(line(f"{scen}, {name} drag nominal", res[scen, name]))
    for scen in ("pre", "post"):
        for est in ("alg3", "kalman"):
            plain = in_loop(runs[scen], est)
            assert res[scen, est]["F_mean"] < 0.6 * plain["F_mean"], (scen, est, res[scen, est], plain)
            assert abs(res[scen, est]["F_bias"]) < 0.03 and res[scen, est]["within"] >= 0.9
