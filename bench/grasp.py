"""Benchmark of the stable grasp (issue 9's speed budget).

    python bench/grasp.py [--members 100] [--repeat 3] [--clock wall|cpu] [--ensemble-breakdown] [--top N]

Prints:
- a single 8 s grasp with the push (diagrams/grasp_push.yaml cut at 8 s: approach, squeeze, lift, the push),
  budget 0.8 s (10x real time), as wall time and as a ratio to the simulated time;
- an ensemble of ``--members`` 8 s grasps (diagrams/stable_grasp.yaml), budget 30 s for 100, on the compiled
  backend (``--ensemble-backend``; its compilation, or the load of the cached one, before the timing);
- a per-block breakdown of one tick of the single run: every block's output and update kernels timed in place
  (the timer's own cost, measured on an empty kernel in the same run, subtracted), in us per tick, with the
  engine's share (the loop and its calls, logging, the NaN guard) as the remainder of the uninstrumented best
  tick (the timers' calls would otherwise count as the engine's); with ``--ensemble-breakdown`` the same for the
  ensemble, in us per member-tick; ``--clock cpu`` times both with the thread's CPU time (against the runs' CPU
  time), for a machine shared with other work;
- a reference measured in the same run, a hand-written float loop of 1000 multiply-adds, so ratios stay
  meaningful on a busy machine. The budget verdicts are given on the wall time (the gate, on an idle machine),
  on the process's CPU time (close to the wall time of an idle machine when others share the cores) and on the
  wall time scaled by the reference to IDLE_REFERENCE_US, the reference's time when the budgets were set. The
  scaled one is a cross-check only: on the shared 2-core machine the reference alone has read 24 to 37 us on one
  day while the grasp's own time moved far less.

Each single run is a fresh load of the diagram and an interpreted run (what ``graspsim run`` of the quick start
does); the first one also generates the plant's kernel source, which a fresh process pays once. ``--repeat``
reports the best of several and the first.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402

PUSH = ROOT / "diagrams" / "grasp_push.yaml"
GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
DURATION = 8.0
#: budgets (s): the single 8 s grasp with the push, the ensemble of 100
SINGLE_BUDGET, ENSEMBLE_BUDGET = 0.8, 30.0
#: the reference loop's time when the budgets were measured (us; the idle 2-core machine, 37.3 us)
IDLE_REFERENCE_US = 37.0


def reference_loop() -> float:
    """Seconds of a plain Python loop of 1000 float multiply-adds (best of 20)."""
    best = float("inf")
    for _ in range(20):
        t0 = time.perf_counter()
        a = 0.0
        for i in range(1000):
            a = a * 0.999 + 1.0
        best = min(best, time.perf_counter() - t0)
    return best


def timed_single(repeat: int):
    """[(wall s, CPU s) of each of ``repeat`` single runs], and the last result."""
    times, result = [], None
    for _ in range(repeat):
        d = sim.load(PUSH)
        t0, c0 = time.perf_counter(), time.process_time()
        result = sim.run(d, duration=DURATION, backend="interpreted")
        times.append((time.perf_counter() - t0, time.process_time() - c0))
    return times, result


def verdict(wall: float, cpu: float, budget: float, ref: float) -> str:
    """The budget verdict on the wall time (the gate), the process's CPU time (about the wall time of an idle
    machine) and the wall time scaled by the same-run reference."""
    scaled = wall * IDLE_REFERENCE_US * 1e-6 / ref
    ok = lambda v: f"{'within' if v <= budget else 'OVER'} ({v / budget:.0%})"  # noqa: E731
    return (f"budget {budget:g} s: wall {wall:.3f} s {ok(wall)}; CPU {cpu:.3f} s {ok(cpu)}; cross-check, scaled "
            f"by the reference from {ref * 1e6:.1f} us to {IDLE_REFERENCE_US:g} us (its time when the budget was "
            f"set; it has read 24-37 us since): {scaled:.3f} s {ok(scaled)}")


def timed_ensemble(n: int, backend: str):
    d = sim.load(GRASP)
    if backend == "compiled":
        sim.run(d, duration=0.01, backend="compiled")      # compile (or load the cache) before the timing
    t0 = time.perf_counter()
    r = sim.run(d, ensemble=n, duration=DURATION, backend=backend)
    return time.perf_counter() - t0, r


def _wrap(fn, acc, key, pc=time.perf_counter):

    def timed(*a):
        t0 = pc()
        y = fn(*a)
        acc[key] += pc() - t0
        return y
    return timed


def per_block(members: int = 1, clock: str = "wall"):
    """us per tick (per member-tick for an ensemble) of every block's kernels on the interpreted backend (timer
    cost subtracted).

    The engine runs copies of the blocks it compiles, so the timers go in where the interpreted loop takes the
    kernels: ``CompiledDiagram.make_loop`` is wrapped for the duration of the run, and wraps each block's
    ``output_kernel``/``update_kernel`` (instance attributes), keyed by the block's path. ``members`` 1 is the
    single push run; more is an ensemble of the stable grasp. ``clock`` "wall" (``time.perf_counter``) or "cpu"
    (``time.thread_time``: what the machine's other processes take does not count; a costlier timer)."""
    from sim import engine
    pc = time.perf_counter if clock == "wall" else time.thread_time
    acc: dict = {}
    calls: dict = {}
    original = engine.CompiledDiagram.make_loop

    def make_loop(self, buffers, draws=None):
        for path, block in self.flat.blocks.items():
            if getattr(block, "_bench_wrapped", False) or not block.is_kernel_block():
                continue
            acc.setdefault(path, 0.0)
            calls[path] = 2 if block.update_kernel is not None else 1
            if block.output_kernel is not None:
                block.output_kernel = _wrap(block.output_kernel, acc, path, pc)
            if block.update_kernel is not None:
                block.update_kernel = _wrap(block.update_kernel, acc, path, pc)
            block._bench_wrapped = True
        return original(self, buffers, draws)

    # the timer's own cost per wrapped call
    calib = {"empty": 0.0}
    empty = _wrap(lambda *a: None, calib, "empty", pc)
    t0 = pc()
    for _ in range(100000):
        empty(1, 2)
    timer = calib["empty"] / 100000
    bare = (pc() - t0) / 100000 - timer
    d = sim.load(PUSH if members == 1 else GRASP)
    engine.CompiledDiagram.make_loop = make_loop
    try:
        t0 = pc()
        r = sim.run(d, duration=DURATION, backend="interpreted") if members == 1 else \
            sim.run(d, ensemble=members, duration=DURATION, backend="interpreted")
        total = pc() - t0
    finally:
        engine.CompiledDiagram.make_loop = original
    ticks = r.t.size
    rows = {p: max(0.0, acc[p] / ticks - calls[p] * timer) * 1e6 / members for p in acc}
    return total, ticks, rows, bare


def print_breakdown(rows: dict, tick_us: float, bare: float, top: int | None = None) -> None:
    print(f"  {'block':<28} {'us/tick':>9} {'share':>7}")
    ranked = sorted(rows.items(), key=lambda kv: -kv[1])
    for path, us in ranked[:top]:
        print(f"  {path:<28} {us:>9.2f} {us / tick_us:>6.1%}")
    if top is not None and len(ranked) > top:
        rest = sum(us for _, us in ranked[top:])
        print(f"  {f'({len(ranked) - top} more blocks)':<28} {rest:>9.2f} {rest / tick_us:>6.1%}")
    engine = max(0.0, tick_us - sum(rows.values()))
    print(f"  {'(engine: loop, calls, log, guard)':<28} {engine:>9.2f} {engine / tick_us:>6.1%}")
    print(f"  {'total':<28} {tick_us:>9.2f}   (an empty Python call: {bare * 1e6:.3f} us)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3, help="single runs (best and first reported)")
    ap.add_argument("--no-ensemble", action="store_true", help="skip the ensemble (the slow part)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="timer of the per-block breakdowns: wall (perf_counter) or cpu (this thread's CPU time, "
                         "for a shared machine)")
    ap.add_argument("--ensemble-breakdown", action="store_true",
                    help="also a per-block breakdown of the ensemble (one more instrumented ensemble run)")
    ap.add_argument("--top", type=int, default=None, help="breakdown rows shown (the rest summed)")
    ap.add_argument("--ensemble-backend", choices=("compiled", "interpreted"), default="compiled",
                    help="backend of the ensemble (the single runs and the breakdowns are interpreted)")
    args = ap.parse_args(argv)
    for name in ("members", "repeat", "top"):
        v = getattr(args, name)
        if v is not None and v < 1:
            ap.error(f"--{name} must be >= 1, got {v}")
    ref = reference_loop()
    print(f"reference: 1000 float multiply-adds in Python: {ref * 1e6:.1f} us")
    times, r = timed_single(args.repeat)
    (first, first_cpu), (single, single_cpu) = times[0], min(times)
    print(f"single {DURATION:g} s grasp with the push: {single:.3f} s wall (best of {args.repeat}; the first, with "
          f"the kernels generated: {first:.3f} s), {single / DURATION:.3f} s per simulated s ({DURATION / single:.1f}x "
          f"real time), {single / r.t.size * 1e6:.1f} us/tick = {single / r.t.size / ref:.2f} reference loops")
    print(f"  best:  {verdict(single, single_cpu, SINGLE_BUDGET, ref)}")
    print(f"  first: {verdict(first, first_cpu, SINGLE_BUDGET, ref)}")
    if not args.no_ensemble:
        c0 = time.process_time()
        ens, re = timed_ensemble(args.members, args.ensemble_backend)
        ens_cpu = time.process_time() - c0
        per = ens / (args.members * re.t.size) * 1e6
        print(f"ensemble of {args.members} x {DURATION:g} s grasps ({args.ensemble_backend}): {ens:.2f} s wall "
              f"({ens / DURATION:.2f} s per simulated s), {per:.2f} us per member-tick")
        scale = 100 / args.members
        print(f"  {verdict(ens * scale, ens_cpu * scale, ENSEMBLE_BUDGET, ref)} (for 100)")
    total, ticks, rows, bare = per_block(1, args.clock)
    tick_us = (single if args.clock == "wall" else min(c for _, c in times)) / r.t.size * 1e6
    print(f"per-block breakdown of a tick (single push run, {args.clock} clock; instrumented {total:.3f} s, {ticks} "
          f"ticks; shares of the uninstrumented best tick, {tick_us:.1f} us):")
    print_breakdown(rows, tick_us, bare, args.top)
    if args.ensemble_breakdown and not args.no_ensemble:
        total, ticks, rows, bare = per_block(args.members, args.clock)
        per_us = (ens if args.clock == "wall" else ens_cpu) / (args.members * re.t.size) * 1e6
        print(f"per-block breakdown of the ensemble of {args.members} ({args.clock} clock; instrumented "
              f"{total:.2f} s; us per member-tick; shares of the uninstrumented run's {per_us:.2f} us):")
        print_breakdown(rows, per_us, bare / args.members, args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
