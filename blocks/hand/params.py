"""HandPlant's parameters: one typed model, the single source of their names, defaults, checks and documentation.

The field docstrings below are what ``graspsim blocks HandPlant`` prints (the block's ``Parameters`` section is
generated from them) and what ``graspsim schema`` shows as descriptions. Validation errors become one-line
``ParameterError`` messages naming the key path (``HandPlant: object.radius must be > 0, got -3.0``). The equations the
parameters enter are in docs/model.md.
"""

from __future__ import annotations

import difflib
import math
from typing import Annotated, Any, Optional

from pydantic import AllowInfNan, BaseModel, BeforeValidator, ConfigDict, Field, Strict, ValidationError, \
    model_validator

from sim.errors import ParameterError

__all__ = ["HandParams", "ObjectParams", "ContactParams", "SupportParams", "DisturbanceParams", "TouchParams",
           "RotationParams", "parse", "parameters_doc", "signature_defaults"]

Num = Annotated[float, Strict(), AllowInfNan(False)]
NumInf = Annotated[float, Strict(), AllowInfNan(True)]
Pos = Annotated[Num, Field(gt=0)]
NonNeg = Annotated[Num, Field(ge=0)]


def _vector(n: int, broadcast: bool):
    def check(v):
        if broadcast and isinstance(v, (int, float)) and not isinstance(v, bool):
            return (v,) * n
        if isinstance(v, (list, tuple)) and len(v) == n:
            return tuple(v)
        what = f"a number or {n} numbers" if broadcast else f"{n} numbers"
        raise ValueError(f"must be {what}, got {v!r}")
    check.per_finger = broadcast
    return BeforeValidator(check)


#: a number for every finger, or a list of three (fingers 1, 2, 3)
PerFinger = Annotated[tuple[Num, Num, Num], _vector(3, True)]
Pair = Annotated[tuple[Num, Num], _vector(2, False)]


def _pairs(v):
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in v):
        return tuple(tuple(p) for p in v)
    raise ValueError(f"must be three [L1, L2] pairs of positive mm, got {v!r}")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class ObjectParams(_Model):
    radius: Pos = 30.0
    """cylinder radius R_o, mm (12-35 are the interesting sizes; 25 puts fingers 1 and 3 in the lock zone)"""
    mass: Pos = 0.3
    """mass m_o, kg (I_o = m_o R_o^2 / 2 about its axis)"""
    position: Pair = (0.0, 0.0)
    """nominal centre [x, y] in the palm plane, mm"""
    spread: NonNeg = 5.0
    """+- mm uniform per-run offset of the position in x and y"""
    theta: Num = 0.0
    """initial rotation about the vertical axis, deg"""
    height: Pos = 80.0
    """cylinder height, mm: a fingertip touches it only while the tip centre's depth lies within the height"""
    level: Optional[Num] = None
    """depth of the cylinder's centre below the palm at the start, mm; null: the mean fingertip depth at the start"""
    floor: Pos = 100.0
    """depth of the floor below the support, mm: a dropped object falls to it and rests there"""


class ContactParams(_Model):
    k: NonNeg = 5.0
    """normal contact stiffness k_c (rubber pad plus structure), N/mm"""
    c: NonNeg = 0.02
    """normal contact damping c_c, N s/mm"""
    mu: NonNeg = 0.6
    """fingertip friction coefficient"""
    k_t: Pos = 2.0
    """bristle (tangential and vertical friction) stiffness, N/mm"""
    c_t: NonNeg = 0.01
    """bristle damping, N s/mm"""


class SupportParams(_Model):
    mu: NonNeg = 0.3
    """Coulomb friction of the support under the object (also used by the floor)"""
    remove_at: Optional[Num] = None
    """time the support is removed ("lift"), s; null: only the lift input removes it"""


class DisturbanceParams(_Model):
    force: Num = 12.0
    """push magnitude at the object centre, N"""
    start: Num = 0.0
    """start of the ramp up, s"""
    stop: Num = 2.2
    """start of the ramp down, s (>= start + ramp)"""
    ramp: NonNeg = 0.2
    """ramp duration, s"""
    direction: Num = 90.0
    """direction in the palm plane, deg (90 = +y: from finger 2's side toward fingers 1 and 3)"""
    direction_spread: NonNeg = 20.0
    """+- deg uniform per-run spread of the direction (the drawn direction is the output ``push_angle``, deg from +y)"""

    @model_validator(mode="after")
    def _order(self):
        if self.stop < self.start + self.ramp:
            raise ValueError(f"disturbance.stop ({self.stop} s) must be >= start + ramp ({self.start + self.ramp} s)")
        return self


class TouchParams(_Model):
    finger: Annotated[int, Strict(), Field(ge=1, le=3)] = 1
    """finger touched, 1, 2 or 3"""
    at: Num = 25.0
    """screw position that triggers the touch, mm (the first control step with s_finger >= at)"""
    peak: Num = 2.5
    """peak of the half-sine fingertip force opposing the motion, N"""
    duration: Pos = 0.4
    """duration of the half-sine, s"""


class RotationParams(_Model):
    J: Pos = 2e-3
    """joint inertia J_r, kg m^2"""
    b: NonNeg = 0.6
    """viscous damping b_r, N m s/rad"""
    k: NonNeg = 0.2
    """motor torque gain k_r, N m/V"""
    u_max: Pos = 3.0
    """rotation command saturation, V"""
    lower: Num = 0.0
    """lower hard stop, deg"""
    upper: Num = 100.0
    """upper hard stop, deg"""
    mu_sl: NonNeg = 1.1
    """self-locking friction coefficient of the joint drive (used only with rotation_self_lock)"""
    T_c0: NonNeg = 0.01
    """load-independent friction torque of the self-locking drive, N m (used only with rotation_self_lock)"""

    @model_validator(mode="after")
    def _order(self):
        if not self.lower < self.upper:
            raise ValueError(f"rotation.lower must be < rotation.upper, got {self.lower} >= {self.upper}")
        return self


_GEAR = 2 * math.pi * 4 / 1e-3           # G = 2 pi N_g / lead (N_g = 4, lead 1 mm), rad/m


class HandParams(_Model):
    substeps: Annotated[int, Strict(), Field(ge=1)] = 2
    """semi-implicit Euler sub-steps per control step (docs/model.md: accuracy against the number of sub-steps)"""
    link_lengths: Annotated[tuple[Pair, Pair, Pair], BeforeValidator(_pairs)] = ((70.0, 50.0), (71.0, 49.0),
                                                                                 (69.0, 51.0))
    """[[L1, L2], [L1, L2], [L1, L2]] proximal and distal link lengths per finger, mm"""
    tip_radius: NonNeg = 8.0
    """fingertip sphere radius r_t, mm"""
    kappa1: Pos = 35.0 / 45.0
    """proximal joint gain before the lock, deg per mm of screw travel"""
    kappa2: Pos = 50.0 / 15.0
    """distal joint gain after the lock, deg/mm"""
    smin_width: Pos = 0.1
    """width of the smooth minimum smin(s, s_L) in the proximal angle, mm"""
    stroke: Pos = 60.0
    """lead-screw travel between the hard stops [0, stroke], mm"""
    s0: PerFinger = (0.0, 0.0, 0.0)
    """initial screw positions, mm (0: straight fingers)"""
    phi0: Pair = (20.0, 20.0)
    """initial rotation angles [phi1, phi3], deg"""
    u_max: Pos = 3.0
    """lead-screw command saturation, V"""
    G_F: Pos = 0.01 * _GEAR / 2.0
    """motor thrust gain k_t G / R, N/V"""
    B_emf: NonNeg = 0.01 * 0.01 * _GEAR ** 2 / 2.0 / 1000.0
    """back-EMF damping k_t k_e G^2 / R, N per mm/s"""
    m_eq: Pos = 2e-6 * _GEAR ** 2
    """reflected inertia J_m G^2, kg"""
    mu_sl: NonNeg = 1.1
    """self-locking screw friction coefficient (> 1: the load alone never moves the screw)"""
    F_c0: NonNeg = 5.0
    """load-independent screw friction, N"""
    link_masses: Annotated[Pair, Field()] = (0.08, 0.05)
    """[m1, m2] link masses, kg"""
    link_centres: Pair = (35.0, 25.0)
    """[c1, c2] centre-of-mass distances of the links from their joints, mm"""
    lock_mean: PerFinger = (44.6, 45.4, 45.0)
    """mean lock position mu_L per finger, mm"""
    lock_sd: NonNeg = 0.4
    """standard deviation of the per-bend lock position draw, mm"""
    lock_clip: Annotated[NumInf, Field(ge=0)] = 0.8
    """truncation of the lock position draw, +- mm: a true truncated normal (out-of-range draws are drawn again)"""
    lock_width: Pos = 0.25
    """width w_L of the tanh lock ramp, mm"""
    rebend_below: NonNeg = 5.0
    """a new bend (new lock draws) starts when s rises again after having fallen below this, mm"""
    lock_step: PerFinger = (1.5, 1.8, 1.3)
    """load-cell step dL_lock at the lock per finger, N"""
    lock_step_sd: NonNeg = 0.1
    """relative per-bend spread of dL_lock: dL_lock (1 + eps), eps ~ N(0, sd^2)"""
    lock_step_clip: Annotated[NumInf, Field(ge=0, lt=1)] = 0.2
    """truncation of eps, +- (resampled, not clipped)"""
    gravity_gain: PerFinger = (1.00, 1.06, 0.95)
    """load-cell gravity gain g_i per finger"""
    gravity_gain_sd: NonNeg = 0.03
    """relative per-run spread of g_i (truncated at +- 3 sd, as every other per-run Gaussian draw)"""
    k_sp: PerFinger = (0.05, 0.06, 0.045)
    """return-spring slope after the lock per finger, N/mm"""
    k_pre: PerFinger = (1.00, 1.03, 0.97)
    """share of the screw's contact load seen by the load cell before the lock"""
    k_post: PerFinger = (0.70, 0.66, 0.73)
    """the same after the lock"""
    b_L: Num = 0.02
    """linkage viscous drag seen by the load cell, N per mm/s"""
    zero_sd: NonNeg = 0.03
    """zeroing error o_run of the load cell per run, N (sd)"""
    drift_step: NonNeg = 5e-4
    """random-walk drift of the load cell, N per control step (sd)"""
    noise_sd: NonNeg = 0.03
    """white noise of the load cell, N (sd)"""
    vibration: NonNeg = 0.015
    """hand-vibration amplitude a_v on the load cells, N"""
    vibration_freq: Pair = (20.0, 40.0)
    """[low, high] of the uniform per-run vibration frequency f_v, Hz"""
    home_sd: NonNeg = 0.02
    """encoder zeroing error s_home per run, mm (sd)"""
    res_E: Pos = 0.01
    """encoder resolution, mm"""
    res_L: Pos = 0.01
    """load-cell resolution, N"""
    res_A: Pos = 0.1
    """rotation-encoder resolution, deg"""
    L_range: Annotated[NumInf, Field(gt=0)] = 200.0
    """load-cell saturation, +- N"""
    deterministic: Annotated[bool, Strict()] = False
    """true switches every random draw and noise term off (nominal locks and gains, no noise); quantization stays"""
    rotation_self_lock: Annotated[bool, Strict()] = False
    """true makes the rotation joints self-locking (Karnopp friction rotation.mu_sl |tau_c| + rotation.T_c0 against
    the contact torque tau_c): an uncontrolled joint then holds; false: backdrivable"""
    object: Optional[ObjectParams] = None
    """the cylinder; null: no object (finger-bend runs)"""
    contact: ContactParams = ContactParams()
    """fingertip contact with the object"""
    support: Optional[SupportParams] = SupportParams()
    """the support under the object; null: none (the object falls from the start)"""
    disturbance: Optional[DisturbanceParams] = None
    """external push at the object centre: ramps up over ramp from start, holds, ramps down from stop; null: none"""
    touches: tuple[TouchParams, ...] = ()
    """human touches (the paper's Fig. 7): a list of half-sine fingertip forces opposing the motion"""
    rotation: RotationParams = RotationParams()
    """rotation joints of fingers 1 and 3"""

    @model_validator(mode="after")
    def _consistent(self):
        if any(v < 0 or v > self.stroke for v in self.s0):
            raise ValueError(f"s0 must lie in [0, stroke={self.stroke}] mm, got {list(self.s0)}")
        if any(p <= 0 for pair in self.link_lengths for p in pair):
            raise ValueError(f"link_lengths must be three [L1, L2] pairs of positive mm, got {self.link_lengths}")
        if any(m < 0 for m in self.link_masses):
            raise ValueError(f"link_masses must be >= 0 kg, got {list(self.link_masses)}")
        lo = min(self.lock_mean) - self.lock_clip
        if lo <= 0 or max(self.lock_mean) + self.lock_clip >= self.stroke:
            raise ValueError(f"lock_mean +- lock_clip must lie inside (0, stroke={self.stroke}) mm, got "
                             f"{list(self.lock_mean)} +- {self.lock_clip}")
        if lo <= self.rebend_below:
            raise ValueError(f"rebend_below ({self.rebend_below} mm) must lie below every lock position")
        lo_f, hi_f = self.vibration_freq
        if not 0 <= lo_f <= hi_f:
            raise ValueError(f"vibration_freq must be [low, high] with 0 <= low <= high Hz, got {[lo_f, hi_f]}")
        r = self.rotation
        if any(p < r.lower or p > r.upper for p in self.phi0):
            raise ValueError(f"phi0 must lie in [{r.lower}, {r.upper}] deg, got {list(self.phi0)}")
        return self


# ---------------------------------------------------------------------------------------------- errors
def _where(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(loc):
    """The model class whose fields are the keys at ``loc`` (for near-miss suggestions)."""
    model = HandParams
    for part in loc:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return model
        ann = field.annotation
        inner = [a for a in getattr(ann, "__args__", (ann,)) if isinstance(a, type) and issubclass(a, BaseModel)]
        if not inner:
            return model
        model = inner[0]
    return model


def _message(err) -> str:
    loc, kind, value = err["loc"], err["type"], err.get("input")
    where = _where(loc)
    ctx = err.get("ctx") or {}
    if kind == "extra_forbidden":
        keys = list(_model_at(loc[:-1]).model_fields)
        near = difflib.get_close_matches(str(loc[-1]), keys, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else f" (keys: {', '.join(keys)})"
        return f"{where}: unknown key{hint}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[kind]
        bound = next(iter(ctx.values()))
        return f"{where} must be {op} {bound:g}, got {value!r}"
    if kind == "finite_number":
        return f"{where} must be finite, got {value}"
    if kind in ("float_type", "float_parsing"):
        return f"{where} must be a number, got {value!r}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"{where} must be an integer, got {value!r}"
    if kind in ("bool_type", "bool_parsing"):
        return f"{where} must be true or false, got {value!r}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        keys = ", ".join(_model_at(loc).model_fields)
        return f"{where} must be a mapping with keys {keys}, got {value!r}"
    if kind in ("tuple_type", "list_type"):
        return f"{where} must be a list, got {value!r}"
    if kind == "value_error":
        msg = str(ctx.get("error", err["msg"]))
        return f"{where} {msg}" if where and msg.startswith("must") else msg
    return f"{where}: {err['msg']}"


def parse(params: dict) -> HandParams:
    """The validated parameter model, or a ParameterError naming the first bad key."""
    try:
        return HandParams(**params)
    except ValidationError as e:
        raise ParameterError(f"HandPlant: {_message(e.errors()[0])}") from None


# ---------------------------------------------------------------------------------------------- documentation
def _type_text(name: str) -> str:
    ann = HandParams.model_fields[name].annotation
    text = getattr(ann, "__name__", str(ann))
    if name in ("object", "support", "disturbance"):
        return "dict or None"
    if name in ("contact", "rotation"):
        return "dict"
    if name == "touches":
        return "list"
    if text == "tuple":
        return "float or list" if _is_per_finger(name) else "list"
    return {"float": "float", "int": "int", "bool": "bool"}.get(text, text)


def _is_per_finger(name: str) -> bool:
    return any(isinstance(m, BeforeValidator) and getattr(m.func, "per_finger", False)
               for m in HandParams.model_fields[name].metadata)


def _default_text(v) -> str:
    if isinstance(v, BaseModel):
        return "{}"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_default_text(x) for x in v) + "]"
    return "null" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


def parameters_doc() -> str:
    """The numpy-style ``Parameters`` section of HandPlant's docstring, from the field docstrings."""
    lines = ["Parameters", "----------"]
    nested = {"object": ObjectParams, "contact": ContactParams, "support": SupportParams,
              "disturbance": DisturbanceParams, "touches": TouchParams, "rotation": RotationParams}
    for name, field in HandParams.model_fields.items():
        lines.append(f"{name} : {_type_text(name)}")
        doc = " ".join((field.description or "").split())
        text = f"{doc} (default {_default_text(field.default)})."
        if name in nested:
            keys = "; ".join(f"{k} ({_default_text(f.default)}): {' '.join((f.description or '').split())}"
                             for k, f in nested[name].model_fields.items())
            text = f"{doc}. Keys: {keys}."
        lines.append(f"    {text}")
    return "\n".join(lines)


def _plain(v) -> Any:
    if isinstance(v, BaseModel):
        return {}
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def signature_defaults() -> dict:
    """{name: default} as plain YAML values (lists, {} for a nested model's defaults), for the constructor."""
    out = {}
    for name, field in HandParams.model_fields.items():
        out[name] = _plain(field.default)
    out["contact"], out["rotation"] = None, None          # None means the defaults, as {} does
    return out
