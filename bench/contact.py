"""Benchmark of the contact detector (Algorithm 2) and of Algorithm 1 fast vs literal.

    python bench/contact.py [--data plant|bands] [--points 150000] [--alg1-points 20000] [--queries 20000]
                            [--skip-literal]

``--data plant`` (default): D is made by the hand plant, ``diagrams/finger_bend.yaml`` run as an ensemble (finger 1;
seed 1 for Algorithm 2's D, seed 3 for Algorithm 1's), whole bends added in member order until D holds about
``--points`` distinct lattice points, cleaned as ``graspsim export`` does (``reports.hand_cli.clean_bends``); the
queries come from held-out plant runs (seed 7: three no-contact bends and three contact-twice runs of
``finger_touch.yaml``) plus uniform points. ``--data bands``: the same from the synthetic generator tests/bands.py.

Every figure is measured in the same run as its references (brute-force numpy, scipy cKDTree, scikit-learn KDTree,
scikit-learn DBSCAN in the literal loop); ratios are printed next to them. Single-query latency is one point per call,
as in a 1 kHz control loop, each call timed on its own (perf_counter_ns; the timer's own cost is printed).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))

import bands  # noqa: E402
from blocks.contact import ContactDetector, ContactModel  # noqa: E402

ROOT = os.path.dirname(HERE)
PLANT_POINTS_PER_BEND = 1500   # first batch = target / this (~100 bends for 150k); each sim.run call costs ~1.2 s
                               # fixed (6000 ticks) plus ~10 ms per member, so few large batches; doubles per call


def plant_runs(diagram, seed, members):
    """Finger 1's (E, L) of ``members`` of a plant diagram: two (n, T) arrays."""
    import sim
    d = sim.load(os.path.join(ROOT, "diagrams", diagram))
    r = sim.run(d, seed=seed, members=list(members), log=["hand.E1", "hand.L1"])
    E, L = (np.asarray(r[k], dtype=float) for k in ("hand.E1", "hand.L1"))
    return (E[None, :], L[None, :]) if E.ndim == 1 else (E, L)


def make_D_plant(target, seed):
    """finger_bend.yaml bends (finger 1) in member order until about ``target`` distinct lattice points, cleaned
    as ``graspsim export`` does. Returns (points (n, 2) [E, L], bends, samples)."""
    from reports.hand_cli import clean_bends
    Es, Ls, seen = [], [], set()
    n, b0, batch = 0, 0, max(8, -(-target // PLANT_POINTS_PER_BEND))
    while n < target:
        E, L = plant_runs("finger_bend.yaml", seed, range(b0, b0 + batch))
        b0, batch = b0 + batch, 2 * batch
        for e, l in zip(E, L):
            Es.append(e)
            Ls.append(l)
            seen.update(((np.rint(e / 0.01).astype(np.int64) << 20) + np.rint(l / 0.01).astype(np.int64)).tolist())
            n = len(seen)
            if n >= target:
                break
    E, L = np.array(Es), np.array(Ls)
    iE, iL, _ = clean_bends(E, L, 0.01, 0.01, "all")
    return np.column_stack([iE * 0.01, iL * 0.01]), len(Es), E.size


def plant_stream():
    """Held-out plant runs of finger 1 as one 1 kHz stream: 3 no-contact bends, 3 contact-twice runs (seed 7)."""
    E0, L0 = plant_runs("finger_bend.yaml", 7, range(3))
    E1, L1 = plant_runs("finger_touch.yaml", 7, range(3, 6))      # other members: other locks and noise
    return np.column_stack([np.concatenate([E0.ravel(), E1.ravel()]), np.concatenate([L0.ravel(), L1.ravel()])])


def make_D(target, seed):
    """Concatenate bends until about ``target`` distinct lattice points."""
    rng = np.random.default_rng(seed)
    Es, Ls, seen = [], [], set()
    n = 0
    while n < target:
        E, L, _ = bands.bend_run(rng)
        Es.append(E)
        Ls.append(L)
        iE = np.rint(E / 0.01).astype(np.int64)
        iL = np.rint(L / 0.01).astype(np.int64)
        seen.update(((iE << 20) + iL).tolist())
        n = len(seen)
    return np.column_stack([np.concatenate(Es), np.concatenate(Ls)]), len(Es)


def per_call(f, Q, repeat_warm=200):
    """Time f(e, l) for each query on its own; returns ns array."""
    pc = time.perf_counter_ns
    for e, l in Q[:repeat_warm]:
        f(e, l)
    out = np.empty(len(Q), dtype=np.int64)
    for k, (e, l) in enumerate(Q):
        t0 = pc()
        f(e, l)
        out[k] = pc() - t0
    return out


def timer_overhead(n=20000):
    pc = time.perf_counter_ns
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        t0 = pc()
        out[k] = pc() - t0
    return float(np.median(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", choices=("plant", "bands"), default="plant",
                    help="D from the hand plant (finger_bend.yaml, default) or from tests/bands.py")
    ap.add_argument("--points", type=int, default=150_000)
    ap.add_argument("--alg1-points", type=int, default=20_000)
    ap.add_argument("--queries", type=int, default=20_000)
    ap.add_argument("--skip-literal", action="store_true")
    args = ap.parse_args(argv)

    from scipy.spatial import cKDTree
    from sklearn.neighbors import KDTree

    print("== Algorithm 2 (real-time detector) ==")
    t0 = time.perf_counter()
    if args.data == "plant":
        raw, runs, rows = make_D_plant(args.points, seed=1)
    else:
        raw, runs = make_D(args.points, seed=1)
        rows = raw.shape[0]
    t_data = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = ContactModel(max_pts=20, fos=1.5).fit(raw)
    t_fit = time.perf_counter() - t0
    s = model.summary()
    print(f"D: {runs} bends ({args.data}, made in {t_data:.2f} s), {rows} rows, {s['n_points']} distinct lattice "
          f"points; fast Algorithm 1 "
          f"{t_fit:.2f} s (incl. the table): Eps={s['eps']:g} MinPts={s['min_pts']} tEps={s['t_eps']:g} "
          f"tMinPts={s['t_min_pts']}, {s['n_checks']} loop checks, {s['n_evals']} evaluated")
    print(f"index: lattice table, {s['index_tiles']} tiles of {1 << model.table_.sh}^2 bits, "
          f"{s['index_bytes'] / 1e6:.2f} MB (D itself as int64: {model.U_.nbytes / 1e6:.2f} MB)")

    # queries: held-out runs (the 1 kHz stream), one with touches, plus uniform points around the band
    rng = np.random.default_rng(7)
    if args.data == "plant":
        stream = plant_stream()
    else:
        held = [bands.bend_run(rng, touches=((25, 2.5), (49, 2.5)) if i % 2 else ())[:2] for i in range(6)]
        stream = np.column_stack([np.concatenate([h[0] for h in held]), np.concatenate([h[1] for h in held])])
    uni = np.column_stack([np.round(rng.uniform(0, 52, 5000), 2), np.round(rng.uniform(-0.5, 5, 5000), 2)])
    Q = np.vstack([stream, uni])
    Q = Q[rng.permutation(len(Q))[:args.queries]]
    Ql = [(float(e), float(l)) for e, l in Q]

    X = (model.U_ * np.array([model.lattice.A, model.lattice.B])).astype(float)
    Xi = model.U_ * np.array([model.lattice.A, model.lattice.B])
    R, T = model.R_, model.T_
    dE, dL, A, B = model.lattice.dE, model.lattice.dL, model.lattice.A, model.lattice.B
    kd = cKDTree(X)
    skt = KDTree(X)

    def q_int(e, l):
        return round(e / dE) * A, round(l / dL) * B

    def brute(e, l):
        x, y = q_int(e, l)
        dx = Xi[:, 0] - x
        dy = Xi[:, 1] - y
        return int(np.count_nonzero(dx * dx + dy * dy <= R * R)) < T

    def ckd(e, l):
        return kd.query_ball_point(q_int(e, l), R, return_length=True) < T

    def sk(e, l):
        return skt.query_radius([q_int(e, l)], R, count_only=True)[0] < T

    # the block's output kernel as the engine calls it: output_kernel(t, x, p, E, L), x its (empty) state row
    blk = ContactDetector(model=model)
    kernel, kp = blk.output_kernel, blk.params()

    def block(e, l):
        return kernel(0.0, [], kp, e, l)

    gblk = ContactDetector(model=model, index="grid")
    grid, gp = gblk.output_kernel, gblk.params()

    def block_grid(e, l):
        return grid(0.0, [], gp, e, l)

    isc = model.is_contact
    n_slow = min(len(Ql), 2000)
    methods = [("ContactDetector (table)", block, Ql), ("model.is_contact (table)", isc, Ql),
               ("ContactDetector (grid, literal Alg. 2)", block_grid, Ql),
               ("scipy cKDTree.query_ball_point", ckd, Ql),
               ("sklearn KDTree.query_radius", sk, Ql[:n_slow]), ("brute force numpy", brute, Ql[:n_slow])]
    ovh = timer_overhead()
    answers = {}
    rows = []
    for name, f, qs in methods:
        answers[name] = [bool(f(e, l)) for e, l in qs]
        ns = per_call(f, qs)
        rows.append((name, len(qs), np.median(ns) / 1e3, np.percentile(ns, 99) / 1e3))
    ref = answers["brute force numpy"]
    agree = all(a[:len(ref)] == ref for a in answers.values())
    full_agree = answers["ContactDetector (table)"] == answers["scipy cKDTree.query_ball_point"] \
        == answers["ContactDetector (grid, literal Alg. 2)"] == answers["model.is_contact (table)"]
    frac = float(np.mean(answers["ContactDetector (table)"]))
    ckd_med = rows[3][2]
    print(f"\nsingle query, one point per call ({len(Ql)} queries; {frac:.1%} contact; timer overhead "
          f"{ovh:.0f} ns included):")
    print(f"  {'method':40s} {'n':>6s} {'median us':>10s} {'p99 us':>9s} {'vs cKDTree':>11s}")
    for name, n, med, p99 in rows:
        print(f"  {name:40s} {n:6d} {med:10.3f} {p99:9.3f} {ckd_med / med:10.1f}x")
    print(f"  identical decisions: brute-force subset {agree}; all fast paths on all queries {full_agree}")

    # batch of 1000
    Qb = Q[:1000]
    qi = np.column_stack([np.rint(Qb[:, 0] / dE) * A, np.rint(Qb[:, 1] / dL) * B])

    def best(f, rep=20):
        ts = []
        for _ in range(rep):
            t0 = time.perf_counter()
            r = f()
            ts.append(time.perf_counter() - t0)
        return min(ts), r

    def brute_batch():
        return np.array([brute(float(e), float(l)) for e, l in Qb])

    b = [("model.is_contact(array)", lambda: model.is_contact(Qb[:, 0], Qb[:, 1]), 20),
         ("ContactDetector.decide (kernel per reading)", lambda: blk.decide(Qb[:, 0], Qb[:, 1]), 20),
         ("scipy cKDTree (return_length)", lambda: kd.query_ball_point(qi, R, return_length=True) < T, 20),
         ("sklearn KDTree (count_only)", lambda: skt.query_radius(qi, R, count_only=True) < T, 5),
         ("brute force numpy", brute_batch, 1)]
    print("\nbatch of 1000 queries:")
    res = []
    for name, f, rep in b:
        t, r = best(f, rep)
        res.append((name, t, np.asarray(r)))
    for name, t, r in res:
        print(f"  {name:40s} {t * 1e3:9.3f} ms  {res[2][1] / t:7.1f}x vs cKDTree  same={np.array_equal(r, res[0][2])}")

    print("\n== Algorithm 1: fast vs literal (scikit-learn DBSCAN in the paper's loop) ==")
    if args.data == "plant":
        raw1, runs1, _ = make_D_plant(args.alg1_points, seed=3)
    else:
        raw1, runs1 = make_D(args.alg1_points, seed=3)
    t0 = time.perf_counter()
    fast = ContactModel(max_pts=20, fos=1.5, method="fast").fit(raw1)
    tf = time.perf_counter() - t0
    print(f"D: {runs1} bends ({args.data}), {fast.n_points_} distinct points; MaxPts = 20, FoS = 1.5")
    print(f"  fast    {tf:8.2f} s  Eps={fast.eps_:g} MinPts={fast.min_pts_} tEps={fast.t_eps_:g} "
          f"tMinPts={fast.t_min_pts_} checks={fast.n_checks_} (evaluated {fast.n_evals_})")
    if not args.skip_literal:
        t0 = time.perf_counter()
        lit = ContactModel(max_pts=20, fos=1.5, method="literal").fit(raw1)
        tl = time.perf_counter() - t0
        same = (fast.eps_, fast.min_pts_, fast.t_eps_, fast.t_min_pts_, fast.n_checks_) == \
            (lit.eps_, lit.min_pts_, lit.t_eps_, lit.t_min_pts_, lit.n_checks_)
        print(f"  literal {tl:8.2f} s  Eps={lit.eps_:g} MinPts={lit.min_pts_} tEps={lit.t_eps_:g} "
              f"tMinPts={lit.t_min_pts_} checks={lit.n_checks_}")
        print(f"  speed-up {tl / tf:.1f}x, identical output: {same}")


if __name__ == "__main__":
    main()
