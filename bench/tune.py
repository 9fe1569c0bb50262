"""Benchmark of graspsim tune: the issue's two budgets, with ratios to references measured in the same run.

    python bench/tune.py

1. ``graspsim tune diagrams/pid_step.yaml --pid pid --method all --out DIR`` with its report (budget 5 s), in a
   fresh process (imports included), against a fresh process that only runs ``graspsim run`` on the same file.
2. A relay identification on the hand (finger_bend.yaml, PID pid1; budget 10 s), against one plain run of the
   same diagram (the relay test runs it twice: once for the operating point's output, once with the relay).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def timed(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t


def main() -> None:
    sys.path.insert(0, str(ROOT))
    py = sys.executable
    env_cmd = [py, "-m", "sim.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        ref = min(timed(env_cmd + ["run", "diagrams/pid_step.yaml", "--out", f"{tmp}/run", "--quiet"])
                  for _ in range(2))
        tune = min(timed(env_cmd + ["tune", "diagrams/pid_step.yaml", "--pid", "pid", "--method", "all", "--out",
                                    f"{tmp}/rep"]) for _ in range(2))
    import sim
    from sim import identify
    d = sim.load(ROOT / "diagrams" / "finger_bend.yaml")
    t = time.perf_counter()
    sim.run(d)
    plain = time.perf_counter() - t
    t = time.perf_counter()
    r = identify.relay_test(d, "pid1")
    relay = time.perf_counter() - t
    print("graspsim tune benchmark (best of 2 for the commands; ratios against references of the same run)")
    print(f"{'what':64s} {'time [s]':>9s} {'budget':>7s} {'ratio':>8s}")
    print(f"{'graspsim run diagrams/pid_step.yaml (fresh process, reference)':64s} {ref:9.2f} {'':>7s} {1:8.2f}x")
    print(f"{'graspsim tune pid_step --method all --out DIR (fresh process)':64s} {tune:9.2f} {5:7.0f} "
          f"{tune / ref:8.2f}x")
    print(f"{'sim.run(finger_bend.yaml), 6 s of the hand (reference)':64s} {plain:9.2f} {'':>7s} {1:8.2f}x")
    print(f"{'relay identification on the hand, pid1 (2 runs of 6 s)':64s} {relay:9.2f} {10:7.0f} "
          f"{relay / plain:8.2f}x")
    print(f"relay result: Ku = {r.Ku:.4g} V/mm, Tu = {r.Tu:.4g} s ({r.periods} periods)")


if __name__ == "__main__":
    main()
