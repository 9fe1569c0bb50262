"""Benchmark of the compiled backend (issue 17's speed targets), with its references timed in the same run.

    python bench/compiled.py [--repeat 3] [--members 100] [--skip-cold] [--skip-grasp]

References, measured here, now (these machines are noisy: read the ratios):
- the reference PID loop (diagrams/pid_step.yaml: PID, saturation, 2nd-order plant, 10k steps) written by hand on
  Python floats, and the same float loop compiled with numba;
Measured:
- the reference loop through ``sim.run(..., backend='compiled')``: one run (target: within 3x the numba float
  loop) and an ensemble of 1000 (target: <= 0.02 us per member-step);
- the stable grasp (diagrams/stable_grasp.yaml, 8 s) compiled: one grasp (target <= 50 ms), ``--members`` grasps
  (target: 100 in <= 3 s on one core), us per member-tick (target <= 3), and the interpreted single run beside it;
- compiling the grasp: cold (a fresh cache folder, a fresh process; target <= 60 s) and warm (a fresh process
  loading the cache; target <= 1.5 s including numba's import); each in a subprocess, so nothing is shared.
Every compiled result is checked bit for bit against the interpreted backend.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import sim  # noqa: E402
from bench.reference_loop import hand_loop, plant_matrices, TS, STEPS, KP, KI, KD, N, UMAX  # noqa: E402

PID_STEP = ROOT / "diagrams" / "pid_step.yaml"
GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
#: a short log of the grasp (the contact flags and force estimates), to show what logging 112 signals costs
FEW = ["hand.E*", "finger*.contact", "finger*.F"]


def numba_float_loop():
    """The hand-written float loop, compiled by numba (the floor: what compiled code does)."""
    import numba

    @numba.njit(cache=False)
    def loop(a00, a01, a10, a11, b0, b1, c0, c1, ys):
        kiTs = KI * TS
        xi = xf = x0 = x1 = 0.0
        for k in range(ys.shape[0]):
            y = c0 * x0 + c1 * x1
            e = 1.0 - y
            d = N * (KD * e - xf)
            u = KP * e + xi + d
            v = -UMAX if u < -UMAX else (UMAX if u > UMAX else u)
            ys[k] = y
            xi += kiTs * e
            xf += TS * d
            x0, x1 = a00 * x0 + a01 * x1 + b0 * v, a10 * x0 + a11 * x1 + b1 * v

    A, B, C = plant_matrices()
    args = tuple(float(v) for v in (*A.ravel(), *B, *C))

    def run():
        ys = np.zeros(STEPS)
        loop(*args, ys)
        return ys
    run()
    return run


def best(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def row(label, seconds, ref=None, ref_label="", target=""):
    ratio = f"{seconds / ref:8.1f}x {ref_label}" if ref else ""
    print(f"  {label:<52} {seconds * 1e3:10.2f} ms  {ratio:<26} {target}")


def reference_loop(repeat):
    print("reference PID loop (10,000 steps)")
    A, B, C = plant_matrices()
    t_hand, ys_hand = best(lambda: hand_loop(A, B, C), repeat)
    nb = numba_float_loop()
    t_nb, ys_nb = best(nb, max(repeat, 5))
    d = sim.load(PID_STEP)
    sim.run(d, backend="compiled")                              # compile (or load) once
    t_one, r = best(lambda: sim.run(d, backend="compiled"), max(repeat, 5))
    assert r.info["backend"] == "compiled", r.info["backend_reason"]
    t_run = min(r.info["timings"]["run_s"] for r in [sim.run(d, backend="compiled") for _ in range(5)])
    t_int, ri = best(lambda: sim.run(d, backend="interpreted"), repeat)
    assert np.array_equal(r["plant.y"], ri["plant.y"]), "compiled and interpreted differ"
    np.testing.assert_allclose(r["plant.y"], ys_hand, rtol=1e-9, atol=1e-12)
    row("hand-written float loop (Python)", t_hand)
    row("the same loop compiled by numba", t_nb, t_hand, "of the Python loop")
    row("sim.run interpreted", t_int, t_hand, "of the Python loop")
    row("sim.run compiled, whole call", t_one, t_nb, "of numba's loop")
    row("sim.run compiled, the loop alone (info run_s)", t_run, t_nb, "of numba's loop", "target <= 3x")
    n = 1000
    t_ens, re = best(lambda: sim.run(d, ensemble=n, backend="compiled"), repeat)
    loop_s = re.info["timings"]["run_s"]
    per = 1e6 * loop_s / (n * STEPS)
    print(f"  {'ensemble of 1000 compiled (loop)':<52} {loop_s * 1e3:10.2f} ms  "
          f"{per:.4f} us per member-step (target <= 0.02); whole call {t_ens:.2f} s")
    k = 7
    alone = sim.run(d, members=[k], backend="interpreted")
    assert np.array_equal(re["plant.y"][k], alone["plant.y"]), "member 7 differs from member 7 alone"


def grasp(repeat, members):
    print("stable grasp (8 s, 8000 ticks)")
    d = sim.load(GRASP)
    sim.run(d, backend="compiled")
    t_c, rc = best(lambda: sim.run(d, backend="compiled"), repeat)
    assert rc.info["backend"] == "compiled", rc.info["backend_reason"]
    t_i, ri = best(lambda: sim.run(d, backend="interpreted"), repeat)
    for name in ri.names:
        assert np.array_equal(rc[name], ri[name], equal_nan=rc[name].dtype.kind == "f"), name
    row("one grasp, interpreted", t_i)
    row("one grasp, compiled (whole call)", t_c, t_i, "of interpreted", "target <= 50 ms")
    row("one grasp, compiled (loop alone)", rc.info["timings"]["run_s"], t_i, "of interpreted")
    cpu0 = time.process_time()
    t_e, re = best(lambda: sim.run(d, ensemble=members, backend="compiled"), 1)
    cpu = time.process_time() - cpu0
    per = 1e6 * re.info["timings"]["run_s"] / (members * re.info["ticks"])
    row(f"{members} grasps compiled (whole call; CPU {cpu:.2f} s)", t_e, None, "",
        f"target 100 in <= 3 s; {per:.2f} us per member-tick (target <= 3)")
    mib = sum(v.nbytes for v in re.signals.values()) / 2**20
    sim.run(d, duration=0.01, backend="compiled", log=FEW)   # another structure: compiled (or loaded) first
    t_few, rf = best(lambda: sim.run(d, ensemble=members, backend="compiled", log=FEW), 1)
    per_few = 1e6 * rf.info["timings"]["run_s"] / (members * rf.info["ticks"])
    row(f"  the same logging {len(rf.names)} signals, not {len(re.names)} ({mib:.0f} MiB)", t_few, None, "",
        f"{per_few:.2f} us per member-tick")
    k = min(members - 1, 3)
    alone = sim.run(d, members=[k], backend="interpreted")
    for name in alone.names:
        assert np.array_equal(re[name][k], alone[name], equal_nan=alone[name].dtype.kind == "f"), name


COMPILE_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import sim
d = sim.load({path!r})
t1 = time.perf_counter()
r = sim.run(d, backend="compiled", duration=0.01)
t2 = time.perf_counter()
assert r.info["backend"] == "compiled", r.info["backend_reason"]
print(json.dumps({{"import_load_s": t1 - t0, "compile_or_load_s": t2 - t1, "total_s": t2 - t0,
                  "compile_s": r.info["compile_s"]}}))
"""


def compile_times(skip_cold):
    print("compiling the stable grasp (each in a fresh process)")
    cache = tempfile.mkdtemp(prefix="graspsim-bench-cache-")
    env = {**os.environ, "GRASPSIM_CACHE_DIR": cache}
    env.pop("NUMBA_CACHE_DIR", None)
    script = COMPILE_SCRIPT.format(root=str(ROOT), path=str(GRASP))

    def once():
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT)
        if out.returncode:
            raise SystemExit(out.stderr)
        return json.loads(out.stdout.strip().splitlines()[-1])
    if not skip_cold:
        cold = once()
        print(f"  {'cold (empty cache): compile':<52} {cold['compile_or_load_s']:10.2f} s   (target <= 60 s)")
    else:
        once()
    warm = once()
    print(f"  {'warm (cached): load and first call':<52} {warm['compile_or_load_s']:10.2f} s   "
          f"(target <= 1.5 s; the process's import and diagram load before it: {warm['import_load_s']:.2f} s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--members", type=int, default=100)
    ap.add_argument("--skip-cold", action="store_true", help="do not time a cold compilation of the grasp")
    ap.add_argument("--skip-grasp", action="store_true")
    args = ap.parse_args(argv)
    reference_loop(args.repeat)
    if not args.skip_grasp:
        grasp(args.repeat, args.members)
        compile_times(args.skip_cold)


if __name__ == "__main__":
    main()
