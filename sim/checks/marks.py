"""What a plot of a check's signal draws for it: the window, limit lines, bands and event times."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .evaluation import _windows, event_ticks, logged_dt
from .metrics import tick_of
from .spec import METRICS, Check, Condition, _first_true, _parse_ref


# ---------------------------------------------------------------------- drawing a check on its signal
@dataclass
class Marks:
    """What a plot of a check's signal draws for it, in the signal's own coordinates (times in s from the run's
    start): the ``window`` of ticks measured (first and last tick's time, None when empty), horizontal ``lines``
    (value, label: a bound, an overshoot limit, a baseline), vertical ``times`` (time, label: a settling-time limit,
    an event) and a ``band`` (low, high, label: the settling or recovery band, drawn over the window)."""
    check: str
    kind: str
    signal: str
    window: Optional[tuple] = None
    lines: list = field(default_factory=list)
    times: list = field(default_factory=list)
    band: Optional[tuple] = None


def metric_unit(check: Check, metric: str, units: Optional[dict] = None) -> str:
    """The unit of a check's metric: ``METRICS``' own (s, %, ticks), or for a value-like metric (a bound's min and
    max, a peak, a deviation) the unit of the check's signal in ``units`` (signal name -> unit); ``iae`` is that
    unit times s."""
    unit = METRICS[check.kind][metric]
    if check.kind == "latency" or not units:
        return unit
    sig = units.get(_parse_ref(check.signal).name, "")
    if not sig:
        return unit
    if unit == "":
        return sig
    return f"{sig}·s" if metric == "iae" else unit


def check_marks(check: Check, result, row: Optional[int] = None) -> Marks:
    """The window and limits of ``check`` on ``result``, for member ``row`` (None: the only member of a single
    run, or for an ensemble its mean over the members, the window from the earliest event). Values the check
    takes from the run (a step's initial and final value, a disturbance's baseline) are read from that series as
    the evaluation reads them; nothing here evaluates the check (see :func:`evaluate`)."""
    s, t = check.spec, np.asarray(result.t, float)
    ref = Condition.parse(s.response).ref if check.kind == "latency" else _parse_ref(s.signal)
    marks = Marks(check.name, check.kind, str(ref))
    K = len(t)
    if K == 0:
        return marks
    dt = logged_dt(result)
    Y = ref.series(result)
    base = event_ticks(check, result)
    if row is None:
        y = Y.mean(axis=0) if len(Y) > 1 else Y[0]
        b = int(base[base >= 0].min()) if (base >= 0).any() else -1
    else:
        y, b = Y[row], int(base[row])
    if b < 0:
        return marks
    if s.after:
        marks.times.append((float(t[b]), f"after: {s.after}"))
    env = getattr(s, "envelope", None)
    lo_s = {"step": env.StepTime if env else getattr(s, "step_time", 0.0), "disturbance": getattr(s, "start", 0.0)}
    lo_s = lo_s.get(check.kind, getattr(s, "start", 0.0))
    hi_s = s.until if check.kind == "disturbance" else s.stop
    lo, hi, valid = _windows(np.array([b]), lo_s, hi_s, dt, K)
    lo, hi = int(lo[0]), int(hi[0])
    if not valid[0]:
        return marks
    marks.window = (float(t[lo]), float(t[hi - 1]))
    lim = check.limits
    if check.kind == "bounds":
        marks.lines += [(lim[m][m], m) for m in ("min", "max") if m in lim]
    elif check.kind == "step":
        initial = env.InitialValue if env else s.initial
        final = env.FinalValue if env else s.final
        y0 = float(initial) if initial is not None else float(y[lo - 1] if lo > 0 else y[lo])
        fin = float(final) if final is not None else float(y[hi - 1])
        D = fin - y0
        half = s.settling_band if not env and s.settling_band is not None else \
            abs(D) * (env.PercentSettling if env else s.settling) / 100.0
        marks.band = (fin - half, fin + half, "settling band")
        sign = 1.0 if D >= 0 else -1.0
        if "overshoot" in lim and "max" in lim["overshoot"]:
            marks.lines.append((fin + sign * abs(D) * lim["overshoot"]["max"] / 100.0, "overshoot max"))
        if "undershoot" in lim and "max" in lim["undershoot"]:
            marks.lines.append((y0 - sign * abs(D) * lim["undershoot"]["max"] / 100.0, "undershoot max"))
        if "settling_time" in lim and "max" in lim["settling_time"]:
            marks.times.append((float(t[lo]) + lim["settling_time"]["max"], "settling_time max"))
    elif check.kind == "disturbance":
        bl = float(s.baseline) if s.baseline is not None else float(y[lo - 1] if lo > 0 else y[lo])
        marks.lines.append((bl, "baseline"))
        if "max_deviation" in lim and "max" in lim["max_deviation"]:
            m = lim["max_deviation"]["max"]
            marks.lines += [(bl + m, "max_deviation max"), (bl - m, "max_deviation max")]
        dev = float(np.nanmax(np.abs(y[lo:hi] - bl)))
        pct = s.band_percent if s.band is not None or s.band_percent is not None else 2.0
        half = max(s.band or 0.0, (pct or 0.0) / 100.0 * dev)
        marks.band = (bl - half, bl + half, "recovery band")
        origin = b + tick_of(s.stop if s.recovery_from == "stop" else s.start, dt)
        if origin < K:
            marks.times.append((float(t[origin]), f"disturbance {'stops' if s.recovery_from == 'stop' else 'starts'}"))
            if "recovery_time" in lim and "max" in lim["recovery_time"]:
                marks.times.append((float(t[origin]) + lim["recovery_time"]["max"], "recovery_time max"))
    else:
        trig = Condition.parse(s.trigger).holds(result)
        trig = trig.any(axis=0) if row is None else trig[row]
        k = _first_true(trig[None, lo:hi])[0]
        if k >= 0:
            marks.times.append((float(t[lo + k]), f"trigger: {s.trigger}"))
            if "latency" in lim and "max" in lim["latency"]:
                marks.times.append((float(t[lo + k]) + lim["latency"]["max"], "latency max"))
    return marks
