"""Benchmark of graspsim tune: the issue's two budgets, with ratios to references measured in the same run.

    python bench/tune.py

1. ``graspsim tune diagrams/pid_step.yaml --pid pid --method all --out DIR`` with its report (budget 5 s), in a
   fresh process (imports included), against a fresh process that only runs ``graspsim run`` on the same file.
2. A relay identification on the hand (finger_bend.yaml, PID pid1; budget 10 s), against one plain run of the
   same diagram (the relay test runs it twice: once for the operating point's output, once with the relay).
3. ``graspsim tune FILE --pid pid --method all`` on diagrams with ``checks:`` (pid_step and the two user diagrams of
   tests/test_tune_checks.py: a DC motor's speed loop and a mass-spring-damper's position loop, each with a step
   and a disturbance check), where every design is now run and judged against the file's checks (budget: 1.5x the
   time before that). With ``--before DIR`` (a checkout of an earlier commit: ``git archive COMMIT | tar -x -C
   DIR``) the same commands run on that tree in the same run, and the ratio after/before is printed.
4. The margin design and the analysis of a PI loop with a 157-sample dead time (133.7 e^(-0.1571 s)/(2.752 s + 1),
   the size of the angle loop's first identified model), against the same on its delay-free rational part. With
   the delay realized as 157 states this took minutes; as the exact factor z^-d it costs a few times the
   delay-free loop.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def timed(cmd, cwd=ROOT) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
    return time.perf_counter() - t


def checks_diagrams(tmp: str) -> dict:
    """{name: path}: pid_step and the DC-motor and mass-spring-damper diagrams of tests/test_tune_checks.py."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_tune_checks import FIXTURES
    out = {"pid_step": ROOT / "diagrams" / "pid_step.yaml"}
    for name, text in FIXTURES.items():
        (Path(tmp) / f"{name}.yaml").write_text(text)
        out[name] = Path(tmp) / f"{name}.yaml"
    return out


def tune_with_checks(before: Path | None, repeat: int = 3) -> None:
    """Section 3: best of ``repeat`` fresh processes per diagram, this tree and (``before``) an earlier one."""
    py = sys.executable
    print(f"graspsim tune FILE --pid pid --method all on diagrams with checks (best of {repeat}, fresh processes)")
    print(f"{'diagram':12s} {'now [s]':>8s} {'before [s]':>11s} {'ratio':>7s} {'budget':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, path in checks_diagrams(tmp).items():
            cmd = [py, "-m", "sim.cli", "tune", str(path), "--pid", "pid", "--method", "all"]
            now = min(timed(cmd) for _ in range(repeat))
            if before is None:
                print(f"{name:12s} {now:8.2f} {'-':>11s} {'-':>7s} {1.5:6.1f}x")
                continue
            old = min(timed(cmd, cwd=before) for _ in range(repeat))
            print(f"{name:12s} {now:8.2f} {old:11.2f} {now / old:6.2f}x {1.5:6.1f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, default=None, metavar="DIR",
                    help="an earlier tree to time section 3 against (ratio after/before)")
    ap.add_argument("--checks-only", action="store_true", help="only section 3")
    args = ap.parse_args()
    tune_with_checks(args.before)
    if args.checks_only:
        return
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
    import control
    from sim.identify import DELAY_STATES_MAX, discrete_model
    from sim.tune import LoopForm, analyze, design_margin
    form = LoopForm(1e-3, 100.0)
    plant = control.tf([133.7], [2.752, 1.0])

    def design_and_analyse(P):
        t0 = time.perf_counter()
        kp, ki, kd, _ = design_margin(P, form, "PI", 60.0, horizon=8.0)
        a = analyze(P, form, kp, ki, kd, horizon=8.0)
        return time.perf_counter() - t0, a
    free, _ = design_and_analyse(discrete_model(plant, 0.0, 1e-3))
    delayed, a = design_and_analyse(discrete_model(plant, 0.1571, 1e-3, DELAY_STATES_MAX))
    print("graspsim tune benchmark (best of 2 for the commands; ratios against references of the same run)")
    print(f"{'what':64s} {'time [s]':>9s} {'budget':>7s} {'ratio':>8s}")
    print(f"{'graspsim run diagrams/pid_step.yaml (fresh process, reference)':64s} {ref:9.2f} {'':>7s} {1:8.2f}x")
    print(f"{'graspsim tune pid_step --method all --out DIR (fresh process)':64s} {tune:9.2f} {5:7.0f} "
          f"{tune / ref:8.2f}x")
    print(f"{'sim.run(finger_bend.yaml), 6 s of the hand (reference)':64s} {plain:9.2f} {'':>7s} {1:8.2f}x")
    print(f"{'relay identification on the hand, pid1 (2 runs of 6 s)':64s} {relay:9.2f} {10:7.0f} "
          f"{relay / plain:8.2f}x")
    print(f"{'PI margin design + analysis, no dead time (reference)':64s} {free:9.2f} {'':>7s} {1:8.2f}x")
    print(f"{'the same with a 157-sample dead time (z^-157)':64s} {delayed:9.2f} {'':>7s} {delayed / free:8.2f}x")
    print(f"relay result: Ku = {r.Ku:.4g} V/mm, Tu = {r.Tu:.4g} s ({r.periods} periods)")
    print(f"dead-time loop: PM {a.pm_deg:.2f} deg at wc = {a.wc:.4g} rad/s, Ms {a.ms:.3g}, GM {a.gm_db:.3g} dB")


if __name__ == "__main__":
    main()
