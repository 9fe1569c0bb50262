"""Benchmark of the contact detector's ``side`` option: ``above`` against ``both`` (the paper's form), same run.

    python bench/contact_side.py [--finger 1] [--queries 20000] [--rounds 5]

D is a shipped contact model (diagrams/models/finger<N>.npz). The queries are held-out plant runs of that finger
(``finger_bend.yaml`` seed 7 members 0-2 and ``finger_touch.yaml`` seed 7 members 3-5, as bench/contact.py), plus
readings of the same stream moved 0.05-0.5 N below it (the case ``above`` adds work for), shuffled.

Single-query latency is one point per call through the block's scalar kernel (the 1 kHz loop), each call timed on
its own (perf_counter_ns; the timer's own cost is printed and included). The methods are measured in interleaved
rounds and each figure is the median over rounds of the per-round median, so load from other processes hits both
sides alike. Batch figures: one ``decide`` call (the kernel per reading) on n readings, best of 50.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from blocks.contact import ContactDetector, ContactModel  # noqa: E402
sys.path.insert(0, HERE)
from contact import timer_overhead  # noqa: E402  (bench/contact.py: the timer's own cost)


def stream(finger):
    import sim
    out = []
    for diagram, members in (("finger_bend.yaml", range(3)), ("finger_touch.yaml", range(3, 6))):
        d = sim.load(os.path.join(ROOT, "diagrams", diagram))
        r = sim.run(d, seed=7, members=list(members), log=[f"hand.E{finger}", f"hand.L{finger}"])
        E, L = (np.atleast_2d(np.asarray(r[f"hand.{k}{finger}"], dtype=float)) for k in ("E", "L"))
        out.append(np.column_stack([E.ravel(), L.ravel()]))
    return np.vstack(out)


def per_call(f, Q):
    pc = time.perf_counter_ns
    out = np.empty(len(Q), dtype=np.int64)
    for k, (e, l) in enumerate(Q):
        t0 = pc()
        f(0.0, None, e, l)
        out[k] = pc() - t0
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--finger", type=int, choices=(1, 2, 3), default=1)
    ap.add_argument("--queries", type=int, default=20_000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)

    m = ContactModel.load(os.path.join(ROOT, "diagrams", "models", f"finger{args.finger}.npz"))
    t0 = time.perf_counter()
    S = stream(args.finger)
    rng = np.random.default_rng(7)
    low = S[rng.integers(0, len(S), len(S) // 4)] - np.column_stack([np.zeros(len(S) // 4),
                                                                     rng.uniform(0.05, 0.5, len(S) // 4)])
    Q = np.vstack([S, low])
    Q = Q[rng.permutation(len(Q))[:args.queries]]
    Ql = [(float(e), float(l)) for e, l in Q]
    print(f"finger {args.finger}: {m}; {len(Ql)} queries (held-out stream + 25 % moved below it, made in "
          f"{time.perf_counter() - t0:.1f} s)")

    blocks, t_build = {}, {}
    for index in ("table", "grid"):
        for side in ("both", "above"):
            for latch in (False, True):
                t0 = time.perf_counter()
                blocks[index, side, latch] = ContactDetector(model=m, index=index, side=side, latch=latch)
                t_build[index, side, latch] = time.perf_counter() - t0

    def scalar(blk):
        out, upd, p = blk.output_kernel, blk.update_kernel, blk.params()     # as the engine calls them
        x = blk.init(1, None)[0].tolist()
        if upd is None:
            return lambda t, _x, e, l: out(t, x, p, e, l)

        def step(t, _x, e, l):
            y = out(t, x, p, e, l, False)
            upd(t, x, p, e, l, False)
            x[0] = 0.0                  # keep the latch open: every call does the lookup
            return y
        return step

    kern = {k: scalar(b) for k, b in blocks.items()}
    answers = {k: [bool(f(0.0, None, e, l)) for e, l in Ql] for k, f in kern.items()}
    med = {k: [] for k in kern}
    p99 = {k: [] for k in kern}
    for _ in range(args.rounds):
        for k, f in kern.items():
            ns = per_call(f, Ql)
            med[k].append(np.median(ns) / 1e3)
            p99[k].append(np.percentile(ns, 99) / 1e3)
    ovh = timer_overhead()
    frac = {s: float(np.mean(answers["table", s, False])) for s in ("both", "above")}
    print(f"contact fraction: both {frac['both']:.1%}, above {frac['above']:.1%}; timer overhead {ovh:.0f} ns "
          f"(included)")
    print(f"\nsingle query, one point per call ({args.rounds} interleaved rounds):")
    print(f"  {'index':6s} {'latch':6s} {'both us':>8s} {'above us':>9s} {'ratio':>6s} {'p99 both':>9s} "
          f"{'p99 above':>10s}   build above s")
    for index in ("table", "grid"):
        for latch in (False, True):
            b, a = np.median(med[index, "both", latch]), np.median(med[index, "above", latch])
            pb, pa = np.median(p99[index, "both", latch]), np.median(p99[index, "above", latch])
            print(f"  {index:6s} {str(latch):6s} {b:8.3f} {a:9.3f} {a / b:6.2f} {pb:9.3f} {pa:10.3f}   "
                  f"{t_build[index, 'above', latch]:.4f}")
    same = all(answers[i, s, True] == answers["table", s, False] for i in ("table", "grid") for s in ("both", "above"))
    print(f"  identical decisions across index and latch (latch held open): {same}")

    print("\noffline batch, one decide call on n readings (best of 50):")
    for n in (50, 1000):
        E, L = Q[:n, 0].copy(), Q[:n, 1].copy()
        row = []
        for side in ("both", "above"):
            blk = blocks["table", side, False]
            ts = []
            for _ in range(50):
                t0 = time.perf_counter()
                r = blk.decide(E, L)
                ts.append(time.perf_counter() - t0)
            row.append(min(ts))
            assert r.tolist() == answers["table", side, False][:n]
        print(f"  n = {n:5d}: both {row[0] * 1e6:8.1f} us, above {row[1] * 1e6:8.1f} us, ratio {row[1] / row[0]:.2f}")


if __name__ == "__main__":
    main()
