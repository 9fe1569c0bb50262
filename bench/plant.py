"""Benchmark of the HandPlant (issue 8's speed targets), with ratios to a float reference loop measured in the same run.

    python bench/plant.py [--repeat 3] [--members 200] [--squeeze-members 100] [--ensemble-backend compiled] [--quick]

Cases (best of ``--repeat``; the machine may be shared, so compare the ratios):
- free bend: diagrams/finger_bend.yaml, a single 5 s run (plant + three PIDs + engine), interpreted; target
  <= 0.2 s;
- closing on a 30 mm object: the same diagram with ``object: {radius: 30, spread: 0}``, single 5 s, interpreted;
  <= 0.25 s;
- 200 free bends of 6 s (finger_bend.yaml as shipped, ``--ensemble 200``, on ``--ensemble-backend``: compiled by
  default, its compilation done before the timings); no slower than about 3 s;
- squeeze and lift: diagrams/squeeze_lift.yaml, 100 members of 5 s, each closing its three fingers at 0.6 V on a
  30 mm object (random offset), the support removed at 2.5 s (the same backend); <= 10 s;
- the reference: a hand-written pure-Python float loop of the three screws' implicit-friction sub-steps (no
  kinematics, no sensors), 5000 ticks of 10 sub-steps (the reference of the earlier benchmark: 0.68 us per sub-step,
  about 0.034 s, on a quiet machine), timed right before each case.

The targets are the issue's seconds on a quiet machine, stated as ratios to that reference (0.2 s = 5.9x, 0.25 s =
7.4x, the 2.94 s of the earlier 200-bend run = 86x, 10 s = 294x), so they can be checked on a busy one.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from blocks.hand import HandPlant  # noqa: E402


REF_QUIET = 5000 * 10 * 0.68e-6          # s: the reference loop on a quiet machine (earlier benchmark)
TARGETS = {"free": 0.2, "grasp": 0.25, "bends": 2.94, "squeeze": 10.0}     # s on a quiet machine


def best(f, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def reference_loop(ticks, substeps):
    """Pure floats: the three screws' implicit-friction sub-steps under a constant gravity load."""
    h = 1e-3 / substeps
    m = 2e-6 * (2 * math.pi * 4 / 1e-3) ** 2 * 1e-3
    B = 1e-4 * (2 * math.pi * 4 / 1e-3) ** 2 / 2 / 1000
    GF = 0.01 * (2 * math.pi * 4 / 1e-3) / 2
    a = m / h
    inv = 1.0 / (a + B)
    s = [0.0, 0.0, 0.0]
    v = [0.0, 0.0, 0.0]
    for k in range(ticks):
        u = 3.0 if k >= 200 else 0.0
        for i in range(3):
            Fl = 0.5
            c = GF * u - Fl
            Fm = 1.1 * Fl + 5.0
            vi, si = v[i], s[i]
            for _ in range(substeps):
                p = a * vi + c
                vi = math.copysign(max(abs(p) - Fm, 0.0), p) * inv
                si = si + h * vi
            v[i], s[i] = vi, si
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--members", type=int, default=200)
    ap.add_argument("--squeeze-members", type=int, default=100)
    ap.add_argument("--ensemble-backend", choices=("compiled", "interpreted", "auto"), default="compiled",
                    help="backend of the two ensemble cases (the single runs are interpreted)")
    ap.add_argument("--quick", action="store_true", help="one repeat, small ensembles (a smoke run)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat, args.members, args.squeeze_members = 1, 10, 5
    substeps = HandPlant.parameters()["substeps"].default
    ref = lambda: best(lambda: reference_loop(5000, 10), args.repeat)[0]  # noqa: E731
    bend = sim.load(ROOT / "diagrams" / "finger_bend.yaml")
    grasp = sim.load(ROOT / "diagrams" / "finger_bend.yaml",
                     overrides=["blocks.hand.object={radius: 30, spread: 0}",
                                "log=[hand.E*, hand.L*, hand.lock*, hand.lam*, hand.fn*]"])
    squeeze = sim.load(ROOT / "diagrams" / "squeeze_lift.yaml")
    eb = args.ensemble_backend
    for d in (bend, grasp):                   # generate the kernels (and compile them) once, outside the timings
        sim.run(d, duration=2.0, backend="interpreted")
    sim.run(bend, ensemble=2, duration=0.1, backend=eb)
    sim.run(squeeze, ensemble=2, duration=0.1, backend=eb)

    rows = []
    r0 = ref()
    t, _ = best(lambda: sim.run(bend, duration=5.0, backend="interpreted"), args.repeat)
    rows.append(("free", "finger_bend.yaml, single 5 s run (interpreted)", t, min(r0, ref())))
    r0 = ref()
    t, rg = best(lambda: sim.run(grasp, duration=5.0, backend="interpreted"), args.repeat)
    contact_ticks = int((rg["hand.fn2"] > 0).sum())
    rows.append(("grasp", f"closing on a 30 mm object, single 5 s ({contact_ticks} ticks in contact)", t,
                 min(r0, ref())))
    r0 = ref()
    t, _ = best(lambda: sim.run(bend, ensemble=args.members, backend=eb), max(1, args.repeat // 2))
    rows.append(("bends", f"finger_bend.yaml, {args.members} members x 6 s ({eb})", t, min(r0, ref())))
    r0 = ref()
    t, rs = best(lambda: sim.run(squeeze, ensemble=args.squeeze_members, backend=eb), 1)
    held = int((rs["hand.slip"][:, -1] < 5.0).sum())
    rows.append(("squeeze", f"squeeze and lift, {args.squeeze_members} members x 5 s ({held} held, {eb})", t,
                 min(r0, ref())))

    print(f"HandPlant benchmark: {substeps} sub-steps per 1 ms tick; best of {args.repeat}; ratios to the float "
          f"reference loop (3 screws x 10 sub-steps x 5000 ticks, timed next to each case)")
    print(f"{'case':72s} {'time':>8s} {'ref':>7s} {'/ ref':>7s} {'target':>8s}")
    ok = True
    for key, label, t, t_ref in rows:
        target = TARGETS[key] / REF_QUIET
        met = t / t_ref <= target or args.quick
        ok = ok and met
        print(f"{label:72s} {t:7.3f}s {t_ref:6.3f}s {t / t_ref:6.1f}x {target:7.1f}x{'' if met else '  MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
