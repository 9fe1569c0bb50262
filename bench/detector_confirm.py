"""The contact detector's ``confirm`` option measured on held-out touch runs: false flags and detection latency.

    python bench/detector_confirm.py [--runs 120] [--seed 2] [--fingers 1 2 3] [--side above] [--k 1 2 3 4 6]

For each touched finger F of ``--fingers``: ``diagrams/finger_touch.yaml`` as an ensemble of ``--runs`` members
with the run seed ``--seed + F - 1`` (the shipped models were learned from ``finger_bend.yaml`` seed 1, whose
member streams these seeds do not share: reports/grasp_models.py), its two touches moved to finger F (``--set
blocks.hand.touches=...``; finger 1 is the file as shipped): a 2.5 N half-sine at s = 25 mm (before the self-lock)
and at s = 49 mm (after it). Each finger's (E, L) is decided offline by ``ContactDetector(model=finger<i>.npz,
side=...)`` (the raw decision, once) and confirmed for each k by the block's own ``confirm_runs`` (what
``decide`` and the kernels compute: a sample is contact iff it and the k - 1 before it are raw contact).

Counted, per k (unlatched, so that both touches of a run are seen):

- false flags: (run, untouched finger) pairs with at least one contact sample, over the runs of every F, and the
  flagged samples; the E of each pair's first flag is printed with ``--where``;
- early flags: touched-finger runs flagged before the first touch's force, or between the touches (from 200
  samples after the first touch's force ends to the second's onset): a finger flagged early stops short;
- latency, samples: from the first sample with fingertip force > 0 of a touch (the truth, ``hand.Ftip<F>``) to the
  first contact sample at or after it, for the pre-lock and the post-lock touch; median and max over the runs, and
  misses (no flag before the force ends).

The target (docs/guide/contact.md): 0 false flags, pre-lock latency <= 10 samples and post-lock <= 60 (the max
over the runs). The script prints the table and the smallest k that meets it, or that none does.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from blocks.contact import ContactDetector  # noqa: E402
from blocks.contact.detector import confirm_runs  # noqa: E402

LEARN_SEED = 1                  # finger_bend.yaml's seed: the shipped models' bends (reports/grasp_models.py)
TARGET = {"false": 0, "pre": 10, "post": 60}
SETTLE = 200                    # samples after a touch's force ends before a flag counts as early again


def touch_runs(finger: int, runs: int, seed: int):
    """The finger_touch ensemble with both touches on ``finger``: dict of (runs, ticks) arrays."""
    import sim
    over = [] if finger == 1 else [
        "blocks.hand.touches=[{finger: %d, at: 25.0, peak: $touch_N, duration: $touch_s}, "
        "{finger: %d, at: 49.0, peak: $touch_N, duration: $touch_s}]" % (finger, finger)]
    d = sim.load(os.path.join(ROOT, "diagrams", "finger_touch.yaml"), overrides=over)
    log = [f"hand.{k}{i}" for k in ("E", "L", "Ftip") for i in (1, 2, 3)]
    r = sim.run(d, ensemble=runs, seed=seed, log=log)
    return {k: np.atleast_2d(np.asarray(r[k], dtype=float)) for k in log}


def segments(force_row):
    """(onset, end) index pairs of the contiguous stretches with force > 0."""
    on = np.r_[False, force_row > 0, False].astype(np.int8)
    d = np.diff(on)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def measure(ks, runs, seed, fingers, side, where=False):
    dets = {i: ContactDetector(model=os.path.join(ROOT, "diagrams", "models", f"finger{i}.npz"), side=side)
            for i in (1, 2, 3)}
    rows = {k: {"false": 0, "false_samples": 0, "pairs": 0, "early": 0, "pre": [], "post": [], "miss": 0,
                "where": []} for k in ks}
    for F in fingers:
        s = seed + F - 1
        if s == LEARN_SEED:
            raise SystemExit(f"seed {s} is the shipped models' learning seed; pick another --seed")
        t0 = time.perf_counter()
        data = touch_runs(F, runs, s)
        print(f"finger {F} touched: {runs} runs, seed {s} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        raw = {i: dets[i].decide(data[f"hand.E{i}"], data[f"hand.L{i}"]) for i in (1, 2, 3)}
        force = data[f"hand.Ftip{F}"]
        for i in (1, 2, 3):
            if i != F:
                assert not (data[f"hand.Ftip{i}"] > 0).any(), "an untouched finger has a fingertip force"
        for k in ks:
            row = rows[k]
            c = {i: confirm_runs(raw[i], k) for i in (1, 2, 3)}
            for i in (1, 2, 3):
                if i == F:
                    continue
                row["pairs"] += runs
                flagged = c[i].any(axis=1)
                row["false"] += int(flagged.sum())
                row["false_samples"] += int(c[i].sum())
                for m in np.flatnonzero(flagged).tolist():
                    j = int(np.argmax(c[i][m]))
                    row["where"].append((F, i, m, j, float(data[f"hand.E{i}"][m, j])))
            for m in range(runs):
                seg = segments(force[m])
                assert len(seg) == 2, f"run {m}: {len(seg)} touches"
                (a1, b1), (a2, b2) = seg
                cm = c[F][m]
                if cm[:a1].any() or cm[min(b1 + SETTLE, a2):a2].any():
                    row["early"] += 1
                for (a, b), key in (((a1, b1), "pre"), ((a2, b2), "post")):
                    hit = np.flatnonzero(cm[a:b])
                    if hit.size:
                        row[key].append(int(hit[0]))
                    else:
                        row["miss"] += 1
    return rows


def meets(row):
    return (row["false"] == TARGET["false"] and row["miss"] == 0 and row["pre"] and row["post"]
            and max(row["pre"]) <= TARGET["pre"] and max(row["post"]) <= TARGET["post"])


def table(rows):
    head = (f"{'confirm':>7}  {'false flags':>15}  {'flagged samples':>15}  {'early':>5}  "
            f"{'pre-lock med/max':>16}  {'post-lock med/max':>17}  {'missed':>6}  target")
    lines = [head, "-" * len(head)]
    for k, r in rows.items():
        pre = f"{np.median(r['pre']):g}/{max(r['pre'])}" if r["pre"] else "-"
        post = f"{np.median(r['post']):g}/{max(r['post'])}" if r["post"] else "-"
        lines.append(f"{k:>7}  {r['false']:>6} of {r['pairs']:<6}  {r['false_samples']:>15}  {r['early']:>5}  "
                     f"{pre:>16}  {post:>17}  {r['miss']:>6}  {'yes' if meets(r) else 'no'}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=120, help="touch runs per touched finger (default 120)")
    ap.add_argument("--seed", type=int, default=2, help="run seed of finger 1's runs; finger F uses seed + F - 1")
    ap.add_argument("--fingers", type=int, nargs="+", default=[1, 2, 3], help="touched fingers (default 1 2 3)")
    ap.add_argument("--side", choices=("both", "above"), default="above",
                    help="the detector's side (default above, the grasp diagrams' setting)")
    ap.add_argument("--k", type=int, nargs="+", default=[1, 2, 3, 4, 6], help="confirm values (default 1 2 3 4 6)")
    ap.add_argument("--where", action="store_true", help="print each false flag (touched, finger, run, row, E)")
    a = ap.parse_args(argv)
    rows = measure(a.k, a.runs, a.seed, a.fingers, a.side)
    seeds = f"{a.seed + min(a.fingers) - 1}..{a.seed + max(a.fingers) - 1}"
    print(f"side {a.side}; {a.runs} runs per touched finger {a.fingers} (seeds {seeds}); false flags: (run, untouched "
          f"finger) pairs flagged; early: touched-finger runs flagged without force; latency in samples (1 ms)")
    print(table(rows))
    if a.where:
        for k, r in rows.items():
            for F, i, m, j, E in r["where"]:
                print(f"  confirm {k}: touched {F}, finger {i} run {m}: first flag at row {j} (E = {E:g} mm)")
    ok = [k for k, r in rows.items() if meets(r)]
    if ok:
        print(f"smallest confirm meeting the target: {min(ok)}")
    else:
        print("no confirm value meets the target (0 false flags, pre-lock max <= 10, post-lock max <= 60, no miss)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
