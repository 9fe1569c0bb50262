"""Per-tick cost of the blocks, against an empty Python function call measured in the same run.

    python bench/blocks.py [--ticks 20000] [--members 1000] [--ens-ticks 300] [--repeat 7] [--only WORD]
                           [--no-compiled]

Each block is called the way the engine's generated loop calls it. Interpreted single run (a kernel block, see
``sim/block.py``): ``output_kernel(t, x, p, [w,] *u)`` then ``update_kernel(...)`` with ``x`` one member's state as
a list of floats, ``p`` its ``params()`` and Python floats/bools (an interpreted-only block: its
``Block.kernels(1)``). Inputs are precomputed rows that exercise the path named in the case (approach = no
contact, contact = estimating). The reference is the same loop calling an empty function with the same arguments
(``def empty(t, x, p, *u)``) once per tick, so the ratio is (block's output + update per tick) / (one empty call
per tick), both with the loop's own overhead included. Compiled (a kernel block only): the kernels compiled by
numba (``sim.jit.jit_kernel``), called from a numba-compiled loop over ``--members`` state rows of
``--ens-ticks`` ticks each, as the compiled backend's loop calls them; the figure is per member-tick, the
compilation excluded. Times are the thread's CPU time (``time.thread_time``), so time the machine spends on other
processes does not count; the best of several rounds is kept. Targets: single run <= 10x the empty call (about
2 us); compiled <= 3 us per member-tick for the whole grasp diagram (issue 17), so a block well below that.

Adding a block is one line in ``CASES``: (label, factory, {input port: value per tick}). A value is a constant,
or a function of (tick index k, members n) returning a float or an (n,) array (called with n = 1 here).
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
from sim.block import MemberStreams  # noqa: E402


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


def _linear_cases():
    """The reference loop's blocks and the other library blocks (blocks/linear.py, nonlinear.py, sources.py)."""
    from blocks.linear import LTI, Gain, Sum, UnitDelay
    from blocks.nonlinear import RateLimiter, Saturation, Switch
    from blocks.pid import PID
    from blocks.sources import Noise, Step
    return [
        ("PID (reference loop)", lambda: PID(kp=2.0, ki=1.0, kd=0.05, N=100.0),
         {"r": 1.0, "y": noisy(0.5, q=1e-6), "reset": False, "track": 0.0}),
        ("LTI order 2 (reference plant)", lambda: LTI(sys={"tf": [[1.0], [1.0, 2.0, 1.0]]}), {"u": noisy(1.0)}),
        ("LTI order 3", lambda: LTI(sys={"tf": [[0.5, 1.0, 2.0, 1.0], [1.0, 3.0, 3.5, 2.0]]}), {"u": noisy(1.0)}),
        ("LTI order 4 (row table)", lambda: LTI(sys={"tf": [[1.0], [1.0, 4.0, 6.0, 4.0, 1.0]]}), {"u": noisy(1.0)}),
        ("Saturation", lambda: Saturation(lower=-5.0, upper=5.0), {"u": noisy(4.9, sd=0.3)}),
        ("Sum +-", lambda: Sum(signs="+-"), {"u1": 1.0, "u2": noisy(0.5)}),
        ("Gain", lambda: Gain(k=2.5), {"u": noisy(0.5)}),
        ("Switch", Switch, {"u1": 1.0, "control": noisy(0.0, sd=1.0), "u2": -1.0}),
        ("UnitDelay", UnitDelay, {"u": noisy(0.5)}),
        ("RateLimiter", lambda: RateLimiter(rising=100.0, falling=-100.0), {"u": noisy(0.5, sd=0.5)}),
        ("Step", lambda: Step(step_time=5.0), {}),
        ("Noise", lambda: Noise(std=0.1), {}),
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
]
CASES += _grasp_cases() + _linear_cases()


# ---------------------------------------------------------------------- timing
def columns_for(block, spec, ticks):
    """One member's inputs, one list per input port (in the block's input order) of per-tick values: Python
    floats or bools on scalar ports, float arrays on vector ports."""
    cols = []
    for name, port in block.inputs.items():
        v = spec.get(name, port.default)
        vals = [v(k, 1) if callable(v) else v for k in range(ticks)]
        if port.shape != ():
            vals = [np.asarray(a, dtype=float) for a in vals]
        elif port.dtype is bool:
            vals = [bool(a) for a in vals]
        else:
            vals = [float(a) for a in vals]
        cols.append(vals)
    return cols


def draws_for(block, ticks, seed=0):
    if not block.draws_per_tick:
        return None
    g = np.random.default_rng(seed)
    shape = (ticks, block.draws_per_tick)
    return g.standard_normal(shape) if block.draw_kind == "normal" else g.random(shape)


def _loop_time(out, upd, x, head, rows):
    """CPU time of the loop (time.thread_time: a shared machine's preemption does not count). ``head``: the
    arguments after t before the inputs: (x,) for an interpreted-only block, (x, p) for a kernel block; ``rows``:
    per tick the rest."""
    t0 = time.thread_time()
    if len(head) == 1:                         # an interpreted-only block: update returns x+
        if upd is None:
            for a in rows:
                out(0.0, x, *a)
        else:
            for a in rows:
                out(0.0, x, *a)
                x = upd(0.0, x, *a)
    else:                                      # a kernel block: update writes x+ into x
        p = head[1]
        if upd is None:
            for a in rows:
                out(0.0, x, p, *a)
        else:
            for a in rows:
                out(0.0, x, p, *a)
                upd(0.0, x, p, *a)
    return time.thread_time() - t0


def empty(t, x, *u):
    return None


def _single_setup(block, spec, ticks):
    """(output, update, x, head, rows) of one member on the interpreted backend, as the engine calls them."""
    block.configure(1e-3)
    cols = columns_for(block, spec, ticks)
    rows = list(zip(*cols)) if cols else [()] * ticks
    streams = MemberStreams(0, "bench", [0])
    if block.is_kernel_block():
        x = np.asarray(block.init(1, streams), dtype=float)[0].tolist()
        w = draws_for(block, ticks)
        if w is not None:
            rows = [(wk,) + r for wk, r in zip(w.tolist(), rows)]
        return block.output_kernel, block.update_kernel, x, (x, block.params()), rows
    out, upd = block.kernels(1)
    x = block.init(1, streams)
    return out, upd, x, (x,), rows


def time_single(factory, spec, ticks, repeat):
    """(best block time per tick, best empty-call time per tick), measured alternately ``repeat`` times so the
    ratio compares the two under the same machine load."""
    best, best_ref = float("inf"), float("inf")
    for _ in range(repeat):
        out, upd, x, head, rows = _single_setup(factory(), spec, ticks)
        best = min(best, _loop_time(out, upd, x, head, rows) / ticks)
        ref_rows = [(0.0,) * len(r) for r in rows]
        best_ref = min(best_ref, _loop_time(empty, None, x, head, ref_rows) / ticks)
    return best, best_ref


def _first_float(block) -> str:
    """A float expression of the output kernel's result ``y`` (summed into a checksum so nothing is optimized
    away)."""
    ports = list(block.outputs.values())
    e = "y" if len(ports) == 1 else "y[0]"
    return f"{e}[0]" if ports[0].shape != () else f"float({e})"


def compiled_loop(block):
    """A numba-compiled ``loop(X, p, W, *columns) -> checksum``: every state row of X through all the ticks of the
    columns, calling the block's compiled kernels as the compiled backend's loop does."""
    from sim.jit import jit_kernel, numba
    ncol = len(block.inputs)
    cols = ", ".join(f"C{i}" for i in range(ncol))
    args = "".join(f", C{i}[k]" for i in range(ncol))
    head = "0.0, x, p" + (", W[k]" if block.draws_per_tick else "")
    lines = [f"def loop(X, p, W{', ' if ncol else ''}{cols}):",
             "    acc = 0.0",
             "    K = W.shape[0]",
             "    for m in range(X.shape[0]):",
             "        x = X[m]",
             "        for k in range(K):",
             f"            y = fo({head}{args})",
             f"            acc += {_first_float(block)}"]
    if block.update_kernel is not None:
        lines.append(f"            fu({head}{args})")
    lines.append("    return acc")
    ns = {"fo": jit_kernel(block.output_kernel), "np": np}
    if block.update_kernel is not None:
        ns["fu"] = jit_kernel(block.update_kernel)
    exec(compile("\n".join(lines) + "\n", f"<bench loop {type(block).__name__}>", "exec"), ns)  # noqa: S102
    return numba().njit(ns["loop"])


def time_compiled(factory, spec, ticks, members, repeat):
    """Best compiled time per member-tick (the compilation excluded), or None for an interpreted-only block."""
    block = factory()
    if not block.is_kernel_block():
        return None
    block.configure(1e-3)
    p = block.params()
    cols = []
    for port, vals in zip(block.inputs.values(), columns_for(block, spec, ticks)):
        cols.append(np.stack(vals) if port.shape != () else np.array(vals, dtype=bool if port.dtype is bool
                                                                      else float))
    w = draws_for(block, ticks)
    W = w if w is not None else np.zeros((ticks, 0))
    x0 = np.asarray(block.init(members, MemberStreams(0, "bench", range(members))), dtype=float)
    if x0.shape[1] == 0:
        x0 = np.zeros((members, 1))            # a stateless block: one unused slot (x is not read)
    loop = compiled_loop(block)
    loop(x0[:1].copy(), p, W[:1], *[c[:1] for c in cols])        # compile
    best = float("inf")
    for _ in range(repeat):
        X = x0.copy()
        t0 = time.thread_time()
        loop(X, p, W, *cols)
        best = min(best, (time.thread_time() - t0) / (ticks * members))
    return best


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=20000, help="ticks of a single run (default 20000)")
    p.add_argument("--members", type=int, default=1000, help="members of the compiled run (default 1000)")
    p.add_argument("--ens-ticks", type=int, default=300, help="ticks of each member, compiled (default 300)")
    p.add_argument("--repeat", type=int, default=7, help="best of this many rounds (default 7)")
    p.add_argument("--only", default=None, help="only the cases whose label contains this (case-insensitive)")
    p.add_argument("--no-compiled", action="store_true", help="skip the compiled column (no numba compilation)")
    args = p.parse_args(argv)
    cases = [c for c in CASES if args.only is None or args.only.lower() in c[0].lower()]
    if not cases:
        print(f"bench/blocks.py: --only {args.only!r} matches no case (the cases: "
              f"{', '.join(c[0] for c in CASES)})", file=sys.stderr)
        return 2
    print(f"per tick, CPU time, best of {args.repeat} rounds; each block alternates with the reference (an empty "
          f"Python function call with the same arguments in the same loop); compiled: {args.members} members x "
          f"{args.ens_ticks} ticks")
    print(f"{'block (path)':34s} {'single us/tick':>14s} {'empty call us':>14s} {'ratio':>7s} "
          f"{'compiled us/member-tick':>24s}")
    for label, factory, spec in cases:
        one, ref = time_single(factory, spec, args.ticks, args.repeat)
        comp = None if args.no_compiled else time_compiled(factory, spec, args.ens_ticks, args.members,
                                                            max(3, args.repeat // 2))
        ctext = "-" if comp is None else f"{1e6 * comp:.4f}"
        print(f"{label:34s} {1e6 * one:14.3f} {1e6 * ref:14.3f} {one / ref:6.1f}x {ctext:>24s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
