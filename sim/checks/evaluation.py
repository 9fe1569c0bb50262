"""Evaluating parsed checks on a run: per-member metrics and pass flags (:class:`Outcome`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .metrics import bounds_metrics, disturbance_metrics, step_metrics, tick_of
from .spec import (METRICS, BoundsCheck, Check, Condition, DisturbanceCheck, LatencyCheck, StepCheck, _first_true,
                   _parse_ref)


# ---------------------------------------------------------------------- evaluation
@dataclass
class Outcome:
    """One check evaluated on a run: per-member metrics and pass flags."""
    check: Check
    metrics: dict                  # metric -> (members,) float array
    passed: np.ndarray             # (members,) bool
    members: list                  # the ensemble member index of each row
    notes: list = field(default_factory=list)     # (members,) text explaining an undefined window, or ""

    def failures(self, row: int) -> list[str]:
        """Text of each limit member ``row`` misses: 'overshoot = 12.3 % > max 10'."""
        out = []
        if self.passed[row]:            # a passing row (also one a latency check's `when` leaves unjudged)
            return out
        for metric, lim in self.check.limits.items():
            v = float(self.metrics[metric][row])
            unit = METRICS[self.check.kind][metric]
            if math.isnan(v):
                out.append(f"{metric} undefined ({self.notes[row] or _undefined(metric)})")
            elif "max" in lim and v > lim["max"]:
                out.append(f"{metric} = {fmt(v)}{_u(unit)} > max {fmt(lim['max'])}")
            elif "min" in lim and v < lim["min"]:
                out.append(f"{metric} = {fmt(v)}{_u(unit)} < min {fmt(lim['min'])}")
        return out

    @property
    def pass_rate(self) -> float:
        return float(self.passed.mean()) if len(self.passed) else 0.0

    @property
    def ok(self) -> bool:
        return self.pass_rate >= self.check.spec.pass_rate - 1e-12

    def margins(self) -> np.ndarray:
        """Per row, the smallest limit margin relative to the limit (negative: failing; -inf: a limited metric is
        undefined; +inf: no limits, or a row a latency check's `when` leaves unjudged: it passes with no metric)."""
        margin = np.full(len(self.passed), np.inf)
        unjudged = np.asarray(self.passed, bool)
        for metric, lim in self.check.limits.items():
            v = self.metrics[metric]
            for side, sign in (("max", 1.0), ("min", -1.0)):
                if side in lim:
                    scale = max(abs(lim[side]), 1e-12)
                    mg = sign * (lim[side] - v) / scale
                    margin = np.minimum(margin, np.where(np.isnan(v), np.where(unjudged, np.inf, -np.inf), mg))
        return margin

    def worst(self) -> int:
        """The row closest to failing (or failing worst): the smallest limit margin, relative to the limit."""
        return self.worst_rows(1)[0]

    def worst_rows(self, k: int) -> list[int]:
        """The ``k`` rows closest to failing (or failing worst), worst first; ties in row order."""
        margin = self.margins()
        if not np.isfinite(margin).any() and not (margin == -np.inf).any():
            return list(range(min(k, len(margin))))
        return [int(i) for i in np.argsort(margin, kind="stable")[:k]]


def _undefined(metric: str) -> str:
    return {"rise_time": "the level is never reached", "settling_time": "never settles in the window",
            "recovery_time": "never recovers in the window", "latency": "the trigger or the response never holds",
            "latency_ticks": "the trigger or the response never holds"}.get(metric, "empty window")


def _u(unit: str) -> str:
    return "" if not unit or unit == "ticks" else (" %" if unit == "%" else f" {unit}")


def fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.6g}"


def evaluate(checks: list[Check], result) -> list[Outcome]:
    """Evaluate every check on a :class:`sim.results.RunResult` (single run or ensemble)."""
    return [evaluate_one(c, result) for c in checks]


def evaluate_one(check: Check, result) -> Outcome:
    n = result.n_members
    members = result.info.get("members") or list(range(n))
    dt = logged_dt(result)
    K = len(result.t)
    base = event_ticks(check, result)
    notes = [""] * n
    for r in np.flatnonzero(base < 0):
        notes[r] = f"'{check.spec.after}' never holds"
    fn = {"step": _eval_step, "disturbance": _eval_disturbance, "bounds": _eval_bounds,
          "latency": _eval_latency}[check.kind]
    metrics = {m: np.full(n, np.nan) for m in METRICS[check.kind]}
    unjudged = fn(check.spec, result, base, dt, K, metrics, notes)
    passed = np.ones(n, dtype=bool)
    for metric, lim in check.limits.items():
        v = metrics[metric]
        ok = ~np.isnan(v)
        if "max" in lim:
            ok &= v <= lim["max"]
        if "min" in lim:
            ok &= v >= lim["min"]
        passed &= ok
    if unjudged is not None:            # a latency check's `when` does not hold for these: they pass unjudged
        passed |= unjudged
    return Outcome(check, metrics, passed, list(members), notes)


def logged_dt(result) -> float:
    """The step between the result's samples, s: a decimated result (log_every) holds every log_every-th tick."""
    return float(result.info.get("log_dt") or result.info.get("dt")
                 or (result.t[1] - result.t[0] if len(result.t) > 1 else 1.0))


def event_ticks(check: Check, result) -> np.ndarray:
    """Per member, the tick every time of the check is measured from: 0, or with ``after:`` the first tick its
    condition holds (-1 where it never does)."""
    if not check.spec.after:
        return np.zeros(result.n_members, dtype=int)
    return _first_true(check.after.holds(result))


def _windows(base, lo_s, hi_s, dt, K):
    """Per-member [lo, hi) tick windows from times relative to each member's base tick (-1: no event)."""
    lo = base + tick_of(lo_s, dt)
    hi = np.full_like(base, K) if hi_s is None else np.minimum(base + tick_of(hi_s, dt), K)
    valid = (base >= 0) & (lo < hi) & (lo < K)
    return lo, hi, valid


def _groups(lo, hi, valid):
    """Members sharing a window, as (rows, lo, hi): one group when the windows are common (the usual case)."""
    rows = np.flatnonzero(valid)
    if not len(rows):
        return
    keys = np.stack([lo[rows], hi[rows]], axis=1)
    if (keys == keys[0]).all():
        yield (slice(None) if len(rows) == len(lo) else rows), int(keys[0, 0]), int(keys[0, 1])
        return
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    for g, (a, b) in enumerate(uniq):
        yield rows[inv.ravel() == g], int(a), int(b)


def _put(metrics, rows, values: dict):
    for k, v in values.items():
        metrics[k][rows] = v


def _note_empty(notes, valid, text):
    for r in np.flatnonzero(~valid):
        notes[r] = notes[r] or text


def _eval_step(s: StepCheck, result, base, dt, K, metrics, notes):
    env = s.envelope
    step_time = env.StepTime if env else s.step_time
    initial = env.InitialValue if env else s.initial
    final = env.FinalValue if env else s.final
    rise = (0.0, env.PercentRise / 100.0) if env else (s.rise[0] / 100.0, s.rise[1] / 100.0)
    settling = (env.PercentSettling if env else s.settling) / 100.0
    band = None if env else s.settling_band
    lo, hi, valid = _windows(base, step_time, s.stop, dt, K)
    _note_empty(notes, valid, "the window is empty")
    Yall = _parse_ref(s.signal).series(result)
    t = result.t
    for rows, a, b in _groups(lo, hi, valid):
        Y = Yall[rows, a:b]
        y0 = Yall[rows, a - 1] if a > 0 else Yall[rows, a]
        init = np.full(len(Y), initial, float) if initial is not None else np.array(y0, float)
        fin = np.full(len(Y), final, float) if final is not None else Y[:, -1].astype(float)
        _put(metrics, rows, step_metrics(Y, t[a:b] - t[a], init, fin, rise, settling, band, final))


def _eval_disturbance(s: DisturbanceCheck, result, base, dt, K, metrics, notes):
    lo, hi, valid = _windows(base, s.start, s.until, dt, K)
    _note_empty(notes, valid, "the window is empty")
    Yall = _parse_ref(s.signal).series(result)
    t = result.t
    origin_s = s.stop if s.recovery_from == "stop" else s.start
    for rows, a, b in _groups(lo, hi, valid):
        Y = Yall[rows, a:b]
        if s.baseline is not None:
            bl = np.full(len(Y), s.baseline, float)
        else:
            bl = np.array(Yall[rows, a - 1] if a > 0 else Yall[rows, a], float)
        k_origin = tick_of(origin_s, dt) - tick_of(s.start, dt)
        _put(metrics, rows, disturbance_metrics(Y, t[a:b] - t[a], bl, k_origin, dt, s.band, s.band_percent))


def _eval_bounds(s: BoundsCheck, result, base, dt, K, metrics, notes):
    lo, hi, valid = _windows(base, s.start, s.stop, dt, K)
    _note_empty(notes, valid, "the window is empty")
    Yall = _parse_ref(s.signal).series(result)
    during = Condition.parse(s.during).holds(result) if s.during else None
    for rows, a, b in _groups(lo, hi, valid):
        mask = during[rows, a:b] if during is not None else None
        _put(metrics, rows, bounds_metrics(Yall[rows, a:b], mask))
    if during is not None:
        for r in np.flatnonzero(np.isnan(metrics["min"])):
            notes[r] = notes[r] or f"'{s.during}' never holds in the window"


def _eval_latency(s: LatencyCheck, result, base, dt, K, metrics, notes):
    lo, hi, valid = _windows(base, s.start, s.stop, dt, K)
    _note_empty(notes, valid, "the window is empty")
    trig = Condition.parse(s.trigger).holds(result)
    resp = Condition.parse(s.response).holds(result)
    when = Condition.parse(s.when).holds(result) if s.when else None
    unjudged = np.zeros(len(lo), dtype=bool)
    for rows, a, b in _groups(lo, hi, valid):
        kt, kr = _first_true(trig[rows, a:b]), _first_true(resp[rows, a:b])
        ticks = np.where((kt >= 0) & (kr >= 0), (kr - kt).astype(float), np.nan)
        idx = np.atleast_1d(np.arange(len(lo))[rows])
        if when is not None:            # judged only where `when` holds on the trigger's first tick
            kt1 = np.atleast_1d(kt)
            at = np.where(kt1 >= 0, a + kt1, 0)
            off = (kt1 >= 0) & ~when[idx, at]
            unjudged[idx[off]] = True
            ticks = np.where(off, np.nan, ticks)
        _put(metrics, rows, {"latency_ticks": ticks, "latency": ticks * dt})
        for r, a_, b_ in zip(idx, np.atleast_1d(kt), np.atleast_1d(kr)):
            if unjudged[r]:
                notes[r] = f"not judged: '{s.when}' does not hold when '{s.trigger}' first does"
            elif a_ < 0:
                notes[r] = f"'{s.trigger}' never holds"
            elif b_ < 0:
                notes[r] = f"'{s.response}' never holds"
    return unjudged
