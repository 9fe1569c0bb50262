"""False contact flags in the self-lock zone (issue 19, item 3): the options measured on held-out touch runs.

    python bench/detector_lockzone.py [--runs 120] [--seed 2] [--quick] [--scratch DIR] [--where]

The runs: ``diagrams/approach_touch.yaml`` (the grasp's Phase-1 approach, a 10 mm/s ramp with feedforward, to
58 mm, no object; finger 1 touched by a 2.5 N half-sine of 0.4 s at s = 25 mm, before the self-lock, and at
49 mm, after it) as an ensemble of ``--runs`` members, run seed ``--seed`` (not 1: the shipped models' bends are
``finger_approach.yaml`` seed 1, reports/grasp_models.py). A second ensemble (same seed) moves finger 1's touch
into the lock zone (one touch at s = 44.6 mm, finger 1's mean lock position) to show what each option costs there.
Each option runs the diagrams with its models and ``e_slack`` (the detectors in the engine, ``side: above``,
unlatched), and confirms the logged decisions offline for its k (``confirm_runs``: what the block's ``confirm``
computes; tests/test_contact_confirm.py checks that the two agree).

Counted per option:

- false: runs with a contact flag on an untouched finger (2 or 3), or on finger 1 outside its touches (before the
  first touch's force, between the touches, after the second; the truth is hand.Ftip1 > 0: with no object
  hand.fn1 stays 0), of ``--runs``; ``where``: the E range of their first flags;
- latency, samples (1 ms): from the first sample of a touch with hand.Ftip1 > 0 to the first flag within the touch;
  median/max over the runs, pre-lock (25 mm), post-lock (49 mm) and in the lock zone (44.6 mm); ``miss``: touches
  never flagged.

The target (issue 19): 0 false, pre-lock latency <= 10 samples and post-lock <= 60 (the median; the maximum is
printed, the pre-lock one exceeds 10 for every option: the half-sine's force rises from zero), no miss. The costs:
model size (the three .npz files), learning time (Algorithm 1 and the table for the three fingers, when an
option learns models) and the detector's compiled query time per reading (over finger 1's readings of the touch
runs, and over its contact readings only, where ``e_slack`` reads up to 2 w + 1 table entries).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from blocks.contact import ContactDetector, ContactModel  # noqa: E402
from blocks.contact.detector import confirm_runs  # noqa: E402

DIAGRAM = Path(ROOT) / "diagrams" / "approach_touch.yaml"
SHIPPED = Path(ROOT) / "diagrams" / "models"
LEARN_SEED = 1
LOCK_TOUCH = 44.6                   # mm: finger 1's mean lock position (blocks/hand/params.py lock_mean)
TARGET = {"pre": 10, "post": 60}
LOG = [f"hand.{k}{i}" for k in ("E", "L") for i in (1, 2, 3)] + ["hand.Ftip1"] + [f"det{i}.contact" for i in (1, 2, 3)]


class Option:
    """One row: a label, the models folder (or how to make it), the detectors' e_slack and confirm k."""

    def __init__(self, label, models="shipped", e_slack=0.0, k=1):
        self.label, self.models, self.e_slack, self.k = label, models, e_slack, k


def options(quick: bool):
    rows = [Option(f"confirm {k}", k=k) for k in ((1, 2, 4) if quick else (1, 2, 3, 4, 5))]
    if not quick:
        rows += [Option("bends 400", models=("bends", 400)), Option("bends 600", models=("bends", 600)),
                 Option("FoS_eps 2.0", models=("fos_eps", 2.0)), Option("FoS_eps 2.5", models=("fos_eps", 2.5))]
    rows += [Option(f"e_slack {s:g}", e_slack=s) for s in ((0.1, 0.3) if quick else (0.1, 0.2, 0.3, 0.4))]
    if not quick:
        rows += [Option(f"e_slack {s:g} + confirm 2", e_slack=s, k=2) for s in (0.1, 0.2, 0.3)]
    return rows


# ---------------------------------------------------------------------- the model sets
def model_set(spec, scratch: Path, echo=print):
    """(folder of finger1..3.npz, learning seconds or 0): the shipped models, models of more bends (built once
    into ``scratch`` with reports.grasp_models.build_models) or the shipped models' Algorithm 1 result with
    another tEps safety factor (Algorithm 1 does not depend on FoS)."""
    if spec == "shipped":
        return SHIPPED, 0.0
    kind, value = spec
    out = scratch / f"{kind}-{value:g}"
    if all((out / f"finger{i}.npz").exists() for i in (1, 2, 3)):
        t = out / "learn_seconds.txt"
        return out, float(t.read_text()) if t.exists() else float("nan")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if kind == "bends":
        from reports.grasp_models import build_models
        build_models(out=out, ensemble=int(value), echo=lambda s: echo(f"  {s}"))
    else:
        for i in (1, 2, 3):
            m = ContactModel.load(SHIPPED / f"finger{i}.npz")
            new = ContactModel(max_pts=m.max_pts, fos_eps=value, fos_pts=m.fos_pts, resolution=m.resolution,
                               count_rule=m.count_rule)
            new._set(m.U_, m.n_raw_points_, m.eps_k_, m.min_pts_, m.n_checks_, m.n_evals_)
            new.save(out / f"finger{i}.npz")
    dt = time.perf_counter() - t0
    (out / "learn_seconds.txt").write_text(f"{dt:.3f}\n")
    return out, dt


# ---------------------------------------------------------------------- the runs
def touch_runs(runs: int, seed: int, models: Path = SHIPPED, e_slack: float = 0.0, lock_zone=False,
               backend="compiled"):
    """approach_touch.yaml as an ensemble: dict of (runs, ticks) arrays of LOG."""
    import sim
    if seed == LEARN_SEED:
        raise SystemExit(f"seed {seed} is the shipped models' learning seed; pick another --seed")
    over = [f"params.e_slack={e_slack!r}"] + [f"blocks.det{i}.model={Path(models) / f'finger{i}.npz'}"
                                              for i in (1, 2, 3)]
    if lock_zone:
        over.append("blocks.hand.touches=[{finger: 1, at: %r, peak: $touch_N, duration: $touch_s}]" % LOCK_TOUCH)
    d = sim.load(DIAGRAM, overrides=over)
    r = sim.run(d, ensemble=runs, seed=seed, log=LOG, backend=backend)
    return {k: np.atleast_2d(np.asarray(r[k])) for k in LOG}


def segments(row):
    """(onset, end) index pairs of the stretches where ``row`` > 0."""
    on = np.diff(np.r_[False, np.asarray(row) > 0, False].astype(np.int8))
    return list(zip(np.flatnonzero(on == 1).tolist(), np.flatnonzero(on == -1).tolist()))


def score(data, k: int, lock=None, n_touch=2):
    """The counts of one option: false runs (and the E of their first flags), latencies, misses."""
    c = {i: confirm_runs(data[f"det{i}.contact"].astype(bool), k) for i in (1, 2, 3)}
    runs = c[1].shape[0]
    out = {"false": 0, "false_23": 0, "false_1": 0, "where": [], "pre": [], "post": [], "lock": [], "miss": 0}
    for m in range(runs):
        seg = segments(data["hand.Ftip1"][m])
        assert len(seg) == n_touch, f"run {m}: {len(seg)} touches"
        inside = np.zeros(c[1].shape[1], dtype=bool)
        for a, b in seg:
            inside[a:b] = True
        flags = {i: np.flatnonzero(c[i][m]) for i in (2, 3)}
        flags[1] = np.flatnonzero(c[1][m] & ~inside)
        bad = [i for i in (1, 2, 3) if flags[i].size]
        if bad:
            out["false"] += 1
            out["false_23"] += any(i != 1 for i in bad)
            out["false_1"] += 1 in bad
            for i in bad:
                out["where"].append((m, i, float(data[f"hand.E{i}"][m, flags[i][0]])))
        keys = ("lock",) if n_touch == 1 else ("pre", "post")
        for (a, b), key in zip(seg, keys):
            hit = np.flatnonzero(c[1][m, a:b])
            if hit.size:
                out[key].append(int(hit[0]))
            else:
                out["miss"] += 1
    if lock is not None:
        lk = score(lock, k, n_touch=1)
        out["lock"], out["miss"] = lk["lock"], out["miss"] + lk["miss"]
    return out


def meets(r) -> bool:
    return (r["false"] == 0 and r["miss"] == 0 and bool(r["pre"]) and bool(r["post"])
            and np.median(r["pre"]) <= TARGET["pre"] and np.median(r["post"]) <= TARGET["post"]
            and max(r["post"]) <= TARGET["post"])


# ---------------------------------------------------------------------- costs
def model_bytes(folder: Path) -> int:
    return sum((Path(folder) / f"finger{i}.npz").stat().st_size for i in (1, 2, 3))


_LOOP = None


def query_ns(det: ContactDetector, E, L, repeat=5) -> float:
    """The compiled per-reading time (ns) of the detector's table query over the readings E, L (the kernel as the
    compiled backend runs it: registered with numba, in a loop over the readings; best of ``repeat``)."""
    global _LOOP
    if _LOOP is None:
        from numba import njit
        from numba.extending import register_jitable

        from blocks.contact import kernels
        from sim.block import KERNEL_FUNCTIONS
        for f in KERNEL_FUNCTIONS:
            if f.__module__ == kernels.__name__ and f is not kernels.contact_table_output:
                register_jitable(f)
        out_k = njit(kernels.contact_table_output)

        @njit
        def loop(p, E, L):
            n = 0
            for j in range(E.size):
                if out_k(0.0, None, p, E[j], L[j]):
                    n += 1
            return n
        _LOOP = loop
    E, L = np.ascontiguousarray(E, dtype=float), np.ascontiguousarray(L, dtype=float)
    if E.size == 0:
        return float("nan")
    _LOOP(det.params(), E[:4], L[:4])
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _LOOP(det.params(), E, L)
        best = min(best, time.perf_counter() - t0)
    return best / E.size * 1e9


# ---------------------------------------------------------------------- the table
def fmt_lat(v):
    return f"{np.median(v):g}/{max(v)}" if v else "-"


def table(rows):
    head = (f"{'option':<24} {'false':>9} {'2-3':>4} {'f1':>4}  {'where E mm':>11}  {'pre med/max':>11}  "
            f"{'post med/max':>12}  {'lock med/max':>12}  {'miss':>4}  {'models kB':>9}  {'learn s':>7}  "
            f"{'ns/read':>7}  {'ns/contact':>10}  target")
    lines = [head, "-" * len(head)]
    for o, r in rows:
        Es = [e for _, _, e in r["where"]]
        where = f"{min(Es):.1f}-{max(Es):.1f}" if Es else "-"
        learn = f"{r['learn_s']:.0f}" if r["learn_s"] else "0"
        lines.append(f"{o.label:<24} {r['false']:>4} of {r['runs']:<3} {r['false_23']:>4} {r['false_1']:>4}  "
                     f"{where:>11}  {fmt_lat(r['pre']):>11}  {fmt_lat(r['post']):>12}  {fmt_lat(r['lock']):>12}  "
                     f"{r['miss']:>4}  {r['bytes'] / 1000:>9.0f}  {learn:>7}  {r['ns']:>7.1f}  "
                     f"{r['ns_contact']:>10.1f}  {'yes' if meets(r) else 'no'}")
    return "\n".join(lines)


def measure(runs: int, seed: int, opts, scratch: Path, echo=print, backend="compiled", lock_zone=True):
    """[(option, counts)] for the options ``opts``; the runs of one (models, e_slack) serve every k."""
    cache, out = {}, []
    for o in opts:
        folder, learn_s = model_set(o.models, scratch, echo)
        key = (str(folder), o.e_slack)
        if key not in cache:
            t0 = time.perf_counter()
            data = touch_runs(runs, seed, folder, o.e_slack, backend=backend)
            lock = touch_runs(runs, seed, folder, o.e_slack, lock_zone=True, backend=backend) if lock_zone else None
            echo(f"  {o.label}: {runs} + {runs if lock_zone else 0} runs ({time.perf_counter() - t0:.0f} s)")
            det = ContactDetector(model=folder / "finger1.npz", side="above", e_slack=o.e_slack)
            E, L = data["hand.E1"].ravel(), data["hand.L1"].ravel()
            hit = data["det1.contact"].ravel().astype(bool)
            cache[key] = (data, lock, query_ns(det, E, L), query_ns(det, E[hit], L[hit]))
        data, lock, ns, ns_c = cache[key]
        r = score(data, o.k, lock)
        r.update(runs=runs, bytes=model_bytes(folder), learn_s=learn_s, ns=ns, ns_contact=ns_c)
        out.append((o, r))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=120, help="touch runs (ensemble members; default 120)")
    ap.add_argument("--seed", type=int, default=2, help="run seed (default 2; not 1, the models' learning seed)")
    ap.add_argument("--quick", action="store_true", help="20 runs (unless --runs), no option that learns models")
    ap.add_argument("--scratch", default=None, help="folder for the learned model sets (default: a temporary one)")
    ap.add_argument("--where", action="store_true", help="print each false flag (run, finger, E)")
    a = ap.parse_args(argv)
    runs = 20 if a.quick and "--runs" not in (argv or sys.argv) else a.runs
    tmp = None
    if a.scratch is None:
        tmp = tempfile.TemporaryDirectory(prefix="lockzone-")
        scratch = Path(tmp.name)
    else:
        scratch = Path(a.scratch)
    t0 = time.perf_counter()
    rows = measure(runs, a.seed, options(a.quick), scratch, echo=lambda s: print(s, file=sys.stderr))
    print(f"approach_touch.yaml, {runs} runs, seed {a.seed}; side above, unlatched; false: runs flagged on finger 2 "
          f"or 3 (2-3) or on finger 1 outside its touches (f1); latency in samples (1 ms) from hand.Ftip1 > 0; "
          f"lock: a touch at s = {LOCK_TOUCH} mm ({time.perf_counter() - t0:.0f} s)")
    print(table(rows))
    if a.where:
        for o, r in rows:
            for m, i, E in r["where"]:
                print(f"  {o.label}: run {m}, finger {i}: first false flag at E = {E:g} mm")
    ok = [o.label for o, r in rows if meets(r)]
    print("meeting the target: " + (", ".join(ok) if ok else "none"))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
