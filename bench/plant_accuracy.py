"""Accuracy of HandPlant's sub-stepped integration against solve_ivp, by the number of sub-steps per 1 ms tick.

    python bench/plant_accuracy.py [--substeps 1 2 3 5 10 20]

Scenarios (tests/hand_reference.py, each an independent continuous-time model solved by scipy's solve_ivp at tight
tolerances): approach (one screw across the lock ramp), squeeze (three fingers closing on a free frictionless
object), lift (a balanced squeeze whose support is removed: the weight settles on the sticking bristles), push
(the squeezed frictionless object pushed 1 N sideways). Prints the largest error of each over 0.3-0.6 s, in mm,
and its ratio to the encoder resolution (0.01 mm).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from hand_reference import SCENARIOS  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 3, 5, 10, 20])
    args = ap.parse_args(argv)
    header = None
    for sub in args.substeps:
        t0 = time.perf_counter()
        row = {}
        for name, scenario in SCENARIOS.items():
            for k, v in scenario(sub).items():
                row[f"{name}: {k}"] = v
        if header is None:
            header = list(row)
            print("max |plant - solve_ivp| by sub-steps per 1 ms tick (mm)")
            print(f"{'sub-steps':>9s}  " + "  ".join(f"{h:>24s}" for h in header))
        print(f"{sub:9d}  " + "  ".join(f"{row[h]:24.2e}" for h in header) + f"   ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
