"""Ablations of the stable grasp: the paper's literal (faithful) modes against the recommended ones.

    python bench/ablations.py [--members N] [--seed S] [--duration T] [--only NAME,NAME] [--markdown]

Each variant is diagrams/stable_grasp.yaml with ``--set`` overrides (printed in the table, so any row can be rerun
with ``graspsim run diagrams/stable_grasp.yaml --set ...``; the Kalman row replaces the estimator block inside the
fingertip controller of lib/grasp.yaml through ``--set subsystems.fingertip_controller.blocks.est=...``). Per
variant and member, measured on the plant's ground truth:

- held: Phase 3 reached, the object not dropped and its slip after the lift <= 5 mm;
- slip: mm the object slid down after the support went away (max over the members);
- force error 2 s into Phase 3: RMS of F_est - F_d and of the true tip force - F_d to the end of the run, worst
  finger (N; max over the members);
- toggles: changes of the fingertip controllers' contact outputs after the first detection (a latched detector
  makes none), and phase changes beyond the two (1 -> 2 -> 3) each finger needs;
- bad targets: Phase 3 samples with a negative F_d,1 or F_d,3, or with the virtual frame invalid.

Timing: every variant's run time is printed as a ratio to the recommended run's, measured in the same process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from reports.grasp_criteria import first, member_getter  # noqa: E402
from reports.grasp_summary import grasp_metrics  # noqa: E402

GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
FINGERS = (1, 2, 3)
K_CONSTANT = 1.6       # N per N: the straight finger's contact gain, used at every E by the "constant" variant


def per_finger(key, value):
    return [f"blocks.finger{i}.{key}={value}" for i in FINGERS]


#: the fingertip controller's estimator replaced by the Kalman one, with the same latch, guard and statics
KALMAN = ("subsystems.fingertip_controller.blocks.est={type: KalmanForceEstimator, finger: $finger, latch: $latch, "
          "guard: $est_guard, statics: $est_statics}")

#: the paper's Phase 3: the user force handed to the frame at once, the force loop's one lower limit throughout
PAPER_SQUEEZE = ["params.grip=.inf", "params.u_min_align=-0.3"]

#: name -> (what it changes, --set overrides)
VARIANTS = {
    "recommended": ("as shipped: latched, FIFO, checked projection, obtuse, nominal statics, Algorithm 3", []),
    "unlatched": ("contact and L_ch not latched (the paper's stateless Algorithms 2-3)", per_finger("latch", "false")),
    "unlatched-hold": ("un-latched, with Phase 2 holding E_stop by the position loop (the finger pulls back)",
                       per_finger("latch", "false") + ["params.hold_gain=1"]),
    "literal-shift": ("Algorithm 3's shift as printed (every slot = the newest L)", per_finger("est_shift", "literal")),
    "abs-projection": ("Eq. 7 with abs(), no validity guard", ["blocks.vf.projection=abs"]),
    "acute-angles": ("Eqs. 9-10 fed acute (deviation) angles", ["blocks.vf.convention=acute"]),
    "measured-angles": ("Eqs. 9-10 on the rotation encoders (the paper) instead of the desired angles",
                        ["blocks.vf.angles=measured"]),
    "constant-statics": (f"K^ = {K_CONSTANT:g} N/N at every E instead of the nominal curve",
                         per_finger("est_statics", K_CONSTANT)),
    "phase2-hold": ("Phase 2 holds E_stop with the position loop instead of a zero command", ["params.hold_gain=1"]),
    "no-guard": ("Algorithm 3 averages up to the detection (guard 0)", per_finger("est_guard", 0)),
    "kalman": ("KalmanForceEstimator instead of Algorithm 3", [KALMAN]),
    "two-sided": ("Algorithm 2 two-sided (side: both): a reading below the band is contact too",
                  per_finger("side", "both")),
    "paper-squeeze": ("F2 from the Phase 3 entry and one retreat limit (no light grip, no fast retreat to align)",
                      PAPER_SQUEEZE),
    "paper-literal": ("all of the paper's forms: unlatched, two-sided, literal shift, abs, acute, measured angles, "
                      "F2 at once", per_finger("latch", "false") + per_finger("side", "both")
                      + per_finger("est_shift", "literal") + PAPER_SQUEEZE
                      + ["blocks.vf.projection=abs", "blocks.vf.convention=acute", "blocks.vf.angles=measured"]),
}


def load_variant(name, extra=()):
    return sim.load(GRASP, overrides=list(VARIANTS[name][1]) + list(extra))


def outcome(result, k=None) -> dict:
    """The measured outcome of member k of a grasp run (see the module docstring)."""
    g = member_getter(result, k)
    m = grasp_metrics(result, k)
    toggles = 0
    for i in FINGERS:
        c = g(f"finger{i}.contact").astype(int)
        kd = first(c)
        toggles += int(np.count_nonzero(np.diff(c[kd:]))) if kd is not None else 0
    extra_phase = sum(max(0, int(np.count_nonzero(np.diff(g(f"phase.phase{i}")))) - 2) for i in FINGERS)
    ph3 = g("phase.phase1") >= 3
    bad = int(np.count_nonzero(ph3 & ((g("vf.Fd1") < 0) | (g("vf.Fd3") < 0) | ~g("vf.valid").astype(bool))))
    tr = m["tracking"]
    return {"held": m["held"], "dropped": m["dropped"], "slip": m["slip"], "phase3": m["phase3"],
            "err_est": max(tr["estimated"]) if tr else float("nan"),
            "err_true": max(tr["true"]) if tr else float("nan"),
            "toggles": toggles, "phase_flips": extra_phase, "bad_targets": bad}


def run_variant(name, members=1, seed=0, duration=None):
    """(outcomes per member, run seconds) of one variant."""
    d = load_variant(name)
    t0 = time.perf_counter()
    r = sim.run(d, ensemble=members, seed=seed, duration=duration)
    secs = time.perf_counter() - t0
    ks = [None] if r.n_members == 1 else list(range(r.n_members))
    return [outcome(r, k) for k in ks], secs


def summarize(outs: list[dict]) -> dict:
    worst = lambda key: float(np.nanmax([o[key] for o in outs])) if not all(  # noqa: E731
        np.isnan(o[key]) for o in outs) else float("nan")
    return {"held": sum(o["held"] for o in outs), "n": len(outs), "dropped": sum(o["dropped"] for o in outs),
            "slip": worst("slip"), "err_est": worst("err_est"), "err_true": worst("err_true"),
            "toggles": max(o["toggles"] for o in outs), "phase_flips": max(o["phase_flips"] for o in outs),
            "bad_targets": max(o["bad_targets"] for o in outs),
            "phase3": sum(o["phase3"] is not None for o in outs)}


def table(rows: dict, times: dict) -> list[str]:
    ref = times.get("recommended")
    head = ("| variant | held | slip, mm | F_est - F_d, N | F_true - F_d, N | contact toggles | phase flips "
            "| bad targets | time ratio | overrides |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, s in rows.items():
        sets = " ".join(f"`{x}`" for x in VARIANTS[name][1]) or "-"
        fmt = lambda v: "-" if np.isnan(v) else f"{v:.2f}"  # noqa: E731
        ratio = f"{times[name] / ref:.2f}" if ref else "-"
        out.append(f"| {name} | {s['held']}/{s['n']} | {fmt(s['slip'])} | {fmt(s['err_est'])} | "
                   f"{fmt(s['err_true'])} | {s['toggles']} | {s['phase_flips']} | {s['bad_targets']} | "
                   f"{ratio} | {sets} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=1, help="grasps per variant (an ensemble; default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="s (default: the diagram's 8 s)")
    ap.add_argument("--only", default=None, help="comma-separated variant names (default: all)")
    args = ap.parse_args(argv)
    names = list(VARIANTS) if args.only is None else args.only.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"--only: unknown variant(s) {', '.join(unknown)} (known: {', '.join(VARIANTS)})")
    if "recommended" not in names:
        names.insert(0, "recommended")       # the reference of the time ratios
    rows, times = {}, {}
    for name in names:
        outs, times[name] = run_variant(name, args.members, args.seed, args.duration)
        rows[name] = summarize(outs)
    print(f"stable_grasp.yaml ablations: {args.members} member(s) per variant, seed {args.seed}; "
          f"recommended run {times['recommended']:.2f} s")
    print("\n".join(table(rows, times)))
    print()
    for name in names:
        print(f"  {name}: {VARIANTS[name][0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
