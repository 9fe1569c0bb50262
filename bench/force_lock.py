"""Benchmark of lock-aware force estimation (issue 19, item 2): Algorithm 3 (``lock: none``) against ``lock: detect``,
each with the weight tare at the lift off and on.

    python bench/force_lock.py [--members 40] [--radii 12:36:2] [--seed 0] [--modes none,detect] [--tares 0,0.2]
                               [--tare-hold true] [--vertical=0,-0.12] [--no-cost]

Random stable grasps (diagrams/stable_grasp.yaml as diagrams/ holds it now, the plant's default pose spread) over
the object radius R_o, on the compiled backend. For each ``--modes`` value the bench copies diagrams/ to a scratch
folder and sets the fingertip controller's force estimator to that mode there (the ``est_lock`` param of
lib/grasp.yaml and the ``est`` block's ``lock: $est_lock``, added to the copy when diagrams/ does not have them
yet), and the weight tare (``--tares``, s; 0 = off): the copy's fingertip_controller gets the input ``lift`` (->
est.lift) and the params ``est_tare`` / ``est_tare_hold`` (-> est.tare, est.tare_hold), and stable_grasp.yaml the
wires lift.y -> finger1..3.lift (TARE_LIB / TARE_WIRES below: the exact lines).
``--vertical`` (comma list of kappa, 0 = off) sets the copy's ``est_vertical`` param (-> est.vertical, added as
VERTICAL_LIB when diagrams/ has no such param).

Only reachable objects count: the plant draws each member's object position within +-spread; the bench logs it
(hand.obj at the first tick) and classifies the member with blocks.hand.reach.reachable(R_o, x, y, P_approach)
(an unreachable object is the approach's limit, not the force loop's). The headline: per radius and overall, the
fraction of reachable grasps with every finger's true tip force within 20 % of its target.

The measure, per finger: the true tip force (hand.Ftip1..3) averaged over 2-3 s into Phase 3 (Phase 3 starts
where phase.phase1 >= 3) against its target (vf.Fd1..3) over the same second; within 20 % counts. A finger is in
the lock zone when hand.lam at its detected contact lies in (0.02, 0.98) or lam rises by more than 0.02 from the
contact to the window (the lock engages during the squeeze); those are reported separately. A grasp passes when
all three fingers are within 20 %; a grasp without 3 s of Phase 3 inside the run counts as failed and is listed.

The cost: both estimators' compiled kernels (output then update, one member) timed in a numba loop over the inputs
one finger saw in a grasp, per tick, against the grasp's own compiled cost per member-tick (the ensemble's wall time
over members x ticks, measured here). The budget: three estimators' extra cost at most 5 % of a grasp tick.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402

LOG = ["hand.Ftip*", "vf.Fd*", "phase.phase1", "hand.lam*", "hand.lock*", "hand.E*", "hand.L*",
       "finger*.contact", "hand.obj", "lift.y", "hand.Lcontact*"]
#: the lines the tare adds to lib/grasp.yaml's fingertip_controller (params, inputs, the est block) and the wires
#: it adds to stable_grasp.yaml
TARE_LIB = {
    "param": "      est_tare: 0.0                 # s, weight tare at the lift (docs/force.md): 0 = off\n"
             "      est_tare_hold: true           # hold F during the tare window (false: a plain re-latch)\n",
    "input": "      lift: est.lift\n",
    "est": ", tare: $est_tare, tare_hold: $est_tare_hold",
}
#: the lines the statics' vertical term adds to lib/grasp.yaml's fingertip_controller (a param, the est block's arg)
VERTICAL_LIB = {
    "param": "      est_vertical: 0.0             # kappa = F_z/F_tip of the statics' vertical term: 0 = off\n",
    "est": ", vertical: $est_vertical",
}
TARE_WIRES = "  - lift.y -> finger1.lift\n  - lift.y -> finger2.lift\n  - lift.y -> finger3.lift\n"
WINDOW = (2.0, 3.0)                 # s into Phase 3
TOL = 0.20
LAM_LO, LAM_HI, LAM_RISE = 0.02, 0.98, 0.02


def patched_diagrams(mode: str, folder: Path, tare: float = 0.0, hold: bool = True, vertical: float = 0.0) -> Path:
    """A copy of diagrams/ in ``folder`` whose fingertip controllers' estimators run ``lock: mode``, the tare
    (``tare`` s, 0: off; wired only when diagrams/ does not wire it yet) and the statics' vertical term
    (``vertical`` = kappa, 0: off; VERTICAL_LIB adds the param when diagrams/ does not have it)."""
    dst = folder / f"diagrams_{mode}_{tare:g}_{int(hold)}_{vertical:g}"
    shutil.copytree(ROOT / "diagrams", dst)
    lib = dst / "lib" / "grasp.yaml"
    text = lib.read_text()
    if "est_lock:" not in text:
        text, n = re.subn(r"^(\s*)(est_statics:[^\n]*\n)", r"\1\2\1est_lock: none                # lock-aware "
                          r"force estimation: none (Algorithm 3) or detect\n", text, count=1, flags=re.M)
        if n != 1:
            raise SystemExit("bench/force_lock.py: no est_statics param in lib/grasp.yaml to add est_lock beside")
        text, n = re.subn(r"(est: \{type: ForceEstimator,[^}]*?)(\})", r"\1, lock: $est_lock\2", text, count=1,
                          flags=re.S)
        if n != 1:
            raise SystemExit("bench/force_lock.py: no `est: {type: ForceEstimator, ...}` line in lib/grasp.yaml")
    text, n = re.subn(r"^(\s*est_lock:\s*)\S+", rf"\g<1>{mode}", text, count=1, flags=re.M)
    top = dst / "stable_grasp.yaml"
    if "est_tare:" not in text:
        text, n1 = re.subn(r"^(\s*est_lock:[^\n]*\n)", lambda m: m.group(1) + TARE_LIB["param"], text, count=1,
                           flags=re.M)
        text, n2 = re.subn(r"^(\s*enter3: \[force.reset, align.reset\]\n)", lambda m: m.group(1) + TARE_LIB["input"],
                           text, count=1, flags=re.M)
        text, n3 = re.subn(r"(est: \{type: ForceEstimator,[^}]*?)(\})", lambda m: m.group(1) + TARE_LIB["est"] + "}",
                           text, count=1, flags=re.S)
        if (n1, n2, n3) != (1, 1, 1):
            raise SystemExit("bench/force_lock.py: lib/grasp.yaml's fingertip_controller is not as expected")
        grasp = top.read_text()
        grasp, n4 = re.subn(r"^(  - lift.y -> hand.lift\n)", lambda m: m.group(1) + TARE_WIRES, grasp, count=1,
                            flags=re.M)
        if n4 != 1:
            raise SystemExit("bench/force_lock.py: no `- lift.y -> hand.lift` wire in stable_grasp.yaml")
        top.write_text(grasp)
    if "est_vertical:" not in text:
        text, n1 = re.subn(r"^(\s*est_lock:[^\n]*\n)", lambda m: m.group(1) + VERTICAL_LIB["param"], text, count=1,
                           flags=re.M)
        text, n2 = re.subn(r"(est: \{type: ForceEstimator,[^}]*?)(\})", lambda m: m.group(1) + VERTICAL_LIB["est"]
                           + "}", text, count=1, flags=re.S)
        if (n1, n2) != (1, 1):
            raise SystemExit("bench/force_lock.py: lib/grasp.yaml's fingertip_controller is not as expected")
    text = re.sub(r"^(\s*est_vertical:\s*)\S+", rf"\g<1>{vertical:g}", text, count=1, flags=re.M)
    text = re.sub(r"^(\s*est_tare:\s*)\S+", rf"\g<1>{tare:g}", text, count=1, flags=re.M)
    text = re.sub(r"^(\s*est_tare_hold:\s*)\S+", rf"\g<1>{str(hold).lower()}", text, count=1, flags=re.M)
    lib.write_text(text)
    return top


def grade(r, R: float, P_approach: float) -> dict:
    """Per finger: relative error of the tip force over the window, lock-zone flag, the load-cell change over
    0.2 s from the lift (dL, N: what a tare sees) and the vertical share of L_contact before the lift; per grasp:
    a window exists, the object is reachable (its start position)."""
    from blocks.hand.reach import reachable
    t = np.asarray(r.t)
    dt = t[1] - t[0]
    ph = np.atleast_2d(np.asarray(r["phase.phase1"]))
    n, nt = ph.shape
    err = np.full((n, 3), np.nan)
    zone = np.zeros((n, 3), bool)
    has = np.zeros(n, bool)
    obj = np.asarray(r["hand.obj"]).reshape(n, 4, nt)
    reach = np.array([reachable(R, obj[m, 0, 0], obj[m, 1, 0], P_approach) for m in range(n)])
    dL = np.full((n, 3), np.nan)
    lift = np.atleast_2d(np.asarray(r["lift.y"]))
    for m in range(n):
        in3 = ph[m] >= 3
        if not in3.any():
            continue
        k3 = int(np.argmax(in3))
        w = slice(k3 + int(round(WINDOW[0] / dt)), k3 + int(round(WINDOW[1] / dt)))
        if w.stop > nt:
            continue
        has[m] = True
        for i in (1, 2, 3):
            c = np.atleast_2d(np.asarray(r[f"finger{i}.contact"]))[m]
            kc = int(np.argmax(c))
            lam = np.atleast_2d(np.asarray(r[f"hand.lam{i}"]))[m]
            Ft = np.atleast_2d(np.asarray(r[f"hand.Ftip{i}"]))[m, w].mean()
            Fd = np.atleast_2d(np.asarray(r[f"vf.Fd{i}"]))[m, w].mean()
            err[m, i - 1] = Ft / Fd - 1.0
            if (lift[m] > 0.5).any():
                kl = int(np.argmax(lift[m] > 0.5))
                Li = np.atleast_2d(np.asarray(r[f"hand.L{i}"]))[m]
                if kl >= 50 and kl + 200 <= nt:
                    dL[m, i - 1] = Li[kl + 100:kl + 200].mean() - Li[kl - 50:kl].mean()
            zone[m, i - 1] = (LAM_LO < lam[kc] < LAM_HI) or (lam[w].mean() - lam[kc] > LAM_RISE)
    return {"err": err, "zone": zone, "has": has, "reach": reach, "dL": dL}


def run_mode(path: Path, radii, members: int, seed: int, duration: float, dump=None) -> tuple[dict, float, dict]:
    """{radius: grade}, the wall seconds per member-tick of the runs (after the first) and the last result."""
    out, walls, ticks, last = {}, 0.0, 0, None
    for i, R in enumerate(radii):
        d = sim.load(path, overrides=[f"params.R_o={R:g}"])
        t0 = time.perf_counter()
        r = sim.run(d, ensemble=members, seed=seed, backend="compiled", log=LOG,
                    duration=max(duration, d.duration))
        wall = time.perf_counter() - t0
        if i:                           # the first run pays the compilation (or the cache load)
            walls += wall
            ticks += members * len(r.t)
        out[R] = grade(r, R, float(d.blocks["phase"].P_approach))
        last = r
        if dump is not None:
            np.savez_compressed(Path(dump) / f"{path.parent.name}_R{R:g}.npz", t=r.t,
                                **{k: np.asarray(r[k]) for k in r.names})
        print(f"  R_o {R:g} mm: {wall:.1f} s", flush=True)
    return out, (walls / ticks if ticks else float("nan")), last


def summarize(res: dict, reachable_only: bool = False) -> dict:
    if reachable_only:
        res = {R: {k: v[g["reach"]] for k, v in g.items()} for R, g in res.items()}
    err = np.concatenate([g["err"] for g in res.values()])
    zone = np.concatenate([g["zone"] for g in res.values()])
    has = np.concatenate([g["has"] for g in res.values()])
    ok = np.abs(err) <= TOL
    s = {"grasps": len(has), "no_window": int((~has).sum()),
         "grasp_ok": float((ok.all(axis=1) & has).mean())}
    for i in range(3):
        sel = has
        z = has & zone[:, i]
        s[f"f{i + 1}"] = (float(ok[sel, i].mean()), int(sel.sum()))
        s[f"f{i + 1}_zone"] = (float(ok[z, i].mean()) if z.any() else float("nan"), int(z.sum()))
        s[f"f{i + 1}_zone_medabs"] = float(np.median(np.abs(err[z, i]))) if z.any() else float("nan")
        s[f"f{i + 1}_medabs"] = float(np.median(np.abs(err[sel, i])))
    zall = has[:, None] & zone
    s["zone_all"] = (float(ok[zall].mean()) if zall.any() else float("nan"), int(zall.sum()))
    s["zone_medabs"] = float(np.median(np.abs(err[zall]))) if zall.any() else float("nan")
    s["zone_p95"] = float(np.percentile(np.abs(err[zall]), 95)) if zall.any() else float("nan")
    s["finger_ok"] = float(ok[has].mean())
    s["grasp_ok_p3"] = float(ok[has].all(axis=1).mean())
    return s


def kernel_cost(result, repeat: int = 5) -> dict:
    """us per tick of ForceEstimator's compiled kernels, lock none / detect, tare off / on (0.2 s), on finger 1's
    inputs of the grasp and its lift (one member, the grasp's est settings: guard 5, N 10)."""
    from numba import njit

    from blocks.force import ForceEstimator
    from sim.jit import jit_kernel
    E = np.ascontiguousarray(np.atleast_2d(np.asarray(result["hand.E1"]))[0], dtype=float)
    L = np.ascontiguousarray(np.atleast_2d(np.asarray(result["hand.L1"]))[0], dtype=float)
    C = np.ascontiguousarray(np.atleast_2d(np.asarray(result["finger1.contact"]))[0], dtype=np.bool_)
    U = np.ascontiguousarray(np.atleast_2d(np.asarray(result["lift.y"]))[0] > 0.5, dtype=np.bool_)
    out = {}
    for mode in ("none", "detect"):
        for tare in (0.0, 0.2):
            b = ForceEstimator(guard=5, N=10, finger=1, lock=mode, tare=tare)
            b.configure(1e-3)
            p = b.params()
            fo, fu = jit_kernel(b.output_kernel), jit_kernel(b.update_kernel)

            @njit
            def loop(x, p, C, L, E, U):
                acc = 0.0
                for k in range(L.shape[0]):
                    y = fo(0.0, x, p, C[k], L[k], E[k], False, U[k])
                    acc += y[0]
                    fu(0.0, x, p, C[k], L[k], E[k], False, U[k])
                return acc

            best = float("inf")
            for _ in range(repeat + 1):
                x = b.init(1)[0].copy()
                t0 = time.perf_counter()
                loop(x, p, C, L, E, U)
                best = min(best, time.perf_counter() - t0)
            out[(mode, tare)] = best / len(L) * 1e6
    return out


def _label(cfg) -> str:
    mode, tare, hold, vertical = cfg
    s = f"{mode}, tare {tare:g} s" + ("" if tare == 0 or hold else " (no hold)") if tare else f"{mode}, tare off"
    return s + (f", vertical {vertical:g}" if vertical else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=40, help="grasps per radius")
    ap.add_argument("--radii", default="12:36:2", help="first:last:step or a comma list, mm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modes", default="none,detect")
    ap.add_argument("--tares", default="0,0.2", help="comma list of tare windows, s (0: off)")
    ap.add_argument("--tare-hold", default="true", help="true, false or both: hold F during the tare window")
    ap.add_argument("--vertical", default="0", help="comma list of kappa = F_z/F_tip for the statics' vertical term "
                    "(ForceEstimator vertical; 0: off)")
    ap.add_argument("--duration", type=float, default=11.0,
                    help="s, at least (the diagram's when longer): room for 3 s of Phase 3 after a slow approach")
    ap.add_argument("--dump", help="folder: save every run's logged signals there (npz per mode and radius)")
    ap.add_argument("--no-cost", action="store_true", help="skip the kernel timing")
    a = ap.parse_args(argv)
    if ":" in a.radii:
        lo, hi, st = (float(v) for v in a.radii.split(":"))
        radii = list(np.arange(lo, hi + st / 2, st))
    else:
        radii = [float(v) for v in a.radii.split(",")]
    holds = {"true": [True], "false": [False], "both": [True, False]}[a.tare_hold]
    cfgs = []
    for mode in a.modes.split(","):
        for tare in (float(v) for v in a.tares.split(",")):
            for hold in (holds if tare > 0 else [True]):
                for v in (float(x) for x in a.vertical.split(",")):
                    cfgs.append((mode, tare, hold, v))
    results, tick_cost, last = {}, {}, None
    with tempfile.TemporaryDirectory(prefix="force_lock_") as tmp:
        for cfg in cfgs:
            print(_label(cfg), flush=True)
            path = patched_diagrams(cfg[0], Path(tmp), cfg[1], cfg[2], cfg[3])
            results[cfg], tick_cost[cfg], last = run_mode(path, radii, a.members, a.seed, a.duration, a.dump)
    print(f"\n{a.members} grasps per radius, R_o = {', '.join(f'{r:g}' for r in radii)} mm, seed {a.seed}; "
          f"true tip force mean over {WINDOW[0]:g}-{WINDOW[1]:g} s into Phase 3 within {TOL:.0%} of its target")
    summ = {c: summarize(results[c]) for c in cfgs}
    rsum = {c: summarize(results[c], reachable_only=True) for c in cfgs}
    print("| | " + " | ".join(_label(c) for c in cfgs) + " |")
    print("|---" * (len(cfgs) + 1) + "|")
    rows = [("reachable grasps, all three fingers within 20 %", lambda c: f"{rsum[c]['grasp_ok']:.1%} of "
             f"{rsum[c]['grasps']}"),
            ("all grasps, all three fingers within 20 %", lambda c: f"{summ[c]['grasp_ok']:.1%} of "
             f"{summ[c]['grasps']}" + (f" ({summ[c]['no_window']} without the window)" if summ[c]["no_window"]
                                       else "")),
            ("reachable grasps without 3 s of Phase 3", lambda c: f"{rsum[c]['no_window']}"),
            ("fingers of reachable grasps within 20 %", lambda c: f"{rsum[c]['finger_ok']:.1%}")]
    for i in (1, 2, 3):
        rows.append((f"finger {i} within 20 % (median abs error), reachable",
                     lambda c, i=i: f"{rsum[c][f'f{i}'][0]:.1%} ({rsum[c][f'f{i}_medabs']:.3f})"))
    rows.append(("lock-zone fingers within 20 % (median / p95 abs error), reachable",
                 lambda c: f"{rsum[c]['zone_all'][0]:.1%} of {rsum[c]['zone_all'][1]} ({rsum[c]['zone_medabs']:.3f}"
                           f" / {rsum[c]['zone_p95']:.3f})"))
    rows.append(("load-cell change 0.1-0.2 s after the lift, median / p95 |dL| N (what a tare adds)",
                 lambda c: "{:.3f} / {:.3f}".format(*_dl(results[c]))))
    for name, f in rows:
        print(f"| {name} | " + " | ".join(f(c) for c in cfgs) + " |")
    print("\nper radius: reachable grasps with all three fingers within 20 % (of reachable; all members)")
    print("| R_o mm | " + " | ".join(_label(c) for c in cfgs) + " |")
    print("|---" * (len(cfgs) + 1) + "|")
    for R in radii:
        cells = []
        for c in cfgs:
            s = summarize({R: results[c][R]}, reachable_only=True) if results[c][R]["reach"].any() else None
            n_all = len(results[c][R]["reach"])
            cells.append(f"{s['grasp_ok']:.0%} of {s['grasps']}/{n_all}" if s else f"- of 0/{n_all}")
        print(f"| {R:g} | " + " | ".join(cells) + " |")
    if not a.no_cost and last is not None:
        k = kernel_cost(last)
        grasp_us = min(v for v in tick_cost.values()) * 1e6
        print("\ncost per tick (compiled, one member, ns): " + ", ".join(
            f"{m} tare {'on' if t else 'off'} {v * 1e3:.1f}" for (m, t), v in k.items())
              + f"; the grasp {grasp_us:.2f} us per member-tick (ensemble wall time)")
        for m in ("none", "detect"):
            extra = 3 * (k[(m, 0.2)] - k[(m, 0.0)])
            print(f"  lock {m}: three estimators' tare extra {extra * 1e3:.1f} ns = {extra / grasp_us:.1%} of a "
                  f"grasp tick")
        both = 3 * (k[("detect", 0.2)] - k[("none", 0.0)])
        print(f"  lock detect + tare against Algorithm 3: {both * 1e3:.1f} ns = {both / grasp_us:.1%}")
        for c in cfgs:
            print(f"  grasp wall per member-tick with {_label(c)}: {tick_cost[c] * 1e6:.2f} us")
    return 0


def _dl(res) -> tuple[float, float]:
    d = np.concatenate([g["dL"][g["reach"] & g["has"]].ravel() for g in res.values()])
    d = np.abs(d[np.isfinite(d)])
    return (float(np.median(d)), float(np.percentile(d, 95))) if d.size else (float("nan"), float("nan"))


if __name__ == "__main__":
    sys.exit(main())
