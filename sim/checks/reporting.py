"""Checks for people and machines: JSON summaries, pass rates with their Wilson intervals, tables, rerun
commands."""

from __future__ import annotations

import math
import shlex
from typing import Optional

import numpy as np

from .evaluation import Outcome, _u, fmt
from .marks import metric_unit
from .spec import METRICS


# ---------------------------------------------------------------------- reports
def _num(v):
    v = float(v)
    return None if math.isnan(v) else (v if math.isfinite(v) else (str(v)))


def outcome_json(o: Outcome, rerun=None) -> dict:
    """The ``--json`` form of one check: single run values, or for an ensemble the per-metric distribution
    (min, p05, median, p95, max; over the members where the metric is defined), the pass rate and the worst member
    (``rerun(member)`` gives the command that reruns it alone)."""
    c = o.check
    out = {"name": c.name, "kind": c.kind, "signal": c.signal, "passed": bool(o.ok)}
    if len(o.passed) == 1:
        out["metrics"] = {m: _num(v[0]) for m, v in o.metrics.items()}
        out["limits"] = c.limits
        return out
    out["metrics"] = {m: distribution(v) for m, v in o.metrics.items()}
    out["limits"] = c.limits
    out["pass_rate"] = o.pass_rate
    out["required_pass_rate"] = c.spec.pass_rate
    out["pass_rate_ci95"] = list(wilson_interval(int(o.passed.sum()), len(o.passed)))
    out["members"] = len(o.passed)
    out["failed_members"] = int((~o.passed).sum())
    worst = [_member_json(o, w, rerun) for w in o.worst_rows(WORST_LISTED)]
    out["worst_member"] = worst[0]
    out["worst_members"] = worst
    return out


def _member_json(o: Outcome, row: int, rerun=None) -> dict:
    member = int(o.members[row])
    return {"member": member, "passed": bool(o.passed[row]),
            "metrics": {m: _num(v[row]) for m, v in o.metrics.items()},
            "failures": o.failures(row) or ([o.notes[row]] if o.notes[row] else []),
            "command": rerun(member) if rerun else None}


#: the normal quantile of a two-sided 95 % interval
Z95 = 1.959963984540054
#: worst members listed per check in summary.json and on the terminal
WORST_LISTED = 5


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion: ``k`` successes in ``n`` trials, ``z`` the normal quantile
    (default: 95 %, two-sided). Returns (low, high) in [0, 1]; (0, 1) for ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # at k = 0 (k = n) the bound is 0 (1) exactly; the formula leaves a rounding residue there
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def distribution(v: np.ndarray) -> dict:
    v = np.asarray(v, float)
    v = v[~np.isnan(v)]
    if not len(v):
        return {"min": None, "p05": None, "median": None, "p95": None, "max": None}
    q = np.percentile(v, [5, 50, 95])
    return {"min": _num(v.min()), "p05": _num(q[0]), "median": _num(q[1]), "p95": _num(q[2]), "max": _num(v.max())}


def rerun_command(path, ensemble: int, seed: int, overrides=(), command: str = "check", duration=None):
    """``rerun(member)`` -> the exact command that reruns one member of this ensemble alone (``duration``: a
    duration given on the command line, s, repeated in the command)."""
    def rerun(member: int) -> str:
        args = ["graspsim", command, str(path), "--ensemble", str(ensemble), "--seed", str(seed),
                "--member", str(member)]
        if duration is not None:
            args += ["--duration", repr(float(duration))]
        for o in overrides or ():
            args += ["--set", o]
        return shlex.join(args)
    return rerun


def summary_json(outcomes: list[Outcome], rerun=None) -> dict:
    """What ``graspsim run`` records in summary.json: every check and whether all passed."""
    return {"passed": all(o.ok for o in outcomes), "checks": [outcome_json(o, rerun) for o in outcomes]}


def table_rows(outcomes: list[Outcome], units: Optional[dict] = None) -> list[list[str]]:
    """Rows (check, metric, value, limit, pass) for a printed table; an ensemble shows median [p05, p95] and the
    pass rate. ``units`` (signal name -> unit, e.g. :func:`sim.results.signal_units`): the unit of a value-like
    metric is its signal's (:func:`metric_unit`)."""
    rows = []
    for o in outcomes:
        c = o.check
        ens = len(o.passed) > 1
        metrics = list(c.limits) or list(METRICS[c.kind])
        for j, metric in enumerate(metrics):
            unit = metric_unit(c, metric, units)
            v = o.metrics[metric]
            if ens:
                d = distribution(v)
                value = f"{fmt(d['median'])} [{fmt(d['p05'])}, {fmt(d['p95'])}]" if d["median"] is not None else "-"
            else:
                value = fmt(float(v[0]))
            value += _u(unit) if value != "-" else ""
            lim = c.limits.get(metric, {})
            limit = " and ".join(s for s in ((f">= {fmt(lim['min'])}" if "min" in lim else ""),
                                            (f"<= {fmt(lim['max'])}" if "max" in lim else "")) if s) or "-"
            if metric in c.limits:
                ok = ~np.isnan(v)
                if "max" in lim:
                    ok &= v <= lim["max"]
                if "min" in lim:
                    ok &= v >= lim["min"]
                ok |= np.isnan(v) & np.asarray(o.passed, bool)      # not judged (a latency check's `when`)
                if not ens and np.isnan(v[0]) and o.passed[0]:
                    verdict = "not judged"
                else:
                    verdict = f"{ok.mean() * 100:.1f} %" if ens else ("pass" if ok[0] else "FAIL")
            else:
                verdict = ""
            rows.append([c.name if j == 0 else "", metric, value, limit, verdict])
        if ens:                      # the check's own verdict over the members, with its 95 % interval
            k, n = int(o.passed.sum()), len(o.passed)
            lo, hi = wilson_interval(k, n)
            rows.append(["", "pass rate", f"{k:,} of {n:,} ({100 * o.pass_rate:.1f} %)",
                         f">= {100 * c.spec.pass_rate:.4g} %",
                         f"{'pass' if o.ok else 'FAIL'}, 95 % interval {100 * lo:.1f}-{100 * hi:.1f} %"])
    return rows


def format_table(rows: list[list[str]], header=("check", "metric", "value", "limit", "pass")) -> str:
    allrows = [list(header)] + rows
    widths = [max(len(r[i]) for r in allrows) for i in range(len(header))]
    return "\n".join("  " + "  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip() for r in allrows)
