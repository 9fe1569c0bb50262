"""Benchmark of the HandPlant (issue 4's speed budget).

    python bench/plant.py [--members 200] [--repeat 3]

Prints, best of ``--repeat``:
- a single 5 s run of diagrams/finger_bend.yaml (plant + three PIDs + engine), budget 1 s;
- the 200-bend ensemble of finger_bend.yaml as shipped (6 s each), budget 60 s;
- the plant alone (output + update, the bend's inputs replayed): cost per control step and per sub-step, single and
  per ensemble member;
- a reference measured in the same run: a hand-written pure-Python float loop of the same three screws' sub-steps
  (no kinematics, no sensors), so the ratios stay meaningful on a noisy machine.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import sim  # noqa: E402
from blocks.hand import HandPlant  # noqa: E402
from sim.block import MemberStreams  # noqa: E402


def best(f, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def plant_alone(n, U, substeps=10):
    p = HandPlant(object=None, substeps=substeps)
    p.name = "hand"
    p.configure(1e-3)
    x = p.init(n, MemberStreams(1, "hand", range(n)))
    zeros = 0.0
    t0 = time.perf_counter()
    for k in range(U.shape[0]):
        t = k * 1e-3
        p.output(t, x)
        u = U[k] if n == 1 else np.full(n, U[k])
        x = p.update(t, x, u, u, u, zeros, zeros, zeros, zeros, zeros, zeros, zeros, zeros)
    return time.perf_counter() - t0


def reference_loop(U, substeps=10):
    """Pure floats: the three screws' implicit-friction sub-steps under constant gravity load."""
    h = 1e-3 / substeps
    m = 2e-6 * (2 * math.pi * 4 / 1e-3) ** 2 * 1e-3
    B = 1e-4 * (2 * math.pi * 4 / 1e-3) ** 2 / 2 / 1000
    GF = 0.01 * (2 * math.pi * 4 / 1e-3) / 2
    a = m / h
    inv = 1.0 / (a + B)
    s = [0.0, 0.0, 0.0]
    v = [0.0, 0.0, 0.0]
    t0 = time.perf_counter()
    for k in range(U.shape[0]):
        u = float(U[k])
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
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    d = sim.load(ROOT / "diagrams" / "finger_bend.yaml")

    t_single, r = best(lambda: sim.run(d, duration=5.0), args.repeat)
    t_ens, re = best(lambda: sim.run(d, ensemble=args.members), max(1, args.repeat // 3))
    U = np.clip(0.5 * (np.where(np.arange(5000) >= 200, 52.0, 0.0) - r["hand.E1"]), -3, 3)   # the bend's command
    S = 10
    t_plant1, _ = best(lambda: plant_alone(1, U, S), args.repeat)
    t_plantN, _ = best(lambda: plant_alone(args.members, U, S), max(1, args.repeat // 3))
    t_ref, _ = best(lambda: reference_loop(U, S), args.repeat)
    ticks = U.shape[0]
    # the same bend closing on a 30 mm cylinder: about 2 s of the 5 s with all three fingers in contact
    grasp = sim.load(ROOT / "diagrams" / "finger_bend.yaml",
                     overrides=["blocks.hand.object={radius: 30, spread: 0}", "log=[hand.fn2]"])
    t_grasp, rg = best(lambda: sim.run(grasp, duration=5.0), args.repeat)
    contact_ticks = int((rg["hand.fn2"] > 0).sum())
    print(f"HandPlant benchmark ({ticks} ticks of 1 ms, {S} sub-steps per tick)")
    print(f"{'case':58s} {'time':>10s} {'budget':>8s}")
    print(f"{'finger_bend.yaml, single 5 s run (plant + 3 PIDs + engine)':58s} {t_single:9.3f}s {'1 s':>8s}")
    dur = re.t.size * 1e-3
    print(f"{f'finger_bend.yaml, {args.members} members x {dur:g} s':58s} {t_ens:9.3f}s {'60 s':>8s}")
    print(f"{'finger_bend.yaml + 30 mm object, single 5 s run':58s} {t_grasp:9.3f}s "
          f"({contact_ticks} ticks in contact)")
    print(f"{'plant alone, single run: per control step':58s} {1e6 * t_plant1 / ticks:8.1f}us")
    print(f"{'plant alone, single run: per sub-step (all 3 fingers)':58s} {1e6 * t_plant1 / ticks / S:8.2f}us")
    print(f"{f'plant alone, {args.members} members: per sub-step per member':58s} "
          f"{1e6 * t_plantN / ticks / S / args.members:8.3f}us")
    print(f"{'reference: float loop of the 3 screws, per sub-step':58s} {1e6 * t_ref / ticks / S:8.2f}us")
    print(f"{'ratio plant (single) / reference loop':58s} {t_plant1 / t_ref:8.2f}x")
    print(f"{'ratio ensemble member / single run (per sub-step)':58s} {t_plantN / args.members / t_plant1:8.4f}x")
    ok = t_single <= 1.0 and t_ens <= 60.0
    print("budgets met" if ok else "BUDGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
