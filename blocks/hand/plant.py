"""The HandPlant block: ports, parameters, random draws and the tick logic around the generated physics kernels."""

from __future__ import annotations

import inspect
import math

import numpy as np

from sim.block import Block, Port
from sim.errors import ParameterError

from . import physics
from .codegen import _fw, compile_kernel, generate
from .draws import member_streams, per_bend_draws, per_run_draws
from .kinematics import FINGER_BASES
from .params import HandParams, parameters_doc, parse, signature_defaults
from .state import LAYOUTS, HandState

__all__ = ["HandPlant"]

G = 9.81                                    # m/s^2
DEG = math.pi / 180.0
CHUNK = 1000                                # ticks of load-cell noise drawn at a time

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


_N_PLAIN = 8 + 3 * len(_TRUTH3) + 2         # scalar outputs before the fingertip vectors


class _Ops:
    """The few per-member operations of the tick logic, for floats (single run) or arrays (ensemble)."""

    def __init__(self, scalar: bool):
        self.scalar = scalar

    def where(self, c, a, b):
        if self.scalar:
            return a if c else b
        return np.where(c, a, b)

    def any(self, v) -> bool:
        return bool(v) if self.scalar or not isinstance(v, np.ndarray) else bool(v.any())

    def sin(self, values: list) -> list:
        """numpy's sine in both modes (numpy and the math module may differ in the last bit)."""
        if self.scalar:
            return np.sin(values).tolist()
        return [np.sin(v) for v in values]


_SCALAR, _ENSEMBLE = _Ops(True), _Ops(False)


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
    #: True takes the full contact path every step (tests compare it with the geometric skip)
    always_contact = False

    def __init__(self, **params):
        self.params: HandParams = parse(params)
        p = self.params
        self.has_obj = p.object is not None
        self.touches = [(t.finger - 1, t.at, t.peak, t.duration) for t in p.touches]
        self.dt = None
        self._kernels: dict = {}
        self.generated_source: dict = {}

    # ------------------------------------------------------------------ compile time
    def configure(self, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
            raise ParameterError(f"HandPlant: sample time must be > 0, got {dt!r}")
        self.dt = float(dt)
        self.consts = _constants(self.params, self.dt)
        self._consts_key = repr(sorted(self.consts.items())) + repr(self.params.rotation_self_lock)
        self._kernels.clear()
        self.generated_source.clear()

    def kernel(self, section: str, scalar: bool, CONTACT=False, ROT=False, OBJ=False):
        """The compiled kernel of one physics section for one mode and flag set (generated on first use)."""
        key = (section, scalar, CONTACT, ROT, OBJ)
        fn = self._kernels.get(key)
        if fn is None:
            if self.dt is None:
                self.configure(1e-3)
            flags = {"SELF_LOCK": self.params.rotation_self_lock, "CONTACT": CONTACT, "ROT": ROT, "OBJ": OBJ}
            tag = "".join(k[0] for k, v in sorted(flags.items()) if v)
            fname = f"{section}_{'scalar' if scalar else 'ensemble'}_{tag or 'plain'}"
            ckey = (fname, self._consts_key)
            if ckey not in _COMPILED:                  # plants with equal constants share their kernels
                src = generate(physics.SECTIONS[section], self.consts, flags, scalar, fname)
                _COMPILED[ckey] = (src, compile_kernel(src, fname))
            self.generated_source[fname], fn = _COMPILED[ckey]
            self._kernels[key] = fn
        return fn

    # ------------------------------------------------------------------ state
    def init(self, n, rng):
        if self.dt is None:
            self.configure(1e-3)
        p = self.params
        scalar = n == 1
        streams = member_streams(rng)
        run = per_run_draws(p, [st.init for st in streams])           # {name: (n,) or (n, 3)}
        x = HandState(n=n, q=[], d=[])
        x.lock_gen = [st.locks for st in streams]
        x.noise_gen = [st.noise for st in streams]
        el = {}
        for name in ("sL", "lockf", "ggain", "o_run", "s_home", "vib_ph"):
            for i in range(3):
                el[f"{name}_{i}"] = run[name][:, i]
        el.update({"vib_w": run["vib_w"], "dirx": run["dirx"], "diry": run["diry"], "zc0": np.zeros(n),
                   "pang": run["push_angle"]})
        x.d = x.layout("d").pack(el, n)
        obj = p.object
        sup = obj is not None and p.support is not None
        xy = run["obj_xy"] if obj is not None else np.zeros((n, 2))
        z = np.zeros(n)
        el = {f"s_{i}": np.full(n, float(p.s0[i])) for i in range(3)}
        el.update({f"v_{i}": z for i in range(3)})
        el.update({f"phi_{m}": np.full(n, p.phi0[m] * DEG) for m in range(2)})
        el.update({f"w_{m}": z for m in range(2)})
        el.update({f"xit_{i}": z for i in range(3)})
        el.update({f"xiz_{i}": z for i in range(3)})
        el.update({"xo": xy[:, 0], "yo": xy[:, 1], "vxo": z, "vyo": z, "th": np.full(n, (obj.theta if obj else 0.0) * DEG),
                   "om": z, "zo": z, "vz": z, "sup": np.full(n, sup), "dropped": np.zeros(n, dtype=bool),
                   "zlift": np.full(n, math.nan if sup or obj is None else 0.0)})
        x.q = x.layout("q").pack(el, n)
        self.refresh(x, sense=False)
        if obj is not None:
            # each member's own fingertips (their depth depends on its lock draws)
            z0 = [x.get("kin", f"z_{i}") for i in range(3)]
            x.set("d", "zc0", ((z0[0] + z0[1]) + z0[2]) * (1.0 / 3.0) if obj.level is None else obj.level)
        zero = 0.0 if scalar else np.zeros(n)
        x.tch = [zero] * 3 if scalar else [np.zeros((3, n))]
        x.was_high = [_mode(np.full(n, p.s0[i] >= p.rebend_below), scalar) for i in range(3)]
        x.pending = [_mode(np.zeros(n, dtype=bool), scalar) for _ in range(3)]
        x.touch_t0 = [_mode(np.full(n, math.nan), scalar) for _ in self.touches]
        x.ni = CHUNK
        x.noise = [0.0] * 6 if scalar else [np.zeros((3, n)), np.zeros((3, n))]
        self._draw_noise(x)
        self._sense(x)
        return x

    # ------------------------------------------------------------------ noise
    def _draw_noise(self, x: HandState) -> None:
        """Advance the load cell's per-tick noise: white n(t) and the drift random walk d(t), 3 fingers each.

        Each member's standard normals come from its own noise stream in chunks of CHUNK ticks (3 white, 3 drift
        increments per tick); the drift is the running sum of its increments."""
        p = self.params
        scalar = x.n == 1
        if x.ni >= CHUNK:
            W = np.stack([g.standard_normal((CHUNK, 6)) for g in x.noise_gen], axis=2)     # (CHUNK, 6, n)
            if p.deterministic:
                W[:] = 0.0
            drift0 = np.array(x.noise[3:6])[:, None] if scalar else x.noise[1]                 # (3, n)
            white = p.noise_sd * W[:, 0:3, :]
            drift = drift0 + np.cumsum(p.drift_step * W[:, 3:6, :], axis=0)
            buf = np.concatenate([white, drift], axis=1)                                     # (CHUNK, 6, n)
            x.wbuf = buf[:, :, 0].tolist() if scalar else buf
            x.ni = 0
        row = x.wbuf[x.ni]
        x.noise = row if scalar else [row[0:3], row[3:6]]
        x.ni += 1

    # ------------------------------------------------------------------ outputs
    def output(self, t, x, *u):
        scalar = x.n == 1
        a_v = 0.0 if self.params.deterministic else self.params.vibration
        d = x.d
        if scalar:
            noise = x.noise + (self._vibration(t, x, a_v) if a_v else [0.0, 0.0, 0.0])
        else:
            lay = x.layout("d")
            vib = a_v * np.sin(lay.get(d, "vib_w") * t + d[lay.where["vib_ph_0"][0]]) if a_v else np.zeros((3, x.n))
            noise = [x.noise[0], x.noise[1], vib]
        y = (self._kernels.get(("outputs", scalar, False, False, False)) or self.kernel("outputs", scalar))(
            x.q, d, x.kin, x.sense, noise, x.tch)
        k = _N_PLAIN
        if scalar:
            array = np.array            # the fingertips (x, y, z) and the object pose
            return (*y[:k], array((y[k], y[k + 3], y[k + 6])), array((y[k + 1], y[k + 4], y[k + 7])),
                    array((y[k + 2], y[k + 5], y[k + 8])), array(y[k + 9:k + 13]), *y[k + 13:])
        # ensemble: (3, n) arrays per per-finger output; the fingertips (x, y, z) as (n, 3) per finger
        tips = np.stack(y[_OX:_OX + 3], axis=2)                                          # (3, n, 3)
        obj = np.stack(y[_OX + 3:_OX + 7], axis=1)
        lay = LAYOUTS["outputs", False]
        return (*lay.unpack(y, 0, _OX), tips[0], tips[1], tips[2], obj, *lay.unpack(y, _OX + 7))

    def _vibration(self, t, x: HandState, a_v: float) -> list:
        """A single run's vibration a_v sin(w_v t + ph_i) of the three load cells at t.

        The ticks t = k dt come in order, so the sines of CHUNK ticks are computed by one numpy call (the same
        operations, element by element, as one call per tick: the same bits); a t off that table (a block
        running at a multiple of the base step, a plant stepped by hand) is computed alone."""
        i = x.vi
        if i >= len(x.vib_t) or x.vib_t[i] != t:
            k = round(t / self.dt)
            T = np.arange(k, k + CHUNK) * self.dt
            if T[0] != t:
                T = np.array([t])
            d = x.d
            vw = d[_DI1["vib_w"]]
            ph = np.array([d[_DI1["vib_ph_0"]], d[_DI1["vib_ph_1"]], d[_DI1["vib_ph_2"]]])
            x.vib_rows = (a_v * np.sin(vw * T[:, None] + ph)).tolist()
            x.vib_t = T.tolist()
            i = 0
        x.vi = i + 1
        return x.vib_rows[i]

    # ------------------------------------------------------------------ update
    def update(self, t, x, u1, u2, u3, ur1, ur3, fx, fy, t1, t2, t3, lift):
        scalar = x.n == 1
        ops = _SCALAR if scalar else _ENSEMBLE
        ql = LAYOUTS["q", scalar]
        q = x.q
        tch = [t1, t2, t3]
        if self.touches:
            tch = self._touch_events(t, x, tch, ops)
        fex, fey = self._external_force(t, x, fx, fy)
        if scalar:
            x.tch = tch
            inp = [u1, u2, u3, ur1, ur3, *tch, fex, fey]
        else:
            x.tch = [_fw(*tch)]
            inp = [_fw(u1, u2, u3), _fw(ur1, ur3), x.tch[0], fex, fey]
        contact = moving = False
        if self.has_obj:
            self._support(t, x, lift, ops)
            # a fingertip touching now needs the contact path anyway; else the geometric bound decides
            tc = x.sense[9:12] if scalar else x.sense[3]
            contact = self.always_contact or (tc[0] or tc[1] or tc[2] if scalar else bool(tc.any())) or ops.any(
                (self._kernels.get(("possible", scalar, False, False, False)) or self.kernel("possible", scalar))(
                    q, x.kin, inp)[0])
            # the object needs integrating unless it rests on its support, untouched and unpushed
            if scalar:
                iv = _QV[True]
                moving = contact or fex != 0.0 or fey != 0.0 or not q[_QS[True]] or q[iv[0]] != 0.0 or \
                    q[iv[1]] != 0.0 or q[iv[2]] != 0.0 or q[iv[3]] != 0.0 or q[iv[4]] != 0.0
            else:
                moving = contact or ops.any(fex != 0.0) or ops.any(fey != 0.0) or \
                    ops.any(q[_QS[False]] ^ True) or any(ops.any(q[k] != 0.0) for k in _QV[False])
        if scalar:
            rot = contact or ur1 != 0.0 or ur3 != 0.0 or q[_W0] != 0.0 or q[_W1] != 0.0
        else:
            rot = contact or ops.any(ur1 != 0.0) or ops.any(ur3 != 0.0) or ops.any(q[_WE] != 0.0)
        step = self._kernels.get(("step", scalar, contact, rot, moving)) or \
            self.kernel("step", scalar, contact, rot, moving)
        x.q = step(q, x.d, x.kin, inp)
        if scalar and x.ni < CHUNK:        # the common case of _draw_noise, inline
            x.noise = x.wbuf[x.ni]
            x.ni += 1
        else:
            self._draw_noise(x)
        self._bends(x, ops)
        self.refresh(x, rotated=rot)
        return x

    def refresh(self, x: HandState, sense: bool = True, rotated: bool = True) -> HandState:
        """Recompute the kinematic map (and the contact forces) from the state, e.g. after ``x.set``;
        ``rotated=False`` keeps the fingers' headings (the joints did not move)."""
        scalar = x.n == 1
        if not x.kin:
            rotated = True
        x.kin = (self._kernels.get(("kinematics", scalar, False, rotated, False)) or
                 self.kernel("kinematics", scalar, ROT=rotated))(x.q, x.d, x.kin or _NO_KIN[scalar])
        if sense:
            self._sense(x)
        return x

    def _sense(self, x: HandState) -> None:
        """Contact forces at the current state, and the dropped flag (latched once unsupported and untouched)."""
        scalar = x.n == 1
        if not self.has_obj:
            if scalar:
                x.sense = [0.0] * 9 + [False] * 3
            else:
                x.sense = [np.zeros((3, x.n))] * 3 + [np.zeros((3, x.n), dtype=bool)]
            return
        x.sense = (self._kernels.get(("sense", scalar, False, False, False)) or self.kernel("sense", scalar))(
            x.q, x.d, x.kin)
        tc = x.sense[9:12] if scalar else x.sense[3]
        q = x.q
        untouched = (tc[0] | tc[1] | tc[2]) ^ True
        qd, qs = _QD[scalar], _QS[scalar]
        q[qd] = q[qd] | ((q[qs] ^ True) & untouched)

    def _support(self, t, x, lift, ops) -> None:
        sp = self.params.support
        if sp is None:
            return
        q, sc = x.q, ops.scalar
        sup = q[_QS[sc]]
        off = sp.remove_at is not None and t >= sp.remove_at - 1e-6 * self.dt
        new = sup & (not off) & ((lift > 0.5) ^ True)
        removed = sup & (new ^ True)
        if ops.any(removed):
            q[_QZL[sc]] = ops.where(removed, q[_QZ[sc]], q[_QZL[sc]])
        q[_QS[sc]] = new

    def _external_force(self, t, x, fx, fy):
        """The push of ``disturbance`` (ramp up, hold, ramp down, along the member's direction) plus Fx, Fy."""
        dist = self.params.disturbance
        if dist is None or not self.has_obj:
            return fx, fy
        t0, t1, rp = dist.start, dist.stop, dist.ramp
        if rp > 0:
            prof = min(max((t - t0) / rp, 0.0), 1.0) - min(max((t - t1) / rp, 0.0), 1.0)
        else:
            prof = float(t0 <= t < t1)
        if prof == 0.0:
            return fx, fy
        F = dist.force * prof
        sc = x.n == 1
        return F * x.d[_DX[sc]] + fx, F * x.d[_DY[sc]] + fy

    def _touch_events(self, t, x, tch, ops):
        """Configured touches: a half-sine force opposing finger i's motion, from the first tick with s_i >= at."""
        tch = list(tch)
        ql = x.layout("q")
        for j, (i, at, peak, dur) in enumerate(self.touches):
            t0 = x.touch_t0[j]
            trig = (t0 != t0) & (ql.get(x.q, f"s_{i}") >= at)
            if ops.any(trig):
                t0 = x.touch_t0[j] = ops.where(trig, t, t0)
            tau = (t - t0) * (1.0 / dur)
            act = (tau >= 0.0) & (tau <= 1.0)
            if ops.any(act):
                f = peak * np.sin(math.pi * ops.where(act, tau, 0.0))
                f = ops.where(act, float(f) if ops.scalar else f, 0.0)
                tch[i] = tch[i] + f
        return tch

    def _bends(self, x: HandState, ops) -> None:
        """Per-bend lock draws: a bend starts when s rises again after having fallen below ``rebend_below``."""
        p = self.params
        rb = p.rebend_below
        ql, dl = x.layout("q"), x.layout("d")
        q = x.q
        if ops.scalar:
            if q[_S1[0]] >= rb and q[_S1[1]] >= rb and q[_S1[2]] >= rb:     # every finger is bending
                x.was_high = [True] * 3
                return
        elif bool((q[_SE] >= rb).all()):       # every finger of every member is bending
            x.was_high = [_TRUE] * 3
            return
        for i in range(3):
            s = ql.get(x.q, f"s_{i}")
            low = s < rb
            if not ops.any(low):
                x.was_high[i] = True if ops.scalar else np.ones(x.n, dtype=bool)
                continue
            fell = x.was_high[i] & low
            x.pending[i] = x.pending[i] | fell
            x.was_high[i] = x.was_high[i] & (fell ^ True)
            start = x.pending[i] & (ql.get(x.q, f"v_{i}") > 0.0)
            if ops.any(start):
                members = [0] if ops.scalar else np.flatnonzero(start).tolist()
                sL, lockf = per_bend_draws(p, i, [x.lock_gen[k][i] for k in members])
                if ops.scalar:
                    dl.set(x.d, f"sL_{i}", float(sL[0]))
                    dl.set(x.d, f"lockf_{i}", float(lockf[0]))
                else:
                    a, b = dl.get(x.d, f"sL_{i}").copy(), dl.get(x.d, f"lockf_{i}").copy()
                    a[members], b[members] = sL, lockf
                    dl.set(x.d, f"sL_{i}", a)
                    dl.set(x.d, f"lockf_{i}", b)
                x.pending[i] = x.pending[i] & (start ^ True)
            x.was_high[i] = x.was_high[i] | (low ^ True)


#: generated kernels by (name, constants): (source, function)
_COMPILED: dict = {}
_W0, _W1 = LAYOUTS["q", True].where["w_0"][0], LAYOUTS["q", True].where["w_1"][0]
_WE = LAYOUTS["q", False].where["w_0"][0]
_SE = LAYOUTS["q", False].where["s_0"][0]
_S1 = [LAYOUTS["q", True].where[f"s_{i}"][0] for i in range(3)]


def _plain(group: str, name: str) -> tuple:
    """(ensemble slot, single-run slot) of a group's plain element (one value per member in both modes), to be
    indexed by ``scalar``."""
    (k1, j1), (k2, j2) = LAYOUTS[group, True].where[name], LAYOUTS[group, False].where[name]
    assert j1 is None and j2 is None, name
    return k2, k1


_QS, _QD, _QZ, _QZL = (_plain("q", nm) for nm in ("sup", "dropped", "zo", "zlift"))
_QV = tuple(zip(*(_plain("q", nm) for nm in ("vxo", "vyo", "om", "vz", "zo"))))
_DX, _DY = _plain("d", "dirx"), _plain("d", "diry")
#: a placeholder kinematic map for the first evaluation (every slot computed)
_NO_KIN = {True: [0.0] * LAYOUTS["kin", True].size, False: [0.0] * LAYOUTS["kin", False].size}
_TRUE = True
_DI1 = {nm: k for nm, (k, _) in LAYOUTS["d", True].where.items()}
#: ensemble outputs kernel: index of its X slot (then Y, z, xo, yo, zo, thd)
_OX = LAYOUTS["outputs", False].group.index("X[*]")


def _mode(v: np.ndarray, scalar: bool):
    """A (n,) array as the slot value of the mode: its one element as a Python scalar, or a contiguous copy."""
    v = np.asarray(v)
    return v.tolist()[0] if scalar else np.ascontiguousarray(v).copy()


def _constants(p: HandParams, dt: float) -> dict:
    """The constants the physics description names, from the parameters and the control step dt (s)."""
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
        "PHI_LO": rot.lower * DEG, "PHI_HI": rot.upper * DEG,
        "B_L": p.b_L, "KSP": list(p.k_sp), "KPRE": list(p.k_pre), "KPOST": list(p.k_post),
        "RES_E": p.res_E, "INV_RES_E": 1.0 / p.res_E, "RES_L": p.res_L, "INV_RES_L": 1.0 / p.res_L,
        "RES_A": p.res_A, "INV_RES_A": 1.0 / p.res_A, "L_RANGE": p.L_range, "INV_DEG": 1.0 / DEG,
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


def _signature():
    params = [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    for name, default in signature_defaults().items():
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default))
    return inspect.Signature(params)


HandPlant.__init__.__signature__ = _signature()
HandPlant.__doc__ = """The lumped Jinki hand: three self-locking lead-screw fingers, load cells, rotation joints, an object.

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
(``blocks/hand/physics.py``) compiled into a float kernel for single runs and a numpy kernel for ensembles, bit for
bit the same; ``generated_source`` holds the kernels.

""" + parameters_doc()
