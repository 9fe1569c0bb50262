"""The HandPlant block: ports, parameters, random draws and the tick logic around the generated physics kernels.

The output kernel (``hand_output``) and the physics helpers the update calls (``hand_kinematics``, ``hand_step``,
``hand_sense``, ``hand_possible``, ``hand_noise``) are generated from ``physics.py`` (once per process, on the
first HandPlant); the update kernel ``hand_update`` (the tick logic: touches, the push, the support, which parts
of the step can change, bends) is written here. All of them are scalar code over one member's state, in the
subset numba compiles, with every number read from ``params()``.
"""

from __future__ import annotations

import inspect
import math
from collections import namedtuple

import numpy as np

from sim.block import Block, Port, kernel_function
from sim.errors import ParameterError

from . import physics
from .codegen import compile_functions, generate, param_names, transform, unparse
from .draws import member_streams, noise_generator, per_run_draws, rebend_draws
from .kinematics import FINGER_BASES
from .params import HandParams, parameters_doc, parse, signature_defaults
from .state import LAYOUT, REBENDS, TOUCH0, layout_for

__all__ = ["HandPlant"]

G = 9.81                                    # m/s^2
DEG = math.pi / 180.0
#: ticks of load-cell drift summed onto the drift at a chunk's start (the chunked random walk of docs/model.md)
NOISE_CHUNK = 1000

#: ground-truth per-finger ports, in output order (name, unit, doc)
_TRUTH3 = (
    ("s", "mm", "true lead-screw position"),
    ("v", "mm/s", "true lead-screw speed"),
    ("lock", "mm", "lock position s_L of the current bend"),
    ("lam", "", "lock engagement lambda(s) in [0, 1]"),
    ("fn", "N", "true contact normal force on the object"),
    ("Ftip", "N", "force on the fingertip opposing its motion (object contact along -h, plus touch)"),
    ("Lgrav", "N", "load-cell term: gravity g_i*F_grav"),
    ("Llock", "N", "load-cell term: locking lambda*(dL + k_sp*(s - s_L)+)"),
    ("Ldrag", "N", "load-cell term: linkage drag b_L*v"),
    ("Lcontact", "N", "load-cell term: contact K_c*F_tip (+ vertical dz/ds part)"),
    ("Lnoise", "N", "load-cell term: zeroing error + drift + white noise + vibration"),
)


def _outputs() -> dict:
    out = {}
    for i in (1, 2, 3):
        out[f"E{i}"] = Port(feedthrough=(), unit="mm", doc=f"finger {i} lead-screw encoder (quantized)")
    for i in (1, 2, 3):
        out[f"L{i}"] = Port(feedthrough=(), unit="N", doc=f"finger {i} load cell (quantized, saturating)")
    for m in (1, 3):
        out[f"A{m}"] = Port(feedthrough=(), unit="deg", doc=f"finger {m} rotation encoder (quantized)")
    for name, unit, doc in _TRUTH3:
        for i in (1, 2, 3):
            out[f"{name}{i}"] = Port(feedthrough=(), unit=unit, doc=f"truth: finger {i} {doc}")
    for m in (1, 3):
        out[f"phi{m}"] = Port(feedthrough=(), unit="deg", doc=f"truth: finger {m} rotation angle")
    for i in (1, 2, 3):
        out[f"X{i}"] = Port(shape=(3,), feedthrough=(), unit="mm", doc=f"truth: fingertip {i} centre (x, y, z)")
    out["obj"] = Port(shape=(4,), feedthrough=(), unit="mm,deg", doc="truth: object pose (x, y, z, theta)")
    out["slip"] = Port(feedthrough=(), unit="mm", doc="truth: vertical slip of the object since the lift (z down)")
    out["dropped"] = Port(dtype=bool, feedthrough=(), doc="truth: the object was dropped (unsupported, untouched)")
    for i in (1, 2, 3):
        out[f"touching{i}"] = Port(dtype=bool, feedthrough=(), doc=f"truth: fingertip {i} touches the object")
    for i in (1, 2, 3):
        out[f"lockstep{i}"] = Port(feedthrough=(), unit="N",
                                   doc=f"truth: finger {i} load-cell lock step dL_lock (1 + eps) of the current bend")
    out["push_angle"] = Port(feedthrough=(), unit="deg",
                             doc="truth: direction of the disturbance's push, drawn per run: deg from +y, positive "
                                 "toward -x (0 without a disturbance)")
    return out



# ---------------------------------------------------------------------- the numbers (params)
def _constants(p: HandParams, dt: float) -> dict:
    """The numbers the physics description names (per-finger ones as lists), from the parameters and the control
    step dt (s)."""
    h = dt / p.substeps
    L1 = [ll[0] for ll in p.link_lengths]
    L2 = [ll[1] for ll in p.link_lengths]
    m1, m2 = p.link_masses
    c1, c2 = p.link_centres
    k1, k2 = p.kappa1 * DEG, p.kappa2 * DEG
    a_s = p.m_eq * 1e-3 / h                             # m_eq kg -> N s^2/mm, over h
    rot = p.rotation
    J, b, kr = rot.J * 1e3, rot.b * 1e3, rot.k * 1e3      # kg m^2 -> N mm s^2; N m s -> N mm s; N m/V -> N mm/V
    c = {
        "NSUB": p.substeps, "H": h, "DT": dt, "INV_WS": 1.0 / p.smin_width, "WS": p.smin_width,
        "INV_WL2": 2.0 / p.lock_width, "HALF_PI": 0.5 * math.pi, "K1": k1, "K2": k2, "L1": L1, "L2": L2,
        "GA": [G * (m1 * c1 + m2 * L1[i]) for i in range(3)], "GC": G * m2 * c2,
        "BX": [b_[0] for b_ in FINGER_BASES], "BY": [b_[1] for b_ in FINGER_BASES],
        "A_S": a_s, "INV_S": 1.0 / (a_s + p.B_emf), "MU_SL": p.mu_sl, "FC0": p.F_c0, "GF": p.G_F,
        "UMAX": p.u_max, "STROKE": p.stroke,
        "KR": kr, "URMAX": rot.u_max, "JH": J / h, "INV_R": 1.0 / (J / h + b), "HJ": h / J,
        "DAMP": 1.0 / (1.0 + h * b / J), "MU_R": rot.mu_sl, "TC0_R": rot.T_c0 * 1e3,
        "PHI_LO": rot.lower * DEG, "PHI_HI": rot.upper * DEG, "SELF_LOCK": bool(p.rotation_self_lock),
        "B_L": p.b_L, "KSP": list(p.k_sp), "KPRE": list(p.k_pre), "KPOST": list(p.k_post),
        "RES_E": p.res_E, "INV_RES_E": 1.0 / p.res_E, "RES_L": p.res_L, "INV_RES_L": 1.0 / p.res_L,
        "RES_A": p.res_A, "INV_RES_A": 1.0 / p.res_A, "L_RANGE": p.L_range, "INV_DEG": 1.0 / DEG,
        "DETERMINISTIC": bool(p.deterministic), "NOISE_SD": p.noise_sd, "DRIFT_STEP": p.drift_step,
        "A_V": 0.0 if p.deterministic else p.vibration, "NOISE_CHUNK": float(NOISE_CHUNK),
    }
    o, ct = p.object, p.contact
    R = o.radius if o else 1.0
    mass = o.mass if o else 1.0
    m_o = mass * 1e-3                                   # kg -> N s^2/mm
    I_o = 0.5 * mass * R ** 2 * 1e-3                    # N mm s^2
    c.update({
        "RT_O": R + p.tip_radius, "H2_O": 0.5 * (o.height if o else 1.0), "KC": ct.k, "CC": ct.c, "KT": ct.k_t,
        "CT": ct.c_t, "MU": ct.mu, "R_O": R, "HM": h / m_o, "HI": h / I_o, "W_O": mass * G,
        "FLOOR": o.floor if o else 1.0, "MU_REST": (p.support.mu if p.support is not None else 0.3),
        "TWO3R": (2.0 / 3.0) * R, "INV_M": 1.0 / m_o,
        # bounds of the contact-possible test (physics.POSSIBLE)
        "JR_MAX": max(L1[i] * k1 + L2[i] * max(k1, k2) for i in range(3)), "RMAX": max(L1[i] + L2[i] for i in range(3)),
        "VTERM": (p.G_F * p.u_max / p.B_emf if p.B_emf > 0 and p.mu_sl >= 1.0 else math.inf),
        "WTERM": (kr * rot.u_max / b if b > 0 else math.inf),
    })
    return c


#: physics constants that are infinite by design (no terminal speed without back-EMF or friction)
_MAY_BE_INFINITE = ("VTERM", "WTERM")


def _extreme(p: HandParams) -> str:
    """``key.path = value`` of the parameter farthest from 1 in magnitude (the one a configuration that the physics
    cannot compute has gone wrong in: a radius of 1e308 mm, a mass of 1e-308 kg)."""
    best, todo = ("the parameters", 0.0), [("", p.model_dump())]
    while todo:
        prefix, v = todo.pop()
        if isinstance(v, dict):
            todo.extend((f"{prefix}{k}.", x) for k, x in v.items())
        elif isinstance(v, (list, tuple)):
            todo.extend((f"{prefix[:-1]}[{i}].", x) for i, x in enumerate(v))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and v != 0 and math.isfinite(v):
            far = abs(math.log10(abs(v)))
            if far > best[1]:
                best = (f"{prefix[:-1]} = {v:g}", far)
    return best[0]


def _flat(consts: dict) -> dict:
    """Per-finger lists as one field per finger (``L1`` -> L1_0, L1_1, L1_2); ints, bools and floats typed."""
    out = {}
    for k, v in consts.items():
        if isinstance(v, list):
            out.update({f"{k}_{i}": float(e) for i, e in enumerate(v)})
        elif isinstance(v, bool):
            out[k] = v
        elif isinstance(v, int):
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out


#: the tick logic's fields of params (after the physics constants)
_TICK_FIELDS = ("has_obj", "has_support", "remove_t", "has_dist", "dist_start", "dist_stop", "dist_ramp",
                "dist_force", "rebend_below", "always_contact", "n_touch", "touch_finger", "touch_at", "touch_peak",
                "touch_inv_dur")


# ---------------------------------------------------------------------- the generated functions
_GEN: dict = {}
_SOURCES: dict = {}
HandParamsTuple = None          # the params namedtuple class (made with the generated functions)
#: the generated functions the update kernel calls (module globals, set by _generated())
hand_kinematics = hand_contact = hand_step = hand_sense = hand_possible = hand_noise = hand_output = None


def _generated() -> dict:
    """Generate and compile the physics functions (once per process); returns {name: function}."""
    global HandParamsTuple
    if _GEN:
        return _GEN
    bodies = {sec.name: unparse(transform(sec)) for sec in physics.SECTIONS}
    known = set(_flat(_constants(HandParams(object={}), 1e-3)))
    fields = []
    for sec in physics.SECTIONS:                 # in order of first use: each function reads few slices
        fields += [nm for nm in param_names(bodies[sec.name], known) if nm not in fields]
    fields += sorted(known - set(fields)) + list(_TICK_FIELDS)
    HandParamsTuple = namedtuple("HandParamsTuple", fields)
    sources = {sec.name: generate(sec, bodies[sec.name], LAYOUT, fields) for sec in physics.SECTIONS}
    funcs = compile_functions(sources)
    for name, fn in funcs.items():
        # an importable module (numba pickles a compiled function's environment by its module's name); the
        # engine hashes each function's __graspsim_source__ on its own
        fn.__module__ = "blocks.hand.codegen"
        fn.__qualname__ = name
        if name != "hand_output":
            kernel_function(fn)
        globals()[name] = fn
    _SOURCES.update(sources)
    _GEN.update(funcs)
    return _GEN


# ---------------------------------------------------------------------- the update kernel (tick logic)
_I = LAYOUT.index
S0, V0, W0 = _I["s_0"], _I["v_0"], _I["w_0"]
VXO, VYO, OM, VZ, ZO, SUP, ZLIFT = (_I[k] for k in ("vxo", "vyo", "om", "vz", "zo", "sup", "zlift"))
DIRX, DIRY = _I["dirx"], _I["diry"]
SL0, LOCKF0, TC0, TCH0 = _I["sL_0"], _I["lockf_0"], _I["tc_0"], _I["tch_0"]
WH0, PEND0, NB0 = _I["was_high_0"], _I["pending_0"], _I["nbend_0"]
RB_SL, RB_LOCKF = _I["rb_sL_0_0"], _I["rb_lockf_0_0"]


def hand_update(t, x, p, w, u1, u2, u3, ur1, ur3, fx, fy, touch1, touch2, touch3, lift):
    """x+ of one member: configured touches, the push, the support, the sub-stepped step (skipping the contact,
    the joints or the object when they cannot change), the load-cell drift, the per-bend lock draws, then the
    kinematic map and the contact forces at the new state."""
    # configured touches: a half-sine force opposing finger i's motion, from the first tick with s_i >= at
    tch_0, tch_1, tch_2 = touch1, touch2, touch3
    nt = p.n_touch
    if nt > 0:
        fingers, at, peak, inv_dur = p.touch_finger, p.touch_at, p.touch_peak, p.touch_inv_dur
        for j in range(nt):
            i = int(fingers[j])
            t0 = x[TOUCH0 + j]
            if t0 != t0 and x[S0 + i] >= float(at[j]):
                t0 = t
                x[TOUCH0 + j] = t
            tau = (t - t0) * float(inv_dur[j])
            if tau >= 0.0 and tau <= 1.0:
                f = float(peak[j]) * math.sin(math.pi * tau)
                if i == 0:
                    tch_0 = tch_0 + f
                elif i == 1:
                    tch_1 = tch_1 + f
                else:
                    tch_2 = tch_2 + f
    fex, fey = fx, fy
    contact = moving = False
    if p.has_obj:
        # the push of ``disturbance``: ramp up, hold, ramp down, along the member's direction; plus Fx, Fy
        if p.has_dist:
            rp = p.dist_ramp
            if rp > 0.0:
                a = (t - p.dist_start) / rp
                a = 0.0 if 0.0 > a else a
                a = 1.0 if 1.0 < a else a
                b = (t - p.dist_stop) / rp
                b = 0.0 if 0.0 > b else b
                b = 1.0 if 1.0 < b else b
                prof = a - b
            else:
                prof = 1.0 if (p.dist_start <= t and t < p.dist_stop) else 0.0
            if prof != 0.0:
                F = p.dist_force * prof
                fex = F * x[DIRX] + fx
                fey = F * x[DIRY] + fy
        # the support: removed at remove_at or by the lift input (the depth at the lift is kept for ``slip``)
        if p.has_support:
            sup = x[SUP] != 0.0
            new = sup and not t >= p.remove_t and not lift > 0.5
            if sup and not new:
                x[ZLIFT] = x[ZO]
            x[SUP] = 1.0 if new else 0.0
        # a fingertip touching now needs the contact path anyway; else the geometric bound decides
        contact = p.always_contact or x[TC0] != 0.0 or x[TC0 + 1] != 0.0 or x[TC0 + 2] != 0.0 or \
            hand_possible(x, p, fex, fey)
        # the object needs integrating unless it rests on its support, untouched and unpushed
        moving = contact or fex != 0.0 or fey != 0.0 or x[SUP] == 0.0 or x[VXO] != 0.0 or x[VYO] != 0.0 or \
            x[OM] != 0.0 or x[VZ] != 0.0 or x[ZO] != 0.0
    rot = contact or ur1 != 0.0 or ur3 != 0.0 or x[W0] != 0.0 or x[W0 + 1] != 0.0
    hand_step(x, p, contact, rot, moving, u1, u2, u3, ur1, ur3, tch_0, tch_1, tch_2, fex, fey)
    hand_noise(x, p, w)
    # per-bend lock draws: a bend starts when s rises again after having fallen below ``rebend_below``
    rb = p.rebend_below
    if x[S0] >= rb and x[S0 + 1] >= rb and x[S0 + 2] >= rb:      # every finger is bending
        x[WH0] = 1.0
        x[WH0 + 1] = 1.0
        x[WH0 + 2] = 1.0
    else:
        for i in range(3):
            if x[S0 + i] < rb:
                if x[WH0 + i] != 0.0:
                    x[PEND0 + i] = 1.0
                    x[WH0 + i] = 0.0
                if x[PEND0 + i] != 0.0 and x[V0 + i] > 0.0:
                    k = i * REBENDS + int(x[NB0 + i]) % REBENDS
                    x[SL0 + i] = x[RB_SL + k]
                    x[LOCKF0 + i] = x[RB_LOCKF + k]
                    x[NB0 + i] = x[NB0 + i] + 1.0
                    x[PEND0 + i] = 0.0
            else:
                x[WH0 + i] = 1.0
    hand_kinematics(x, p, rot)
    if p.has_obj:
        hand_sense(x, p)
    x[TCH0] = tch_0
    x[TCH0 + 1] = tch_1
    x[TCH0 + 2] = tch_2


# ---------------------------------------------------------------------- params() as both a method and the model
class _ParamsAccess:
    """``plant.params()`` is the kernels' params (the block contract); ``plant.params.<name>`` still reads the
    validated parameter model (``plant.config``, a HandParams), for code written before the contract."""

    __slots__ = ("_block",)

    def __init__(self, block):
        self._block = block

    def __call__(self):
        return self._block.kernel_params()

    def __getattr__(self, name):
        return getattr(self._block.config, name)


class _ParamsDescriptor:
    def __get__(self, obj, cls=None):
        return self if obj is None else _ParamsAccess(obj)


class HandPlant(Block):
    inputs = {
        **{f"u{i}": Port(default=0.0, unit="V", doc=f"finger {i} lead-screw motor command") for i in (1, 2, 3)},
        **{f"ur{m}": Port(default=0.0, unit="V", doc=f"finger {m} rotation motor command") for m in (1, 3)},
        "Fx": Port(default=0.0, unit="N", doc="external force on the object centre, x"),
        "Fy": Port(default=0.0, unit="N", doc="external force on the object centre, y"),
        **{f"touch{i}": Port(default=0.0, unit="N", doc=f"force on fingertip {i} opposing its motion")
           for i in (1, 2, 3)},
        "lift": Port(default=0.0, doc="> 0.5 removes the object's support"),
    }
    outputs = _outputs()
    draws_per_tick = 6                  # per tick: the load cells' white noise (3) and drift increments (3)
    draw_kind = "normal"
    #: True takes the full contact path every step (tests compare it with the geometric skip)
    always_contact = False
    params = _ParamsDescriptor()

    def __init__(self, **params):
        self.config: HandParams = parse(params)
        p = self.config
        self.has_obj = p.object is not None
        self.touches = [(t.finger - 1, t.at, t.peak, t.duration) for t in p.touches]
        self.layout = layout_for(len(self.touches))
        self.state_names = tuple(self.layout.names)
        gen = _generated()
        self.output_kernel = gen["hand_output"]
        self.update_kernel = hand_update
        self.dt = None
        self._consts = None

    @property
    def generated_source(self) -> dict:
        """The generated functions' source, by name."""
        return dict(_SOURCES)

    # ------------------------------------------------------------------ compile time
    def configure(self, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
            raise ParameterError(f"HandPlant: sample time must be > 0, got {dt!r}")
        self.dt = float(dt)
        try:
            consts = _flat(_constants(self.config, self.dt))
            bad = next((k for k, v in consts.items() if k not in _MAY_BE_INFINITE and not math.isfinite(v)), None)
            why = f"{bad} = {consts[bad]}" if bad else None
        except (OverflowError, ZeroDivisionError) as e:      # R_o**2 beyond floats, a mass or inertia of 0.0
            why = f"{type(e).__name__}: {e}"
        if why is not None:
            raise ParameterError(f"HandPlant: {_extreme(self.config)} puts the physics out of the range of floats "
                                 f"at the sample time {self.dt:g} s ({why})")
        self._consts = consts

    def kernel_params(self):
        """The kernels' numbers (a namedtuple: the physics constants, then the tick logic's)."""
        if self._consts is None:
            self.configure(1e-3)
        p = self.config
        sp, dist, obj = p.support, p.disturbance, p.object
        tick = {
            "has_obj": obj is not None, "has_support": obj is not None and sp is not None,
            "remove_t": (sp.remove_at - 1e-6 * self.dt) if sp is not None and sp.remove_at is not None else math.inf,
            "has_dist": dist is not None, "dist_start": dist.start if dist else 0.0,
            "dist_stop": dist.stop if dist else 0.0, "dist_ramp": dist.ramp if dist else 0.0,
            "dist_force": dist.force if dist else 0.0, "rebend_below": p.rebend_below,
            "always_contact": bool(self.always_contact), "n_touch": len(self.touches),
            "touch_finger": np.array([t[0] for t in self.touches], dtype=np.int64),
            "touch_at": np.array([t[1] for t in self.touches], dtype=np.float64),
            "touch_peak": np.array([t[2] for t in self.touches], dtype=np.float64),
            "touch_inv_dur": np.array([1.0 / t[3] for t in self.touches], dtype=np.float64),
        }
        for k in ("remove_t", "dist_start", "dist_stop", "dist_ramp", "dist_force", "rebend_below"):
            tick[k] = float(tick[k])
        return HandParamsTuple(**self._consts, **tick)

    # ------------------------------------------------------------------ state
    def draw_generators(self, rng) -> list:
        """The generators of the per-tick draws ``w``, one per member: each member's load-cell noise stream
        (child 4 of its stream; ``draws.py``)."""
        return [noise_generator(g) for g in rng.generators]

    def init(self, n, rng):
        """The state of ``n`` members (rows of ``state_names``): the per-run draws, the lock draws of the next
        re-bends, the start pose, and the kinematic map and contact forces there."""
        if self._consts is None:
            self.configure(1e-3)
        p = self.config
        idx = self.layout.index
        streams = member_streams(rng)
        run = per_run_draws(p, [st.init for st in streams])           # {name: (n,) or (n, 3)}
        x = np.zeros((n, self.layout.size))
        for name in ("sL", "lockf", "ggain", "o_run", "s_home", "vib_ph"):
            for i in range(3):
                x[:, idx[f"{name}_{i}"]] = run[name][:, i]
        x[:, idx["vib_w"]] = run["vib_w"]
        x[:, idx["dirx"]] = run["dirx"]
        x[:, idx["diry"]] = run["diry"]
        x[:, idx["pang"]] = run["push_angle"]
        obj = p.object
        sup = obj is not None and p.support is not None
        for i in range(3):
            x[:, idx[f"s_{i}"]] = float(p.s0[i])
            x[:, idx[f"was_high_{i}"]] = 1.0 if p.s0[i] >= p.rebend_below else 0.0
        for m in range(2):
            x[:, idx[f"phi_{m}"]] = p.phi0[m] * DEG
        if obj is not None:
            x[:, idx["xo"]] = run["obj_xy"][:, 0]
            x[:, idx["yo"]] = run["obj_xy"][:, 1]
        x[:, idx["th"]] = (obj.theta if obj else 0.0) * DEG
        x[:, idx["sup"]] = 1.0 if sup else 0.0
        x[:, idx["zlift"]] = math.nan if sup or obj is None else 0.0
        for j in range(len(self.touches)):
            x[:, idx[f"touch_t0_{j}"]] = math.nan
        for k, st in enumerate(streams):
            for i in range(3):
                sl, lf = rebend_draws(p, i, st.locks[i], REBENDS)
                x[k, RB_SL + i * REBENDS:RB_SL + (i + 1) * REBENDS] = sl
                x[k, RB_LOCKF + i * REBENDS:RB_LOCKF + (i + 1) * REBENDS] = lf
        kp = self.kernel_params()
        gen = _generated()
        rows = []
        for k in range(n):
            row = x[k].tolist()
            gen["hand_kinematics"](row, kp, True)
            if obj is not None:
                # each member's own fingertips (their depth depends on its lock draws)
                z = [row[idx[f"z_{i}"]] for i in range(3)]
                row[idx["zc0"]] = ((z[0] + z[1]) + z[2]) * (1.0 / 3.0) if obj.level is None else float(obj.level)
                gen["hand_sense"](row, kp)
            rows.append(row)
        return np.array(rows, dtype=float).reshape(n, self.layout.size)

    def refresh(self, row) -> None:
        """Recompute the kinematic map and the contact forces of one member's state row (a list or a float64
        array), e.g. after setting a slot by hand."""
        kp = self.kernel_params()
        gen = _generated()
        gen["hand_kinematics"](row, kp, True)
        if self.has_obj:
            gen["hand_sense"](row, kp)

    def kernels(self, n: int = 1):
        """(output, update) of one member in the older form ``output(t, x, *u)``, ``update(t, x, *u) -> x+`` (for
        tools that drive the block by hand: linearization), with ``params()`` bound and the per-tick draws ``w``
        all zero (the load cells' white noise and drift increments left out)."""
        p, fo, fu = self.params(), self.output_kernel, self.update_kernel
        w = [0.0] * self.draws_per_tick

        def output(t, x, *u):
            return fo(t, x, p, w, *u)

        def update(t, x, *u):
            fu(t, x, p, w, *u)
            return x
        return output, update

    def slot(self, name: str) -> int:
        """The index of a state slot by name (``state_names``)."""
        return self.layout.index[name]


def _signature():
    params = [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    for name, default in signature_defaults().items():
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default))
    return inspect.Signature(params)


HandPlant.__init__.__signature__ = _signature()

#: what a parameter's entry says beyond its field docstring in blocks/hand/params.py (inserted before its default)
_PARAMETER_NOTES = {
    "L_range": "``.inf``: no load-cell saturation (the reading is only quantized)",
}


def _noted(doc: str, notes: dict) -> str:
    """The ``Parameters`` section ``doc`` with ``notes[name]`` added to the description of each ``name``."""
    lines = doc.splitlines()
    for i, line in enumerate(lines[:-1]):
        name = line.partition(" : ")[0]
        if name in notes:
            lines[i + 1] = lines[i + 1].replace(" (default", f"; {notes[name]} (default", 1)
    return "\n".join(lines)


HandPlant.__doc__ = (
    """The lumped Jinki hand: three self-locking lead-screw fingers, load cells, rotation joints, an object.

Inputs (all default to 0, so a diagram wires only what it drives): ``u1, u2, u3`` lead-screw motor commands
(V, saturated at +-u_max), ``ur1, ur3`` rotation motor commands (V), ``Fx, Fy`` an external force on the object
centre (N, added to ``disturbance``), ``touch1..3`` a force on fingertip i opposing its motion (N, added to
``touches``), ``lift`` (> 0.5 removes the support).

Outputs, sensors (quantized, what a controller may read): ``E1..3`` (mm), ``L1..3`` (N), ``A1, A3`` (deg).
Ground truth (for tests and reports): ``s1..3`` ``v1..3`` ``lock1..3`` ``lam1..3`` ``fn1..3`` ``Ftip1..3``,
the load-cell decomposition ``Lgrav1..3 + Llock1..3 + Ldrag1..3 + Lcontact1..3 + Lnoise1..3`` (= L before
quantization and saturation), ``phi1, phi3`` (deg), fingertip centres ``X1..3`` = (x, y, z) mm (z: depth below
the palm), the object pose ``obj`` = (x, y, z mm, theta deg; z down, 0 = on the support), ``slip`` (mm the object
slid down since the support was removed), ``dropped`` (true once the object is unsupported and no fingertip touches
it; latched), ``touching1..3``, ``lockstep1..3`` (the lock step of the current bend, N) and ``push_angle`` (the
direction of the ``disturbance`` push drawn for this run, deg from +y, positive toward -x; constant over the run, 0
without a disturbance). No output reads an input at the same tick.

Equations (docs/model.md has them in full, with the parameters): per finger a DC motor drives a self-locking lead
screw (Karnopp friction mu_sl |F_load| + F_c0, solved implicitly per sub-step, so the load alone never moves it);
the finger bends about its base until the self-lock near 45 mm (a per-bend random position), then only the distal
link bends; the load cell sees gravity, the lock step and return spring, linkage drag, the contact force through
K_c = (dr/ds)(k_pre (1 - lam) + k_post lam), zeroing error, drift, noise and vibration. Rotation joints of
fingers 1 and 3 are backdrivable (or self-locking). The object is a finite cylinder on a support, touched through
contact springs with bristle friction; once unsupported it hangs on friction, may slip and is dropped to a floor.

Per-finger parameters take one number (all fingers) or a list of three. The physics is one description
(``blocks/hand/physics.py``) rewritten into scalar kernel functions over one member (``blocks/hand/codegen.py``):
the same code runs interpreted and compiled by numba, bit for bit alike, and every number is data (``params()``),
so a changed parameter or object size reuses one compilation; ``generated_source`` holds the generated functions.

State (``state_names``, one float64 vector per member; ``blocks/hand/state.py`` describes the groups): the dynamic
state ``s_0..2 v_0..2 phi_0..1 w_0..1 xo yo vxo vyo th om zo vz xit_0..2 xiz_0..2 sup dropped zlift``; the per-run
and per-bend draws ``sL_* lockf_* ggain_* o_run_* s_home_* vib_w vib_ph_* dirx diry zc0 pang``; the kinematic map
``r z drds dzds Fgrav lam smax hx hy dhx dhy X Y`` (``_0..2`` each); the contact forces ``fn_* fh_* Fzo_* tc_*``;
the touch forces ``tch_*``; the load-cell drift ``nbase_* ncsum_* nrow``; the bend bookkeeping ``was_high_*
pending_* nbend_*``; the lock draws of the next re-bends ``rb_sL_<finger>_<k> rb_lockf_<finger>_<k>`` (k <
REBENDS = 32, made at init; a finger's 33rd re-bend in one run reuses the first's draws, and so on); one
``touch_t0_<j>`` per configured touch. Per tick the block draws 6 standard normals (``draws_per_tick``: the load
cells' white noise and drift increments) from the member's noise stream (``draw_generators``).

""" + _noted(parameters_doc(), _PARAMETER_NOTES))
