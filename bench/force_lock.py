"""Benchmark of lock-aware force estimation (issue 19, item 2): Algorithm 3 (``lock: none``) against ``lock: detect``.

    python bench/force_lock.py [--members 40] [--radii 12:36:2] [--seed 0] [--modes none,detect] [--no-cost]

Random stable grasps (diagrams/stable_grasp.yaml as diagrams/ holds it now, the plant's default pose spread) over
the object radius R_o, on the compiled backend. For each ``--modes`` value the bench copies diagrams/ to a scratch
folder and sets the fingertip controller's force estimator to that mode there (the ``est_lock`` param of
lib/grasp.yaml and the ``est`` block's ``lock: $est_lock``, added to the copy when diagrams/ does not have them
yet). The measure, per finger: the true tip force (hand.Ftip1..3) averaged over 2-3 s into Phase 3 (Phase 3 starts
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
       "finger*.contact"]
WINDOW = (2.0, 3.0)                 # s into Phase 3
TOL = 0.20
LAM_LO, LAM_HI, LAM_RISE = 0.02, 0.98, 0.02


def patched_diagrams(mode: str, folder: Path) -> Path:
    """A copy of diagrams/ in ``folder`` whose fingertip controllers' estimators run ``lock: mode``."""
    dst = folder / f"diagrams_{mode}"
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
    lib.write_text(text)
    return dst / "stable_grasp.yaml"


def grade(r) -> dict:
    """Per finger: relative error of the tip force over the window, lock-zone flag; per grasp: a window exists."""
    t = np.asarray(r.t)
    dt = t[1] - t[0]
    ph = np.atleast_2d(np.asarray(r["phase.phase1"]))
    n, nt = ph.shape
    err = np.full((n, 3), np.nan)
    zone = np.zeros((n, 3), bool)
    has = np.zeros(n, bool)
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
            zone[m, i - 1] = (LAM_LO < lam[kc] < LAM_HI) or (lam[w].mean() - lam[kc] > LAM_RISE)
    return {"err": err, "zone": zone, "has": has}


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
        out[R] = grade(r)
        last = r
        if dump is not None:
            np.savez_compressed(Path(dump) / f"{path.parent.name}_R{R:g}.npz", t=r.t,
                                **{k: np.asarray(r[k]) for k in r.names})
        print(f"  R_o {R:g} mm: {wall:.1f} s", flush=True)
    return out, (walls / ticks if ticks else float("nan")), last


def summarize(res: dict) -> dict:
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
    """us per tick of ForceEstimator's compiled kernels, lock none and detect, on finger 1's inputs of the grasp
    (one member, the grasp's est settings: guard 5, N 10)."""
    from numba import njit

    from blocks.force import ForceEstimator
    from sim.jit import jit_kernel
    E = np.ascontiguousarray(np.atleast_2d(np.asarray(result["hand.E1"]))[0], dtype=float)
    L = np.ascontiguousarray(np.atleast_2d(np.asarray(result["hand.L1"]))[0], dtype=float)
    C = np.ascontiguousarray(np.atleast_2d(np.asarray(result["finger1.contact"]))[0], dtype=np.bool_)
    out = {}
    for mode in ("none", "detect"):
        b = ForceEstimator(guard=5, N=10, finger=1, lock=mode)
        b.configure(1e-3)
        p = b.params()
        fo, fu = jit_kernel(b.output_kernel), jit_kernel(b.update_kernel)

        @njit
        def loop(x, p, C, L, E):
            acc = 0.0
            for k in range(L.shape[0]):
                y = fo(0.0, x, p, C[k], L[k], E[k], False)
                acc += y[0]
                fu(0.0, x, p, C[k], L[k], E[k], False)
            return acc

        best = float("inf")
        for _ in range(repeat + 1):
            x = b.init(1)[0].copy()
            t0 = time.perf_counter()
            loop(x, p, C, L, E)
            best = min(best, time.perf_counter() - t0)
        out[mode] = best / len(L) * 1e6
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=40, help="grasps per radius")
    ap.add_argument("--radii", default="12:36:2", help="first:last:step or a comma list, mm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modes", default="none,detect")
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
    modes = a.modes.split(",")
    results, tick_cost, last = {}, {}, None
    with tempfile.TemporaryDirectory(prefix="force_lock_") as tmp:
        for mode in modes:
            print(f"lock: {mode}", flush=True)
            path = patched_diagrams(mode, Path(tmp))
            results[mode], tick_cost[mode], last = run_mode(path, radii, a.members, a.seed, a.duration,
                                                             a.dump)
    print(f"\n{a.members} grasps per radius, R_o = {', '.join(f'{r:g}' for r in radii)} mm, seed {a.seed}; "
          f"true tip force mean over {WINDOW[0]:g}-{WINDOW[1]:g} s into Phase 3 within {TOL:.0%} of its target")
    summ = {m: summarize(results[m]) for m in modes}
    head = "| | " + " | ".join(f"lock: {m}" for m in modes) + " |"
    print(head)
    print("|---" * (len(modes) + 1) + "|")
    rows = [("grasps, all three fingers within 20 %", lambda s: f"{s['grasp_ok']:.1%} of {s['grasps']}"
             + (f" ({s['no_window']} without the window)" if s["no_window"] else "")),
            ("... of the grasps that reached 3 s of Phase 3", lambda s: f"{s['grasp_ok_p3']:.1%} of "
             f"{s['grasps'] - s['no_window']}"),
            ("fingers within 20 %", lambda s: f"{s['finger_ok']:.1%}")]
    for i in (1, 2, 3):
        rows.append((f"finger {i} within 20 % (median abs error)",
                     lambda s, i=i: f"{s[f'f{i}'][0]:.1%} of {s[f'f{i}'][1]} ({s[f'f{i}_medabs']:.3f})"))
        rows.append((f"finger {i} in the lock zone",
                     lambda s, i=i: f"{s[f'f{i}_zone'][0]:.1%} of {s[f'f{i}_zone'][1]} "
                                    f"({s[f'f{i}_zone_medabs']:.3f})"))
    rows.append(("lock-zone fingers within 20 % (median / p95 abs error)",
                 lambda s: f"{s['zone_all'][0]:.1%} of {s['zone_all'][1]} ({s['zone_medabs']:.3f} / "
                           f"{s['zone_p95']:.3f})"))
    for name, f in rows:
        print(f"| {name} | " + " | ".join(f(summ[m]) for m in modes) + " |")
    print("\nper radius: grasps with all three within 20 % (lock-zone fingers within 20 %, of)")
    print("| R_o mm | " + " | ".join(modes) + " |")
    print("|---" * (len(modes) + 1) + "|")
    for R in radii:
        cells = []
        for m in modes:
            s = summarize({R: results[m][R]})
            cells.append(f"{s['grasp_ok']:.0%} ({s['zone_all'][0]:.0%} of {s['zone_all'][1]})")
        print(f"| {R:g} | " + " | ".join(cells) + " |")
    if not a.no_cost and last is not None:
        k = kernel_cost(last)
        grasp_us = min(v for v in tick_cost.values()) * 1e6
        extra = 3 * (k["detect"] - k["none"])
        print(f"\ncost per tick (compiled, one member): Algorithm 3 {k['none'] * 1e3:.1f} ns, detect "
              f"{k['detect'] * 1e3:.1f} ns; the grasp {grasp_us:.2f} us per member-tick (ensemble wall time); "
              f"three estimators' extra {extra * 1e3:.1f} ns = {extra / grasp_us:.1%} of a grasp tick (budget 5 %)")
        for m in modes:
            print(f"  grasp wall per member-tick with lock: {m}: {tick_cost[m] * 1e6:.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
