"""Command ``graspsim tune``: tune a PID block of a diagram, print the designs, write a report or the gains.

    graspsim tune diagrams/pid_step.yaml --pid pid --method all --out reports/pid_step
    graspsim tune diagrams/finger_bend.yaml --pid pid1 --model step --type PI --json
    graspsim tune diagrams/pid_step.yaml --pid pid --method margin --pm 65 --write

Exit codes: 0 ok; 1 a design target cannot be met ("cannot meet PM 80 deg; best is 71 deg"); 2 bad input.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from sim.errors import UserError


def register(commands, reports) -> None:
    from sim.tune import KINDS, METHODS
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
    p.add_argument("--step", type=float, default=1.0, metavar="SIZE",
                   help="reference step for the actuator-limit check (default 1, measurement units)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the file, e.g. blocks.hand.deterministic=true (repeatable)")
    p.add_argument("--out", default=None, metavar="DIR", help="write the report (HTML + Markdown + PNG) here")
    p.add_argument("--json", action="store_true", help="print JSON: one object, or a list for --method all")
    p.add_argument("--write", action="store_true",
                   help="write the chosen gains (the recommended ones for --method all) back into the file, "
                        "keeping its comments and layout")
    p.set_defaults(func=cmd_tune)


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
    kind = args.type or _default_kind(block)
    methods = list(METHODS) if args.method == "all" else [args.method]
    results, loop, skipped = tune(diagram, args.pid, methods=methods, kind=kind, pm_deg=args.pm, wc=args.wc,
                                  source=args.model, ms_max=args.ms, u_max=args.u_max, step_size=args.step,
                                  at=args.at, amplitude=args.amplitude)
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
                               timing=f"Tuned in {t_tuned - t_start:.2f} s.")
    written = None
    if args.write:
        if chosen is None:
            raise UserError("--write: no design to write (none is stable)")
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
    return 0


def _print_text(results, loop, skipped, best, reason, all_methods) -> None:
    from reports.tuning_report import _model_text, methods_table
    print(_model_text(loop))
    header, rows = methods_table(results)
    keep = [0, 2, 3, 4, 5, 6, 7, 8, 11, 12, 13, 14]
    short = ["method", "kp", "ki", "kd", "GM dB", "PM deg", "wc", "Ms", "OS% lin", "Ts lin", "OS% nl", "Ts nl"]
    widths = [max(len(short[j]), *(len(str(r[i])) for r in rows)) for j, i in enumerate(keep)]
    print("  ".join(h.rjust(w) if j else h.ljust(w) for j, (h, w) in enumerate(zip(short, widths))))
    for r in rows:
        print("  ".join(str(r[i]).rjust(w) if j else str(r[i]).ljust(w) for j, (i, w) in enumerate(zip(keep, widths))))
    for s in skipped:
        print(f"not computed: {s}")
    if all_methods:
        print(f"recommended: {reason}" if best is not None else f"no recommendation: {reason}")


# ---------------------------------------------------------------------- --write
def write_gains(path: Path, pid_path: str, kp: float, ki: float, kd: float) -> str:
    """Put the gains into the diagram file, keeping its comments and layout.

    ruamel.yaml's round-trip loader finds each value's node and its exact line and column; the value's token is
    replaced there, and nothing else of the text changes (a round-trip dump would also re-flow long lines and
    drop the alignment of flow mappings). A gain the file does not set yet is added through ruamel's round-trip
    dump. Either way the new text is loaded again and must equal the old tree with the new values, or nothing
    is written. A gain written as ``$name`` goes to ``params.name`` (every block using it changes; the message
    says which); an expression (``${...}``, ``2*$k``) is refused. Inside a subsystem the instance's own
    parameter is written when the inner gain is ``$name`` and the instance sets it, else the subsystem's default.
    """
    from ruamel.yaml import YAML
    from sim.fileio import atomic_write_text
    # ruamel's round-trip loader builds plain mappings, lists and scalars only (no Python objects), and the file
    # has already been read and validated by the project's own safe reader (tags refused) before tuning.
    round_trip = YAML(typ="rt")
    text = path.read_text(encoding="utf-8")
    data = round_trip.load(text)
    expected = round_trip.load(text)
    values = {"kp": _round(kp), "ki": _round(ki), "kd": _round(kd)}
    edits, where, missing = [], [], False
    for key, value in values.items():
        node, nkey, msg = _target(data, pid_path, key, value)
        _target(expected, pid_path, key, value)[0][nkey] = value
        where.append(msg)
        if nkey in node:
            line, col = node.lc.value(nkey)
            edits.append((line, col, value))
        else:
            node[nkey] = value
            missing = True
    if missing:
        import io
        round_trip.width = 4096
        round_trip.indent(mapping=2, sequence=4, offset=2)
        buf = io.StringIO()
        _apply_tree(data, expected)
        round_trip.dump(data, buf)
        new_text = buf.getvalue()
    else:
        new_text = _splice(text, edits)
    if _plain(YAML(typ="safe").load(new_text)) != _plain(expected):
        raise UserError(f"--write: could not edit {path} safely (its layout defeats the editor); set the gains "
                        f"by hand: kp = {values['kp']:g}, ki = {values['ki']:g}, kd = {values['kd']:g}")
    atomic_write_text(path, new_text)
    return f"wrote {', '.join(f'{k} = {v:g}' for k, v in values.items())} to {path} ({'; '.join(where)})"


def _apply_tree(data, expected):
    """Copy the new values (already in ``expected``) into ``data`` (both round-trip trees of the same file)."""
    if isinstance(data, dict):
        for k in expected:
            if k in data and isinstance(data[k], (dict, list)):
                _apply_tree(data[k], expected[k])
            else:
                data[k] = expected[k]
    elif isinstance(data, list):
        for i, v in enumerate(expected):
            if isinstance(data[i], (dict, list)):
                _apply_tree(data[i], v)
            else:
                data[i] = v


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x


def _splice(text: str, edits) -> str:
    """Replace the scalar token starting at each (line, col) by the value, from the last edit to the first."""
    lines = text.splitlines(keepends=True)
    for line, col, value in sorted(edits, reverse=True):
        s = lines[line]
        end = _token_end(s, col)
        lines[line] = s[:col] + repr(float(value)) + s[end:]
    return "".join(lines)


def _token_end(s: str, col: int) -> int:
    if s[col] in "'\"":
        q = s[col]
        j = col + 1
        while j < len(s):
            if s[j] == q and not (q == "'" and j + 1 < len(s) and s[j + 1] == "'"):
                return j + 1
            j += 2 if (q == "'" and s[j] == "'") else 1
        return len(s)
    j = col
    while j < len(s) and s[j] not in ",}]\r\n" and not (s[j] == "#" and s[j - 1] in " \t"):
        j += 1
    while j > col and s[j - 1] in " \t":
        j -= 1
    return j


def _round(v: float) -> float:
    return float(f"{v:.6g}")


def _target(data, pid_path: str, key: str, value: float):
    """(mapping, key, message): where gain ``key`` of PID ``pid_path`` lives in the round-trip tree."""
    parts = pid_path.split(".")
    scope = data                # the mapping whose "blocks" and "params" apply
    scope_name = ""
    instance = None
    for i, name in enumerate(parts):
        blocks = scope.get("blocks") or {}
        if name not in blocks:
            raise UserError(f"--write: {pid_path}: no block {name!r} in {scope_name or 'the file'}")
        node = blocks[name]
        if i == len(parts) - 1:
            return _gain_node(scope, scope_name, node, instance, key, value, pid_path)
        sub_type = node.get("type")
        subs = data.get("subsystems") or {}
        if sub_type not in subs:
            raise UserError(f"--write: {'.'.join(parts[:i + 1])} is a {sub_type} whose definition is not in this "
                            f"file (an included library?); edit the gains there")
        instance = node
        scope = subs[sub_type]
        scope_name = f"subsystems.{sub_type}"
    raise UserError(f"--write: cannot find {pid_path}")


def _gain_node(scope, scope_name, node, instance, key, value, pid_path):
    import re
    cur = node.get(key)
    prefix = f"{scope_name}.blocks" if scope_name else "blocks"
    leaf = pid_path.split(".")[-1]
    if isinstance(cur, str):
        m = re.fullmatch(r"\$([A-Za-z_]\w*)", cur.strip())
        if not m:
            raise UserError(f"--write: {prefix}.{leaf}.{key} is the expression {cur!r}; edit it by hand "
                            f"(the tuned value is {value:g})")
        pname = m.group(1)
        if instance is not None and pname in instance:
            return instance, pname, f"{key} -> the instance's {pname}"
        params = scope.get("params")
        if params is None or pname not in params:
            raise UserError(f"--write: {prefix}.{leaf}.{key} refers to ${pname}, which is not in "
                            f"{scope_name + '.' if scope_name else ''}params")
        users = [b for b, spec in (scope.get("blocks") or {}).items()
                 if any(isinstance(v, str) and v.strip() == f"${pname}" for v in spec.values())]
        shared = f", shared by {', '.join(users)}" if len(users) > 1 else ""
        return params, pname, f"{key} -> {scope_name + '.' if scope_name else ''}params.{pname}{shared}"
    return node, key, f"{key} -> {prefix}.{leaf}.{key}"
