"""Off-axis objects pushed out during the squeeze (issue 19): the grasp envelope of bench/envelope.py against any
diagram and extra ``--set`` overrides, with the rates per |x| and radius bin and the push across the palm.

    python bench/offaxis.py                                   # diagrams/stable_grasp.yaml, 600 grasps, seed 0
    python bench/offaxis.py --diagram /tmp/offaxis/diagrams/stable_grasp.yaml --set 'blocks.vf.point=circumcentre'
    python bench/offaxis.py --grasps 200 --set 'params.grip=0.2' --set 'params.lift_after=2.0' --csv /tmp/o.csv
    python bench/offaxis.py --phases 30                       # where the push happens: alignment, ramp, to the lift

The design, the members, the seeds and the judgement are bench/envelope.py's (imported: ``design``, ``judge``,
``feasible``, ``failure_class``), so the same ``--seed`` and ``--grasps`` give the same conditions and the numbers
compare with its report; only the diagram and the overrides differ. Only the reachable grasps are run (the
unreachable ones are envelope.py's business). Prints the success rate overall, per |x| bin and per radius bin,
the failure classes, and the median push across the palm (``shift_squeeze``: the object's centre from the Phase 3
entry to the lift) of the held and the dropped grasps per |x| bin.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _envelope():
    spec = importlib.util.spec_from_file_location("envelope", ROOT / "bench" / "envelope.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["envelope"] = mod
    spec.loader.exec_module(mod)
    return mod


env = _envelope()


def configure(diagram: Path, extra: list[str]) -> None:
    """Point bench/envelope.py's runner at ``diagram`` with ``extra`` overrides after each point's own (the workers
    are forked, so they inherit this)."""
    base = env.overrides
    env.GRASP = Path(diagram).resolve()
    if getattr(base, "_offaxis", False):
        base = base._base
    def overrides(p, _base=base):        # noqa: E306
        return _base(p) + list(extra)
    overrides._offaxis, overrides._base = True, base
    env.overrides = overrides


def summary(rows: list[dict]) -> list[str]:
    judged = [r for r in rows if r["reachable"] and r["feasible"]]
    ok = sum(r["success"] for r in judged)
    held = sum(r["held"] for r in judged)
    lines = [f"  success: {env.rate_text(ok, len(judged))}",
             f"  held:    {env.rate_text(held, len(judged))}"]
    for name in ("|x|", "radius"):
        for lo, hi, rs in env.bins(judged, name):
            k = sum(r["success"] for r in rs)
            h = sum(r["held"] for r in rs)
            sh = np.array([r["shift_squeeze"] for r in rs if np.isfinite(r["shift_squeeze"])])
            med = f"{np.median(sh):5.1f}" if sh.size else "    -"
            p90 = f"{np.percentile(sh, 90):5.1f}" if sh.size else "    -"
            lines.append(f"    {name:<7}{lo:5.3g}-{hi:<5.3g} success {env.rate_text(k, len(rs))}; held {h}; "
                         f"push median {med} mm, 90 % {p90} mm")
    fails = [r for r in judged if not r["success"]]
    groups: dict = {}
    for r in fails:
        groups.setdefault(env.failure_class(r), []).append(r)
    lines.append(f"  failures ({len(fails)} of {len(judged)}):")
    for cls, rs in sorted(groups.items(), key=lambda x: -len(x[1])):
        lines.append(f"    {len(rs):4d}  {cls}")
        for r in sorted(rs, key=lambda r: -abs(r["x"]))[:2]:
            lines.append(f"          R {r['radius']:.1f} at ({r['x']:+.1f}, {r['y']:+.1f}), m {r['mass']:.2f}, "
                         f"mu {r['mu']:.2f}, F2 {r['F2']:.1f}: {r['cause']}  [seed {r['seed']} member {r['member']}]")
    return lines


def push_phases(diagram: Path, extra: list[str], n_points: int = 30, seed: int = 0, min_x: float = 7.5) -> list[str]:
    """Where the push happens, on the first ``n_points`` feasible design points with |x| > ``min_x`` (both members,
    compiled): the object's displacement in the palm plane in the first 0.1 s of Phase 3, from the Phase 3 entry
    to ``squeeze.aligned`` (the rotations' alignment), over the 0.5 s after it (the ramp) and from there to the
    lift; medians (mm), of all and of the dropped grasps."""
    import sim
    pts = env.design(n_points * 20, seed)
    sel = [(i, p) for i, p in enumerate(pts) if abs(p["x"]) > min_x and env.feasible(p["mass"], p["mu"], p["F2"])]
    rows = []
    for i, p in sel[:n_points]:
        r = sim.run(sim.load(diagram, overrides=env.overrides(p)), ensemble=env.MEMBERS, seed=seed * 100_000 + i,
                    backend="compiled")
        for k in range(env.MEMBERS):
            def g(name):
                return np.asarray(r[name])[k]
            k3 = int(np.flatnonzero(g("phase.phase1") > 2.5)[0])
            al = np.flatnonzero(g("squeeze.aligned") > 0.5)
            kl = int(np.flatnonzero(g("lift.y") > 0.5)[0])
            ka = min(int(al[0]) if al.size else kl, kl)
            kr = min(ka + 500, kl)
            xy = g("hand.obj")[:2]

            def shift(a, b):
                return float(np.hypot(*(xy[:, b] - xy[:, a])))
            rows.append((shift(k3, min(k3 + 100, kl)), shift(k3, ka), shift(ka, kr), shift(kr, kl),
                         (ka - k3) * float(r.t[1] - r.t[0]), env.judge(r, k)["held"]))
    a = np.array(rows, float)
    out = [f"  push by stage, {len(a)} grasps with |x| > {min_x:g} mm (medians, mm; 90 % in brackets):"]
    for what, m in (("all", np.ones(len(a), bool)), ("dropped", a[:, 5] == 0)):
        if m.any():
            b = a[m]
            out.append(f"    {what:<8} n {m.sum():3d}: first 0.1 s {np.median(b[:, 0]):.1f}; to aligned "
                       f"{np.median(b[:, 1]):.1f} ({np.percentile(b[:, 1], 90):.1f}) after "
                       f"{np.median(b[:, 4]):.2f} s; ramp {np.median(b[:, 2]):.1f} ({np.percentile(b[:, 2], 90):.1f}); "
                       f"ramp end to lift {np.median(b[:, 3]):.1f}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--diagram", default=str(ROOT / "diagrams" / "stable_grasp.yaml"))
    ap.add_argument("--set", action="append", default=[], dest="sets", help="extra override (repeatable)")
    ap.add_argument("--grasps", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--csv", default=None)
    ap.add_argument("--phases", type=int, default=0, metavar="N",
                    help="instead: where the push happens, on N off-axis points (|x| > 7.5 mm)")
    a = ap.parse_args(argv)
    configure(Path(a.diagram), a.sets)
    if a.phases:
        for line in push_phases(env.GRASP, a.sets, a.phases, a.seed):
            print(line)
        return 0
    pts = env.design(-(-a.grasps // env.MEMBERS), a.seed)
    t0 = time.perf_counter()
    env.run_point({"point": pts[0], "index": 0, "kind": "reachable", "seed": 0, "members": env.MEMBERS})
    t1 = time.perf_counter()
    rows = env.run_all(pts, "reachable", a.seed, a.workers)
    print(f"offaxis: {len(rows)} grasps of {a.diagram} {' '.join(a.sets)} (seed {a.seed}); compile/load "
          f"{t1 - t0:.0f} s, grasps {time.perf_counter() - t1:.0f} s")
    for line in summary(rows):
        print(line)
    if a.csv:
        env.write_csv(rows, Path(a.csv))
        print(f"wrote {a.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
