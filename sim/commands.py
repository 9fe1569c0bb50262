"""The core commands: run, validate, blocks, schema.

Each handler is a short list of steps: load (errors are UserErrors, printed as one line by ``sim.cli``), act,
print a summary, return the exit code.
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
#: modules whose ``summarize(diagram, result) -> str | None`` adds a domain summary to ``run``'s output
RUN_SUMMARIES = ("reports.grasp_summary",)


def register(commands) -> None:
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
    p.add_argument("--plot", action="store_true", help="also write PNGs: the file's plot: scopes (plot.png), or one per block")
    p.add_argument("--compress", action="store_true",
                   help="deflate signals.npz (about 4x smaller, about 17x slower to write and 4-8x to read)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--workers", type=int, help="split the ensemble across this many local processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="split the ensemble over a Dask cluster at ADDRESS")
    p.add_argument("--backend", choices=("auto", "interpreted", "compiled"), default="auto",
                   help="how the tick loop runs: 'auto' (compiled when its compilation is cached or the run is "
                        "large, else interpreted), 'interpreted' or 'compiled' (numba; cached per user)")
    p.add_argument("--dump-loop", action="store_true",
                   help="print the generated step loop (Python source, one comment per block) and exit")
    p.set_defaults(func=cmd_run)
    register_cache(commands)

    p = commands.add_parser("validate", help="check a diagram file without running it",
                            description="Load and check a diagram: YAML, keys, block types and parameters, wires, "
                                        "shapes, unconnected inputs, algebraic loops.")
    p.add_argument("diagram", nargs="+")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_validate)

    p = commands.add_parser("blocks", help="list block types, or document one",
                            description="Without NAME: one line per block type. With NAME: its ports, parameters "
                                        "(defaults, units) and documentation.")
    p.add_argument("name", nargs="?")
    p.set_defaults(func=cmd_blocks)

    p = commands.add_parser("schema", help="print the JSON Schema of diagram files",
                            description="Print the JSON Schema of the diagram format (for editors).")
    p.add_argument("--out", help="write to this file instead of stdout")
    p.set_defaults(func=cmd_schema)


def register_cache(commands) -> None:
    p = commands.add_parser("cache", help="the compiled-code cache: where it is, what it holds, clear it",
                            description="Compiled diagram loops are cached per user (GRASPSIM_CACHE_DIR, else "
                                        "$XDG_CACHE_HOME/graspsim, else ~/.cache/graspsim).")
    p.add_argument("action", choices=("info", "clear"), help="info: folder, entries and size; clear: delete them")
    p.set_defaults(func=cmd_cache)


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
    try:
        if (args.workers or 0) > 1 or args.scheduler:    # members in chunks on processes or a cluster
            if args.member:
                raise UserError("--member runs members alone; it does not combine with --workers/--scheduler")
            from .sweep import run_split
            result, _ = run_split(path, args.set, ensemble=args.ensemble, seed=args.seed, duration=args.duration,
                                  workers=args.workers, scheduler=args.scheduler, progress=progress,
                                  backend=args.backend)
        else:
            result = run(diagram, ensemble=args.ensemble, seed=args.seed, members=args.member,
                         duration=args.duration, progress=progress, backend=args.backend)
    except SimulationError as e:
        if e.result is None:
            raise
        e.result.save(out, compress=args.compress)           # never lose what was computed
        raise type(e)(f"{e.message} (partial results in {out}/)", e.where, e.result) from e.__cause__
    checks = _evaluate_checks(diagram, result, path, args.set)
    from .results import signal_units
    result.info["units"] = signal_units(diagram, result.names)      # y labels of --plot; kept in summary.json
    if diagram.plot:
        result.info["scopes"] = diagram.plot                         # the file's plot: section, for --plot
    result.save(out, plot=args.plot, compress=args.compress, log=None if args.quiet else sys.stderr)
    if not args.quiet:
        _print_run_summary(diagram, result, out, debug=getattr(args, "debug", False))
        if checks:
            print(checks)
    return 0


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


def _domain_summaries(diagram, result) -> list[str]:
    import importlib
    import importlib.util
    texts = []
    for mod_name in RUN_SUMMARIES:
        if importlib.util.find_spec(mod_name) is not None:
            text = importlib.import_module(mod_name).summarize(diagram, result)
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
