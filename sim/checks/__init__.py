"""Response checks: step, disturbance, bounds and latency specifications, evaluated on a run.

A diagram file's ``checks:`` section lists them; ``docs/checks.md`` is the reference with examples. Each check has
a ``name``, a ``kind`` and limits ``{max: x, min: y}`` on its metrics; it passes when every limit holds (limits are
inclusive; a metric that is undefined, e.g. a settling time of a response that never settles, fails every limit).

Kinds and metrics (times in s, measured from the tick of the step, the disturbance start or the event):

- ``step`` (``signal``, ``step_time``, ``initial``, ``final``): ``rise_time`` (from the first sample at or beyond
  ``rise[0]`` % of the step to the first at or beyond ``rise[1]`` %, default 10-90), ``settling_time`` (first
  sample after which the signal stays within ``settling`` % of the step of the final value, default 2),
  ``overshoot`` and ``undershoot`` (% of the step), ``peak`` (largest ``|y - initial|``), ``peak_time``,
  ``steady_state_error`` (``|final - y|`` on the last sample). With ``initial`` 0 and the step at 0 these are
  exactly python-control's ``step_info`` on the same samples (no interpolation between samples: a level counts as
  reached on the first sample at or beyond it). ``envelope:`` accepts Simulink's StepResponseEnvelope fields.
- ``disturbance`` (``signal``, ``start``, ``stop``): ``max_deviation`` (largest ``|y - baseline|`` from
  ``start`` on, the baseline being the value on the tick before ``start``), ``recovery_time`` (from ``stop`` to
  the first sample after which ``|y - baseline|`` stays within the band), ``final_offset`` (``|y - baseline|`` on
  the last sample), ``iae`` (sum of ``|y - baseline| * dt``).
- ``bounds`` (``signal``, a window, ``min``/``max``): metrics ``min`` and ``max`` of the signal in the window.
- ``latency`` (``trigger``, ``response``: conditions such as ``hand.fn1 > 0`` or ``finger1.contact``):
  ``latency_ticks`` and ``latency`` (s) from the first tick the trigger holds to the first tick the response holds
  (negative when the response comes first).

Windows: ``start``/``stop`` in s (ticks with ``start <= t < stop``; a time T falls on the first tick with
``t >= T - 1e-6*dt``, as the Step block's edges do); ``after: CONDITION`` measures every time of the check from the
first tick the condition holds (per ensemble member); ``during: CONDITION`` (bounds) keeps only the ticks where it
holds. Ensembles: a check is evaluated per member (vectorized over members that share a window).

The package, by concern: ``spec`` (the file format, signal references and conditions, parsing), ``metrics`` (step,
disturbance and bounds metrics on arrays), ``evaluation`` (checks on a run: :class:`Outcome`), ``marks`` (what a
plot draws for a check), ``reporting`` (JSON, tables, pass-rate intervals, rerun commands) and ``running`` (a
diagram file's checks: :func:`run_checks`; a result's checks from Python: :func:`check`). Every name is
importable from ``sim.checks``.
"""

from __future__ import annotations

from .spec import (
    EDGE_TOL, METRICS, KINDS, _Strict, Limit, _CONDITION_DOC, _CheckBase, Envelope, StepCheck, DisturbanceCheck,
    BoundsCheck, LatencyCheck, SPECS, Spec, schema, _REF, _REF_RE, _COND_RE, _OPS, Ref, Condition, _first_true,
    Check, _parse_ref, _limits_of, parse_checks, _located, _near, validate_signals)
from .metrics import (
    tick_of, step_metrics, disturbance_metrics, bounds_metrics)
from .evaluation import (
    Outcome, _undefined, _u, fmt, evaluate, evaluate_one, logged_dt, event_ticks, _windows, _groups, _put,
    _note_empty, _eval_step, _eval_disturbance, _eval_bounds, _eval_latency)
from .marks import (
    Marks, metric_unit, check_marks)
from .reporting import (
    _num, outcome_json, _member_json, Z95, WORST_LISTED, wilson_interval, distribution, rerun_command,
    summary_json, table_rows, format_table)
from .running import (
    FileReport, run_checks, stopped_outcome, check)

__all__ = [
    "EDGE_TOL", "METRICS", "KINDS", "Limit", "Envelope", "StepCheck", "DisturbanceCheck", "BoundsCheck",
    "LatencyCheck", "SPECS", "Spec", "schema", "Ref", "Condition", "Check", "parse_checks", "validate_signals",
    "tick_of", "step_metrics", "disturbance_metrics", "bounds_metrics", "Outcome", "fmt", "evaluate",
    "evaluate_one", "logged_dt", "event_ticks", "Marks", "metric_unit", "check_marks", "outcome_json", "Z95",
    "WORST_LISTED", "wilson_interval", "distribution", "rerun_command", "summary_json", "table_rows",
    "format_table", "FileReport", "run_checks", "stopped_outcome", "check"]
