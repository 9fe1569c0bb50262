"""The ``graspsim`` command.

Exit codes: 0 ok, 1 a check failed, 2 bad input (one line on stderr, never a traceback; ``--debug`` adds the
traceback), 130 interrupted (Ctrl-C; ``run`` saves what it computed first). Output cut short by the reader (``graspsim
schema | head``) ends quietly.

Every command is a row of :data:`COMMANDS`, the one table from ``graspsim X`` to its handler: the module, the
function there that adds the command's parser (to the top-level sub-parser collection, or for ``report KIND`` to the
one under ``graspsim report``) and returns it, and the handler. ``handler(args)`` returns the exit code and raises
:class:`sim.errors.UserError` for a user's mistake. Every call builds every parser (``graspsim --help`` lists them
all), so the modules of the table import nothing heavy at their top: each handler imports the library it drives.
A module or function of the table that is missing is an error (:class:`CommandTableError`), never a shorter CLI.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from .errors import UserError

#: (command, module, function adding its parser, handler), in the order ``graspsim --help`` lists them. The
#: handler None: a command group (``report``), whose function returns the sub-parser collection its ``report KIND``
#: rows go into.
COMMANDS = (
    ("run", "sim.commands", "add_run", "cmd_run"),
    ("cache", "sim.commands", "add_cache", "cmd_cache"),
    ("validate", "sim.commands", "add_validate", "cmd_validate"),
    ("blocks", "sim.commands", "add_blocks", "cmd_blocks"),
    ("schema", "sim.commands", "add_schema", "cmd_schema"),
    ("report", "sim.cli", "add_report", None),
    ("learn-contact", "reports.contact_cli", "add_learn_contact", "cmd_learn"),
    ("detect", "reports.contact_cli", "add_detect", "cmd_detect"),
    ("report contact", "reports.contact_cli", "add_report", "cmd_report"),
    ("export", "reports.hand_cli", "add_export", "cmd_export"),
    ("report bends", "reports.hand_cli", "add_report_bends", "cmd_report_bends"),
    ("check", "sim.check_cli", "add_check", "cmd_check"),
    ("sweep", "sim.check_cli", "add_sweep", "cmd_sweep"),
    ("tune", "reports.tune_cli", "add_tune", "cmd_tune"),
    ("report force", "reports.force_cli", "add_report_force", "cmd_report_force"),
    ("models", "reports.grasp_cli", "add_models", "cmd_models"),
    ("report grasp", "reports.grasp_report_cli", "add_report_grasp", "cmd_report_grasp"),
    ("graph", "sim.graph_cli", "add_graph", "cmd_graph"),
)


class CommandTableError(ImportError):
    """A row of :data:`COMMANDS` names a module or a function that does not exist (a broken install or a typo in
    the table): ``graspsim`` refuses to start rather than run without the command."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspsim",
        description="Discrete-time block-diagram simulator of the Jinki hand's stable-grasp controller.")
    parser.add_argument("--version", action="version", version=f"graspsim {_version()}")
    parser.add_argument("--debug", action="store_true",
                        help="on an error, also print the Python traceback (for reporting a bug)")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups = {"": commands}
    for name, module, add, handler in COMMANDS:
        group, _, command = name.rpartition(" ")
        if group not in groups:
            raise CommandTableError(f"graspsim: command table row {name!r}: no command group {group!r} before it")
        add_parser = _lookup(name, module, add)
        made = add_parser(groups[group])
        sub = groups[group].choices.get(command)
        if sub is None or (handler is not None and made is not sub):
            raise CommandTableError(f"graspsim: command table row {name!r}: {module}.{add} did not add the parser "
                                    f"of {command!r}")
        if handler is None:
            groups[name] = made         # a group: the function returned the collection of its rows
        else:
            sub.set_defaults(func=_lookup(name, module, handler))
    for sub in commands.choices.values():   # --debug after the command name too (graspsim run x.yaml --debug)
        if "--debug" not in sub._option_string_actions:
            sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


def _lookup(name: str, module: str, attr: str):
    """``module.attr`` of a row of the command table, or a :class:`CommandTableError` saying which row is broken."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is not None and (module == e.name or module.startswith(e.name + ".")):
            raise CommandTableError(f"graspsim: command {name!r}: no module {module} (sim.cli.COMMANDS)") from e
        raise                           # the module exists but imports one that does not: its own traceback
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise CommandTableError(f"graspsim: command {name!r}: module {module} has no {attr} "
                                f"(sim.cli.COMMANDS)") from None


def add_report(commands):
    """``graspsim report``: the group of the report kinds; without a kind it prints its help (exit 2)."""
    report = commands.add_parser("report", help="build an HTML + Markdown report",
                                 description="Build a self-contained HTML report (plus Markdown and PNGs).")
    kinds = report.add_subparsers(dest="kind", metavar="KIND")
    report.set_defaults(func=lambda args: _missing_kind(report))
    return kinds


def _version() -> str:
    from importlib import metadata
    try:
        return metadata.version("graspsim")
    except metadata.PackageNotFoundError:
        return "(not installed)"


def _missing_kind(parser) -> int:
    parser.print_help(sys.stderr)
    return 2


def main(argv=None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:
        # The reader went away (graspsim schema | head): stop quietly, and keep Python from complaining again
        # when it flushes stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def _main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)   # argparse itself exits 2 with one usage line on a bad option
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        code = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except UserError as e:
        _debug(args)
        print(f"graspsim: error: {e}", file=sys.stderr)
        return e.exit_code
    except OSError as e:   # an unwritable --out, a full disk: the user's environment, not a bug
        _debug(args)
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"graspsim: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _debug(args)
        print("graspsim: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


def _debug(args) -> None:
    if getattr(args, "debug", False):
        traceback.print_exc()


if __name__ == "__main__":
    sys.exit(main())
