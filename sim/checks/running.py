"""Running a diagram file's checks: load, run (a single run, or an ensemble reduced chunk by chunk), evaluate."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .evaluation import Outcome, evaluate
from .reporting import outcome_json, rerun_command
from .spec import METRICS, Check, parse_checks, validate_signals


# ---------------------------------------------------------------------- running a file's checks
@dataclass
class FileReport:
    """A diagram file run once (or as an ensemble) with its checks evaluated."""
    path: str
    diagram: object
    outcomes: list
    info: dict
    overrides: list
    stopped: Optional[str] = None
    ensemble: object = None        # the sim.montecarlo.EnsembleResult of an ensemble (rates, metrics, stopped)
    result: object = None          # with keep_signals: the RunResult run (an ensemble's kept members), for plots

    @property
    def passed(self) -> bool:
        return all(o.ok for o in self.outcomes)

    def rerun(self):
        return rerun_command(self.path, self.info.get("ensemble", 1), self.info.get("seed", 0), self.overrides)

    def to_json(self) -> dict:
        rerun = self.rerun() if self.info.get("n_members", 1) > 1 else None
        out = {"diagram": self.path, "passed": self.passed,
               "checks": [outcome_json(o, rerun) for o in self.outcomes]}
        if self.ensemble is not None:
            s = self.ensemble.summary_json()
            out.update(members=s["members"], rates=s["rates"], metrics=s["metrics"],
                       stopped_members=s["stopped_members"])
        return out


def run_checks(path, overrides=(), ensemble=None, seed=None, members=None, workers=None, scheduler=None,
               progress=False, diagram=None, backend="auto", memory=None, keep_signals=False) -> FileReport:
    """Load a diagram file, run it and evaluate its checks; an ensemble runs in chunks within ``memory`` (bytes or
    a size such as '1GiB'), in this process or on ``workers`` / a Dask ``scheduler``, each chunk reduced as it
    finishes (:func:`sim.montecarlo.run_ensemble`).

    A single run that stops on a NaN or Inf fails every check (each says why); in an ensemble, the member that
    stopped fails them. A bad file raises a UserError. ``keep_signals``: the report keeps the run's signals
    (``report.result``; an ensemble keeps members by the ensemble runner's default rule: all that fit half the
    budget, else the first, the failing and the worst), for ``graspsim check --plot``.
    """
    from ..engine import run
    from ..errors import SimulationError
    from ..loader import load
    overrides = list(overrides or ())
    if diagram is None:
        diagram = load(path, overrides=overrides)
    from ..montecarlo import runs_chunked
    if runs_chunked(diagram, ensemble, members, workers, scheduler):      # chunked, reduced as it runs
        from ..montecarlo import run_ensemble
        try:
            mc = run_ensemble(path, overrides, diagram=diagram, ensemble=ensemble, seed=seed, members=members,
                              memory=memory, keep=None if keep_signals else 0, workers=workers,
                              scheduler=scheduler, backend=backend, progress=progress, command="check")
        except SimulationError as e:
            if e.result is None:          # interrupted before a chunk finished
                raise
            mc = e.result
            return FileReport(str(path), diagram, mc.outcomes, dict(mc.info), overrides, e.message, mc, mc.kept)
        return FileReport(str(path), diagram, mc.outcomes, dict(mc.info), overrides, None, mc, mc.kept)
    stopped = None
    try:
        result = run(diagram, ensemble=ensemble, seed=seed, members=members, progress=progress, backend=backend)
    except SimulationError as e:
        if e.result is None:
            raise
        result, stopped = e.result, e.message
    info = dict(result.info)
    if stopped:
        outcomes = [stopped_outcome(c, result, stopped) for c in diagram.checks]
    else:
        outcomes = evaluate(diagram.checks, result)
    return FileReport(str(path), diagram, outcomes, info, overrides, stopped,
                      result=result if keep_signals else None)


def stopped_outcome(check: Check, result, message: str) -> Outcome:
    """Every member fails: the run did not finish."""
    n = result.n_members
    members = result.info.get("members") or list(range(n))
    metrics = {m: np.full(n, np.nan) for m in METRICS[check.kind]}
    return Outcome(check, metrics, np.zeros(n, dtype=bool), list(members), [f"run stopped: {message}"] * n)


def check(result, checks) -> list[Outcome]:
    """Evaluate checks on a :class:`sim.results.RunResult` made in Python (a single run or an ensemble).

    checks: the entries of a ``checks:`` section as Python dicts, as a diagram file writes them (docs/checks.md),
    or :class:`Check` objects already parsed (``Diagram.checks`` of a loaded file).
    Returns one :class:`Outcome` per check, in order. Raises :class:`sim.errors.UserError` located at the entry's
    key path (``checks.1.signal: no signal 'plant.z'; did you mean plant.y?``) for a malformed entry or a signal
    the result did not log, before anything is evaluated.
    """
    checks = list(checks)
    def where(keypath):
        return ".".join(map(str, keypath))
    raw = [(i, c) for i, c in enumerate(checks) if not isinstance(c, Check)]
    parsed = dict(zip((i for i, _ in raw), parse_checks([c for _, c in raw], where))) if raw else {}
    ordered = [parsed.get(i, c) for i, c in enumerate(checks)]
    shapes = {name: np.asarray(v).shape[(1 if result.n_members > 1 else 0):-1] for name, v in result.signals.items()}
    validate_signals(ordered, result.names, lambda name: shapes.get(name), where)
    return evaluate(ordered, result)
