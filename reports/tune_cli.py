"""Command ``graspsim tune``: tune a PID block of a diagram, print the designs, write a report or the gains.

    graspsim tune diagrams/pid_step.yaml --pid pid --method all --out reports/pid_step
    graspsim tune diagrams/finger_bend.yaml --pid pid1 --model step --type PI --json
    graspsim tune diagrams/pid_step.yaml --pid pid --method margin --pm 65 --write

Exit codes: 0 ok; 1 a design target cannot be met ("cannot meet PM 80 deg; best is 71 deg"); 2 bad input.
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
from pathlib import Path

from sim.errors import UserError

#: sim.tune's argument names (its errors and notes speak of them) -> this command's options
OPTIONS = {"kind": "--type", "methods": "--method", "reject": "--reject", "measure": "--reject", "source": "--model",
           "pm_deg": "--pm", "wc": "--wc", "ms_max": "--ms", "u_max": "--u-max", "step_size": "--step",
           "amplitude": "--amplitude", "at": "--at"}
_NAMES = "|".join(sorted(map(re.escape, OPTIONS), key=len, reverse=True))


def as_options(text: str) -> str:
    """A text of sim.tune in this command's words: an argument's name opening the message or a ``method: `` note
    (``wc must lie ...``, ``at 12: ...``), a hint ``name='value'`` (``--model step``) or ``name=`` (``--type``)."""
    text = re.sub(rf"(^|: )(?:({_NAMES}) (?=must |[-\d.'])|(at) (?=[-\d.]))",
                  lambda m: f"{m[1]}{OPTIONS[m[2] or m[3]]} ", text)
    text = re.sub(rf"\b({_NAMES})='([^']*)'", lambda m: f"{OPTIONS[m[1]]} {m[2]}", text)
    return re.sub(rf"\b({_NAMES})=(?=[\s).,;]|$)", lambda m: OPTIONS[m[1]], text)


def _in_options(e: UserError, pid: str) -> UserError:
    """sim.tune's error as this command says it: options for argument names, ``--pid NAME`` for the PID's path."""
    where = f"--pid {e.where}" if e.where == pid else e.where
    err = type(e)(as_options(e.message), where)
    err.__dict__.update({k: v for k, v in e.__dict__.items() if k not in ("message", "where")})
    return err


def add_tune(commands):
    from sim.tune.rules import KINDS, METHODS      # sim.tune.rules: plain tuples (no numpy, no python-control)
    p = commands.add_parser(
        "tune", help="tune a PID block (margins, classic rules, relay) and report",
        description="Tune the gains of one PID block of a diagram for its exact discretization: a phase-margin "
                    "design or a classic rule on a linearized or identified plant; print each design's margins "
                    "and step metrics (linear loop and nonlinear diagram); optionally write a report or the "
                    "gains. Exit 1 when a design target cannot be met.")
    p.add_argument("diagram", help="diagram YAML file")
    p.add_argument("--pid", required=True, metavar="NAME",
                   help="path of the PID block (finger1.force_pid inside a subsystem)")
    p.add_argument("--method", default="margin", choices=METHODS + ("all",),
                   help="tuning method (default margin); all: every method side by side")
    p.add_argument("--type", default=None, choices=KINDS,
                   help="controller type (default: the block's current one, from its nonzero gains)")
    p.add_argument("--pm", type=float, default=60.0, metavar="DEG",
                   help="target phase margin of the margin design, deg (default 60)")
    p.add_argument("--wc", type=float, default=None, metavar="RAD_S",
                   help="crossover of the margin design, rad/s (default: automatic)")
    p.add_argument("--model", default="linearize", choices=("linearize", "step", "relay"),
                   help="plant model: linearize the diagram (default), identify it from a step test, or a "
                        "step test plus a relay test for the ultimate point")
    p.add_argument("--at", type=float, default=None, metavar="T",
                   help="operating point, s: of the linearization (default: the end of the diagram's run), or "
                        "where the step test starts from the run's own state (default: from rest at a tenth "
                        "of the run)")
    p.add_argument("--amplitude", type=float, default=None, metavar="U",
                   help="step test amplitude, in the PID's output unit (default: a third of its output limit)")
    p.add_argument("--ms", type=float, default=2.0, metavar="MS",
                   help="largest sensitivity peak Ms the margin design accepts (default 2.0)")
    p.add_argument("--u-max", type=float, default=None, metavar="U",
                   help="actuator limit of the margin design (default: the PID's limit or a Saturation it "
                        "drives; 0: none)")
    p.add_argument("--step", type=float, default=None, metavar="SIZE",
                   help="reference step for the actuator-limit check, measurement units (default: the diagram's: "
                        "its reference Step, or its step check's initial -> final, or a Constant reference against "
                        "the measurement at t = 0; printed)")
    p.add_argument("--reject", default=None, choices=("iae", "peak"),
                   help="margin design target: the smallest IAE or peak deviation of a load step at the plant "
                        "input (the phase margin searched over 30-75 deg, within --ms and the actuator limit) "
                        "instead of --pm at the fastest crossover")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the file, e.g. blocks.hand.deterministic=true (repeatable)")
    p.add_argument("--out", default=None, metavar="DIR", help="write the report (HTML + Markdown + PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON: one object, or a list for --method all")
    p.add_argument("--write", action="store_true",
                   help="write the chosen gains (the recommended ones for --method all) back into the file, "
                        "keeping its comments and layout; refused (exit 1) when they fail a check of the file")
    p.add_argument("--force", action="store_true",
                   help="with --write: write the gains even when they fail a check of the file")
    return p


def _default_kind(block) -> str:
    i, d = block.ki != 0, block.kd != 0
    return {(False, False): "P", (True, False): "PI", (False, True): "PD", (True, True): "PID"}[(i, d)]


def _check_number(name, value, positive=True):
    if value is None:
        return
    if not math.isfinite(value) or (positive and value <= 0):
        raise UserError(f"{name} must be a {'positive ' if positive else ''}finite number, got {value:g}")


def cmd_tune(args) -> int:
    from sim.linearize import find_block
    from sim.loader import load
    from sim.tune import METHODS, LoopForm, recommend, tune
    t_start = time.perf_counter()
    _check_number("--pm", args.pm)
    _check_number("--wc", args.wc)
    _check_number("--ms", args.ms)
    _check_number("--step", args.step)
    if args.u_max is not None and not (math.isfinite(args.u_max) and args.u_max >= 0):
        raise UserError(f"--u-max must be >= 0 (0: no limit), got {args.u_max:g}")
    if args.ms is not None and args.ms < 1:
        raise UserError(f"--ms must be >= 1 (Ms is at least 1 for any loop), got {args.ms:g}")
    if args.amplitude is not None and not (math.isfinite(args.amplitude) and args.amplitude != 0):
        raise UserError(f"--amplitude must be a non-zero finite number, got {args.amplitude:g}")
    if args.at is not None and not (math.isfinite(args.at) and args.at >= 0):
        raise UserError(f"--at must be a time >= 0 s, got {args.at:g}")
    path = Path(args.diagram)
    diagram = load(path, overrides=args.set)
    try:
        block = find_block(diagram, args.pid)
    except UserError as e:
        raise UserError(f"--pid {args.pid}: {e.message}") from None
    if type(block).type_name() != "PID":
        raise UserError(f"--pid {args.pid}: block is a {type(block).type_name()}, not a PID")
    if args.write:                    # a gain --write cannot reach is refused before any tuning work
        from reports.tune_write import find_targets
        find_targets(path, args.pid)
    kind = args.type or _default_kind(block)
    methods = list(METHODS) if args.method == "all" else [args.method]
    if args.force and not args.write:
        raise UserError("--force goes with --write (it writes gains that fail a check of the file)")
    try:
        results, loop, skipped = tune(diagram, args.pid, methods=methods, kind=kind, pm_deg=args.pm, wc=args.wc,
                                      source=args.model, ms_max=args.ms, u_max=args.u_max, step_size=args.step,
                                      at=args.at, amplitude=args.amplitude, reject=args.reject)
    except UserError as e:
        raise _in_options(e, args.pid) from e.__cause__
    skipped = [as_options(s) for s in skipped]
    loop.setup["step_source"] = as_options(loop.setup["step_source"])
    if not results:
        raise UserError(f"no method gave a {kind} design: " + "; ".join(skipped))
    best, reason = recommend(results, args.ms)
    chosen = best if args.method == "all" else results[0]
    t_tuned = time.perf_counter()
    report = None
    if args.out:
        from reports.tuning_report import tuning_report
        from sim.tune import current_design
        form = LoopForm.of(block, diagram.dt)
        report = tuning_report([current_design(diagram, args.pid, loop, _default_kind(block))] + results, loop,
                               best, reason, args.out,
                               title=f"Gain tuning: {diagram.title}, PID {args.pid} ({kind})", notes=skipped,
                               form=form, ms_max=args.ms, command="graspsim " + " ".join(sys.argv[1:]) if
                               Path(sys.argv[0]).name in ("graspsim", "cli.py", "__main__.py") else "",
                               timing=f"Tuned in {t_tuned - t_start:.2f} s.", diagram=diagram, pid=args.pid)
    written = refused = None
    if args.write:
        if chosen is None:
            raise UserError("--write: no design to write (none is valid)")
        if chosen.checks_passed is False and not args.force:
            refused = WriteRefused(f"--write: not written: the {chosen.method} gains kp = {chosen.kp:.4g}, ki = "
                                   f"{chosen.ki:.4g}, kd = {chosen.kd:.4g} fail the file's checks "
                                   f"({'; '.join(chosen.failures())}); --force writes them anyway")
        else:
            from reports.tune_write import write_gains
            written = write_gains(path, args.pid, chosen.kp, chosen.ki, chosen.kd)
    if args.json:
        objs = [r.as_json() for r in results]
        print(json.dumps(objs if args.method == "all" else objs[0]))
    else:
        _print_text(results, loop, skipped, best, reason, args.method == "all")
    if report and not args.json:
        print(f"wrote {report}")
    if written and not args.json:
        print(written)
    if refused is not None:
        raise refused
    return 0


def _print_text(results, loop, skipped, best, reason, all_methods) -> None:
    from reports.tuning_report import (_model_text, failing_notes, invalid_notes, methods_table, setup_lines,
                                       skipped_notes)
    print(_model_text(loop))
    for line in setup_lines(loop):
        print(line)
    header, rows = methods_table(results)
    keep = [0, 2, 3, 4, 5, 6, 7, 8, 11, 12, 13, 14, 15]
    short = ["method", "kp", "ki", "kd", "GM dB", "PM deg", "wc", "Ms", "OS% lin", "Ts lin", "OS% nl", "Ts nl",
             "checks"]
    widths = [max(len(short[j]), *(len(str(r[i])) for r in rows)) for j, i in enumerate(keep)]
    last = len(keep) - 1

    def line(cells):
        return "  ".join(str(c).rjust(w) if 0 < j < last else str(c).ljust(w)
                         for j, (c, w) in enumerate(zip(cells, widths))).rstrip()
    print(line(short))
    for r in rows:
        print(line([r[i] for i in keep]))
    for note in invalid_notes(results) + failing_notes(results):
        print(note)
    for s in skipped_notes(skipped):
        print(f"not computed: {s}")
    if all_methods:
        print(f"recommended: {reason}" if best is not None else f"no recommendation: {reason}")


class WriteRefused(UserError):
    """--write refused: the gains fail a check of the file (exit 1: the request was well formed, the answer no)."""

    exit_code = 1
