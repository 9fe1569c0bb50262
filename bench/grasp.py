"""Benchmark of the stable grasp (issue 9's speed budget).

    python bench/grasp.py [--members 100] [--repeat 1]

Prints:
- a single 8 s grasp with the push (diagrams/grasp_push.yaml cut at 8 s: approach, squeeze, lift, the push),
  budget 0.8 s (10x real time), as wall time and as a ratio to the simulated time;
- an ensemble of ``--members`` 8 s grasps (diagrams/stable_grasp.yaml), budget 30 s for 100;
- a per-block breakdown of one tick of the single run: every block's output and update kernels timed in place
  (the timer's own cost, measured on an empty kernel in the same run, subtracted), in us per tick, with the
  engine's share (the loop, logging, the NaN guard) as the remainder;
- a reference measured in the same run, a hand-written float loop of 1000 multiply-adds, so ratios stay
  meaningful on a busy machine.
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
    best, result = float("inf"), None
    for _ in range(repeat):
        d = sim.load(PUSH)
        t0 = time.perf_counter()
        result = sim.run(d, duration=DURATION)
        best = min(best, time.perf_counter() - t0)
    return best, result


def timed_ensemble(n: int):
    d = sim.load(GRASP)
    t0 = time.perf_counter()
    r = sim.run(d, ensemble=n, duration=DURATION)
    return time.perf_counter() - t0, r


def _wrap(fn, acc, key):
    pc = time.perf_counter

    def timed(*a):
        t0 = pc()
        y = fn(*a)
        acc[key] += pc() - t0
        return y
    return timed


def per_block():
    """us per tick of every block's kernels in a single push run (timer cost subtracted).

    The engine runs copies of the blocks it compiles, so the timers go in at the class level: ``Block.kernels``
    is wrapped for the duration of the run, keyed by each block's path (``Block.name``)."""
    from sim.block import Block
    acc: dict = {}
    calls: dict = {}
    original = Block.kernels

    def kernels(self, n):
        out, upd = original(self, n)
        acc.setdefault(self.name, 0.0)
        calls[self.name] = 1 if upd is None else 2
        return _wrap(out, acc, self.name), (None if upd is None else _wrap(upd, acc, self.name))

    # the timer's own cost per wrapped call
    calib = {"empty": 0.0}
    empty = _wrap(lambda *a: None, calib, "empty")
    t0 = time.perf_counter()
    for _ in range(100000):
        empty(1, 2)
    timer = calib["empty"] / 100000
    bare = (time.perf_counter() - t0) / 100000 - timer
    d = sim.load(PUSH)
    Block.kernels = kernels
    try:
        t0 = time.perf_counter()
        r = sim.run(d, duration=DURATION)
        total = time.perf_counter() - t0
    finally:
        Block.kernels = original
    ticks = r.t.size
    rows = {p: max(0.0, acc[p] / ticks - calls[p] * timer) * 1e6 for p in acc}
    return total, ticks, rows, bare


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-ensemble", action="store_true", help="skip the ensemble (the slow part)")
    args = ap.parse_args(argv)
    ref = reference_loop()
    print(f"reference: 1000 float multiply-adds in Python: {ref * 1e6:.1f} us")
    single, r = timed_single(args.repeat)
    print(f"single {DURATION:g} s grasp with the push: {single:.3f} s wall, {single / DURATION:.3f} s per simulated s "
          f"({DURATION / single:.1f}x real time; budget 0.8 s), {single / r.t.size * 1e6:.1f} us/tick "
          f"= {single / r.t.size / ref:.2f} reference loops")
    if not args.no_ensemble:
        ens, re = timed_ensemble(args.members)
        per = ens / (args.members * re.t.size) * 1e6
        print(f"ensemble of {args.members} x {DURATION:g} s grasps: {ens:.2f} s wall ({ens / DURATION:.2f} s per "
              f"simulated s; budget 30 s for 100), {per:.2f} us per member-tick")
    total, ticks, rows, bare = per_block()
    print(f"per-block breakdown of a tick (single push run, instrumented: {total:.3f} s, {ticks} ticks):")
    print(f"  {'block':<28} {'us/tick':>9} {'share':>7}")
    tick_us = total / ticks * 1e6
    for path, us in sorted(rows.items(), key=lambda kv: -kv[1]):
        print(f"  {path:<28} {us:>9.2f} {us / tick_us:>6.1%}")
    blocks_us = sum(rows.values())
    print(f"  {'(engine: loop, log, guard)':<28} {max(0.0, tick_us - blocks_us):>9.2f} "
          f"{max(0.0, tick_us - blocks_us) / tick_us:>6.1%}")
    print(f"  {'total':<28} {tick_us:>9.2f}   (an empty Python call: {bare * 1e6:.3f} us)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
