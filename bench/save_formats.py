"""signals.npz stored (np.savez) vs deflated (np.savez_compressed): write and read-back time and size.

Usage (on a real run folder; the 200-member finger bend is the case issue 12 names):

    graspsim run diagrams/finger_bend.yaml --ensemble 200 --out runs/fb200
    python bench/save_formats.py runs/fb200

Each form is written and read back 3 times (best time kept, the file fsync'ed inside the write timing); the ratios
compare the two in the same run, so a loaded machine shifts both alike.
"""

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import sim.results


def measure(arrays: dict, savez, path: Path, repeats: int = 3) -> tuple[float, float, int]:
    writes, reads = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        savez(path, **arrays)
        with open(path, "rb") as f:
            os.fsync(f.fileno())
        writes.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with np.load(path) as z:
            {k: z[k] for k in z.files}
        reads.append(time.perf_counter() - t0)
    return min(writes), min(reads), path.stat().st_size


def main(folder: str) -> None:
    r = sim.results.load(folder)
    arrays = {"t": r.t, **r.signals}
    print(f"{folder}: {len(arrays)} arrays, {r.nbytes / 1e6:.1f} MB in memory, {r.n_members} members")
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, savez in (("savez", np.savez), ("savez_compressed", np.savez_compressed)):
            res[name] = w, rd, size = measure(arrays, savez, Path(tmp) / f"{name}.npz")
            print(f"{name:<17} write {w:6.2f} s  read {rd:6.2f} s  size {size / 1e6:6.1f} MB")
    (w1, r1, s1), (w0, r0, s0) = res["savez"], res["savez_compressed"]
    print(f"savez / savez_compressed: write {w1 / w0:.3f}  read {r1 / r0:.3f}  size {s1 / s0:.2f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/finger-bend")
