"""Monte Carlo at scale: the grasp's success rate over many random grasps, in bounded memory.

    python bench/montecarlo.py                  # 1,000 and 10,000 grasps on 2 workers, the 3 x 3 sweep, interpreted
    python bench/montecarlo.py --quick          # 200 and 1,000 grasps (a few minutes less)

Every figure is one ``graspsim`` command run in a subprocess, as a user runs it: wall time and the peak resident
memory of the largest process (``ru_maxrss`` of the waited-for children: the command and its worker processes).
The reference measured in the same run is one grasp alone (``graspsim run --backend compiled``, cache warm; the
time its loop ran): an ensemble's wall time per member is printed as a ratio to it (with 2 workers the ideal is
0.5, start-up and reductions add to it), so a loaded machine shows as both growing together.

Targets (issue "Monte Carlo at scale"): 10,000 grasps in <= 5 min on 2 cores with the compiled engine, peak
resident memory <= 1.5 GB per process; 1,000 vs 10,000 members within 20 % of peak memory; a sweep of the grasp
over 3 x 3 gains with 20 members a point in <= 1 min; without the compiled engine, the same memory bounds.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GRASP = ROOT / "diagrams" / "stable_grasp.yaml"


def measure(args: list[str], cwd) -> tuple[float, float, str]:
    """(wall s, peak RSS MB of the largest process, stdout) of ``graspsim ARGS`` in a fresh process tree.

    ru_maxrss of RUSAGE_CHILDREN is the largest of every process waited for so far, so each command runs in its
    own Python child that reports its own children's maximum."""
    code = ("import json, resource, subprocess, sys, time; t = time.perf_counter(); "
            "p = subprocess.run([sys.executable, '-m', 'sim.cli'] + sys.argv[1:], capture_output=True, text=True); "
            "print(json.dumps([time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, "
            "p.returncode, p.stdout, p.stderr]))")
    out = subprocess.run([sys.executable, "-c", code] + args, capture_output=True, text=True, cwd=cwd, check=True)
    wall, rss, rc, stdout, stderr = json.loads(out.stdout)
    if rc not in (0, 1):
        raise SystemExit(f"graspsim {' '.join(args)} failed ({rc}):\n{stderr}")
    return wall, rss, stdout


def headline(stdout: str) -> str:
    return next((line.strip() for line in stdout.splitlines() if "success rate" in line), "(no headline)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="200 and 1,000 grasps instead of 1,000 and 10,000")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--interpreted", type=int, default=60,
                    help="members of the interpreted-engine memory check (it costs ~0.7 s a grasp)")
    a = ap.parse_args()
    small, large = (200, 1000) if a.quick else (1000, 10_000)
    w = str(a.workers)
    print(f"machine: {os.cpu_count()} cores; {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        # warm the compiled loop's cache (a cold compile is ~55 s, paid once per user and structure)
        measure(["run", str(GRASP), "--backend", "compiled", "--out", f"{tmp}/warm"], tmp)
        _, ref_rss, out = measure(["run", str(GRASP), "--backend", "compiled", "--out", f"{tmp}/one"], tmp)
        ref = float(re.search(r"ran in ([0-9.]+) s", out).group(1))
        print(f"reference: one grasp alone, compiled, warm cache: its loop ran in {1e3 * ref:.1f} ms; the process "
              f"peaked at {ref_rss:.0f} MB")
        rows = []
        for n in (small, large):
            wall, rss, out = measure(["check", str(GRASP), "--ensemble", str(n), "--workers", w], tmp)
            rows.append((n, wall, rss))
            print(f"check --ensemble {n:,} --workers {w}: {wall:.1f} s ({1e3 * wall / n:.1f} ms a grasp, "
                  f"{wall / n / ref:.3f} x one grasp alone), peak {rss:.0f} MB per process")
            print(f"  {headline(out)}")
        (n0, _, r0), (n1, _, r1) = rows
        print(f"peak memory {n1:,} vs {n0:,} members: {r1 / r0:.2f} x (target within 1.20 x)")
        # a sweep of the grasp over 3 x 3 gains, 20 members a point
        sweep = Path(tmp) / "sweep.yaml"
        sweep.write_text(f"diagram: {GRASP}\nensemble: 20\ngrid:\n  params.kp_F: [1.0, 1.5, 2.0]\n"
                         f"  params.ki_F: [0.3, 0.6, 0.9]\n")
        wall, rss, out = measure(["sweep", str(sweep), "--workers", w, "--out", f"{tmp}/sweep"], tmp)
        print(f"sweep 3 x 3 gains x 20 members (180 grasps), --workers {w}: {wall:.1f} s (target <= 60 s), "
              f"peak {rss:.0f} MB per process")
        # the interpreted engine: the same chunking, the same bound
        n = a.interpreted
        for members in (n // 3, n):
            wall, rss, out = measure(["check", str(GRASP), "--ensemble", str(members), "--workers", w, "--backend",
                                      "interpreted"], tmp)
            print(f"interpreted: check --ensemble {members} --workers {w}: {wall:.1f} s "
                  f"({wall / members:.2f} s a grasp), peak {rss:.0f} MB per process")
    return 0


if __name__ == "__main__":
    sys.exit(main())
