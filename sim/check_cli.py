"""Commands ``graspsim check`` (run diagrams, evaluate their checks, gate CI) and ``graspsim sweep``.

Exit codes of ``check``: 0 every check passed, 1 a check failed, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import json
import sys

from .commands import add_ensemble_options
from .errors import UserError


def add_check(commands):
    p = commands.add_parser(
        "check", help="run diagrams and evaluate their checks (exit 1 if one fails)",
        description="Run each diagram file, evaluate its checks: section and print a table (check, metric, value, "
                    "limit, pass). Exit code 0 if every check passes, 1 if one fails, 2 on bad input.")
    p.add_argument("files", nargs="+", metavar="FILE", help="diagram YAML files")
    p.add_argument("--ensemble", type=int, help="number of ensemble members (each check is evaluated per member)")
    p.add_argument("--member", type=int, action="append", help="run only this member (repeatable)")
    p.add_argument("--seed", type=int, help="seed of the runs")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the files, e.g. blocks.pid.kp=3 (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object per file instead of the table")
    p.add_argument("--junit", metavar="FILE", help="also write JUnit XML (one test case per check)")
    p.add_argument("--plot", metavar="DIR", help="also write one PNG per check into DIR (FILE-CHECK.png): its "
                                                 "signal with the check's window and limits, the metric values, "
                                                 "pass or FAIL in the title (an ensemble: the 5-95 %% band of the "
                                                 "kept members and the worst of them)")
    add_ensemble_options(p, keep=False)
    p.add_argument("--backend", choices=("auto", "interpreted", "compiled"), default="auto",
                   help="how the runs' tick loops run (see graspsim run --help)")
    return p


def add_sweep(commands):
    p = commands.add_parser(
        "sweep", help="run a grid or Latin hypercube sweep of a diagram, with its checks",
        description="Run every point of a sweep file (a grid or a Latin hypercube sample over --set keys), each a "
                    "run or an ensemble with its checks; write results.csv (and results.parquet with pyarrow), "
                    "summary.png and sweep.json. Finished points are kept: rerunning resumes.")
    p.add_argument("sweep", metavar="SWEEP.yaml")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the points on a Dask cluster at ADDRESS")
    p.add_argument("--out", help="results folder (default sweeps/<sweep file name>)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--backend", choices=("auto", "interpreted", "compiled"), default="auto",
                   help="how the points' tick loops run ('auto' compiles a sweep whose total work is large)")
    return p


# ---------------------------------------------------------------------- check
def cmd_check(args) -> int:
    from .checks import run_checks
    from .loader import load
    if args.ensemble is not None and args.ensemble < 1:
        raise UserError(f"--ensemble must be >= 1, got {args.ensemble}")
    # load every file first: a bad file is bad input (exit 2) before anything runs
    diagrams = [(path, load(path, overrides=args.set)) for path in args.files]
    if not any(d.checks for _, d in diagrams):
        raise UserError(f"no checks in {', '.join(args.files)} (add a checks: section; see docs/checks.md)")
    if args.plot:
        from pathlib import Path
        try:
            Path(args.plot).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UserError(f"cannot create the folder: {e.strerror or e}", f"--plot {args.plot}") from None
    progress = sys.stderr.isatty() and not args.json
    reports = []
    for path, d in diagrams:
        if not d.checks:
            if not args.json:
                print(f"{path}: no checks")
            continue
        try:
            rep = run_checks(path, args.set, ensemble=args.ensemble, seed=args.seed, members=args.member,
                             workers=args.workers, scheduler=args.scheduler, progress=progress, diagram=d,
                             backend=args.backend, memory=args.memory, keep_signals=bool(args.plot))
        except UserError as e:
            from .commands import as_option
            raise as_option(e) from None
        if args.plot:
            write_check_plots(rep, args.plot)
            rep.result = None                  # the signals are drawn: do not hold them while the next file runs
        reports.append(rep)
        if args.json:
            print(json.dumps(_strict_json(rep.to_json())))
        else:
            print_report(rep)
    if args.junit:
        write_junit(reports, args.junit)
    n = sum(len(r.outcomes) for r in reports)
    failed = sum(not o.ok for r in reports for o in r.outcomes)
    if args.plot and not args.json:
        print(f"check plots in {args.plot}/")
    if not args.json:
        print((f"all {n} checks passed" if n > 1 else "the check passed") if not failed
              else f"{failed} of {n} check{'s' if n > 1 else ''} failed")
    return 1 if failed else 0


def print_report(rep) -> None:
    from .checks import format_table, table_rows, wilson_interval
    info = rep.info
    n = info.get("n_members", 1)
    print(f"{rep.path}: {rep.diagram.title}, {info['ticks']} ticks of {info['dt']:g} s, {n:,} member"
          f"{'s' if n > 1 else ''}, seed {info['seed']}")
    mc = rep.ensemble
    headline = mc.headline() if mc is not None else None
    if headline:
        print(f"  {headline}")
    if rep.stopped:
        print(f"  the run stopped: {rep.stopped}")
    print(format_table(table_rows(rep.outcomes, report_units(rep))))
    rerun = rep.rerun()
    for o in rep.outcomes:
        if o.ok and (n == 1 or o.passed.all()):
            continue
        if n == 1:
            why = "; ".join(o.failures(0)) or o.notes[0]
            print(f"  FAIL {o.check.name}: {why}")
        else:
            w = o.worst()
            verdict = "FAIL" if not o.ok else "note"
            lo, hi = wilson_interval(int(o.passed.sum()), len(o.passed))
            print(f"  {verdict} {o.check.name}: {o.passed.sum():,} of {len(o.passed):,} members pass "
                  f"({100 * o.pass_rate:.2f} %, 95 % interval {100 * lo:.2f}-{100 * hi:.2f} %; need "
                  f"{o.check.spec.pass_rate:.0%}); worst member {o.members[w]}: "
                  f"{'; '.join(o.failures(w)) or o.notes[w]}")
            print(f"       rerun it alone: {rerun(int(o.members[w]))}")
    if mc is not None:
        for s in mc.stopped_members()[:5]:
            print(f"  member {s['member']} stopped: {s['reason']}\n       rerun it alone: {s['command']}")


def write_check_plots(rep, folder) -> list:
    """One PNG per check of a report, ``folder/<file stem>-<check name>.png`` (:func:`sim.results.check_figure`);
    the paths written."""
    from pathlib import Path
    import matplotlib.pyplot as plt
    from .fileio import atomic_writer
    from .results import check_figure
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    units = report_units(rep)
    paths = []
    for o in rep.outcomes:
        fig = check_figure(o, rep.result, units)
        path = folder / f"{_slug(Path(rep.path).stem)}-{_slug(o.check.name)}.png"
        atomic_writer(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
        plt.close(fig)
        paths.append(path)
    return paths


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in str(name)).strip("-.") or "check"


def report_units(rep) -> dict:
    """Signal name -> unit of the signals the report's checks read (the file's units:, else the ports')."""
    from .checks import _parse_ref
    from .results import signal_units
    names = list(dict.fromkeys(_parse_ref(o.check.signal).name for o in rep.outcomes
                               if o.check.kind != "latency"))
    return signal_units(rep.diagram, names) if names else {}


def _strict_json(obj):
    """NaN and infinities as strings, so the output is standard JSON."""
    import math
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_strict_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else str(obj)
    return obj


def write_junit(reports, path) -> None:
    """JUnit XML: a <testsuite> per diagram file, a <testcase> per check, a <failure> naming metric, value, limit."""
    import xml.etree.ElementTree as ET
    from .checks import format_table, table_rows
    from .fileio import atomic_write_text
    root = ET.Element("testsuites", name="graspsim check")
    total = failures = 0
    for rep in reports:
        fails = sum(not o.ok for o in rep.outcomes)
        suite = ET.SubElement(root, "testsuite", name=rep.path, tests=str(len(rep.outcomes)),
                              failures=str(fails), errors="0", skipped="0",
                              time=f"{rep.info.get('timings', {}).get('run_s', 0.0):.6f}")
        total += len(rep.outcomes)
        failures += fails
        rerun = rep.rerun()
        n = rep.info.get("n_members", 1)
        units = report_units(rep)
        for o in rep.outcomes:
            case = ET.SubElement(suite, "testcase", classname=rep.diagram.title, name=o.check.name,
                                 file=rep.path, time="0")
            text = format_table(table_rows([o], units))
            if not o.ok:
                w = o.worst() if n > 1 else 0
                reasons = o.failures(w) or [o.notes[w]]
                msg = "; ".join(reasons)
                if n > 1:
                    msg = f"pass rate {o.pass_rate:.1%}; worst member {o.members[w]}: {msg}"
                    text += f"\nrerun it alone: {rerun(int(o.members[w]))}"
                fail = ET.SubElement(case, "failure", message=msg, type="CheckFailed")
                fail.text = text
            else:
                ET.SubElement(case, "system-out").text = text
    root.set("tests", str(total))
    root.set("failures", str(failures))
    ET.indent(root)
    atomic_write_text(path, '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode")
                      + "\n")


# ---------------------------------------------------------------------- sweep
def cmd_sweep(args) -> int:
    from .sweep import run_sweep
    progress = sys.stderr.isatty() and not args.quiet
    s = run_sweep(args.sweep, out=args.out, workers=args.workers, scheduler=args.scheduler, progress=progress,
                  backend=args.backend)
    if not args.quiet:
        resumed = f" ({s['resumed']} done before)" if s["resumed"] else ""
        print(f"{s['sweep']}: {s['points']} points{resumed}; {s['passed']} passed, {s['failed']} failed"
              + (f" ({s['errors']} with errors)" if s["errors"] else "") + f"; ran in {s['elapsed_s']:.2f} s")
        for f in s["files"]:
            print(f"  {f}")
    return 0
