"""The ``graspsim`` command.

Exit codes: 0 ok, 1 a check failed, 2 bad input (one line on stderr, never a traceback; ``--debug`` adds the
traceback), 130 interrupted (Ctrl-C; ``run`` saves what it computed first). Output cut short by the reader (``graspsim
schema | head``) ends quietly.

Core commands live here; the domain commands (``learn-contact``, ``detect``, ``export``, the report kinds) live
beside the code they drive and are plugged in through ``EXTENSIONS``: each module there defines
``register(commands, reports)``, where ``commands`` is the top-level argparse sub-parser collection and ``reports``
the one under ``graspsim report``. Every parser sets ``func=handler``; ``handler(args)`` returns the exit code and
raises :class:`sim.errors.UserError` for a user's mistake.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import traceback

from .errors import UserError

#: modules that add commands (imported only if present)
EXTENSIONS = ("reports.contact_cli", "reports.hand_cli", "sim.check_cli", "reports.tune_cli", "reports.force_cli",
              "reports.grasp_cli", "sim.graph_cli")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspsim",
        description="Discrete-time block-diagram simulator of the Jinki hand's stable-grasp controller.")
    parser.add_argument("--version", action="version", version=f"graspsim {_version()}")
    parser.add_argument("--debug", action="store_true",
                        help="on an error, also print the Python traceback (for reporting a bug)")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    from . import commands as core
    core.register(commands)
    report = commands.add_parser("report", help="build an HTML + Markdown report",
                                 description="Build a self-contained HTML report (plus Markdown and PNGs).")
    reports = report.add_subparsers(dest="kind", metavar="KIND")
    report.set_defaults(func=lambda args: _missing_kind(report))
    for mod_name in EXTENSIONS:
        if importlib.util.find_spec(mod_name) is not None:
            importlib.import_module(mod_name).register(commands, reports)
    for sub in commands.choices.values():   # --debug after the command name too (graspsim run x.yaml --debug)
        if "--debug" not in sub._option_string_actions:
            sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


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
