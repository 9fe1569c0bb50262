"""The core commands: run, cache, validate, blocks, schema (their rows in ``sim.cli.COMMANDS``).

Each handler is a short list of steps: load (errors are UserErrors, printed as one line by ``sim.cli``), act,
print a summary, return the exit code. Every ``graspsim`` call imports this module to build the parsers, so it
imports nothing heavy at the top: the handlers import the libraries they drive.
"""

from __future__ import annotations

import inspect
import json
import math
import sys
from pathlib import Path

from .errors import SimulationError, UserError

#: the diagram ``graspsim run`` runs when given none
DEFAULT_DIAGRAM = Path(__file__).resolve().parent.parent / "diagrams" / "stable_grasp.yaml"
#: modules whose ``summarize(diagram, result) -> str | None`` adds a domain summary to ``run``'s output, and whose
#: ``json_summary(result) -> dict | None`` (if defined) goes into summary.json under the module's ``JSON_KEY``
RUN_SUMMARIES = ("reports.grasp_summary",)


def add_run(commands):
    p = commands.add_parser("run", help="simulate a diagram file and save its results",
                            description="Simulate a diagram file; save signals.npz/.csv, config.yaml, summary.json.")
    p.add_argument("diagram", nargs="?", default=None,
                   help=f"diagram YAML file (default: the built-in {DEFAULT_DIAGRAM.name})")
    p.add_argument("--out", help="results folder (default: runs/<diagram name>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the file, e.g. blocks.pid.kp=3 (repeatable)")
    p.add_argument("--ensemble", type=int, help="number of ensemble members")
    p.add_argument("--member", type=int, action="append", help="run only this member (repeatable)")
    p.add_argument("--seed", type=int, help="seed of the run")
    p.add_argument("--duration", type=float, help="simulated time, s")
    p.add_argument("--plot", action="store_true",
                   help="also write PNGs: the file's plot: scopes (plot.png), or one per block")
    p.add_argument("--compress", action="store_true",
                   help="deflate signals.npz (about 4x smaller, about 17x slower to write and 4-8x to read)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_ensemble_options(p)
    p.add_argument("--backend", choices=("auto", "interpreted", "compiled"), default="auto",
                   help="how the tick loop runs: 'auto' (compiled when its compilation is cached or the run is "
                        "large, else interpreted), 'interpreted' or 'compiled' (numba; cached per user)")
    p.add_argument("--dump-loop", action="store_true",
                   help="print the generated step loop (Python source, one comment per block) and exit")
    return p


def add_validate(commands):
    p = commands.add_parser("validate", help="check a diagram file without running it",
                            description="Load and check a diagram: YAML, keys, block types and parameters, wires, "
                                        "shapes, unconnected inputs, algebraic loops.")
    p.add_argument("diagram", nargs="+")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    return p


def add_blocks(commands):
    p = commands.add_parser("blocks", help="list block types, or document one",
                            description="Without NAME: one line per block type. With NAME: its ports, parameters "
                                        "(defaults, units) and documentation.")
    p.add_argument("name", nargs="?")
    return p


def add_schema(commands):
    p = commands.add_parser("schema", help="print the JSON Schema of diagram files",
                            description="Print the JSON Schema of the diagram format (for editors).")
    p.add_argument("--out", help="write to this file instead of stdout")
    return p


def add_ensemble_options(p, keep: bool = True) -> None:
    """The options of ``run`` and ``check`` that say how an ensemble runs (docs/guide/montecarlo.md); ``keep``:
    with --keep and --log-every (what is saved: ``run`` only)."""
    p.add_argument("--workers", type=int, help="run the ensemble's chunks on this many local processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the ensemble's chunks on a Dask cluster at ADDRESS")
    p.add_argument("--memory", metavar="SIZE", default=None,
                   help="memory budget of one process, e.g. 1GiB (the default), 512MiB: members run in chunks "
                        "that fit it")
    if not keep:
        return
    p.add_argument("--keep", metavar="K", default=None,
                   help="members whose signals are kept: a number, 'none' or 'all' (default: all when they take "
                        "at most half the budget, else 10: the first, the failing and the worst by check margin)")
    p.add_argument("--log-every", type=int, metavar="K", default=None,
                   help="keep and save every K-th tick of the signals (the file's log_every; checks still see "
                        "every tick)")


def is_ensemble(args, diagram) -> bool:
    """Does this run go through the chunked ensemble runner (:func:`sim.montecarlo.runs_chunked`)?"""
    from .montecarlo import runs_chunked
    return runs_chunked(diagram, args.ensemble, args.member, args.workers, args.scheduler)


def add_cache(commands):
    p = commands.add_parser("cache", help="the compiled-code cache: where it is, what it holds, clear it",
                            description="Compiled diagram loops are cached per user (GRASPSIM_CACHE_DIR, else "
                                        "$XDG_CACHE_HOME/graspsim, else ~/.cache/graspsim).")
    p.add_argument("action", choices=("info", "clear"), help="info: folder, entries and size; clear: delete them")
    return p


def cmd_cache(args) -> int:
    from .jit import cache_info, clear_cache
    if args.action == "clear":
        n, size = clear_cache()
        print(f"removed {n} compiled loop{'s' if n != 1 else ''} ({size / 2**20:.1f} MiB)")
        return 0
    info = cache_info()
    print(f"cache folder: {info['folder']}")
    print(f"compiled loops: {info['loops']} ({info['bytes'] / 2**20:.1f} MiB in all)")
    for title, when in info["entries"][:20]:
        print(f"  {when}  {title}")
    return 0


def cmd_run(args) -> int:
    from .engine import run
    from .loader import load
    path = Path(args.diagram) if args.diagram else DEFAULT_DIAGRAM
    diagram = load(path, overrides=args.set)
    from .engine import MAX_ENSEMBLE
    if args.ensemble is not None and not 1 <= args.ensemble <= MAX_ENSEMBLE:
        raise UserError(f"--ensemble must be between 1 and {MAX_ENSEMBLE:,}, got {args.ensemble}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.dump_loop:
        from .engine import compile_diagram
        compiled = compile_diagram(diagram)
        if args.backend == "compiled":
            from .compiled import loop_source
            print(loop_source(compiled), end="")
        else:
            print(compiled.source, end="")
        return 0
    out = Path(args.out) if args.out else Path("runs") / _slug(diagram.title)
    progress = sys.stderr.isatty() and not args.quiet
    if is_ensemble(args, diagram):
        return _run_ensemble(args, path, diagram, out, progress)
    log_every = args.log_every if args.log_every is not None else diagram.log_every
    try:
        result = run(diagram, ensemble=args.ensemble, seed=args.seed, members=args.member,
                     duration=args.duration, progress=progress, backend=args.backend)
    except SimulationError as e:
        if e.result is None:
            raise
        e.result.save(out, compress=args.compress)           # never lose what was computed
        raise type(e)(f"{e.message} (partial results in {out}/)", e.where, e.result) from e.__cause__
    checks = _evaluate_checks(diagram, result, path, args.set)    # on every tick, before any decimation
    from .montecarlo import decimate
    result = decimate(result, log_every)
    from .results import signal_units
    result.info["units"] = signal_units(diagram, result.names)      # y labels of --plot; kept in summary.json
    if diagram.plot:
        result.info["scopes"] = diagram.plot                         # the file's plot: section, for --plot
    result.info.update(_domain_json(result))
    result.save(out, plot=args.plot, compress=args.compress, log=None if args.quiet else sys.stderr)
    if not args.quiet:
        _print_run_summary(diagram, result, out, debug=getattr(args, "debug", False))
        if checks:
            print(checks)
    return 0


#: library arguments (a UserError's ``where``) -> the options of run/check that set them
ENSEMBLE_OPTIONS = {"memory": "--memory", "keep": "--keep", "log_every": "--log-every"}


def as_option(e: UserError) -> UserError:
    """The error of an ensemble argument, located at its command-line option (``keep: ...`` -> ``--keep: ...``)."""
    name, _, value = (e.where or "").partition(" ")           # 'keep all' -> '--keep all'
    if name in ENSEMBLE_OPTIONS:
        err = type(e)(e.message, f"{ENSEMBLE_OPTIONS[name]} {value}".rstrip())
        err.__dict__.update({k: v for k, v in e.__dict__.items() if k not in ("message", "where")})
        return err
    return e


def _run_ensemble(args, path, diagram, out, progress) -> int:
    """``graspsim run`` of an ensemble: chunked and reduced (sim.montecarlo); members.csv and the kept members."""
    from .montecarlo import run_ensemble
    try:
        mc = run_ensemble(path, args.set, diagram=diagram, ensemble=args.ensemble, seed=args.seed,
                          members=args.member, duration=args.duration, memory=args.memory, keep=args.keep,
                          log_every=args.log_every, workers=args.workers, scheduler=args.scheduler,
                          backend=args.backend, progress=progress, command="run")
    except SimulationError as e:
        if e.result is None:
            raise
        e.result.save(out, compress=args.compress)           # never lose what was computed
        raise type(e)(f"{e.message} (partial results in {out}/)", e.where, e.result) from e.__cause__
    except UserError as e:
        raise as_option(e) from None
    if mc.kept is not None:
        from .results import signal_units
        mc.kept.info["units"] = signal_units(diagram, mc.kept.names)
        if diagram.plot:
            mc.kept.info["scopes"] = diagram.plot
    mc.save(out, plot=args.plot, compress=args.compress, log=None if args.quiet else sys.stderr)
    if not args.quiet:
        print_ensemble_summary(mc, out)
    return 0


def print_ensemble_summary(mc, out=None) -> None:
    """The terminal summary of a reduced ensemble: the headline rate first, each check's pass rate with its 95 %
    interval and worst member, the domain summary, members that stopped, what was kept and where."""
    info, plan = mc.info, mc.plan
    print(f"{info['diagram']}: {mc.n_members:,} members x {info['ticks']:,} ticks of {info['dt']:g} s, seed "
          f"{info['seed']}; {len(plan.chunks())} chunk{'s' if len(plan.chunks()) > 1 else ''} of up to "
          f"{plan.chunk:,} members on {info['workers']} process{'es' if info['workers'] > 1 else ''}; ran in "
          f"{info['timings']['run_s']:.1f} s")
    if info.get("backend"):
        print(f"  backend: {info['backend']} ({info.get('backend_reason') or ''})")
    headline = mc.headline()
    if headline:
        print(headline)
    for o in mc.outcomes:
        lo, hi = _interval(o)
        line = (f"  check {o.check.name}: {o.passed.sum():,} of {len(o.passed):,} pass ({100 * o.pass_rate:.2f} %, "
                f"95 % interval {100 * lo:.2f}-{100 * hi:.2f} %; need {100 * o.check.spec.pass_rate:.0f} %)")
        print(line)
        if not o.passed.all():
            w = o.worst()
            print(f"    worst member {o.members[w]}: {'; '.join(o.failures(w)) or o.notes[w]}")
            if mc.rerun:
                print(f"    rerun it alone: {mc.rerun(int(o.members[w]))}")
    if mc.outcomes:
        failed = [o.check.name for o in mc.outcomes if not o.ok]
        print(f"checks: {len(mc.outcomes) - len(failed)} of {len(mc.outcomes)} passed"
              + (f" (failed: {', '.join(failed)})" if failed else ""))
    text = mc.domain_text()
    if text:
        print(text)
    for s in mc.stopped_members()[:5]:
        print(f"  member {s['member']} stopped: {s['reason']}" + (f"\n    rerun it alone: {s['command']}"
                                                                  if s["command"] else ""))
    kept = mc.kept.info["members"] if mc.kept is not None else []
    what = ("signals of every member" if len(kept) == mc.n_members else
            f"signals of {len(kept)} member{'s' if len(kept) != 1 else ''}"
            + (f" ({', '.join(map(str, kept[:12]))}{', ...' if len(kept) > 12 else ''})" if kept else ""))
    if out is not None:
        print(f"results in {out}/: members.csv (one row per member), summary.json, {what}")


def _interval(o) -> tuple[float, float]:
    from .checks import wilson_interval
    return wilson_interval(int(o.passed.sum()), len(o.passed))


def _evaluate_checks(diagram, result, path, overrides) -> str:
    """Evaluate the file's checks into result.info (so summary.json records them); one line to print."""
    if not diagram.checks:
        return ""
    from .checks import evaluate, rerun_command, summary_json
    outcomes = evaluate(diagram.checks, result)
    rerun = rerun_command(path, result.info["ensemble"], result.info["seed"], overrides)
    result.info["checks"] = summary_json(outcomes, rerun if result.n_members > 1 else None)
    failed = [o.check.name for o in outcomes if not o.ok]
    return (f"checks: {len(outcomes) - len(failed)} of {len(outcomes)} passed"
            + (f" (failed: {', '.join(failed)}; graspsim check {path} shows why)" if failed else ""))


def _print_run_summary(diagram, result, out, debug=False) -> None:
    info = result.info
    n = result.n_members
    tm = info["timings"]
    print(f"{diagram.title}: {info['ticks']} ticks of {info['dt']:g} s, {n} member{'s' if n > 1 else ''}, "
          f"seed {info['seed']}; ran in {tm['run_s']:.3f} s ({tm['us_per_tick']:.2f} us/tick)")
    if info.get("backend"):
        compiled = f", compiled or loaded in {info['compile_s']:.1f} s" if info.get("compile_s") else ""
        print(f"  backend: {info['backend']} ({info.get('backend_reason', '')}{compiled})")
        if debug and info.get("loop_file"):
            print(f"  compiled loop source: {info['loop_file']}")
    final = result.final_values()           # per component: hand.obj[0], hand.obj[1], ...
    for label, last in list(final.items())[:12]:
        if isinstance(last, float):
            print(f"  {label:<24} final {last:.6g}")
        else:
            print(f"  {label:<24} final mean {last['mean']:.6g}  [{last['min']:.6g}, {last['max']:.6g}]")
    if len(final) > 12:
        print(f"  ... and {len(final) - 12} more signal components")
    for text in _domain_summaries(diagram, result):
        print(text)
    save_s = tm.get("save_s")
    print(f"results in {out}/" + ("" if save_s is None else f" (saved in {save_s:.2f} s)"))


def _summary_modules():
    import importlib
    import importlib.util
    return [importlib.import_module(name) for name in RUN_SUMMARIES if importlib.util.find_spec(name) is not None]


def _domain_json(result) -> dict:
    """{JSON_KEY: the module's json_summary} for summary.json, for each summary module that has one."""
    out = {}
    for mod in _summary_modules():
        data = mod.json_summary(result) if hasattr(mod, "json_summary") else None
        if data is not None:
            out[mod.JSON_KEY] = data
    return out


def _domain_summaries(diagram, result) -> list[str]:
    texts = []
    for mod in _summary_modules():
        text = mod.summarize(diagram, result)
        if text:
            texts.append(text)
    return texts


def cmd_validate(args) -> int:
    from .loader import load
    for path in args.diagram:
        d = load(path, overrides=args.set)
        flat = d.flatten()
        print(f"{path}: ok ({len(flat.blocks)} blocks, {len(flat.drivers)} wires, "
              f"{round(d.duration / d.dt)} ticks of {d.dt:g} s)")
    return 0


def cmd_blocks(args) -> int:
    from . import registry
    types = registry.block_types()
    if not args.name:
        width = max(len(n) for n in types)
        for name, cls in sorted(types.items()):
            first = (inspect.getdoc(cls) or "").split("\n")[0]
            print(f"{name:<{width}}  {first}")
        return 0
    cls = registry.lookup(args.name)
    print(describe_block(cls))
    return 0


def describe_block(cls) -> str:
    """Ports, parameters and documentation of a block type, as text."""
    lines = [cls.type_name(), "=" * len(cls.type_name()), inspect.getdoc(cls) or "", ""]
    try:
        instance = cls()
    except Exception:   # a block without defaults for every parameter: show its class-level ports
        instance = cls
    lines.append("Inputs:" if instance.inputs else "Inputs: none")
    for name, port in instance.inputs.items():
        default = "" if port.default is None else f" (default {port.default!r})"
        lines.append(f"  {name:<12} {port.describe()}{default}  {port.doc}".rstrip())
    lines.append("Outputs:" if instance.outputs else "Outputs: none")
    for name, port in instance.outputs.items():
        ft = port.feedthrough
        ft_text = "feedthrough: all inputs" if ft is None else ("no feedthrough" if not ft else
                                                               f"feedthrough: {', '.join(ft)}")
        lines.append(f"  {name:<12} {port.describe()}  ({ft_text})  {port.doc}".rstrip())
    lines.append("Parameters (constructor keywords; YAML keys):")
    for pname, p in cls.parameters().items():
        default = "required" if p.default is inspect.Parameter.empty else f"default {p.default!r}"
        lines.append(f"  {pname:<14} {default}")
    return "\n".join(lines)


def cmd_schema(args) -> int:
    from .fileio import atomic_write_text
    from .loader import schema
    text = json.dumps(schema(), indent=2)
    if args.out:
        atomic_write_text(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in name).strip("-") or "run"
