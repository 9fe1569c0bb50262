"""pytest plugin: ``pytest --graspsim diagrams/`` collects every check of the diagram files as a test item.

Registered through the ``pytest11`` entry point ``graspsim`` (pyproject.toml), so it is loaded in every pytest
session: without ``--graspsim`` it adds its options and nothing else, and imports nothing beyond pytest (the
simulator, numpy and the rest are imported when a diagram file is collected).

Each diagram file with a ``checks:`` section runs once (on the first of its items); each check is an item named
after it (``diagrams/pid_step.yaml::step-response``), so ``-k`` selects checks. A failure shows every limit missed:
metric, value and limit (for an ensemble: the pass rate, the worst member and the command that reruns it).
Options: ``--graspsim-ensemble N``, ``--graspsim-seed S``, ``--graspsim-set KEY=VALUE`` (repeatable).
"""

from __future__ import annotations

import re

import pytest

_CHECKS_SECTION = re.compile(rb"^checks:", re.MULTILINE)


def pytest_addoption(parser):
    group = parser.getgroup("graspsim", "graspsim response checks")
    group.addoption("--graspsim", action="store_true", default=False,
                    help="collect the checks: of diagram YAML files (in the paths given) as test items")
    group.addoption("--graspsim-ensemble", type=int, default=None, metavar="N",
                    help="run each diagram as an ensemble of N members")
    group.addoption("--graspsim-seed", type=int, default=None, metavar="S", help="seed of the runs")
    group.addoption("--graspsim-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a value of every diagram, e.g. blocks.pid.kp=3 (repeatable)")


def pytest_collect_file(file_path, parent):
    if not parent.config.getoption("graspsim"):
        return None
    if file_path.suffix not in (".yaml", ".yml"):
        return None
    try:
        if not _CHECKS_SECTION.search(file_path.read_bytes()):     # cheap: only files with a checks: section
            return None
    except OSError:
        return None
    return DiagramChecks.from_parent(parent, path=file_path)


class CheckFailed(Exception):
    """A check missed a limit; the message lists each one."""


class DiagramChecks(pytest.File):
    """One diagram file: its checks are the items; the file runs once, when the first of them runs."""

    def collect(self):
        import os
        from sim.loader import load
        # the path as the user would type it, so messages and rerun commands read 'diagrams/x.yaml:12:5'
        self.file = os.path.relpath(self.path, self.config.invocation_params.dir)
        self.diagram = load(self.file, overrides=self.config.getoption("graspsim_set"))
        self._report = None
        for check in self.diagram.checks:
            yield CheckItem.from_parent(self, name=check.name, check=check)

    def report(self):
        """The run of this file with every check evaluated (cached: one run per file per session)."""
        if self._report is None:
            from sim.checks import run_checks
            self._report = run_checks(self.file, self.config.getoption("graspsim_set"),
                                      ensemble=self.config.getoption("graspsim_ensemble"),
                                      seed=self.config.getoption("graspsim_seed"), diagram=self.diagram)
        return self._report

    def repr_failure(self, excinfo):
        from sim.errors import UserError
        if isinstance(excinfo.value, UserError):      # a bad file: its one located line, not a traceback
            return str(excinfo.value)
        return super().repr_failure(excinfo)


class CheckItem(pytest.Item):
    def __init__(self, *, check, **kw):
        super().__init__(**kw)
        self.check = check

    def runtest(self):
        report = self.parent.report()
        outcome = next(o for o in report.outcomes if o.check.name == self.check.name)
        if outcome.ok:
            return
        n = len(outcome.passed)
        w = outcome.worst() if n > 1 else 0
        lines = outcome.failures(w) or [outcome.notes[w] or "failed"]
        if n > 1:
            head = (f"{int(outcome.passed.sum())} of {n} members pass (need {outcome.check.spec.pass_rate:.0%}); "
                    f"worst member {outcome.members[w]}:")
            lines = [head] + [f"  {x}" for x in lines] + [f"rerun it alone: {report.rerun()(int(outcome.members[w]))}"]
        raise CheckFailed("\n".join(lines))

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, CheckFailed):
            c = self.check
            return f"check {c.name} ({c.kind}, {c.signal}) failed at {c.where}:\n{excinfo.value}"
        from sim.errors import UserError
        if isinstance(excinfo.value, UserError):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        m = re.match(r".*?:(\d+):\d+", self.check.where or "")
        return self.path, (int(m.group(1)) - 1 if m else 0), f"check {self.check.name}"
