"""The checks' specification: the file format (pydantic models, JSON Schema), signal references and
conditions, and parsing a ``checks:`` section into :class:`Check` objects with located errors."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import UserError, did_you_mean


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
    when: Optional[str] = Field(None, description="judge a member only if this holds on the tick the trigger first "
                                "holds; a member where it does not is not judged by this check and passes it (" +
                                _CONDITION_DOC + ")")


SPECS = {"step": StepCheck, "disturbance": DisturbanceCheck, "bounds": BoundsCheck, "latency": LatencyCheck}
Spec = Union[StepCheck, DisturbanceCheck, BoundsCheck, LatencyCheck]


def schema() -> dict:
    """JSON Schema of the ``checks:`` list (one variant per kind, chosen by ``kind``), with its ``$defs``."""
    from typing import Annotated
    from pydantic import TypeAdapter
    from ..loader.fileformat import _REFERENCE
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
            if s.when:
                out.append(("when", Condition.parse(s.when).ref))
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
                          ("when", getattr(spec, "when", None)),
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
        from ..loader.fileformat import fields_at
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
