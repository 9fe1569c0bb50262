"""The stable grasp on the shipped diagrams: the acceptance criteria of the paper's Figs. 22, 23 and 24, computed here
from the plant's ground truth (true contact forces, fingertip and object positions; the metric code is
reports/grasp_criteria.py, shared with ``graspsim report grasp``), plus an ensemble's success
rate, the phase logic's monotonicity and the PID switches.

Every scenario runs once per session (one ensemble each, cached) and every metric is printed (``-rP`` or ``-s``
shows them). Thresholds are the project's (docs/grasp.md):

- Fig. 22, detection: each finger detected <= 10 samples after its first true contact force before the lock zone
  (<= 60 in it and after it: LOCK_ZONE), with a true tip force <= 1 N at detection; E moves <= 0.5 mm after
  detection and, once the finger has stopped, stays within +-0.05 mm through Phase 2 (for >= 98 % of the fingers:
  see the test); Phase 3 begins on the last finger's detection.
- Fig. 23, force tracking, from 2 s after Phase 3 begins: |F_est - F_d| <= max(5 % F_d, 0.25 N) throughout, RMS
  <= 0.2 N, the true force within 20 % of the target on average on every finger that stays clear of the lock zone
  (on every object; printed for the others, where the nominal statics' lock-zone error is known and kept); the
  targets balance (|sum F_d,i u_i| <= 1e-6 N on the controller's own geometry); the object slower than 1 mm/s from
  3 s on; each rotation within 2 deg of its target.
- Fig. 24, a push of 10, 12 or 15 N: while it lasts every normal force > 0.2 N, at most 2 mm more vertical slip,
  no drop, each rotation changes by >= 1 deg and the targets F_d,1, F_d,3 change; the return within 3 s of the
  release (<= 30 % of the peak displacement, or <= 3 mm) is printed, not gated. The push begins 2.5 s or more into
  Phase 3, so Fig. 23 is judged on the same run too, from 2 s after Phase 3 until the push.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sim
# the metrics themselves are shared with `graspsim report grasp`
from reports.grasp_criteria import fig22, fig23, fig24, first, push_ticks

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
N_PRELOCK = 50                # the success-rate ensemble: random object pose, lock draws and noise
N_OTHER = 6                   # the post-lock and mixed objects: members run alone


def run(name, ensemble, seed=0, duration=None, sets=()):
    d = sim.load(DIAGRAMS / name, overrides=list(sets))
    return sim.run(d, ensemble=ensemble, seed=seed, duration=duration)


def run_alone(name, n, seed, duration=None, sets=()):
    """Members 0..n-1 each run alone (a single run takes the fast float path: cheaper than a small ensemble)."""
    d = sim.load(DIAGRAMS / name, overrides=list(sets))
    return [sim.run(d, ensemble=n, members=[k], seed=seed, duration=duration) for k in range(n)]


@pytest.fixture(scope="session")
def prelock():
    return [run("grasp_prelock.yaml", N_PRELOCK, seed=11, duration=8.5)]   # Phase 3 by 4.8 s


@pytest.fixture(scope="session")
def postlock():
    return run_alone("grasp_postlock.yaml", N_OTHER, seed=12, duration=9.0)   # Phase 3 by about 5.4 s


@pytest.fixture(scope="session")
def mixed():
    return run_alone("grasp_mixed.yaml", N_OTHER, seed=13, duration=9.0)


@pytest.fixture(scope="session", params=[10.0, 12.0, 15.0], ids=lambda f: f"{f:g}N")
def push(request):
    return request.param, run_alone("grasp_push.yaml", 1, seed=14, sets=[f"params.push={request.param}"])


def members(runs):
    """Per member of a list of results: a function name -> that member's signal (time on the last axis)."""
    def getter(r, k):
        return lambda name: np.asarray(r[name])[k] if r.n_members > 1 else np.asarray(r[name])
    return [getter(r, k) for r in runs for k in range(r.n_members)]


def check_fig22(m):
    """The criteria on every finger of a member; a false flag (the detector firing before any contact force, at the
    low rate the contact model's own acceptance tests allow: in the lock zone) is reported, not judged here."""
    if any(f["false"] for f in m["fingers"]):
        return
    assert all(f["lag"] is not None for f in m["fingers"]), m["fingers"]
    assert m["k3"] == max(f["kd"] for f in m["fingers"]), "Phase 3 begins on the last detection"
    for f in m["fingers"]:
        assert f["lag"] <= (60 if f["post"] else 10), f
        assert f["F_tip"] <= 1.0 and f["moved"] <= 0.5, f


def check_fig23(m):
    """The true force is gated on the fingers clear of the lock zone (``true_clear``); in and after it the nominal
    statics are off by the random lock's distance from 45 mm and the smaller post-lock gain, a known error that is
    reported (``true_mean``, every finger)."""
    assert m["band"] <= 1.0 and m["rms"] <= 0.2, m
    assert m["true_clear"] is None or m["true_clear"] <= 0.2, m
    assert m["balance"] <= 1e-6 and m["speed"] < 1.0 and m["angle"] <= 2.0, m


def report(title, rows):
    print(f"\n{title}")
    for row in rows:
        print("  " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))


# ---------------------------------------------------------------------- Figs. 22 and 23 on the three objects
@pytest.mark.parametrize("scenario", ["prelock", "postlock", "mixed"])
def test_fig22_detection(scenario, request):
    ms = [fig22(g) for g in members(request.getfixturevalue(scenario))]
    worst = lambda m, key: max((f[key] for f in m["fingers"] if f[key] is not None), default=None)  # noqa: E731
    report(f"Fig. 22 {scenario}: per member, worst finger",
           [{"lag": worst(m, "lag"), "post-lock fingers": sum(bool(f["post"]) for f in m["fingers"]),
             "F_tip": worst(m, "F_tip"), "moved": worst(m, "moved"), "drift": worst(m, "drift"),
             "false detections": sum(f["false"] for f in m["fingers"])} for m in ms[:8]])
    false = sum(f["false"] for m in ms for f in m["fingers"])
    print(f"  false flags: {false} of {3 * len(ms)} fingers")
    # with hold_gain 1 (Phase 2 holding E_stop) a finger that overshot it by its stopping distance (~0.4 mm) is
    # pulled back once the hold loop crosses the screw's dead band (measured: 85 % within 0.05 mm); the default
    # zero command leaves it where it stopped
    drifts = [f["drift"] for m in ms for f in m["fingers"] if not f["false"]]
    still = np.mean(np.array(drifts) <= 0.05)
    print(f"  fingers that stay within 0.05 mm through Phase 2: {100 * still:.1f} % (max {max(drifts):.2f} mm)")
    assert still >= 0.98
    assert false <= max(1, len(ms) // 10), "more false flags than the contact model's acceptance allows"
    for m in ms:
        check_fig22(m)
    real = [f for m in ms for f in m["fingers"] if not f["false"]]
    if scenario == "prelock":     # the pose varies by +-5 mm: a finger may touch just past its lock
        assert np.mean([f["post"] for f in real]) <= 0.1
    if scenario == "postlock":
        assert all(f["post"] for f in real)


@pytest.mark.parametrize("scenario", ["prelock", "postlock", "mixed"])
def test_fig23_force_tracking(scenario, request):
    gs = [g for g in members(request.getfixturevalue(scenario))
          if not any(f["false"] for f in fig22(g)["fingers"])]     # judged on grasps without a false flag
    ms = [fig23(g) for g in gs]
    report(f"Fig. 23 {scenario}", ms[:8])
    for m in ms:
        check_fig23(m)
    if scenario == "postlock":      # every finger touches past its lock: none has its true force gated
        assert all(m["true_clear"] is None for m in ms)


def test_ensemble_success_rate(prelock):
    """Held, not dropped, slip <= 5 mm and the estimated forces within the Fig. 23 band after 2 s."""
    ok = []
    for g in members(prelock):
        m = fig23(g)
        ok.append(not g("hand.dropped").any() and g("hand.slip").max() <= 5.0 and m["band"] <= 1.0)
    rate = np.mean(ok)
    print(f"\nsuccess rate over {len(ok)} grasps (random pose, locks, noise): {100 * rate:.1f} %")
    assert rate >= 0.98


def test_the_force_loops_retreat_fast_only_while_the_rotations_align(postlock, push):
    """Phase 3's two stages: before ``squeeze.aligned`` the commands reach down to u_min_align (the screws back off
    so the tips can slide round the 12 mm object), from it on never below u_min_F (the push's slow retreat)."""
    for runs in (postlock, push[1]):
        params = runs[0].config["params"]
        fast, slow = params["u_min_align"], params["u_min_F"]
        assert fast < slow
        lowest_before = []
        for g in members(runs):
            k3, ka = first(g("phase.phase1") >= 3), first(g("squeeze.aligned"))
            assert k3 is not None and ka is not None and ka > k3
            for i in (1, 2, 3):
                u = g(f"finger{i}.u")
                assert u[k3:ka].min() >= fast - 1e-12 and u[ka:].min() >= slow - 1e-12
                lowest_before.append(u[k3:ka].min())
        if runs is postlock:           # the fast retreat is used there: the screws back off at the limit
            assert min(lowest_before) == pytest.approx(fast, abs=1e-12)


# ---------------------------------------------------------------------- Fig. 24, the push
def test_fig24_push(push):
    force, runs = push
    cfg = runs[0].config["blocks"]["hand"]["disturbance"]
    rows = [fig24(g, cfg) for g in members(runs)]
    report(f"Fig. 24, {force:g} N push", rows)
    for row in rows:
        assert row["fn_min"] > 0.2 and row["slip"] <= 2.0 and not row["dropped"], row
        assert row["dphi"] >= 1.0 and row["dFd"] > 0.0, row


def test_fig23_before_the_push(push):
    """The push begins >= 2.5 s into Phase 3: the squeeze is judged on the same run, up to the push."""
    force, runs = push
    k0 = push_ticks(runs[0].config["blocks"]["hand"]["disturbance"])[0]
    gs = members(runs)
    for g in gs:
        k3 = first(g("phase.phase1") >= 3)
        assert k0 - k3 >= 2500, "the push must begin 2.5 s or more into Phase 3"
    ms = [fig23(g, k_end=k0) for g in gs]
    report(f"Fig. 23 before the {force:g} N push", ms)
    for m in ms:
        check_fig23(m)


# ---------------------------------------------------------------------- phases and switches
def test_phases_never_go_backwards(prelock, postlock, mixed):
    for runs in (prelock, postlock, mixed):
        for g in members(runs):
            for i in (1, 2, 3):
                p = g(f"phase.phase{i}")
                assert np.all(np.diff(p) >= 0) and p[0] == 1.0 and p[-1] == 3.0


def test_pid_outputs_at_a_switch_are_their_proportional_share(prelock):
    """On the entry tick the PID that takes over has a zero integrator and no derivative kick, so its command is
    exactly its proportional term: the command changes by no more than that share."""
    params = prelock[0].config["params"]
    # on the Phase 3 entry the rotations are not aligned yet: the force loop runs with its alignment limit
    kp_pos, kp_F, kp_A, u_min = params["kp_pos"], params["kp_F"], params["kp_A"], params["u_min_align"]
    hold = params["hold_gain"]
    for g in members(prelock)[:2]:
        k3 = first(g("phase.enter3"))
        for i in (1, 2, 3):
            k2 = first(g(f"phase.enter2_{i}"))
            if k2 != k3:        # the last finger goes on to Phase 3 on the same tick: the force loop takes over
                e = g(f"phase.E_stop{i}")[k2] - g(f"hand.E{i}")[k2]
                assert g(f"finger{i}.u")[k2] == pytest.approx(hold * np.clip(kp_pos * e, -3, 3), abs=1e-12)
            e = g(f"vf.Fd{i}")[k3] - g(f"finger{i}.F_est")[k3]
            assert g(f"finger{i}.u")[k3] == pytest.approx(np.clip(kp_F * e, u_min, 3), abs=1e-12)
        for j in (1, 3):
            e = g(f"angle{j}.ref")[k3] - g(f"hand.A{j}")[k3]
            assert g(f"angle{j}.u")[k3] == pytest.approx(np.clip(kp_A * e, -3, 3), abs=1e-12)
