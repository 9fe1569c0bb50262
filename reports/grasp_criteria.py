"""The stable grasp's acceptance criteria (the paper's Figs. 22, 23 and 24), computed from the plant's ground truth.

Shared by ``graspsim report grasp`` (reports/grasp_report.py) and the scenario tests (tests/test_grasp_scenarios.py).
Every function takes ``g``, a function from a logged signal name to that member's array (time on the last axis;
:func:`member_getter` builds one from a run's results). Thresholds are the project's (docs/grasp.md):

- Fig. 22, detection: each finger detected <= 10 samples after its first true contact force before the lock zone
  (<= 60 in it and after it: see LOCK_ZONE), with a true tip force <= 1 N at detection; E moves <= 0.5 mm after
  detection and, once the finger has stopped, stays within +-0.05 mm through Phase 2; Phase 3 begins on the last
  finger's detection.
- Fig. 23, force tracking, from 2 s after Phase 3 begins: |F_est - F_d| <= max(5 % F_d, 0.25 N) throughout, RMS
  <= 0.2 N, the true force within 20 % of the target on average on every finger clear of the lock zone (not
  judged when none is; the same over every finger is a soft criterion: near and after its lock the nominal
  statics are off by the random lock's distance from 45 mm); the targets balance (|sum F_d,i u_i| <= 1e-6 N on
  the controller's own geometry); the object slower than 1 mm/s from 3 s on; each rotation within 2 deg of its
  target.
- Fig. 24, a push: while it lasts every normal force > 0.2 N, at most 2 mm more vertical slip, no drop, each
  rotation changes by >= 1 deg and the targets F_d,1, F_d,3 change; the return within 3 s of the release (<= 30 %
  of the peak displacement, or <= 3 mm) is soft (reported, not a failure).
"""

from __future__ import annotations

import numpy as np

DT = 1e-3
#: E (mm) from which some bends of a finger's contact model have locked: the lock mean - 0.8 mm (the draw's
#: truncation) - 2 lock-ramp widths (0.25 mm), per finger. Below it the model's band is single and narrow ("pre-lock",
#: <= 10 samples); from it on both branches are in the data, as after the lock (<= 60 samples).
LOCK_ZONE = (44.6 - 1.3, 45.4 - 1.3, 45.0 - 1.3)
SETTLE = 2.0          # s into Phase 3 from which the force tracking is judged


def member_getter(result, k: int | None = None):
    """name -> member ``k``'s signal of ``result`` (``k`` None or a single run: the signal itself)."""
    if result.n_members > 1 and k is not None:
        return lambda name: np.asarray(result[name])[k]
    return lambda name: np.asarray(result[name])


def first(mask):
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def fig22(g):
    """Detection metrics of one member, per finger: lag (samples from the first true contact force), post (E at
    detection in the lock zone or after it), F_tip (true tip force at detection, N), moved (most E moved after
    detection until Phase 3, mm), drift (E's excursion once stopped, mm), kd (detection tick), false (flagged before
    any contact force)."""
    k3 = first(g("phase.phase1") >= 3)
    out = {"k3": k3, "fingers": []}
    for i in (1, 2, 3):
        kd = first(g(f"finger{i}.contact"))
        kt = first(g(f"hand.fn{i}") > 0)
        E = g(f"hand.E{i}")
        if kd is None or kt is None or kd < kt:        # never detected, never touched, or detected untouched
            out["fingers"].append({"lag": None, "post": None, "F_tip": None, "moved": None, "drift": None,
                                   "kd": kd, "false": kd is not None and (kt is None or kd < kt)})
            continue
        v = g(f"hand.v{i}")
        post = bool(E[kd] >= LOCK_ZONE[i - 1])
        end = max(k3 if k3 is not None else E.size, kd + 1)     # the last finger: its detection tick only
        after = E[kd:end]
        k_stop = first(v[kd:end] == 0.0)
        stop = kd + k_stop if k_stop is not None else end
        out["fingers"].append({"lag": kd - kt, "post": post, "F_tip": float(g(f"hand.Ftip{i}")[kd]),
                               "moved": float(np.abs(after - E[kd]).max()),
                               "drift": float(np.abs(E[stop:end] - E[end - 1]).max()) if stop < end else 0.0,
                               "kd": kd, "false": False})
    return out


def balance_residual(g, k0, k1):
    """max_k |sum_i F_d,i u_i| with u_i = (P - X_i)/|P - X_i| on the controller's own (nominal) geometry."""
    P = g("vf.P")[:, k0:k1]
    tot = np.zeros_like(P)
    for i in (1, 2, 3):
        X = g(f"fk.X{i}")[:, k0:k1]
        u = (P - X) / np.linalg.norm(P - X, axis=0)
        tot += g(f"vf.Fd{i}")[k0:k1] * u
    return float(np.linalg.norm(tot, axis=0).max())


def fig23(g, k_end=None, dt=DT):
    """Force-tracking metrics from SETTLE s after Phase 3 begins to ``k_end`` (default: the end), worst finger:
    band (max |F_est - F_d| / max(5 % F_d, 0.25 N)), rms (N), true_mean and true_max (relative true-force error),
    true_clear (true_mean over the fingers clear of the lock zone: E below LOCK_ZONE from Phase 3 to ``k_end``;
    None when there is none), balance (N), speed (object, mm/s, from 3 s on), angle (deg from the rotation target).
    None without Phase 3."""
    k3 = first(g("phase.phase1") >= 3)
    if k3 is None:
        return None
    ks = k3 + int(round(SETTLE / dt))
    k_end = k_end or g("phase.phase1").size
    if ks >= k_end:
        return None
    m = {"band": 0.0, "rms": 0.0, "true_mean": 0.0, "true_max": 0.0, "true_clear": None}
    for i in (1, 2, 3):
        Fd, Fe, Ft = g(f"vf.Fd{i}")[ks:k_end], g(f"finger{i}.F_est")[ks:k_end], g(f"hand.Ftip{i}")[ks:k_end]
        m["band"] = max(m["band"], float(np.max(np.abs(Fe - Fd) / np.maximum(0.05 * Fd, 0.25))))
        m["rms"] = max(m["rms"], float(np.sqrt(np.mean((Fe - Fd) ** 2))))
        rel = np.abs(Ft - Fd) / Fd
        m["true_mean"] = max(m["true_mean"], float(rel.mean()))
        m["true_max"] = max(m["true_max"], float(rel.max()))
        if g(f"hand.E{i}")[k3:k_end].max() < LOCK_ZONE[i - 1]:     # the nominal statics hold only below the lock
            m["true_clear"] = max(m["true_clear"] or 0.0, float(rel.mean()))
    m["balance"] = balance_residual(g, k3, k_end)
    xy = g("hand.obj")[:2, k3 + int(round(3.0 / dt)):k_end]
    m["speed"] = float((np.hypot(*(xy[:, 10:] - xy[:, :-10])) / (10 * dt)).max()) if xy.shape[1] > 10 else np.inf
    m["angle"] = max(float(np.abs(g(f"hand.A{j}")[ks:k_end] - np.clip(180.0 - g(f"vf.Ad{j}")[ks:k_end], 0, 100)).max())
                     for j in (1, 3))
    return m


def push_ticks(disturbance: dict, dt=DT):
    """(k0 start, k_on full force, k_off ramp-down start, k_rel released) of a HandPlant disturbance config."""
    start, stop, ramp = (float(disturbance.get(k, d)) for k, d in (("start", 0.0), ("stop", 2.2), ("ramp", 0.2)))
    return (int(round(start / dt)), int(round((start + ramp) / dt)), int(round(stop / dt)),
            int(round((stop + ramp) / dt)))


def fig24(g, disturbance: dict, dt=DT):
    """Push metrics: fn_min (N, at full force), slip (mm more during the push), dropped, dphi (deg, smallest
    rotation change of fingers 1 and 3), dFd (N, smallest change of F_d,1, F_d,3), peak (mm planar displacement),
    after 3 s (mm, 3 s after the release), returned (soft)."""
    k0, k_on, k_off, k_rel = push_ticks(disturbance, dt)
    fn = np.stack([g(f"hand.fn{i}")[k_on:k_off] for i in (1, 2, 3)])
    slip = g("hand.slip")
    xy = g("hand.obj")[:2]
    disp = np.hypot(xy[0] - xy[0, k0], xy[1] - xy[1, k0])
    k_rel = min(k_rel, disp.size - 1)
    peak = float(disp[k0:k_rel].max())
    back = float(disp[min(disp.size - 1, k_rel + int(round(3.0 / dt)))])
    return {"fn_min": float(fn.min()) if fn.size else float("nan"), "slip": float(slip[k_rel] - slip[k0]),
            "dropped": bool(g("hand.dropped").any()),
            "dphi": min(float(np.ptp(g(f"hand.A{j}")[k0:k_rel])) for j in (1, 3)),
            "dFd": min(float(np.ptp(g(f"vf.Fd{j}")[k0:k_rel])) for j in (1, 3)),
            "peak": peak, "after 3 s": back, "returned (soft)": back <= max(0.3 * peak, 3.0)}


# ---------------------------------------------------------------------- pass / fail
def fig22_pass(m) -> list[tuple]:
    """(criterion, value, limit, passed) rows of a fig22() result."""
    rows = []
    for i, f in enumerate(m["fingers"], 1):
        if f["false"]:
            rows.append((f"finger {i} detection", "before any contact force", "after contact", False))
            continue
        if f["lag"] is None:
            rows.append((f"finger {i} detection", "never", "detected", False))
            continue
        lim = 60 if f["post"] else 10
        rows += [(f"finger {i} lag, samples ({'post' if f['post'] else 'pre'}-lock)", f["lag"], f"<= {lim}",
                  f["lag"] <= lim),
                 (f"finger {i} true tip force at detection, N", f["F_tip"], "<= 1", f["F_tip"] <= 1.0),
                 (f"finger {i} E moved after detection, mm", f["moved"], "<= 0.5", f["moved"] <= 0.5),
                 (f"finger {i} E drift once stopped (Phase 2), mm", f["drift"], "<= 0.05", f["drift"] <= 0.05)]
    kds = [f["kd"] for f in m["fingers"]]
    ok = m["k3"] is not None and None not in kds and m["k3"] == max(kds)
    rows.append(("Phase 3 begins on the last detection", "yes" if ok else "no", "yes", ok))
    return rows


def fig23_pass(m) -> list[tuple]:
    return [("abs(F_est - F_d) / max(5 % F_d, 0.25 N), worst", m["band"], "<= 1", m["band"] <= 1.0),
            ("RMS F_est - F_d, N, worst finger", m["rms"], "<= 0.2", m["rms"] <= 0.2),
            ("true force error, mean relative, worst finger clear of the lock zone",
             "no such finger" if m["true_clear"] is None else m["true_clear"], "<= 0.2",
             None if m["true_clear"] is None else m["true_clear"] <= 0.2),     # None: not judged
            ("true force error, mean relative, worst finger (soft)", m["true_mean"], "<= 0.2", m["true_mean"] <= 0.2),
            ("norm of sum F_d,i u_i, N", m["balance"], "<= 1e-6", m["balance"] <= 1e-6),
            ("object speed from 3 s, mm/s", m["speed"], "< 1", m["speed"] < 1.0),
            ("rotation from its target, deg", m["angle"], "<= 2", m["angle"] <= 2.0)]


def fig24_pass(m) -> list[tuple]:
    return [("smallest normal force during the push, N", m["fn_min"], "> 0.2", m["fn_min"] > 0.2),
            ("vertical slip during the push, mm", m["slip"], "<= 2", m["slip"] <= 2.0),
            ("dropped", "yes" if m["dropped"] else "no", "no", not m["dropped"]),
            ("smallest rotation change, deg", m["dphi"], ">= 1", m["dphi"] >= 1.0),
            ("smallest change of F_d,1 / F_d,3, N", m["dFd"], "> 0", m["dFd"] > 0.0),
            ("displacement 3 s after the release, mm (soft)", m["after 3 s"],
             f"<= max(30 % of {m['peak']:.2f}, 3)", m["returned (soft)"])]
