"""Per-tick cost of the force-estimation and grasp blocks, against an empty Python function call measured in the
same run.

    python bench/blocks.py [--ticks 20000] [--members 1000] [--ens-ticks 300] [--repeat 7] [--only WORD]

Each block is called the way the engine's generated loop calls it: for a single run its ``scalar_output`` then its
``scalar_update`` (``Block.kernels(1)``) with Python floats/bools, for an ensemble the array kernels on arrays of
shape (members,). Inputs are precomputed rows that exercise the path named in the case (approach = no contact,
contact = estimating). The reference is the same loop calling an empty function ``def empty(t, x, *u)`` once per
tick, so the ratio is (block's output + update per tick) / (one empty call per tick), both with the loop's own
overhead included. Times are the thread's CPU time (``time.thread_time``), so time the machine spends on other
processes does not count; the best of several rounds is kept. Targets: single run <= 10x the empty call (about 2 us), ensemble <= 0.05 us per member-tick.

Adding a block is one line in ``CASES``: (label, factory, {input port: value per tick}). A value is a constant,
or a function of (tick index k, members n) returning a float or an (n,) array.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from blocks.force import ForceEstimator, KalmanForceEstimator  # noqa: E402


# ---------------------------------------------------------------------- inputs
def ramp(start, per_tick, jitter=0.0, q=0.01):
    """E-like input: start + per_tick*k, member-jittered, quantized to q."""
    def f(k, n):
        v = start + per_tick * k
        if n == 1:
            return round(v / q) * q
        return np.round((v + jitter * np.arange(n) / n) / q) * q
    return f


def noisy(level, sd=0.03, q=0.01, seed=0):
    rng = np.random.default_rng(seed)

    def f(k, n):
        v = level + sd * rng.standard_normal(n)
        v = np.round(v / q) * q
        return float(v[0]) if n == 1 else v
    return f


def moving(X0, seed, step=1e-3):
    """A fingertip centre drifting from X0 (mm), a different drift per member: the frame is re-evaluated every
    tick."""
    rng = np.random.default_rng(seed)

    def f(k, n):
        d = step * k * (1.0 + 0.1 * rng.standard_normal((n, 2)))
        return X0 + d[0] if n == 1 else X0 + d
    return f


def _grasp_inputs():
    """Fingertip centres of a grasp posture (E 41.3 / 33.0 / 41.3 mm, phi 20 deg), from ForwardKinematics."""
    from blocks.grasp import ForwardKinematics
    fk = ForwardKinematics()
    X = fk.kernels(1)[0](0.0, fk.init(1, None), 41.3, 33.0, 41.3, 20.0, 20.0)
    return {f"X{i}": np.asarray(X[i - 1], dtype=float) for i in (1, 2, 3)}


def _grasp_cases():
    try:
        from blocks.grasp import ForwardKinematics, PhaseLogic, VirtualFrame
    except ImportError:           # the grasp blocks are not in this checkout
        return []
    X = _grasp_inputs()
    return [
        ("ForwardKinematics", ForwardKinematics,
         {"E1": ramp(41.0, 1e-4), "E2": ramp(33.0, 1e-4), "E3": ramp(41.0, 1e-4), "A1": 20.0, "A3": 20.0}),
        # every finger inside the lock zone (|E - 45| < 3.6 mm): the smooth minimum's log-add-exp is evaluated
        ("ForwardKinematics (lock zone)", ForwardKinematics,
         {"E1": ramp(44.0, 1e-4, 2.0), "E2": ramp(46.0, 1e-4, 2.0), "E3": ramp(45.0, 1e-4, 2.0), "A1": 20.0,
          "A3": 20.0}),
        ("VirtualFrame", VirtualFrame, {**X, "A1": 20.0, "A3": 20.0, "F2": 5.0}),
        ("VirtualFrame desired (moving)", lambda: VirtualFrame(angles="desired"),
         {**{f"X{i}": moving(X[f"X{i}"], i) for i in (1, 2, 3)}, "F2": 5.0}),
        ("PhaseLogic (approach)", PhaseLogic,
         {"contact1": False, "contact2": False, "contact3": False, "E1": ramp(10.0, 0.0118),
          "E2": ramp(10.0, 0.0118), "E3": ramp(10.0, 0.0118), "reset": False}),
    ]


CASES = [
    ("ForceEstimator (approach)", ForceEstimator, {"contact": False, "L": noisy(0.3), "E": ramp(10.0, 0.0118, 0.5),
                                                   "reset": False}),
    ("ForceEstimator (contact)", ForceEstimator, {"contact": True, "L": noisy(2.0), "E": ramp(25.0, 1e-4, 0.05),
                                                  "reset": False}),
    ("ForceEstimator linear (approach)", lambda: ForceEstimator(weights="linear"),
     {"contact": False, "L": noisy(0.3), "E": ramp(10.0, 0.0118, 0.5), "reset": False}),
    ("ForceEstimator drag (approach)", lambda: ForceEstimator(drag="nominal"),
     {"contact": False, "L": noisy(0.3), "E": ramp(10.0, 0.0118, 0.5), "reset": False}),
    ("KalmanForceEstimator (approach)", KalmanForceEstimator,
     {"contact": False, "L": noisy(0.3), "E": ramp(10.0, 0.0118, 0.5), "reset": False}),
    ("KalmanForceEstimator (contact)", KalmanForceEstimator,
     {"contact": True, "L": noisy(2.0), "E": ramp(25.0, 1e-4, 0.05), "reset": False}),
] + _grasp_cases()


# ---------------------------------------------------------------------- timing
def rows_for(block, spec, ticks, n):
    """Per-tick argument tuples in the block's input order."""
    cols = []
    for name, port in block.inputs.items():
        v = spec.get(name, port.default)
        if callable(v):
            cols.append([v(k, n) for k in range(ticks)])
        elif n > 1 and port.shape == ():
            arr = np.full(n, v, dtype=port.dtype)
            cols.append([arr] * ticks)
        elif n > 1:
            cols.append([np.tile(np.asarray(v, dtype=float), (n, 1))] * ticks)
        else:
            cols.append([v] * ticks)
    return list(zip(*cols))


def _loop_time(out, upd, x, rows):
    """CPU time of the loop (time.thread_time: a shared machine's preemption does not count)."""
    t0 = time.thread_time()
    if upd is None:
        for a in rows:
            out(0.0, x, *a)
    else:
        for a in rows:
            out(0.0, x, *a)
            x = upd(0.0, x, *a)
    return time.thread_time() - t0


def empty(t, x, *u):
    return None


def time_case(factory, spec, ticks, n, repeat, ref_rows):
    """(best block time per tick, best empty-call time per tick), measured alternately ``repeat`` times so the
    ratio compares the two under the same machine load."""
    best, best_ref = float("inf"), float("inf")
    for _ in range(repeat):
        block = factory()
        block.configure(1e-3)
        out, upd = block.kernels(n)
        rows = rows_for(block, spec, ticks, n)
        best = min(best, _loop_time(out, upd, block.init(n, None), rows) / ticks)
        if ref_rows is not None:
            best_ref = min(best_ref, _loop_time(empty, None, None, ref_rows) / len(ref_rows))
    return best, best_ref


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=20000, help="ticks of a single run (default 20000)")
    p.add_argument("--members", type=int, default=1000, help="ensemble size (default 1000)")
    p.add_argument("--ens-ticks", type=int, default=300, help="ticks of the ensemble run (default 300)")
    p.add_argument("--repeat", type=int, default=7, help="best of this many rounds (default 7)")
    p.add_argument("--only", default=None, help="only the cases whose label contains this (case-insensitive)")
    args = p.parse_args(argv)
    cases = [c for c in CASES if args.only is None or args.only.lower() in c[0].lower()]
    if not cases:
        print(f"bench/blocks.py: --only {args.only!r} matches no case (the cases: "
              f"{', '.join(c[0] for c in CASES)})", file=sys.stderr)
        return 2
    print(f"per tick, CPU time, best of {args.repeat} rounds; each block alternates with the reference (an empty "
          f"Python function call in the same loop); ensemble of {args.members}")
    print(f"{'block (path)':34s} {'single us/tick':>14s} {'empty call us':>14s} {'ratio':>7s} "
          f"{'ensemble us/member-tick':>24s}")
    for label, factory, spec in cases:
        probe = factory()
        ref_rows = [(0.0,) * len(probe.inputs)] * args.ticks
        one, ref = time_case(factory, spec, args.ticks, 1, args.repeat, ref_rows)
        ens, _ = time_case(factory, spec, args.ens_ticks, args.members, max(3, args.repeat // 2), None)
        print(f"{label:34s} {1e6 * one:14.3f} {1e6 * ref:14.3f} {one / ref:6.1f}x {1e6 * ens / args.members:24.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
