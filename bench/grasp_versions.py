"""The stable grasp's cost per tick against an earlier revision of this repository, measured in the same run.

    python bench/grasp_versions.py --against be81e4f [--members 40] [--repeat 3] [--duration 8]

Checks the revision out into a temporary ``git worktree`` and runs, alternately in fresh subprocesses (so each
imports its own code), ``diagrams/stable_grasp.yaml`` of both: an interpreted single run (what ``graspsim run``
does) and a compiled ensemble of ``--members`` grasps (the compilation, or the load of the cached one, is done
first and not timed), both cut at ``--duration`` s so the two do the same number of ticks. Prints the best of
``--repeat`` of each, per tick (interpreted) and per member-tick (compiled), and the ratio new / old: how much
the changes since that revision cost a grasp's tick. The machine's noise is shared by both sides of a ratio.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: what each subprocess runs: one timing, printed as JSON
PROBE = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import sim
mode, members, duration = sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
d = sim.load(sys.argv[1] + "/diagrams/stable_grasp.yaml")
if mode == "interpreted":
    t0 = time.perf_counter()
    r = sim.run(d, duration=duration, backend="interpreted")
    dt = time.perf_counter() - t0
    print(json.dumps({"us": 1e6 * dt / r.info["ticks"]}))
else:
    sim.run(d, ensemble=2, duration=0.01, backend="compiled")          # compile or load, untimed
    t0 = time.perf_counter()
    r = sim.run(d, ensemble=members, duration=duration, backend="compiled")
    dt = time.perf_counter() - t0
    print(json.dumps({"us": 1e6 * dt / (r.info["ticks"] * members)}))
"""


def probe(tree: Path, mode: str, members: int, duration: float) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, str(tree), mode, str(members), str(duration)],
                         capture_output=True, text=True, check=True, cwd=tree)
    return json.loads(out.stdout.strip().splitlines()[-1])["us"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", required=True, help="the earlier revision (a commit, tag or branch)")
    ap.add_argument("--members", type=int, default=40, help="compiled ensemble size (default 40)")
    ap.add_argument("--repeat", type=int, default=3, help="alternating repetitions; the best counts (default 3)")
    ap.add_argument("--duration", type=float, default=8.0, help="simulated seconds of each run (default 8)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.against],
                       check=True, capture_output=True)
        try:
            rows = []
            for mode in ("interpreted", "compiled"):
                best = {"old": float("inf"), "new": float("inf")}
                for _ in range(args.repeat):
                    for name, tree in (("old", old), ("new", ROOT)):
                        best[name] = min(best[name], probe(tree, mode, args.members, args.duration))
                rows.append((mode, best["old"], best["new"]))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    unit = {"interpreted": "us/tick (single run)", "compiled": f"us/member-tick ({args.members} members)"}
    print(f"stable_grasp.yaml, {args.duration:g} s, best of {args.repeat}; {args.against} (old) vs the working tree")
    for mode, o, n in rows:
        print(f"  {mode:<12} old {o:8.2f}  new {n:8.2f} {unit[mode]:<32} new/old {n / o:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
