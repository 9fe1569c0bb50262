"""The grasp envelope: many stable grasps over object radius, position, mass, tip friction and F2, judged on the
plant's ground truth, with the success map.

    python bench/envelope.py                    # 600 reachable grasps (300 points x 2 members) + 30 unreachable
    python bench/envelope.py --quick            # 100 reachable grasps, a few minutes less
    python bench/envelope.py --grasps 1000 --seed 3 --workers 2 --out docs/img/envelope.png --csv runs/envelope.csv

The design (seeded, reproducible): a Latin hypercube (scipy.stats.qmc, seeded by ``--seed``) over six unit axes,
mapped to radius R_o in [12, 36] mm, the object's position (x, y) anywhere in the *reachable set* of that radius
(:func:`reach_box`: y across the set's extent at x = 0, x across its half-width at that y; the nominal position, no
per-run spread), mass in [0.05, 0.6] kg, tip friction mu in [0.4, 0.8] and F2 in [5, 15] N. Each point runs
``MEMBERS`` members (their own lock draws and sensor noise) of ``diagrams/stable_grasp.yaml`` on the compiled
backend (one compilation for every point: the numbers are data). A few more points put the object *outside* the
reachable set (:func:`unreachable_points`); each must end its attempt with ``phase.failed`` and a reason.

Every grasp is judged by :func:`judge` (the one statement of success, which tests/test_grasp_envelope.py imports):

- **held**: Phase 3 reached, the attempt not ended (``failed`` 0), the object not dropped and at most
  ``HELD_SLIP`` = 5 mm of slip after the support goes away (reports/grasp_summary.py's ``held``, the truth);
- **force tracking**: on every finger, the mean of the true tip force ``hand.Ftip<i>`` and, separately, of the
  estimate ``finger<i>.F_est`` over ``TRACK_WINDOW`` = 2-3 s into Phase 3 within ``TRACK_TOL`` = 20 % of the mean
  target ``vf.Fd<i>`` over the same window.

A point is judged only when it is *reachable* (``blocks.hand.reach.reachable``) and *feasible*
(:func:`feasible`: friction can carry the weight with a margin); infeasible points are run and reported apart.
The target (issue 19): >= 98 % of the reachable feasible grasps succeed, and no condition bin under 90 %.

Prints the overall rate with its Wilson 95 % interval, the rate per bin of each factor, the infeasible and the
unreachable points, the worst conditions with a ``graspsim run`` command that reruns each failing grasp alone, and
the time taken; writes the figure (``--out``, default docs/img/envelope.png) and, with ``--csv``, one row per grasp.
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from blocks.hand import reach  # noqa: E402

GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
P_APPROACH = 52.0               # mm, the diagram's approach setpoint (params.P_approach)
MEMBERS = 2                     # members per point (random lock draws, noise); >= 2: one compiled ensemble loop

#: the ranges of the envelope (issue 19, item 4)
RANGES = {"radius": (12.0, 36.0), "mass": (0.05, 0.6), "mu": (0.4, 0.8), "F2": (5.0, 15.0)}
#: the object's nominal centre is looked for within +-BOX mm of the palm centre, in x and y
BOX = 15.0
#: condition bins per factor in the printed table and the figure
BINS = 4

# ---------------------------------------------------------------------- success: the one statement of it
HELD_SLIP = 5.0                 # mm of slip after the lift: more is not held
TRACK_WINDOW = (2.0, 3.0)       # s into Phase 3: the window over which the forces are averaged
TRACK_TOL = 0.20                # |mean force - mean target| <= TRACK_TOL x mean target, true and estimated

# ---------------------------------------------------------------------- feasibility: can friction hold it at all
G = 9.81                        # m/s^2
NORMAL_SUM = 1.0 + 2 * 0.56     # sum of the three targets per newton of F2 (fingers 1, 3 take ~0.56 F2 each)
FEASIBLE_MARGIN = 1.5           # the friction capacity must exceed the weight by this factor


def friction_capacity(mu: float, F2: float) -> float:
    """N: the vertical load the three tips can carry by friction, mu x (F2 + F_d1 + F_d3) = mu x NORMAL_SUM x F2."""
    return mu * NORMAL_SUM * F2


def feasible(mass: float, mu: float, F2: float, margin: float = FEASIBLE_MARGIN) -> bool:
    """True when a grasp of an object of ``mass`` (kg) with tip friction ``mu`` and finger-2 force ``F2`` (N) can be
    held by *any* controller that squeezes with the virtual frame's balanced targets, with a margin:
    ``mu * NORMAL_SUM * F2 >= margin * mass * G``.

    The three normal forces are F2 on finger 2 and about 0.56 F2 on fingers 1 and 3 (Eqs. 9-10 at the force angles
    of a grasp, 140-160 deg; the bench prints the ratio measured over its grasps), so the tips' friction carries at
    most mu x 2.12 F2 upward; below the weight m g the object slides out whatever the controller does. The margin
    (1.5) covers what the idealization leaves out: the force is still ramping to F2 when the support goes away
    (1 s into Phase 3; on small objects the rotations align late and the ramp is at 85-100 %), part of the
    friction cone is spent on the tangential forces the rotation loops press with, and the 5 mm slip allowance is
    taken by the bristles' creep under a load close to the capacity."""
    return friction_capacity(mu, F2) >= margin * mass * G


# ---------------------------------------------------------------------- the reachable set and the design
@functools.lru_cache(maxsize=4096)
def reach_box(radius: float, box: float = BOX, P_approach: float = P_APPROACH, step: float = 1.0, tol: float = 0.02):
    """(y_lo, y_hi) of the reachable set of an object of ``radius`` along x = 0 (within +-``box``), or None when
    no centre on that line is reachable; the set is symmetric in x (fingers 1 and 3 mirror each other)."""
    ys = np.arange(-box, box + step / 2, step)
    ok = np.array([reach.reachable(radius, 0.0, y, P_approach) for y in ys])
    if not ok.any():
        return None
    idx = np.flatnonzero(ok)
    i0, i1 = idx[0], idx[-1]

    def edge(inside, outside):
        while abs(outside - inside) > tol:
            mid = (inside + outside) / 2
            if reach.reachable(radius, 0.0, mid, P_approach):
                inside = mid
            else:
                outside = mid
        return inside
    lo = ys[i0] if i0 == 0 else edge(ys[i0], ys[i0 - 1])
    hi = ys[i1] if i1 == len(ys) - 1 else edge(ys[i1], ys[i1 + 1])
    return float(lo), float(hi)


def half_width(radius: float, y: float, box: float = BOX, P_approach: float = P_APPROACH, step: float = 1.0,
               tol: float = 0.02) -> float:
    """The largest |x| <= ``box`` such that every centre (x', y) with |x'| <= |x| is reachable (0 if only x = 0)."""
    x = 0.0
    while x + step <= box and reach.reachable(radius, x + step, y, P_approach):
        x += step
    if x + step > box:
        if reach.reachable(radius, box, y, P_approach):
            return box
        outside = box
    else:
        outside = x + step
    inside = x
    while outside - inside > tol:
        mid = (inside + outside) / 2
        if reach.reachable(radius, mid, y, P_approach):
            inside = mid
        else:
            outside = mid
    return float(inside)


def position_in_reach(radius: float, uy: float, ux: float) -> tuple[float, float]:
    """The object's centre for unit coordinates (``uy``, ``ux``) in [0, 1]: y across the reachable extent at
    x = 0, then x across the reachable half-width at that y (ux = 0.5: x = 0)."""
    lo, hi = reach_box(radius)
    y = lo + uy * (hi - lo)
    w = half_width(radius, y)
    return float(round((2 * ux - 1) * w, 3)), float(round(y, 3))


def _scale(u, name):
    lo, hi = RANGES[name]
    return float(lo + u * (hi - lo))


def design(n_points: int, seed: int) -> list[dict]:
    """``n_points`` reachable conditions: a Latin hypercube over (radius, y, x, mass, mu, F2)."""
    from scipy.stats import qmc
    u = qmc.LatinHypercube(d=6, seed=seed).random(n_points)
    pts = []
    for row in u:
        R = round(_scale(row[0], "radius"), 3)
        x, y = position_in_reach(R, row[1], row[2])
        pts.append({"radius": R, "x": x, "y": y, "mass": round(_scale(row[3], "mass"), 4),
                    "mu": round(_scale(row[4], "mu"), 4), "F2": round(_scale(row[5], "F2"), 3)})
    return pts


#: mm beyond P_approach at which an object is *clearly* unreachable: some finger first touches it there or never
UNREACH_MARGIN = 1.0


def clearly_unreachable(radius: float, x: float, y: float, P_approach: float = P_APPROACH) -> bool:
    """True when some finger never touches the object within its stroke, or first touches it beyond
    ``P_approach + UNREACH_MARGIN``: its approach ends before the contact (the random lock position moves a
    post-lock contact by up to 0.8 mm, so the band between ``reachable``'s margin and this one is neither)."""
    E = reach.contact_positions(radius, x, y)
    return bool(np.any(~np.isfinite(E)) or np.any(E > P_approach + UNREACH_MARGIN))


def unreachable_points(n: int, seed: int) -> list[dict]:
    """``n`` conditions whose object is clearly out of reach (:func:`clearly_unreachable`; centres drawn uniformly
    within +-25 mm, rejected otherwise), the other factors drawn over their ranges."""
    rng = np.random.default_rng([seed, 19])
    pts = []
    while len(pts) < n:
        R = round(float(rng.uniform(*RANGES["radius"])), 3)
        x, y = (round(float(v), 3) for v in rng.uniform(-25.0, 25.0, 2))
        if not clearly_unreachable(R, x, y):
            continue
        mass, mu, F2 = (float(rng.uniform(*RANGES[k])) for k in ("mass", "mu", "F2"))
        pts.append({"radius": R, "x": x, "y": y, "mass": round(mass, 4), "mu": round(mu, 4), "F2": round(F2, 3)})
    return pts


def overrides(p: dict) -> list[str]:
    """The --set overrides of condition ``p`` on diagrams/stable_grasp.yaml (the object at its nominal centre)."""
    return [f"params.R_o={p['radius']}", f"blocks.hand.object.position=[{p['x']}, {p['y']}]",
            "blocks.hand.object.spread=0", f"blocks.hand.object.mass={p['mass']}",
            f"blocks.hand.contact={{mu: {p['mu']}}}", f"params.F2={p['F2']}"]


def rerun_command(p: dict, seed: int, member: int, ensemble: int = MEMBERS) -> str:
    sets = " ".join(f"--set '{o}'" for o in overrides(p))
    return f"graspsim run {sets} --ensemble {ensemble} --seed {seed} --member {member}"


# ---------------------------------------------------------------------- judging one grasp
def judge(result, k: int | None = None) -> dict:
    """Member ``k`` of a stable-grasp ``result`` judged on the plant's truth: ``success`` and why not (``cause``),
    with ``held``, ``slip`` (mm), ``failed``/``reason`` (the attempt ended), ``phase3`` (s), per finger the relative
    error of the window means ``true_err``/``est_err`` (fractions) and E at detection, and ``normal_ratio``
    (sum of the true normal forces / F2 target over the window), and how far the object's centre moved in the palm
    plane (mm) during the approach (``shift_approach``: start to Phase 3) and the squeeze (``shift_squeeze``: Phase 3
    to the lift)."""
    from reports.grasp_summary import grasp_metrics
    m = grasp_metrics(result, k)
    t = np.asarray(result.t)
    dt = float(t[1] - t[0])

    def g(name):
        a = np.asarray(result[name])
        return a if k is None else a[k]
    out = {"held": bool(m["held"]) and not m.get("failed"), "slip": m["slip"], "dropped": m["dropped"],
           "failed": int(m.get("failed") or 0), "reason": m.get("reason") or "", "phase3": m["phase3"],
           "E_det": [f["E"] for f in m["fingers"]], "true_err": [math.nan] * 3, "est_err": [math.nan] * 3,
           "normal_ratio": math.nan, "shift_approach": math.nan, "shift_squeeze": math.nan, "success": False,
           "cause": ""}
    if out["failed"]:
        out["cause"] = "attempt ended: " + out["reason"]
        return out
    if m["phase3"] is None:
        out["cause"] = "no Phase 3 (a finger never detected its contact)"
        return out
    k3 = int(round(m["phase3"] / dt))
    a, b = k3 + int(round(TRACK_WINDOW[0] / dt)), k3 + int(round(TRACK_WINDOW[1] / dt))
    if b > t.size:
        out["cause"] = f"Phase 3 at {m['phase3']:.2f} s: the tracking window ends after the run"
        return out
    for i in range(3):
        Fd = float(np.mean(g(f"vf.Fd{i + 1}")[a:b]))
        out["true_err"][i] = float(np.mean(g(f"hand.Ftip{i + 1}")[a:b]) - Fd) / Fd if Fd > 0 else math.inf
        out["est_err"][i] = float(np.mean(g(f"finger{i + 1}.F_est")[a:b]) - Fd) / Fd if Fd > 0 else math.inf
    xy = np.asarray(g("hand.obj"))[:2]
    lift = np.flatnonzero(np.asarray(g("lift.y")) > 0.5) if "lift.y" in result.signals else np.array([], int)
    kl = int(lift[0]) if lift.size else t.size - 1
    out["shift_approach"] = float(np.hypot(*(xy[:, k3] - xy[:, 0])))
    out["shift_squeeze"] = float(np.hypot(*(xy[:, kl] - xy[:, k3])))
    F2 = float(np.mean(g("vf.Fd2")[a:b]))
    if F2 > 0:
        out["normal_ratio"] = float(np.mean(sum(g(f"hand.fn{i}")[a:b] for i in (1, 2, 3)))) / F2
    causes = []
    if m["dropped"]:
        causes.append(f"dropped (pushed {out['shift_squeeze']:.1f} mm across the palm between Phase 3 and the lift)")
    elif m["slip"] > HELD_SLIP:
        causes.append(f"slip {m['slip']:.1f} mm")
    for key, what in (("true_err", "true"), ("est_err", "estimated")):
        bad = [(i + 1, e) for i, e in enumerate(out[key]) if not abs(e) <= TRACK_TOL]
        if bad:
            causes.append(f"{what} force off on " + ", ".join(f"finger {i} ({100 * e:+.0f} %)" for i, e in bad))
    out["cause"] = "; ".join(causes)
    out["success"] = not causes
    return out


# ---------------------------------------------------------------------- running
def run_point(job: dict) -> list[dict]:
    """Worker: one condition, ``job['members']`` members on the compiled backend, each judged."""
    import sim
    p, seed = job["point"], job["seed"]
    d = sim.load(GRASP, overrides=overrides(p))
    r = sim.run(d, ensemble=job["members"], seed=seed, backend=job.get("backend", "compiled"))
    rows = []
    for k in range(job["members"]):
        j = judge(r, k)
        rows.append({**p, "point": job["index"], "kind": job["kind"], "seed": seed, "member": k,
                     "reachable": reach.reachable(p["radius"], p["x"], p["y"], P_APPROACH),
                     "feasible": feasible(p["mass"], p["mu"], p["F2"]), **j})
    return rows


def run_all(points: list[dict], kind: str, seed: int, workers: int, members: int = MEMBERS, offset: int = 0,
            progress: bool = True) -> list[dict]:
    from sim.sweep import Executor
    jobs = [{"point": p, "index": offset + i, "kind": kind, "seed": seed * 100_000 + offset + i, "members": members}
            for i, p in enumerate(points)]
    rows: list[dict] = []
    done = 0
    with Executor(workers) as ex:
        for _, part in ex.map_unordered(run_point, jobs):
            rows.extend(part)
            done += 1
            if progress and sys.stderr.isatty():
                print(f"\r  {kind}: {done} of {len(jobs)} points", end="", file=sys.stderr, flush=True)
    if progress and sys.stderr.isatty():
        print(file=sys.stderr)
    return sorted(rows, key=lambda r: (r["point"], r["member"]))


# ---------------------------------------------------------------------- reporting
def wilson(k, n):
    from sim.montecarlo import wilson_interval
    return wilson_interval(int(k), int(n))


def rate_text(k, n):
    if n == 0:
        return "no grasps"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} % ({k} of {n}; 95 % interval {100 * lo:.1f}-{100 * hi:.1f} %)"


def factor_value(r: dict, name: str) -> float:
    if name == "position":
        return position_fraction(r)
    if name == "|x|":
        return abs(float(r["x"]))
    return float(r[name])


def position_fraction(r: dict) -> float:
    """Where the centre lies in its reachable set along y: 0 at the finger-2 end (y_lo), 1 at the far end."""
    box = reach_box(r["radius"])
    if box is None or box[1] <= box[0]:
        return 0.5
    return float(np.clip((r["y"] - box[0]) / (box[1] - box[0]), 0.0, 1.0))


FACTORS = ("radius", "position", "|x|", "mass", "mu", "F2")
UNITS = {"radius": "mm", "position": "y, share of the reachable extent", "|x|": "mm, off the palm's axis",
         "mass": "kg", "mu": "", "F2": "N"}


def bin_edges(name):
    lo, hi = {"position": (0.0, 1.0), "|x|": (0.0, BOX)}.get(name) or RANGES[name]
    return np.linspace(lo, hi, BINS + 1)


def bins(rows, name):
    """[(low, high, rows in the bin)] over ``BINS`` equal bins of factor ``name``."""
    e = bin_edges(name)
    vals = np.array([factor_value(r, name) for r in rows])
    idx = np.clip(np.searchsorted(e, vals, side="right") - 1, 0, BINS - 1)
    return [(e[b], e[b + 1], [r for r, i in zip(rows, idx) if i == b]) for b in range(BINS)]


LOCK_ZONE = 44.0     # mm of screw: a finger detected at or beyond this squeezes past its lock (locks at 44.6-45.4)


def failure_class(r: dict) -> str:
    """The failure's class, for the report: the first of these that applies."""
    if r["failed"]:
        return "attempt ended on a reachable object (a finger reached P_approach without contact)"
    if r["phase3"] is None:
        return "Phase 3 never began"
    if r["dropped"] or r["slip"] > HELD_SLIP:
        pushed = np.isfinite(r["shift_squeeze"]) and r["shift_squeeze"] > 5.0
        return ("not held: pushed > 5 mm across the palm during the squeeze (before the lift), then dropped"
                if pushed else "not held: slipped or dropped after the lift, without being pushed away")
    true_bad = [i for i, e in enumerate(r["true_err"]) if not abs(e) <= TRACK_TOL]
    if true_bad:
        E = [np.nan if e is None else e for e in r["E_det"]]
        past = all(E[i] >= LOCK_ZONE for i in true_bad)
        low = all(r["true_err"][i] < 0 for i in true_bad)
        where = ("only on fingers past their lock (detected at E >= 44 mm)" if past
                 else "on a finger before its lock too")
        return (f"held; true force {'low' if low else 'off'} {where}"
                + ("; estimate off too" if any(not abs(e) <= TRACK_TOL for e in r["est_err"]) else ""))
    return "held; estimated force off (true force within 20 %)"


def load_ratio_table(judged: list[dict]) -> list[str]:
    """The true force's error (median over the fingers of the held grasps) against the load ratio m g / F2, for
    fingers detected before their lock and past it: how much the weight on the tips costs the true squeeze."""
    cells: dict = {}
    edges = (0.0, 0.2, 0.4, 0.7, math.inf)
    for r in judged:
        if not r["held"]:
            continue
        ratio = r["mass"] * G / r["F2"]
        b = next(i for i in range(len(edges) - 1) if ratio < edges[i + 1])
        for e, Ed in zip(r["true_err"], r["E_det"]):
            if np.isfinite(e) and Ed is not None:
                cells.setdefault((b, Ed >= LOCK_ZONE), []).append(e)
    lines = ["  true force error, median (share outside 20 %), of the held grasps' fingers, by load m g / F2:"]
    for b in range(len(edges) - 1):
        part = []
        for past, what in ((False, "before the lock"), (True, "past it")):
            v = np.array(cells.get((b, past), []))
            part.append(f"{what} {100 * np.median(v):+.0f} % ({100 * np.mean(np.abs(v) > TRACK_TOL):.0f} % of "
                        f"{v.size})" if v.size else f"{what} -")
        hi = "" if math.isinf(edges[b + 1]) else f"{edges[b + 1]:g}"
        label = f"{edges[b]:g}-{hi or 'up'}"
        lines.append(f"    m g / F2 {label:<8} " + "; ".join(part))
    return lines


def report(rows: list[dict], seed: int, elapsed: float) -> list[str]:
    judged = [r for r in rows if r["kind"] == "reachable" and r["reachable"] and r["feasible"]]
    infeas = [r for r in rows if r["kind"] == "reachable" and r["reachable"] and not r["feasible"]]
    unreach = [r for r in rows if r["kind"] == "unreachable"]
    ok = sum(r["success"] for r in judged)
    lines = [f"envelope: {len(rows)} grasps of {GRASP.relative_to(ROOT)} ({MEMBERS} members a point), seed {seed}; "
             f"ran in {elapsed:.0f} s",
             f"  reachable and feasible: {len(judged)}; reachable, infeasible (mu x {NORMAL_SUM:.2f} F2 < "
             f"{FEASIBLE_MARGIN:g} m g): {len(infeas)}; unreachable: {len(unreach)}",
             f"  success rate (held, slip <= {HELD_SLIP:g} mm, true and estimated force within {100 * TRACK_TOL:.0f} %"
             f" of the target {TRACK_WINDOW[0]:g}-{TRACK_WINDOW[1]:g} s into Phase 3): {rate_text(ok, len(judged))}",
             f"  held (ignoring the force criterion): {rate_text(sum(r['held'] for r in judged), len(judged))}"]
    nr = np.array([r["normal_ratio"] for r in judged if np.isfinite(r["normal_ratio"])])
    if nr.size:
        lines.append(f"  measured sum of normal forces / F2 target: median {np.median(nr):.2f}, 5-95 % "
                     f"{np.percentile(nr, 5):.2f}-{np.percentile(nr, 95):.2f} (feasibility assumes {NORMAL_SUM:.2f})")
    lines.append("  per condition bin (reachable, feasible):")
    worst_bins = []
    for name in FACTORS:
        for lo, hi, rs in bins(judged, name):
            k = sum(r["success"] for r in rs)
            lines.append(f"    {name:<8} {lo:6.3g}-{hi:<6.3g} {rate_text(k, len(rs))}")
            if rs:
                worst_bins.append((k / len(rs), name, lo, hi, k, len(rs)))
    worst_bins.sort()
    under = [w for w in worst_bins if w[0] < 0.90]
    lines.append("  worst bins: " + "; ".join(f"{n} {lo:.3g}-{hi:.3g}: {100 * r:.1f} % ({k} of {m})"
                                                for r, n, lo, hi, k, m in worst_bins[:3]))
    target = ok >= 0.98 * len(judged) and not under
    lines.append(f"  target (>= 98 % overall, no bin under 90 %): {'met' if target else 'NOT met'}")
    if infeas:
        held = sum(r["held"] for r in infeas)
        lines.append(f"  infeasible points (not judged): held in {rate_text(held, len(infeas))}")
    if unreach:
        ended = sum(r["failed"] > 0 and bool(r["reason"]) for r in unreach)
        lines.append(f"  unreachable: attempt ended with a reason in {ended} of {len(unreach)}"
                     + ("" if ended == len(unreach) else
                        " (NOT all: " + "; ".join(f"point {r['point']} member {r['member']}: {r['cause'] or 'held'}"
                                                  for r in unreach if not r["failed"]) + ")"))
    lines.extend(load_ratio_table(judged))
    fails = [r for r in judged if not r["success"]]
    if fails:
        groups: dict = {}
        for r in fails:
            groups.setdefault(failure_class(r), []).append(r)
        lines.append(f"  failures ({len(fails)} of {len(judged)}), by class (the first that applies):")
        for cls, rs in sorted(groups.items(), key=lambda x: -len(x[1])):
            lines.append(f"    {len(rs):4d}  {cls}")
        lines.append("  worst conditions, per class (rerun each grasp alone with the command below it):")
        for cls, rs in sorted(groups.items(), key=lambda x: -len(x[1])):
            lines.append(f"    {cls}:")
            rs = sorted(rs, key=lambda r: -max((abs(e) for e in r["true_err"] + r["est_err"] if np.isfinite(e)),
                                               default=0) - (100 if r["dropped"] else 0) * r["shift_squeeze"])
            for r in rs[:3]:
                Ed = ", ".join("-" if e is None else f"{e:.1f}" for e in r["E_det"])
                lines.append(f"      R {r['radius']:.1f} at ({r['x']:+.1f}, {r['y']:+.1f}), m {r['mass']:.2f} kg, "
                             f"mu {r['mu']:.2f}, F2 {r['F2']:.1f} N: {r['cause']} (E at detection {Ed} mm)")
                lines.append(f"        {rerun_command(r, r['seed'], r['member'])}")
    return lines


def outline(radius: float, lim: float = 25.0, step: float = 1.0):
    """(xs, ys, reachable mask) on a grid, for the figure's contour of the reachable set."""
    xs = np.arange(0.0, lim + step / 2, step)
    ys = np.arange(-lim, lim + step / 2, step)
    z = np.array([[reach.reachable(radius, x, y, P_APPROACH) for x in xs] for y in ys], float)
    # the set is symmetric in x
    return np.concatenate([-xs[:0:-1], xs]), ys, np.concatenate([z[:, :0:-1], z], axis=1)


def figure(rows: list[dict], path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    judged = [r for r in rows if r["kind"] == "reachable" and r["reachable"] and r["feasible"]]
    ncol = max(BINS + 2, len(FACTORS))
    fig, axes = plt.subplots(2, ncol, figsize=(3.2 * ncol, 6.8))
    for b, (lo, hi, _) in enumerate(bins(judged, "radius")):
        ax = axes[0][b]
        for R, ls in ((lo, "-"), (hi, "--")):
            X, Y, Z = outline(R)
            ax.contour(X, Y, Z, levels=[0.5], colors="0.3", linestyles=ls, linewidths=0.9)
        ax.add_patch(plt.Rectangle((-BOX, -BOX), 2 * BOX, 2 * BOX, fill=False, ec="tab:blue", ls=":", lw=0.8))
        sel = [r for r in rows if lo <= r["radius"] <= hi if not (b < BINS - 1 and r["radius"] == hi)]
        kinds = (("success", lambda r: r["kind"] == "reachable" and r["feasible"] and r["success"], "tab:green", "o"),
                 ("failure", lambda r: r["kind"] == "reachable" and r["feasible"] and not r["success"], "tab:red", "o"),
                 ("infeasible", lambda r: r["kind"] == "reachable" and not r["feasible"], "0.6", "s"),
                 ("unreachable (ended)", lambda r: r["kind"] == "unreachable" and r["failed"], "k", "x"),
                 ("unreachable (not ended)", lambda r: r["kind"] == "unreachable" and not r["failed"], "m", "x"))
        for label, f, c, mk in kinds:
            s = [r for r in sel if f(r)]
            if s:
                ax.scatter([r["x"] for r in s], [r["y"] for r in s], s=16 if mk != "x" else 22, c=c, marker=mk,
                           label=label, alpha=0.8, linewidths=1)
        js = [r for r in judged if lo <= r["radius"] <= hi]
        k = sum(r["success"] for r in js)
        ax.set_title(f"R {lo:.0f}-{hi:.0f} mm: {100 * k / max(len(js), 1):.0f} % of {len(js)}", fontsize=9)
        ax.set_xlim(-25, 25)
        ax.set_ylim(-25, 25)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]", fontsize=8)
        if b == 0:
            ax.set_ylabel("y [mm] (finger 2 at -y)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.2)
    # success rate over radius x |x| (the position's offset from the palm's axis), per cell
    ax = axes[0][BINS]
    er, ex = bin_edges("radius"), bin_edges("|x|")
    z = np.full((BINS, BINS), np.nan)
    for i, (_, _, rs) in enumerate(bins(judged, "radius")):
        for j, (_, _, cell) in enumerate(bins(rs, "|x|")):
            if cell:
                z[j, i] = 100 * sum(r["success"] for r in cell) / len(cell)
                ax.text((er[i] + er[i + 1]) / 2, (ex[j] + ex[j + 1]) / 2, f"{z[j, i]:.0f}\nn={len(cell)}",
                        ha="center", va="center", fontsize=6)
    mesh = ax.pcolormesh(er, ex, z, cmap="RdYlGn", vmin=0, vmax=100, edgecolors="white", lw=0.5)
    fig.colorbar(mesh, ax=ax, fraction=0.05, pad=0.02).ax.tick_params(labelsize=6)
    ax.set_xlabel("radius [mm]", fontsize=8)
    ax.set_ylabel("|x| [mm]", fontsize=8)
    ax.set_title("success [%]: radius x |x|", fontsize=9)
    ax.tick_params(labelsize=7)
    for a in axes[0][BINS + 2:]:
        a.axis("off")
    ax = axes[0][BINS + 1]
    handles, labels = [], []
    for a in axes[0][:BINS]:
        h, lab = a.get_legend_handles_labels()
        for hh, ll in zip(h, lab):
            if ll not in labels:
                handles.append(hh)
                labels.append(ll)
    from matplotlib.lines import Line2D
    handles += [Line2D([], [], color="0.3", ls="-"), Line2D([], [], color="0.3", ls="--")]
    handles.append(Line2D([], [], color="tab:blue", ls=":"))
    labels += ["reachable set, bin's smallest R", "reachable set, bin's largest R",
               f"sampled box (+-{BOX:g} mm)"]
    ax.legend(handles, labels, loc="center", fontsize=8, frameon=False)
    ax.axis("off")
    for j, name in enumerate(FACTORS):
        ax = axes[1][j]
        centres, rates, err_lo, err_hi, ns = [], [], [], [], []
        for lo, hi, rs in bins(judged, name):
            k, n = sum(r["success"] for r in rs), len(rs)
            if n == 0:
                continue
            wl, wh = wilson(k, n)
            centres.append((lo + hi) / 2)
            rates.append(100 * k / n)
            err_lo.append(100 * (k / n - wl))
            err_hi.append(100 * (wh - k / n))
            ns.append(n)
        width = (bin_edges(name)[1] - bin_edges(name)[0]) * 0.8
        ax.bar(centres, rates, width=width, color="tab:green", alpha=0.6)
        ax.errorbar(centres, rates, yerr=[err_lo, err_hi], fmt="none", ecolor="k", capsize=3, lw=0.8)
        for c, rt, n in zip(centres, rates, ns):
            ax.text(c, 3, f"n={n}", ha="center", fontsize=6)
        ax.axhline(98, color="tab:blue", ls="--", lw=0.8)
        ax.axhline(90, color="tab:red", ls=":", lw=0.8)
        ax.set_ylim(0, 103)
        ax.set_xlabel(f"{name} [{UNITS[name]}]" if UNITS[name] else name, fontsize=8)
        if j == 0:
            ax.set_ylabel("success rate [%] (95 % interval)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.2, axis="y")
    fig.suptitle(f"Grasp envelope: {len(judged)} reachable, feasible grasps of stable_grasp.yaml "
                 f"(dashed: 98 % target, dotted: 90 %)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_csv(rows: list[dict], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = ["point", "member", "kind", "seed", "radius", "x", "y", "mass", "mu", "F2", "reachable", "feasible",
            "success", "held", "slip", "dropped", "failed", "phase3", "true_err", "est_err", "E_det", "normal_ratio",
            "shift_approach", "shift_squeeze", "cause", "reason"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([" ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r[c])
                        if isinstance(r[c], list) else r[c] for c in cols])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=600, help="reachable grasps (points x %d members)" % MEMBERS)
    ap.add_argument("--seed", type=int, default=0, help="seed of the design and of every point's run")
    ap.add_argument("--quick", action="store_true", help="100 reachable grasps")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "envelope.png"), help="the figure (PNG)")
    ap.add_argument("--csv", default=None, help="also write one row per grasp to this CSV file")
    a = ap.parse_args(argv)
    n = 100 if a.quick else a.grasps
    n_points = -(-n // MEMBERS)
    n_unreach = max(4, n_points // 20)
    t0 = time.perf_counter()
    pts = design(n_points, a.seed)
    far = unreachable_points(n_unreach, a.seed)
    t_design = time.perf_counter() - t0
    # compile (or load) the loop once in this process before the workers fork
    run_point({"point": pts[0], "index": 0, "kind": "reachable", "seed": 0, "members": MEMBERS})
    t1 = time.perf_counter()
    rows = run_all(pts, "reachable", a.seed, a.workers)
    rows += run_all(far, "unreachable", a.seed, a.workers, offset=n_points)
    elapsed = time.perf_counter() - t1
    for line in report(rows, a.seed, elapsed):
        print(line)
    print(f"  time: design {t_design:.1f} s, compile/load {t1 - t0 - t_design:.1f} s, grasps {elapsed:.1f} s "
          f"({1000 * elapsed / len(rows):.0f} ms a grasp, {a.workers} workers)")
    out = figure(rows, Path(a.out))
    if a.csv:
        write_csv(rows, Path(a.csv))
    print(f"wrote {out}" + (f" and {a.csv}" if a.csv else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
