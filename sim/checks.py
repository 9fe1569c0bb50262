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
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import dataclass, field
from typing import Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import UserError, did_you_mean

#: a time T falls on the first tick k with k*dt >= T - EDGE_TOL*dt (the Step block's rule)
EDGE_TOL = 1e-6

#: metric -> unit, per kind, in display order
METRICS = {
    "step": {"rise_time": "s", "settling_time": "s", "overshoot": "%", "undershoot": "%", "peak": "",
             "peak_time": "s", "steady_state_error": ""},
    "disturbance": {"max_deviation": "", "recovery_time": "s", "final_offset": "", "iae": "s"},
    "bounds": {"min": "", "max": ""},
    "latency": {"latency": "s", "latency_ticks": "ticks"},
}
KINDS = tuple(METRICS)


# ---------------------------------------------------------------------- the file format
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Limit(_Strict):
    """Limits on one metric; inclusive; give one or both."""
    min: Optional[float] = Field(None, description="the metric must be >= this")
    max: Optional[float] = Field(None, description="the metric must be <= this")

    @model_validator(mode="after")
    def _one_at_least(self):
        if any(v is not None and math.isnan(v) for v in (self.min, self.max)):
            raise ValueError("a limit must be a number, got NaN")
        if self.min is None and self.max is None:
            raise ValueError("a limit needs min or max, e.g. {max: 1.5}")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min {self.min} is above max {self.max}")
        return self


_CONDITION_DOC = "a condition on a logged signal: 'hand.fn1 > 0', 'phase.phase1 == 3', 'finger1.contact', 'not x.y'"


class _CheckBase(_Strict):
    name: str = Field(min_length=1, description="the check's name (unique in the file)")
    after: Optional[str] = Field(None, description="the check's times are measured from the first tick this "
                                                   "condition holds (" + _CONDITION_DOC + ")")
    pass_rate: float = Field(1.0, gt=0, le=1, description="ensembles: the least fraction of members that must pass")


class Envelope(BaseModel):
    """Simulink's StepResponseEnvelope fields (Check Step Response Characteristics block)."""
    model_config = ConfigDict(extra="forbid", strict=True)
    StepTime: float = Field(0.0, ge=0, description="s")
    InitialValue: Optional[float] = Field(None, description="default: the value on the tick before the step")
    FinalValue: Optional[float] = Field(None, description="default: the last value of the run")
    RiseTime: Optional[float] = Field(None, gt=0, description="s after the step by which PercentRise is reached")
    PercentRise: float = Field(80.0, gt=0, le=100, description="% of the step")
    SettlingTime: Optional[float] = Field(None, gt=0, description="s after the step from which the signal stays "
                                                                  "within PercentSettling")
    PercentSettling: float = Field(1.0, gt=0, lt=100, description="% of the step")
    PercentOvershoot: Optional[float] = Field(None, ge=0, description="% of the step")
    PercentUndershoot: Optional[float] = Field(None, ge=0, description="% of the step")


class StepCheck(_CheckBase):
    """A step response: rise, settling, overshoot, undershoot, peak, steady-state error."""
    kind: Literal["step"]
    signal: str = Field(description="logged signal, 'block.port' (or 'block.port[i]' for a vector)")
    step_time: float = Field(0.0, ge=0, description="s (from `after`'s event if given)")
    initial: Optional[float] = Field(None, description="value before the step (default: the value on the tick "
                                                       "before it; the first sample for a step at 0)")
    final: Optional[float] = Field(None, description="target value (default: the last value in the window)")
    stop: Optional[float] = Field(None, gt=0, description="end of the window, s (default: the end of the run)")
    rise: list[float] = Field([10.0, 90.0], min_length=2, max_length=2,
                              description="rise time levels [low, high], % of the step")
    settling: float = Field(2.0, gt=0, lt=100, description="settling band, % of the step")
    settling_band: Optional[float] = Field(None, gt=0, description="settling band in signal units (instead of %)")
    envelope: Optional[Envelope] = None
    rise_time: Optional[Limit] = None
    settling_time: Optional[Limit] = None
    overshoot: Optional[Limit] = None
    undershoot: Optional[Limit] = None
    peak: Optional[Limit] = None
    peak_time: Optional[Limit] = None
    steady_state_error: Optional[Limit] = None

    @model_validator(mode="after")
    def _consistent(self):
        lo, hi = self.rise
        if not 0 <= lo < hi <= 100:
            raise ValueError(f"rise must be two percents 0 <= low < high <= 100, got {list(self.rise)}")
        if self.envelope is not None:
            given = [k for k in ("step_time", "initial", "final", "rise", "settling", "settling_band", "rise_time",
                                 "settling_time", "overshoot", "undershoot") if k in self.model_fields_set]
            if given:
                raise ValueError(f"give either envelope or {given[0]}, not both (the envelope sets it)")
        if self.steady_state_error is not None and self.final is None:
            raise ValueError("steady_state_error needs final (the target value)")
        return self


class DisturbanceCheck(_CheckBase):
    """Rejection of a disturbance acting from `start` to `stop`."""
    kind: Literal["disturbance"]
    signal: str = Field(description="logged signal")
    start: float = Field(ge=0, description="s: the disturbance begins")
    stop: float = Field(ge=0, description="s: the disturbance ends")
    until: Optional[float] = Field(None, gt=0, description="end of the window, s (default: the end of the run)")
    baseline: Optional[float] = Field(None, description="reference value (default: the value on the tick "
                                                        "before start)")
    band: Optional[float] = Field(None, ge=0, description="recovery band, signal units")
    band_percent: Optional[float] = Field(None, gt=0, description="recovery band, % of max_deviation (with band: "
                                                                  "the larger of the two; neither: 2 %)")
    recovery_from: Literal["start", "stop"] = Field("stop", description="origin of recovery_time")
    max_deviation: Optional[Limit] = None
    recovery_time: Optional[Limit] = None
    final_offset: Optional[Limit] = None
    iae: Optional[Limit] = None

    @model_validator(mode="after")
    def _ordered(self):
        if self.stop < self.start:
            raise ValueError(f"stop ({self.stop} s) is before start ({self.start} s)")
        if self.until is not None and self.until <= self.start:
            raise ValueError(f"until ({self.until} s) must be after start ({self.start} s)")
        return self


class BoundsCheck(_CheckBase):
    """The signal stays within [min, max] in a window."""
    kind: Literal["bounds"]
    signal: str = Field(description="logged signal")
    start: float = Field(0.0, ge=0, description="start of the window, s")
    stop: Optional[float] = Field(None, gt=0, description="end of the window, s (default: the end of the run)")
    during: Optional[str] = Field(None, description="keep only the ticks where this holds (" + _CONDITION_DOC + ")")
    min: Optional[float] = Field(None, description="the signal must stay >= this")
    max: Optional[float] = Field(None, description="the signal must stay <= this")

    @model_validator(mode="after")
    def _limits(self):
        if any(v is not None and math.isnan(v) for v in (self.min, self.max)):
            raise ValueError("min and max must be numbers, got NaN")
        if self.min is None and self.max is None:
            raise ValueError("bounds needs min or max")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min {self.min} is above max {self.max}")
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(f"stop ({self.stop} s) must be after start ({self.start} s)")
        return self


class LatencyCheck(_CheckBase):
    """Ticks and seconds from the first tick a trigger holds to the first tick a response holds."""
    kind: Literal["latency"]
    trigger: str = Field(description=_CONDITION_DOC)
    response: str = Field(description=_CONDITION_DOC)
    start: float = Field(0.0, ge=0, description="start of the window searched, s")
    stop: Optional[float] = Field(None, gt=0, description="end of the window searched, s")
    latency: Optional[Limit] = None
    latency_ticks: Optional[Limit] = None


SPECS = {"step": StepCheck, "disturbance": DisturbanceCheck, "bounds": BoundsCheck, "latency": LatencyCheck}
Spec = Union[StepCheck, DisturbanceCheck, BoundsCheck, LatencyCheck]


def schema() -> dict:
    """JSON Schema of the ``checks:`` list (one variant per kind, chosen by ``kind``), with its ``$defs``."""
    from typing import Annotated
    from pydantic import TypeAdapter
    from .loader.fileformat import _REFERENCE
    s = TypeAdapter(list[Annotated[Spec, Field(discriminator="kind")]]).json_schema()
    for model in s["$defs"].values():        # any value may be a $name / ${expression}, resolved at load time
        for key, prop in model.get("properties", {}).items():
            if key != "kind":
                desc = prop.pop("description", None)
                model["properties"][key] = {"anyOf": [prop, _REFERENCE]} | ({"description": desc} if desc else {})
    return s


# ---------------------------------------------------------------------- signals and conditions
_REF = r"([A-Za-z_][\w.]*\w)(?:\[(\d+)\])?"
_REF_RE = re.compile(rf"^\s*{_REF}\s*$")
_COND_RE = re.compile(rf"^\s*(not\s+)?{_REF}\s*(?:(>=|<=|==|!=|>|<)\s*(\S+))?\s*$")
_OPS = {">": np.greater, ">=": np.greater_equal, "<": np.less, "<=": np.less_equal, "==": np.equal,
        "!=": np.not_equal}


@dataclass(frozen=True)
class Ref:
    """A logged signal, or one component of a vector signal (``hand.obj[1]``)."""
    name: str
    index: Optional[int] = None

    def __str__(self):
        return self.name if self.index is None else f"{self.name}[{self.index}]"

    def series(self, result) -> np.ndarray:
        """(members, ticks) float array."""
        a = np.asarray(result.signals[self.name])
        if result.n_members == 1:
            a = a[None]
        if self.index is not None:
            a = a[:, self.index, :]
        return a if a.dtype == np.float64 else a.astype(np.float64)


@dataclass(frozen=True)
class Condition:
    """``signal [op number]``, optionally negated with ``not``; a bare signal means ``!= 0``."""
    ref: Ref
    op: str = "!="
    value: float = 0.0
    negate: bool = False
    text: str = ""

    @classmethod
    def parse(cls, text: str) -> "Condition":
        m = _COND_RE.match(text) if isinstance(text, str) else None
        if not m:
            raise UserError(f"expected a condition like 'hand.fn1 > 0' or 'finger1.contact', got {text!r}")
        neg, name, index, op, raw = m.groups()
        value = 0.0
        if op is not None:
            low = raw.lower()
            if low in ("true", "false"):
                value = 1.0 if low == "true" else 0.0
            else:
                try:
                    value = float(raw)
                except ValueError:
                    raise UserError(f"in condition {text!r}: {raw!r} is not a number") from None
        return cls(Ref(name, None if index is None else int(index)), op or "!=", value, bool(neg), text.strip())

    def holds(self, result) -> np.ndarray:
        """(members, ticks) bool."""
        c = _OPS[self.op](self.ref.series(result), self.value)
        return ~c if self.negate else c


def _first_true(c: np.ndarray) -> np.ndarray:
    """Index of the first True per row, -1 where none."""
    i = c.argmax(axis=1)
    return np.where(c[np.arange(len(c)), i], i, -1)


# ---------------------------------------------------------------------- a parsed check
@dataclass
class Check:
    """One entry of ``checks:``: its spec, where it was written, the signals it reads and its limits."""
    spec: Spec
    where: str = ""
    limits: dict = field(default_factory=dict)          # metric -> {"min": x, "max": y}

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def kind(self) -> str:
        return self.spec.kind

    @property
    def after(self) -> Optional[Condition]:
        return Condition.parse(self.spec.after) if self.spec.after else None

    @property
    def signal(self) -> str:
        """The signal the check is about (a latency check: its response's signal)."""
        if self.kind == "latency":
            return str(Condition.parse(self.spec.response).ref)
        return self.spec.signal

    def refs(self) -> list[tuple[str, Ref]]:
        """(key, signal) pairs this check reads, for validation against the log."""
        s = self.spec
        out = [("after", Condition.parse(s.after).ref)] if s.after else []
        if self.kind == "latency":
            out += [("trigger", Condition.parse(s.trigger).ref), ("response", Condition.parse(s.response).ref)]
        else:
            out.append(("signal", _parse_ref(s.signal)))
        if self.kind == "bounds" and s.during:
            out.append(("during", Condition.parse(s.during).ref))
        return out


def _parse_ref(text: str) -> Ref:
    m = _REF_RE.match(text)
    if not m:
        raise UserError(f"expected a signal 'block.port' or 'block.port[i]', got {text!r}")
    return Ref(m.group(1), None if m.group(2) is None else int(m.group(2)))


def _limits_of(spec: Spec) -> dict:
    if spec.kind == "bounds":
        out = {}
        if spec.min is not None:
            out["min"] = {"min": spec.min}
        if spec.max is not None:
            out["max"] = {"max": spec.max}
        return out
    if spec.kind == "step" and spec.envelope is not None:
        e = spec.envelope
        pairs = (("rise_time", e.RiseTime), ("settling_time", e.SettlingTime), ("overshoot", e.PercentOvershoot),
                 ("undershoot", e.PercentUndershoot))
        return {m: {"max": v} for m, v in pairs if v is not None}
    out = {}
    for metric in METRICS[spec.kind]:
        lim = getattr(spec, metric, None)
        if lim is not None:
            out[metric] = {k: v for k, v in (("min", lim.min), ("max", lim.max)) if v is not None}
    return out


def parse_checks(raw, where, keypath: tuple = ("checks",)) -> list[Check]:
    """The ``checks:`` section (a list of mappings) -> checks; ``where(keypath)`` locates an error.

    Raises a :class:`UserError` naming file:line:col and the key path of the first mistake.
    """
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise UserError("checks must be a list, each entry {name: ..., kind: step|disturbance|bounds|latency, ...}",
                        where(keypath))
    checks, seen = [], {}
    for i, entry in enumerate(raw):
        kp = keypath + (i,)
        if not isinstance(entry, dict):
            raise UserError(f"a check is a mapping {{name: ..., kind: {'|'.join(KINDS)}, ...}}, got {entry!r}",
                            where(kp))
        kind = entry.get("kind")
        if kind is None:
            raise UserError(f"missing required key 'kind' (one of: {', '.join(KINDS)})", where(kp))
        if not isinstance(kind, str) or kind not in SPECS:
            raise UserError(f"unknown check kind {kind!r}{_near(kind, KINDS)} (kinds: {', '.join(KINDS)})",
                            where(kp + ("kind",)))
        model = SPECS[kind]
        try:
            spec = model.model_validate(entry)
        except ValidationError as e:
            raise _located(e, kind, where, kp) from None
        check = Check(spec, where(kp), _limits_of(spec))
        for key, text in (("after", spec.after), ("trigger", getattr(spec, "trigger", None)),
                          ("response", getattr(spec, "response", None)), ("during", getattr(spec, "during", None)),
                          ("signal", getattr(spec, "signal", None))):
            if text is not None:
                try:
                    _parse_ref(text) if key == "signal" else Condition.parse(text)
                except UserError as e:
                    raise e.at(where(kp + (key,))) from None
        if spec.name in seen:
            raise UserError(f"check name {spec.name!r} is used twice (first at {seen[spec.name]})",
                            where(kp + ("name",)))
        seen[spec.name] = check.where
        checks.append(check)
    return checks


def _located(e: ValidationError, kind: str, where, kp: tuple) -> UserError:
    model = SPECS[kind]
    err = next((x for x in e.errors() if x["type"] == "extra_forbidden"), e.errors()[0])
    loc = tuple(err["loc"])
    if err["type"] == "extra_forbidden":
        from .loader.fileformat import fields_at
        fields = fields_at(loc[:-1], model)
        return UserError(f"unknown key{_near(loc[-1], fields)} (expected one of: {', '.join(fields)})",
                         where(kp + loc))
    if err["type"] == "missing":
        return UserError(f"missing required key {loc[-1]!r}", where(kp + loc[:-1]))
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    else:
        msg = f"{msg[0].lower()}{msg[1:]}, got {err.get('input')!r}"
    # a limit like `overshoot: 10` is the common slip: say what a limit looks like
    if len(loc) == 1 and loc[0] in METRICS[kind] and kind != "bounds" and err["type"] == "model_type":
        msg = f"a limit is {{max: x}}, {{min: x}} or both, got {err.get('input')!r}"
    return UserError(msg, where(kp + loc))


def _near(word, options) -> str:
    return did_you_mean(word, options, cutoff=0.5)


def validate_signals(checks: list[Check], log_names, signal_shape, where) -> None:
    """Every signal a check reads must be logged (and a vector be indexed): else a located UserError.

    log_names: the names the run records; signal_shape(name): the port's shape, or None if there is no such
    signal at all; where(keypath): location text.
    """
    logged = list(log_names)
    for i, check in enumerate(checks):
        for key, ref in check.refs():
            loc = where(("checks", i, key))
            if ref.name not in logged:
                shape = signal_shape(ref.name)
                if shape is None:
                    raise UserError(f"no signal {ref.name!r}{_near(ref.name, logged)} (logged: {', '.join(logged)})",
                                    loc)
                raise UserError(f"{ref.name} is not logged; add it to log: so the check can read it", loc)
            shape = tuple(signal_shape(ref.name) or ())
            if ref.index is None and shape:
                raise UserError(f"{ref.name} is a vector of {shape[0]}; name one component, e.g. {ref.name}[0]",
                                loc)
            if ref.index is not None and (len(shape) != 1 or ref.index >= shape[0]):
                raise UserError(f"{ref} is out of range ({ref.name} has shape {shape or 'scalar'})", loc)


# ---------------------------------------------------------------------- metrics on arrays
def tick_of(time_s: float, dt: float) -> int:
    """The first tick k with k*dt >= time_s - EDGE_TOL*dt."""
    return int(math.ceil(time_s / dt - EDGE_TOL))


def step_metrics(Y, T, initial, final, rise=(0.1, 0.9), settling=0.02, band=None, target=None) -> dict:
    """Step metrics of each row of Y (members, samples), sampled at T (s from the step tick).

    initial, final: (members,) values before and after the step; rise: fractions of the step; settling: fraction
    (or ``band``: absolute); target: the value for ``steady_state_error``. Definitions as python-control's
    ``step_info`` on ``Y - initial`` (first sample at or beyond a level; no interpolation).
    """
    m, L = Y.shape
    rows = np.arange(m)
    D = np.asarray(final, float) - initial
    sgn = np.sign(D)[:, None]
    d = Y - initial[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        if rise[0] == 0:     # "from the step": the step tick itself
            i_lo, has_lo = np.zeros(m, dtype=int), np.ones(m, dtype=bool)
        else:
            c = sgn * (d - rise[0] * D[:, None]) >= 0
            i_lo = c.argmax(axis=1)
            has_lo = c[rows, i_lo]
        c = sgn * (d - rise[1] * D[:, None]) >= 0
        i_hi = c.argmax(axis=1)
        has_hi = c[rows, i_hi]
        rise_time = np.where(has_lo & has_hi, T[i_hi] - T[i_lo], np.nan)

        # "not inside" rather than ">=": a NaN sample is outside the band, never settled
        outside = ~(np.abs(d / D[:, None] - 1) < settling) if band is None else ~(np.abs(d - D[:, None]) < band)
        last = L - 1 - outside[:, ::-1].argmax(axis=1)
        settled = np.where(outside[rows, last], last + 1, 0)
        settling_time = np.where(settled < L, T[np.minimum(settled, L - 1)], np.nan)

        sd = sgn * d
        dy_os = np.abs(sd.max(axis=1)) - np.abs(D)
        overshoot = np.where(dy_os > 0, np.abs(100.0 * dy_os / D), 0.0)
        y_us = d[rows, sd.argmin(axis=1)]
        undershoot = np.where(sgn[:, 0] * y_us < 0, -100.0 * y_us / D, 0.0)

        a = np.abs(d)
        i_pk = a.argmax(axis=1)
        peak, peak_time = a[rows, i_pk], T[i_pk]
        sse = np.abs(target - Y[:, -1]) if target is not None else np.zeros(m)
    out = {"rise_time": rise_time, "settling_time": settling_time, "overshoot": overshoot,
           "undershoot": undershoot, "peak": peak, "peak_time": peak_time, "steady_state_error": sse}
    undefined = ~((D != 0) & np.isfinite(D))     # no step: nothing is defined
    if undefined.any():
        for k in out:
            if k != "steady_state_error":
                out[k] = np.where(undefined, np.nan, out[k])
    return out


def disturbance_metrics(Y, T, baseline, i_origin, dt, band=None, band_percent=None) -> dict:
    """Disturbance metrics of each row of Y (members, samples from the start tick on), at T (s from start).

    baseline: (members,); i_origin: sample index recovery is measured from (the stop tick); band: absolute
    recovery band; band_percent: % of max_deviation (the larger of the two; neither given: 2 %).
    """
    m, L = Y.shape
    rows = np.arange(m)
    e = np.abs(Y - baseline[:, None])
    max_dev = e.max(axis=1)
    if band is None and band_percent is None:
        band_percent = 2.0
    b = np.maximum(band or 0.0, (band_percent or 0.0) / 100.0 * max_dev)
    recovery = np.full(m, np.nan)
    if i_origin < L:
        outside = e[:, i_origin:] > b[:, None]
        n = L - i_origin
        last = n - 1 - outside[:, ::-1].argmax(axis=1)
        rec = np.where(outside[rows, last], last + 1, 0) + i_origin
        recovery = np.where(rec < L, T[np.minimum(rec, L - 1)] - T[i_origin], np.nan)
    return {"max_deviation": max_dev, "recovery_time": recovery, "final_offset": e[:, -1],
            "iae": e.sum(axis=1) * dt}


def bounds_metrics(Y, mask=None) -> dict:
    """min and max of each row of Y over the samples where mask holds (NaN where none)."""
    if mask is None:
        if Y.shape[1] == 0:
            nan = np.full(len(Y), np.nan)
            return {"min": nan, "max": nan.copy()}
        return {"min": Y.min(axis=1), "max": Y.max(axis=1)}
    lo = np.where(mask, Y, np.inf).min(axis=1, initial=np.inf)
    hi = np.where(mask, Y, -np.inf).max(axis=1, initial=-np.inf)
    empty = ~mask.any(axis=1)
    return {"min": np.where(empty, np.nan, lo), "max": np.where(empty, np.nan, hi)}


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
        undefined; +inf: no limits)."""
        margin = np.full(len(self.passed), np.inf)
        for metric, lim in self.check.limits.items():
            v = self.metrics[metric]
            for side, sign in (("max", 1.0), ("min", -1.0)):
                if side in lim:
                    scale = max(abs(lim[side]), 1e-12)
                    mg = sign * (lim[side] - v) / scale
                    margin = np.minimum(margin, np.where(np.isnan(v), -np.inf, mg))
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
    fn(check.spec, result, base, dt, K, metrics, notes)
    passed = np.ones(n, dtype=bool)
    for metric, lim in check.limits.items():
        v = metrics[metric]
        ok = ~np.isnan(v)
        if "max" in lim:
            ok &= v <= lim["max"]
        if "min" in lim:
            ok &= v >= lim["min"]
        passed &= ok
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
    for rows, a, b in _groups(lo, hi, valid):
        kt, kr = _first_true(trig[rows, a:b]), _first_true(resp[rows, a:b])
        ticks = np.where((kt >= 0) & (kr >= 0), (kr - kt).astype(float), np.nan)
        _put(metrics, rows, {"latency_ticks": ticks, "latency": ticks * dt})
        idx = np.arange(len(lo))[rows]
        for r, a_, b_ in zip(np.atleast_1d(idx), np.atleast_1d(kt), np.atleast_1d(kr)):
            if a_ < 0:
                notes[r] = f"'{s.trigger}' never holds"
            elif b_ < 0:
                notes[r] = f"'{s.response}' never holds"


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
                verdict = (f"{ok.mean() * 100:.1f} %" if ens else ("pass" if ok[0] else "FAIL"))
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


__all__ = ["Check", "Outcome", "parse_checks", "validate_signals", "evaluate", "step_metrics",
           "disturbance_metrics", "bounds_metrics", "outcome_json", "summary_json", "schema", "KINDS", "METRICS"]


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
    from .engine import run
    from .errors import SimulationError
    from .loader import load
    overrides = list(overrides or ())
    if diagram is None:
        diagram = load(path, overrides=overrides)
    n = len(members) if members else (ensemble if ensemble is not None else
                                      (len(diagram.members) if diagram.members else diagram.ensemble))
    if members and ((workers and workers > 1) or scheduler):
        raise UserError("--member runs one member alone; it does not combine with --workers/--scheduler")
    if n > 1 or (workers and workers > 1) or scheduler:       # chunked, reduced as it runs (sim.montecarlo)
        from .montecarlo import run_ensemble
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
