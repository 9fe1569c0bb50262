"""Benchmark: the reference PID loop (diagrams/pid_step.yaml, 10,000 steps) three ways, in one process.

    python bench/reference_loop.py [--repeat 5] [--skip-control]

1. ``sim.run`` on diagrams/pid_step.yaml (single run, and an ensemble of 1000 members);
2. a hand-written loop of the same difference equations on Python floats (the floor for a Python simulator);
3. python-control's ``input_output_response`` on an ``interconnect`` of the same loop (one run: it is slow).

Prints the best of ``--repeat`` wall times and the ratios against the hand-written loop measured in the same run
(these machines are noisy: compare ratios, not seconds). It also checks that all three agree.
Targets (issue 2): single run <= 5x the hand-written loop; ensemble of 1000 in < 1 s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))     # this tree's packages first: bench/blocks.py must not shadow the blocks package

import numpy as np  # noqa: E402

import sim  # noqa: E402
TS, STEPS, KP, KI, KD, N, UMAX = 1e-3, 10000, 2.0, 1.0, 0.05, 100.0, 5.0


def plant_matrices():
    import control
    P = control.c2d(control.ss(control.tf([1.0], [1.0, 2.0, 1.0])), TS, "zoh")
    return np.asarray(P.A), np.asarray(P.B).ravel(), np.asarray(P.C).ravel()


def hand_loop(A, B, C):
    """The loop written out on floats: what a careful engineer would write by hand."""
    a00, a01, a10, a11 = (float(v) for v in A.ravel())
    b0, b1 = (float(v) for v in B)
    c0, c1 = (float(v) for v in C)
    kiTs = KI * TS
    xi = xf = x0 = x1 = 0.0
    ys = [0.0] * STEPS
    for k in range(STEPS):
        y = c0 * x0 + c1 * x1
        e = 1.0 - y
        d = N * (KD * e - xf)
        u = KP * e + xi + d
        v = -UMAX if u < -UMAX else (UMAX if u > UMAX else u)
        ys[k] = y
        xi += kiTs * e
        xf += TS * d
        x0, x1 = a00 * x0 + a01 * x1 + b0 * v, a10 * x0 + a11 * x1 + b1 * v
    return np.array(ys)


def control_loop():
    """python-control: PID, saturation and plant as I/O systems, interconnected, simulated."""
    import control
    A, B, C = plant_matrices()
    plant = control.ss(A, B.reshape(2, 1), C.reshape(1, 2), 0, TS, inputs="v", outputs="y", name="plant")

    def pid_update(t, x, u, params):
        e = u[0]
        d = N * (KD * e - x[1])
        return np.array([x[0] + KI * TS * e, x[1] + TS * d])

    def pid_output(t, x, u, params):
        e = u[0]
        return np.array([KP * e + x[0] + N * (KD * e - x[1])])

    pid = control.nlsys(pid_update, pid_output, inputs="e", outputs="u", states=2, dt=TS, name="pid")
    sat = control.nlsys(None, lambda t, x, u, p: np.clip(u, -UMAX, UMAX), inputs="u", outputs="v", dt=TS,
                        name="sat")
    err = control.summing_junction(inputs=["r", "-y"], output="e", dt=TS)
    loop = control.interconnect([plant, pid, sat, err], inplist="r", outlist="y", dt=TS)
    t = np.arange(STEPS) * TS
    return control.input_output_response(loop, t, np.ones(STEPS)).outputs.ravel()


def best_of(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-control", action="store_true", help="skip python-control (it takes 10-20 s)")
    args = ap.parse_args()

    A, B, C = plant_matrices()
    diagram = sim.load(ROOT / "diagrams" / "pid_step.yaml")
    t_hand, y_hand = best_of(lambda: hand_loop(A, B, C), args.repeat)
    t_sim, r = best_of(lambda: sim.run(diagram), args.repeat)
    t_ens, ens = best_of(lambda: sim.run(diagram, ensemble=1000), max(1, args.repeat // 2))
    assert np.max(np.abs(r["plant.y"] - y_hand)) < 1e-9, "sim.run disagrees with the hand-written loop"
    assert np.array_equal(ens["plant.y"][999], r["plant.y"]), "ensemble member differs from the single run"
    rows = [("hand-written float loop", t_hand), ("sim.run, single run", t_sim),
            ("sim.run, ensemble of 1000", t_ens)]
    if not args.skip_control:
        t_ctl, y_ctl = best_of(control_loop, 1)
        assert np.max(np.abs(y_ctl - y_hand)) < 1e-9, "python-control disagrees with the hand-written loop"
        rows.append(("python-control interconnect + input_output_response", t_ctl))

    print(f"reference PID loop with saturation, {STEPS} steps (best of {args.repeat}; ratios vs the hand loop)")
    print(f"{'method':<55} {'time [ms]':>10} {'ratio':>9} {'us/step':>9}")
    for name, t in rows:
        print(f"{name:<55} {1e3 * t:>10.2f} {t / t_hand:>8.2f}x {1e6 * t / STEPS:>9.3f}")
    ratio = t_sim / t_hand
    print(f"\nsingle run: {ratio:.2f}x the hand loop (target <= 5x): {'ok' if ratio <= 5 else 'MISSED'}")
    print(f"ensemble of 1000: {t_ens:.3f} s, {1e6 * t_ens / STEPS / 1000:.3f} us per member-step "
          f"(target < 1 s): {'ok' if t_ens < 1 else 'MISSED'}")
    if not args.skip_control:
        print(f"python-control takes {t_ctl / t_sim:.0f}x as long as sim.run")


if __name__ == "__main__":
    main()
