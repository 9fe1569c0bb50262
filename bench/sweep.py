"""Benchmark of checks, sweeps and split ensembles (issue 11's speed budget).

    python bench/sweep.py [--repeat 3] [--members 2000] [--points 64] [--skip-ensemble]

Prints ratios against references measured in the same run (the machine is shared and noisy):
- evaluating a diagram's checks against the run they check (budget <= 5 %): pid_step.yaml single run,
  finger_bend.yaml single run and a 200-bend ensemble;
- a 64-point grid sweep of pid_step.yaml (kp x kd) on 2 local workers against 1 worker (budget <= 0.65x);
- a 2,000-member finger_bend.yaml ensemble split over 2 local workers against one process (budget <= 0.65x),
  logging the four signals its checks read (hand.E1, hand.L1, hand.lam1, hand.lock1; logging all 36 would be
  3.5 GB), gathered signals checked bit-identical to the one-process run.
Every repetition is printed, then the median ratio.

Wall-clock ratios need idle cores. On a machine shared with other sessions the kernel's autogroup scheduling gives
each session a fixed share of the CPU however many processes it starts, so the bench also prints (1) a calibration
measured in the same run, two pure-Python CPU loops on 2 processes against one after the other (about 0.5x on an
idle 2-core machine, about 1.0x when this session's share is one core's worth or less), and (2) the CPU-time
critical path: the parent's own CPU time (loading, gathering, table, plot) plus the busiest worker's, against the
one-process CPU time, which is the wall-clock ratio an idle machine would give (less process start-up).
"""

from __future__ import annotations

import argparse
import multiprocessing
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import sim  # noqa: E402
from sim.checks import evaluate  # noqa: E402
from sim.sweep import run_split, run_sweep  # noqa: E402

PID = ROOT / "diagrams" / "pid_step.yaml"
BEND = ROOT / "diagrams" / "finger_bend.yaml"
BEND_LOG = "log=[hand.E1, hand.L1, hand.lam1, hand.lock1]"


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def timed_cpu(f):
    """(wall s, this process's CPU s, result)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = f()
    return time.perf_counter() - t0, time.process_time() - c0, out


def _spin(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def calibration(n: int = 3_000_000) -> float:
    """Two CPU-bound loops on 2 processes against the same two one after the other (wall ratio)."""
    t1, _ = timed(lambda: (_spin(n), _spin(n)))
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])                      # start-up out of the timing
        t2, _ = timed(lambda: pool.map(_spin, [n, n]))
    return t2 / t1


def checks_cost(repeat: int) -> None:
    print("checks against the run they check (budget <= 5 %)")
    print(f"  {'diagram':<34} {'run [s]':>9} {'checks [s]':>11} {'ratio':>8}")
    for label, path, ensemble in (("pid_step.yaml, single run", PID, 1), ("finger_bend.yaml, single run", BEND, 1),
                                  ("finger_bend.yaml, 200 bends", BEND, 200)):
        d = sim.load(path)
        runs, evals = [], []
        for _ in range(repeat):
            t_run, r = timed(lambda: sim.run(d, ensemble=ensemble))
            t_chk, _ = timed(lambda: evaluate(d.checks, r))
            runs.append(t_run)
            evals.append(t_chk)
        run_s, chk_s = min(runs), min(evals)
        print(f"  {label:<34} {run_s:9.4f} {chk_s:11.5f} {100 * chk_s / run_s:7.2f} %")


def sweep_speedup(repeat: int, points: int) -> None:
    side = int(round(points ** 0.5))
    kp = ", ".join(f"{0.5 + 5.5 * i / (side - 1):.4g}" for i in range(side))
    kd = ", ".join(f"{0.6 * i / (side - 1):.4g}" for i in range(side))
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    spec = tmp / "sweep.yaml"
    spec.write_text(f"diagram: {PID}\nseed: 0\ngrid:\n  params.kp: [{kp}]\n  params.kd: [{kd}]\n")
    print(f"\n{side * side}-point grid sweep of pid_step.yaml (budget: 2 workers <= 0.65x 1 worker)")
    walls, cpus = [], []
    try:
        for i in range(repeat):
            print(f"  calibration: 2 processes vs 1, pure Python loops: {calibration():.2f}x")
            wall, cpu, tables = {}, {}, {}
            for w in (1, 2):
                out = tmp / f"out-{i}-{w}"
                wall[w], parent, s = timed_cpu(lambda: run_sweep(spec, out=out, workers=w))
                # the critical path: the parent's own CPU plus the busiest worker's (1 worker: all in the parent)
                cpu[w] = parent + (max(s["cpu_s_by_worker"]) if w > 1 else 0.0)
                tables[w] = (out / "results.csv").read_text()
            walls.append(wall[2] / wall[1])
            cpus.append(cpu[2] / cpu[1])
            print(f"  run {i + 1}: wall 1 worker {wall[1]:6.2f} s, 2 workers {wall[2]:6.2f} s: {walls[-1]:.2f}x; "
                  f"CPU critical path {cpu[1]:.2f} s vs {cpu[2]:.2f} s: {cpus[-1]:.2f}x "
                  f"(tables identical: {tables[1] == tables[2]})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"  median: wall {statistics.median(walls):.2f}x, CPU critical path {statistics.median(cpus):.2f}x")


def ensemble_speedup(repeat: int, members: int) -> None:
    print(f"\n{members}-member finger_bend.yaml ensemble (budget: 2 workers <= 0.65x one process)")
    walls, cpus = [], []
    d = sim.load(BEND, overrides=[BEND_LOG])
    for i in range(repeat):
        print(f"  calibration: 2 processes vs 1, pure Python loops: {calibration():.2f}x")
        t1, c1, one = timed_cpu(lambda: sim.run(d, ensemble=members))
        t2, c2, (split, _) = timed_cpu(lambda: run_split(BEND, [BEND_LOG], ensemble=members, workers=2))
        same = all(np.array_equal(one[n], split[n]) for n in one.names)
        crit = c2 + max(split.info["timings"]["chunk_cpu_s"])
        walls.append(t2 / t1)
        cpus.append(crit / c1)
        print(f"  run {i + 1}: wall one process {t1:6.2f} s, 2 workers {t2:6.2f} s: {walls[-1]:.2f}x; "
              f"CPU critical path {c1:.2f} s vs {crit:.2f} s: {cpus[-1]:.2f}x (bit-identical: {same})")
        del one, split
    print(f"  median: wall {statistics.median(walls):.2f}x, CPU critical path {statistics.median(cpus):.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--members", type=int, default=2000)
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--skip-ensemble", action="store_true")
    args = ap.parse_args()
    checks_cost(args.repeat)
    sweep_speedup(args.repeat, args.points)
    if not args.skip_ensemble:
        ensemble_speedup(args.repeat, args.members)


if __name__ == "__main__":
    main()
