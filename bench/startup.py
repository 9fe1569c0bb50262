"""Start-up cost of the CLI and of the contact models: ``graspsim --help``, ``validate`` and ``run`` in fresh
processes; ``ContactModel.load``, the lattice table build and ``sim.load`` of the grasp.

    python bench/startup.py [--repeat 3] [--cli] [--targets-only]

Prints first the CLI start-up targets, each a fresh process (``python -c "from sim.cli import main; ..."``, the
console script's own code, so a pyenv shim's start-up is not counted), wall time best of ``--repeat`` and its ratio
to ``python -c "import numpy"`` timed the same way in the same run (the floor of any command that touches an
array; a loaded machine shifts both alike, so compare ratios across runs, not seconds):

- ``graspsim --help`` (target <= 0.3 s: every subparser is built, no library is imported);
- ``graspsim validate diagrams/pid_step.yaml`` (a small LTI diagram; target <= 0.8 s);
- ``graspsim run diagrams/pid_step.yaml`` (into a temporary folder, with an empty compiled-code cache, so the
  small run is interpreted; target <= 1.2 s),

and which of python-control, scipy.signal, matplotlib and numba each one imported. ``--targets-only`` stops there.
Then, best of ``--repeat`` (the first call too where it differs: it pays the imports):

- per shipped model (diagrams/models/finger1..3.npz): ``ContactModel.load`` as a whole, and its parts measured
  apart: reading the arrays, ordering D (``np.unique`` and the linear sortedness check that replaces it on a sorted
  D), building the lattice table from D and adopting the stored one (digest, checks, tile dict); the model's
  ``table_source_`` says which one the load used. Where the file stores a table, the load of a copy without it
  (the first file format: the order check, then the build) is timed too;
- ``sim.load("diagrams/stable_grasp.yaml")`` (three contact detectors among its blocks);
- with ``--cli``: a whole ``graspsim run`` (no argument: the stable grasp) in a fresh process, wall and CPU time
  (the child's user + system time), output in a temporary folder.

Those times are also given as a ratio to a reference measured in the same run, a plain Python loop of 1000 float
multiply-adds (best of 20), so a loaded machine shifts both alike: compare ratios across runs, not seconds.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from blocks import contact  # noqa: E402
from blocks.contact import ContactModel, LatticeTable  # noqa: E402
sys.path.insert(0, str(ROOT / "bench"))
from grasp import reference_loop  # noqa: E402  (bench/grasp.py: 1000 float multiply-adds)

GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
MODELS = [ROOT / "diagrams" / "models" / f"finger{i}.npz" for i in (1, 2, 3)]
SMALL_LTI = ROOT / "diagrams" / "pid_step.yaml"
#: the libraries a command should import only where it uses them
HEAVY = ("control", "scipy.signal", "matplotlib", "numba")
#: (what, graspsim arguments, target s or None); "{tmp}" is a temporary folder. The last two have no target: the
#: same loop without its LTI plant (a DiscreteIntegrator), which shows what the LTI block costs (scipy.linalg)
TARGETS = [("graspsim --help", ["--help"], 0.3),
           ("graspsim validate diagrams/pid_step.yaml", ["validate", str(SMALL_LTI)], 0.8),
           ("graspsim run diagrams/pid_step.yaml", ["run", str(SMALL_LTI), "--quiet", "--out", "{tmp}/run"], 1.2),
           ("  validate, the loop without its LTI block", ["validate", "{tmp}/no_lti.yaml"], None),
           ("  run, the loop without its LTI block", ["run", "{tmp}/no_lti.yaml", "--quiet", "--out", "{tmp}/run2"],
            None)]
NO_LTI = """name: no-lti
dt: 1.0e-3
duration: 10.0
blocks:
  ref:   {type: Constant, value: 1.0}
  pid:   {type: PID, kp: 2.0, ki: 1.0, kd: 0.05, N: 100.0}
  sat:   {type: Saturation, lower: -5.0, upper: 5.0}
  plant: {type: DiscreteIntegrator}
wires: [ref.y -> pid.r, plant.y -> pid.y, pid.u -> sat.u, sat.y -> plant.u]
log: [plant.y, pid.u]
"""
_CLI = ("import sys\nfrom sim.cli import main\ntry:\n    code = main(sys.argv[1:])\nexcept SystemExit as e:\n"
        "    code = e.code\nsys.stdout.flush()\nprint('HEAVY', *[m for m in {heavy!r} if m in sys.modules], "
        "file=sys.stderr)\nsys.exit(code)")


def fresh_wall(args, repeat: int, cwd) -> tuple[float, list[float], str]:
    """(best wall s, every wall s, last stderr) of ``python args`` in fresh processes, with an empty compiled-code
    cache of their own (``GRASPSIM_CACHE_DIR`` in ``cwd``): ``run --backend auto`` interprets a small diagram as on
    its first run, whatever the user's cache holds."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "GRASPSIM_CACHE_DIR": str(Path(cwd) / "cache")}
    times, err = [], ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, *args], env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
        times.append(time.perf_counter() - t0)
        err = p.stderr
        if p.returncode != 0:
            raise SystemExit(f"python {' '.join(args)} failed (exit {p.returncode}):\n{p.stderr}")
    return min(times), times, err


def cli_targets(repeat: int) -> None:
    """The CLI start-up targets, as ratios to ``python -c "import numpy"`` in the same run."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "no_lti.yaml").write_text(NO_LTI)
        ref, _, _ = fresh_wall(["-c", "import numpy"], repeat, tmp)
        print(f"CLI start-up, fresh processes, wall best of {repeat}; reference python -c \"import numpy\": "
              f"{ref:.3f} s")
        print(f"  {'command':<44} {'wall s':>7} {'x numpy':>8} {'target s':>9}  imported")
        for what, args, target in TARGETS:
            args = [a.replace("{tmp}", tmp) for a in args]
            t, times, err = fresh_wall(["-c", _CLI.format(heavy=HEAVY), *args], repeat, tmp)
            heavy = next((ln.split()[1:] for ln in err.splitlines() if ln.startswith("HEAVY")), [])
            verdict = "" if target is None else "ok" if t <= target else "OVER"
            shown = "-" if target is None else f"{target:.1f}"
            print(f"  {what:<44} {t:7.3f} {t / ref:8.2f} {shown:>7} {verdict:>4}  "
                  f"{', '.join(heavy) or 'none of ' + ', '.join(HEAVY)}")
            print(f"      all runs: {', '.join(f'{x:.3f}' for x in times)}")


def best_of(fn, repeat: int):
    """(best s, first s, last result) of ``repeat`` calls of fn()."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), times[0], out


def read_arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def is_sorted_unique(D) -> bool:
    """The linear check (as ``ContactModel.load`` does it, if this tree has it; else the same test inline)."""
    f = getattr(contact, "_sorted_unique_rows", None)
    if f is not None:
        return f(D)
    a, b = D[:-1], D[1:]
    return bool(np.all((a[:, 0] < b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] < b[:, 1]))))


def cli_run(repeat: int):
    """[(wall s, CPU s)] of ``graspsim run`` (no argument) in fresh processes."""
    code = "import sys; from sim.cli import main; sys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, "run", "--quiet", "--out", str(Path(tmp) / "run")],
                           env=env, check=True, cwd=tmp)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            out.append((wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cli", action="store_true", help="also time a whole 'graspsim run' in a fresh process")
    ap.add_argument("--targets-only", action="store_true", help="only the CLI start-up targets")
    args = ap.parse_args(argv)
    R = max(1, args.repeat)
    cli_targets(R)
    if args.targets_only:
        return
    ref = reference_loop()
    print(f"reference: 1000 float multiply-adds in Python: {ref * 1e6:.1f} us (best of 20)")
    print(f"(times: best of {R}; x = ratio to the reference)")

    def show(what, t, first=None):
        extra = f"   first {first:.3f} s" if first is not None and first > 1.2 * t else ""
        print(f"  {what:<48} {t:8.4f} s  {t / ref:9.0f} x{extra}")

    total = 0.0
    for path in MODELS:
        t_load, first, m = best_of(lambda: ContactModel.load(path), R)
        total += t_load
        print(f"{path.name}: {m.n_points_} points, table {m.table_.keys.size} tiles; "
              f"table source: {getattr(m, 'table_source_', 'built (this tree does not store tables)')}")
        show("ContactModel.load", t_load, first)
        t, _, arrays = best_of(lambda: read_arrays(path), R)
        show("  read the arrays (np.load)", t)
        D = np.asarray(arrays["D"], dtype=np.int64)
        t, _, _ = best_of(lambda: np.unique(D, axis=0), R)
        show("  np.unique(D, axis=0)", t)
        t, _, ok = best_of(lambda: is_sorted_unique(D), R)
        show(f"  sortedness check (sorted: {ok})", t)
        t, _, T = best_of(lambda: LatticeTable(m.U_, m.lattice, m.R_, m.T_), R)
        show("  build the lattice table from D", t)
        entries = getattr(contact, "TABLE_ENTRIES", ())
        if any(k in arrays for k in entries):
            with tempfile.TemporaryDirectory() as tmp:
                old = Path(tmp) / path.name
                np.savez_compressed(old, **{k: v for k, v in arrays.items() if k not in entries})
                t, _, _ = best_of(lambda: ContactModel.load(old), R)
            show("ContactModel.load, the file without its table", t)
        adopt = getattr(contact, "_stored_table", None)
        if adopt is not None:
            t, _, S = best_of(lambda: adopt(arrays, m, m.U_), R)
            show(f"  adopt the stored table ({'ok' if S is not None else 'rejected'})", t)
            if S is not None:
                same = all(np.array_equal(getattr(S, a), getattr(T, a)) for a in ("keys", "bits", "self_counts"))
                print(f"    stored table == rebuilt table: {same}")
    print(f"three models: {total:.3f} s  ({total / ref:.0f} x)")

    t, first, _ = best_of(lambda: sim.load(GRASP), R)
    print("sim.load(diagrams/stable_grasp.yaml):")
    show("sim.load", t, first)

    if args.cli:
        runs = cli_run(R)
        wall, cpu = min(w for w, _ in runs), min(c for _, c in runs)
        print("graspsim run (stable_grasp.yaml, fresh process, --quiet):")
        show("wall", wall)
        show("CPU (user + system)", cpu)
        print("  all runs (wall, CPU): " + ", ".join(f"({w:.2f}, {c:.2f})" for w, c in runs))


if __name__ == "__main__":
    main()
