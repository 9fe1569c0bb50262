"""The lumped Jinki hand (SPEC section 2): three lead-screw fingers with a self-lock, two rotation joints, an object.

Model (units: mm, N, s, rad inside; deg at the angle ports; V for motor commands)
------------------------------------------------------------------------------
Per finger i (state s_i, v_i: lead-screw position and speed):

- Kinematics (SPEC 2.1): q1 = k1*smin(s, s_L), q2 = k2*(s - smin(s, s_L)) with the softplus smooth minimum
  smin(a, b) = b - w*log(1 + exp((b - a)/w)) (w = ``smin_width``); r = L1 sin q1 + L2 sin(q1+q2),
  z = L1 cos q1 + L2 cos(q1+q2); planar fingertip X_i = B_i + r h_i(phi_i). ``s - smin`` is also the smooth
  max(0, s - s_L) used by q2 and by the return spring.
- Actuator (SPEC 2.2): u = sat(u_cmd, +-u_max); m_eq dv/dt = G_F u - B_emf v - F_load - F_f with
  F_load = F_grav(s) + (dr/ds) F_tip + (dz/ds) F_z and the self-locking Coulomb friction
  F_f in (mu_sl |F_load| + F_c0) * Sign(v). Friction and back-EMF are integrated *implicitly* per sub-step
  (time stepping): with p = m_eq v/h + G_F u - F_load and F_max = mu_sl |F_load| + F_c0 the sub-step sticks
  (v+ = 0) exactly when |p| <= F_max, i.e. Karnopp's stick condition |F_a - F_load| <= F_f,max at rest,
  and otherwise v+ = (p - F_max sign p)/(m_eq/h + B_emf). This lands on v = 0 exactly, so no velocity dead band
  is needed, and it is stable for any sub-step (stick/slip is the stiff part). Because mu_sl > 1 the load alone
  never moves the screw.
- Self-lock (SPEC 2.3): s_L = mu_L,i + clip(N(0, lock_sd^2), +-lock_clip), drawn again for each bend (a bend
  starts when s rises again after having fallen below ``rebend_below`` mm); lambda = (1 + tanh((s - s_L)/w_L))/2.
- Load cell (SPEC 2.4): L_true = g_i F_grav + lambda [dL_i + k_sp,i (s - smin)] + b_L v + split(s) (dr/ds F_tip
  + dz/ds F_z), split = k_pre (1 - lambda) + k_post lambda (so the contact gain is K_c = split*dr/ds);
  L = Q_0.01(sat(L_true + o_run + d(t) + n(t) + a_v sin(2 pi f_v t + phase), +-L_range)).
  E = Q_0.01(s - s_home), A_m = Q_0.1(phi_m in deg).
- Rotation joints m = 1, 3 (SPEC 2.5): J_r dw/dt = k_r u_r - b_r w + tau_c, tau_c the generalized force of the
  contact on the finger (virtual work, r dh/dphi . F_on_finger; SPEC's cross product with the sign that makes
  positive u_r open both fingers), rigid stops at [lower, upper]; damping implicit.
- Object (SPEC 2.6): a vertical cylinder (x, y, theta, z; z down, 0 = resting on the support). Contact per finger:
  delta = R_o + r_t - |X_i - x_o|, f_n = max(0, k_c delta + c_c d(delta)/dt) when delta > 0; tangential
  (planar-tangent and vertical) bristle friction f = sat_{mu f_n}(k_t xi + c_t d(xi)/dt). The support carries
  the weight while present (planar Coulomb friction mu_tab N, a torsional one mu_tab N 2R/3, solved implicitly
  like the screw) and is removed at ``support.remove_at`` or when the ``lift`` input is true.

Sub-stepping: ``substeps`` semi-implicit Euler steps of h = dt/substeps per control step. The kinematic map
(F_grav, dr/ds, dz/ds, the fingertip Jacobians) is evaluated exactly at the start of every control step and the
fingertip positions move along it to first order inside the step (the error is (d2r/ds2) (v dt)^2/2 < 1e-5 mm);
the contact, friction, bristle and support forces are evaluated at every sub-step. Sensors read the state only
(no feedthrough): the load cell sees the forces acting at the end of the previous step.

Randomness (all from the per-member streams, so member k alone is bit-identical to member k of an ensemble): at
``init`` the per-run draws (gravity gain, lock amplitude, zeroing error o_run, s_home, vibration f_v and phase,
first lock positions, object offset, push direction); then one stream per finger for the per-bend lock draws and
one stream for the per-tick noise (white noise and drift increments, drawn in chunks).
"""

from __future__ import annotations

import difflib
import math

import numpy as np

from sim.block import Block, Port, check_finite, check_int, check_nonnegative, check_positive, check_vector
from sim.errors import ParameterError

__all__ = ["HandPlant", "FINGER_BASES", "finger_kinematics"]

G = 9.81                                    # m/s^2
DEG = math.pi / 180.0

#: rotation-axis positions B_1, B_2, B_3 in the palm plane (mm), SPEC 2.1
FINGER_BASES = ((-45.0, 90.0), (0.0, -90.0), (45.0, 90.0))

_BASES = np.array(FINGER_BASES)[None, :, :]

_SENSOR_PORTS = ("E1", "E2", "E3", "L1", "L2", "L3", "A1", "A3")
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
    return out


_N_SCALAR_OUT = 8 + 3 * len(_TRUTH3) + 2

_DEFAULTS = {
    "object": {"radius": 30.0, "mass": 0.3, "position": [0.0, 0.0], "spread": 5.0, "theta": 0.0, "height": 80.0,
               "level": None, "floor": 100.0},
    "contact": {"k": 5.0, "c": 0.02, "mu": 0.6, "k_t": 2.0, "c_t": 0.01},
    "support": {"mu": 0.3, "remove_at": None},
    "disturbance": {"force": 12.0, "start": 0.0, "stop": 2.2, "ramp": 0.2, "direction": 90.0,
                    "direction_spread": 20.0},
    "rotation": {"J": 2e-3, "b": 0.6, "k": 0.2, "u_max": 3.0, "lower": 0.0, "upper": 100.0, "mu_sl": 1.1,
                 "T_c0": 0.01},
    "touch": {"finger": 1, "at": 25.0, "peak": 2.5, "duration": 0.4},
}


def _nested(block, pname: str, value, defaults: dict) -> dict:
    """A dict parameter merged over its defaults, with near-miss suggestions for unknown keys."""
    if not isinstance(value, dict):
        raise ParameterError(f"{type(block).__name__}: {pname} must be a mapping with keys "
                             f"{', '.join(defaults)}, got {value!r}")
    for key in value:
        if key not in defaults:
            near = difflib.get_close_matches(str(key), list(defaults), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (keys: {', '.join(defaults)})"
            raise ParameterError(f"{type(block).__name__}: {pname}.{key}: unknown key{hint}")
    return {**defaults, **value}


def _per_finger(block, pname: str, value, count: int = 3) -> np.ndarray:
    """A number (same for every finger) or a list of ``count`` numbers."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.full(count, check_finite(block, pname, value))
    return check_vector(block, pname, value, length=count)


def finger_kinematics(s, s_lock, L1, L2, k1, k2, w):
    """Nominal-form finger kinematics (SPEC 2.1): returns (r, z, dr/ds, dz/ds, q1, q12, smax, dsmin/ds).

    Works on numpy arrays (broadcasting); angles in rad, lengths in mm. ``smax`` is the smooth max(0, s - s_lock).
    """
    t = (s_lock - s) * (1.0 / w)
    sp = np.logaddexp(0.0, t)
    smin = s_lock - w * sp
    sig = np.exp(t - sp)                    # d smin / ds = sigmoid(t)
    q1 = k1 * smin
    smax = s - smin
    q12 = q1 + k2 * smax
    dq1 = k1 * sig
    dq12 = k2 + (k1 - k2) * sig
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    r = L1 * s1 + L2 * s12
    z = L1 * c1 + L2 * c12
    drds = L1 * c1 * dq1 + L2 * c12 * dq12
    dzds = -(L1 * s1 * dq1 + L2 * s12 * dq12)
    return r, z, drds, dzds, q1, q12, smax, sig, dq1, dq12


class HandPlant(Block):
    """The lumped Jinki hand of SPEC section 2: three self-locking lead-screw fingers, load cells, rotation joints, object.

    Inputs (all default to 0, so a diagram wires only what it drives): ``u1, u2, u3`` lead-screw motor commands
    (V, saturated at +-u_max), ``ur1, ur3`` rotation motor commands (V), ``Fx, Fy`` an external force on the object
    centre (N, added to ``disturbance``), ``touch1..3`` a force on fingertip i opposing its motion (N, added to
    ``touches``), ``lift`` (> 0.5 removes the support).

    Outputs, sensors (quantized, what a controller may read): ``E1..3`` (mm), ``L1..3`` (N), ``A1, A3`` (deg).
    Ground truth (for tests and reports): ``s1..3`` ``v1..3`` ``lock1..3`` ``lam1..3`` ``fn1..3`` ``Ftip1..3``,
    the load-cell decomposition ``Lgrav1..3 + Llock1..3 + Ldrag1..3 + Lcontact1..3 + Lnoise1..3`` (= L before
    quantization and saturation), ``phi1, phi3`` (deg), fingertip centres ``X1..3`` = (x, y, z) mm and the object
    pose ``obj`` = (x, y, z mm, theta deg), ``slip`` (mm the object slid down since the support was removed),
    ``dropped`` (true once the object is unsupported and no fingertip touches it; latched), ``touching1..3``.
    No output reads an input at the same tick.

    Per-finger parameters take one number (all fingers) or a list of three. The defaults are SPEC 2's.

    Parameters
    ----------
    substeps : int
        Semi-implicit Euler sub-steps per control step (SPEC: 10, i.e. 0.1 ms at 1 kHz).
    link_lengths : list
        [[L1, L2], [L1, L2], [L1, L2]] proximal and distal link lengths per finger, mm.
    tip_radius : float
        Fingertip sphere radius r_t, mm.
    kappa1 : float
        Proximal joint gain before the lock, deg per mm of screw travel (35/45).
    kappa2 : float
        Distal joint gain after the lock, deg/mm (50/15).
    smin_width : float
        Width of the smooth minimum smin(s, s_L) in q1, mm.
    stroke : float
        Lead-screw travel between the hard stops [0, stroke], mm.
    s0 : float or list
        Initial screw positions, mm (0: straight fingers).
    phi0 : list
        Initial rotation angles [phi1, phi3], deg.
    u_max : float
        Lead-screw command saturation, V.
    G_F : float
        Motor thrust gain k_t G/R, N/V (125.66).
    B_emf : float
        Back-EMF damping k_t k_e G^2/R, N per mm/s (31.58).
    m_eq : float
        Reflected inertia J_m G^2, kg (1263.3).
    mu_sl : float
        Self-locking friction coefficient (> 1: not backdrivable).
    F_c0 : float
        Load-independent screw friction, N.
    link_masses : list
        [m1, m2] link masses, kg, with centres ``link_centres`` from their joints.
    link_centres : list
        [c1, c2] centre-of-mass distances from the joints, mm.
    lock_mean : float or list
        Mean lock position mu_L per finger, mm (44.6, 45.4, 45.0).
    lock_sd : float
        Standard deviation of the per-bend lock draw, mm.
    lock_clip : float
        Truncation of the lock draw, +- mm: a true truncated normal (out-of-range draws are drawn again). Every
        other per-run Gaussian draw is truncated at +- 3 sd the same way.
    lock_width : float
        Width w_L of the tanh lock ramp, mm.
    rebend_below : float
        A new bend (new lock draw) starts when s rises again after falling below this, mm.
    lock_step : float or list
        Load-cell step dL_lock at the lock per finger, N (1.5, 1.8, 1.3).
    lock_step_sd : float
        Relative per-bend spread of dL_lock (x(1 + N(0, sd^2))).
    lock_step_clip : float
        Truncation of the relative lock-step draw, +- (resampled, not clipped; 0.2).
    gravity_gain : float or list
        Load-cell gravity gain g_i per finger (1.00, 1.06, 0.95).
    gravity_gain_sd : float
        Relative per-run spread of g_i.
    k_sp : float or list
        Return-spring slope after the lock per finger, N/mm (0.05, 0.06, 0.045).
    k_pre : float or list
        Share of the screw's contact load seen by the load cell before the lock (1.00, 1.03, 0.97).
    k_post : float or list
        The same after the lock (0.70, 0.66, 0.73).
    b_L : float
        Linkage viscous drag seen by the load cell, N per mm/s.
    zero_sd : float
        Zeroing error o_run of the load cell per run, N (sd).
    drift_step : float
        Random-walk drift of the load cell, N per control step (sd).
    noise_sd : float
        White noise of the load cell, N (sd).
    vibration : float
        Hand-vibration amplitude a_v on the load cells, N.
    vibration_freq : list
        [low, high] of the uniform per-run vibration frequency f_v, Hz.
    home_sd : float
        Encoder zeroing error s_home per run, mm (sd).
    res_E : float
        Encoder resolution, mm.
    res_L : float
        Load-cell resolution, N.
    res_A : float
        Rotation-encoder resolution, deg.
    L_range : float
        Load-cell saturation, +- N.
    deterministic : bool
        True switches every random draw and every noise term off (nominal locks, gains, no noise); the
        quantization stays.
    rotation_self_lock : bool
        True makes the rotation joints self-locking (Karnopp friction rotation.mu_sl |tau_c| + rotation.T_c0
        against the contact torque tau_c, like the screw): an uncontrolled joint then holds. False (default):
        backdrivable.
    object : dict or None
        The cylinder: {radius: mm (30), mass: kg (0.3), position: [x, y] mm ([0, 0]), spread: +- mm uniform per-run
        offset of the position (5), theta: deg (0), height: mm (80; a fingertip touches the cylinder only while
        its centre's depth lies within the height), level: depth of the cylinder's centre below the palm at the
        start, mm (null: the mean fingertip depth at the start), floor: mm below the support where a dropped
        object comes to rest (100)}. null: no object (finger-bend runs).
    contact : dict
        Fingertip contact: {k: N/mm (5), c: N s/mm (0.02), mu: friction (0.6), k_t: bristle N/mm (2),
        c_t: bristle N s/mm (0.01)}.
    support : dict or None
        The table under the object: {mu: Coulomb friction (0.3), remove_at: time the support is removed, s, or
        null (only the ``lift`` input removes it)}. null: no support at all.
    disturbance : dict or None
        External push at the object centre: {force: N (12), start: s, stop: s, ramp: s (0.2), direction: deg in
        the palm plane (90 = +y), direction_spread: +- deg uniform per run (20)}. The force ramps up over
        ``ramp`` from ``start``, holds, and ramps down over ``ramp`` from ``stop``. null: none.
    touches : list
        Human touches (Fig. 7): a list of {finger: 1..3, at: screw position that triggers it, mm, peak: N,
        duration: s}; each is a half-sine fingertip force opposing the motion, starting at the first control
        step at which s_finger >= at.
    rotation : dict
        Rotation joints: {J: kg m^2 (2e-3), b: N m s/rad (0.6), k: N m/V (0.2), u_max: V (3), lower: deg (0),
        upper: deg (100), mu_sl: self-locking friction coefficient (1.1) and T_c0: N m (0.01), used only with
        rotation_self_lock}.
    """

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

    def __init__(self, *, substeps: int = 10,
                 link_lengths: list = ((70.0, 50.0), (71.0, 49.0), (69.0, 51.0)), tip_radius: float = 8.0,
                 kappa1: float = 35.0 / 45.0, kappa2: float = 50.0 / 15.0, smin_width: float = 0.1,
                 stroke: float = 60.0, s0=0.0, phi0: list = (20.0, 20.0),
                 u_max: float = 3.0, G_F: float = 0.01 * (2 * math.pi * 4 / 1e-3) / 2.0,
                 B_emf: float = 0.01 * 0.01 * (2 * math.pi * 4 / 1e-3) ** 2 / 2.0 / 1000.0,
                 m_eq: float = 2e-6 * (2 * math.pi * 4 / 1e-3) ** 2, mu_sl: float = 1.1, F_c0: float = 5.0,
                 link_masses: list = (0.08, 0.05), link_centres: list = (35.0, 25.0),
                 lock_mean=(44.6, 45.4, 45.0), lock_sd: float = 0.4, lock_clip: float = 0.8,
                 lock_width: float = 0.25, rebend_below: float = 5.0,
                 lock_step=(1.5, 1.8, 1.3), lock_step_sd: float = 0.1, lock_step_clip: float = 0.2,
                 gravity_gain=(1.00, 1.06, 0.95), gravity_gain_sd: float = 0.03,
                 k_sp=(0.05, 0.06, 0.045), k_pre=(1.00, 1.03, 0.97), k_post=(0.70, 0.66, 0.73),
                 b_L: float = 0.02, zero_sd: float = 0.03, drift_step: float = 5e-4, noise_sd: float = 0.03,
                 vibration: float = 0.015, vibration_freq: list = (20.0, 40.0), home_sd: float = 0.02,
                 res_E: float = 0.01, res_L: float = 0.01, res_A: float = 0.1, L_range: float = 200.0,
                 deterministic: bool = False, rotation_self_lock: bool = False,
                 object: dict | None = None, contact: dict | None = None, support: dict | None = {},
                 disturbance: dict | None = None, touches: list = (), rotation: dict | None = None):
        self.substeps = check_int(self, "substeps", substeps, minimum=1)
        ll = np.asarray(link_lengths, dtype=float) if _is_num_matrix(link_lengths) else None
        if ll is None or ll.shape != (3, 2) or not np.all(np.isfinite(ll)) or not np.all(ll > 0):
            raise self.error(f"link_lengths must be three [L1, L2] pairs of positive mm, got {link_lengths!r}")
        self.L1, self.L2 = ll[:, 0].copy(), ll[:, 1].copy()
        self.r_t = check_nonnegative(self, "tip_radius", tip_radius)
        self.k1 = check_positive(self, "kappa1", kappa1) * DEG
        self.k2 = check_positive(self, "kappa2", kappa2) * DEG
        self.w_s = check_positive(self, "smin_width", smin_width)
        self.stroke = check_positive(self, "stroke", stroke)
        self.s0 = _per_finger(self, "s0", s0)
        if np.any(self.s0 < 0) or np.any(self.s0 > self.stroke):
            raise self.error(f"s0 must lie in [0, stroke={self.stroke}] mm, got {list(self.s0)}")
        self.phi0 = check_vector(self, "phi0", phi0, length=2)
        self.u_max = check_positive(self, "u_max", u_max)
        self.G_F = check_positive(self, "G_F", G_F)
        self.B_emf = check_nonnegative(self, "B_emf", B_emf)
        self.m_eq = check_positive(self, "m_eq", m_eq)
        self.mu_sl = check_nonnegative(self, "mu_sl", mu_sl)
        self.F_c0 = check_nonnegative(self, "F_c0", F_c0)
        lm = check_vector(self, "link_masses", link_masses, length=2)
        lc = check_vector(self, "link_centres", link_centres, length=2)
        if np.any(lm < 0):
            raise self.error(f"link_masses must be >= 0 kg, got {list(lm)}")
        self.link_masses, self.link_centres = lm, lc
        self.lock_mean = _per_finger(self, "lock_mean", lock_mean)
        self.lock_sd = check_nonnegative(self, "lock_sd", lock_sd)
        self.lock_clip = check_nonnegative(self, "lock_clip", lock_clip, allow_inf=True)
        if np.any(self.lock_mean - self.lock_clip <= 0) or np.any(self.lock_mean + self.lock_clip >= self.stroke):
            raise self.error(f"lock_mean +- lock_clip must lie inside (0, stroke={self.stroke}) mm, got "
                             f"{list(self.lock_mean)} +- {self.lock_clip}")
        self.w_L = check_positive(self, "lock_width", lock_width)
        self.rebend_below = check_nonnegative(self, "rebend_below", rebend_below)
        if np.any(self.lock_mean - self.lock_clip <= self.rebend_below):
            raise self.error(f"rebend_below ({self.rebend_below} mm) must lie below every lock position")
        self.lock_step = _per_finger(self, "lock_step", lock_step)
        self.lock_step_sd = check_nonnegative(self, "lock_step_sd", lock_step_sd)
        self.lock_step_clip = check_nonnegative(self, "lock_step_clip", lock_step_clip, allow_inf=True)
        if self.lock_step_clip >= 1.0:
            raise self.error(f"lock_step_clip must be < 1 (the step keeps its sign), got {self.lock_step_clip}")
        self.gravity_gain = _per_finger(self, "gravity_gain", gravity_gain)
        self.gravity_gain_sd = check_nonnegative(self, "gravity_gain_sd", gravity_gain_sd)
        self.k_sp = _per_finger(self, "k_sp", k_sp)
        self.k_pre = _per_finger(self, "k_pre", k_pre)
        self.k_post = _per_finger(self, "k_post", k_post)
        self.b_L = check_finite(self, "b_L", b_L)
        self.zero_sd = check_nonnegative(self, "zero_sd", zero_sd)
        self.drift_step = check_nonnegative(self, "drift_step", drift_step)
        self.noise_sd = check_nonnegative(self, "noise_sd", noise_sd)
        self.vibration = check_nonnegative(self, "vibration", vibration)
        vf = check_vector(self, "vibration_freq", vibration_freq, length=2)
        if not 0 <= vf[0] <= vf[1]:
            raise self.error(f"vibration_freq must be [low, high] with 0 <= low <= high Hz, got {list(vf)}")
        self.vibration_freq = vf
        self.home_sd = check_nonnegative(self, "home_sd", home_sd)
        self.res_E = check_positive(self, "res_E", res_E)
        self.res_L = check_positive(self, "res_L", res_L)
        self.res_A = check_positive(self, "res_A", res_A)
        self.L_range = check_positive(self, "L_range", L_range, allow_inf=True)
        if not isinstance(deterministic, (bool, np.bool_)):
            raise self.error(f"deterministic must be true or false, got {deterministic!r}")
        self.deterministic = bool(deterministic)
        if not isinstance(rotation_self_lock, (bool, np.bool_)):
            raise self.error(f"rotation_self_lock must be true or false, got {rotation_self_lock!r}")
        self.rot_lock = bool(rotation_self_lock)

        # ---- object, contact, support, disturbance, touches, rotation
        if object is None:
            self.obj = None
        else:
            o = _nested(self, "object", object, _DEFAULTS["object"])
            self.obj = {
                "radius": check_positive(self, "object.radius", o["radius"]),
                "mass": check_positive(self, "object.mass", o["mass"]),
                "position": check_vector(self, "object.position", o["position"], length=2),
                "spread": check_nonnegative(self, "object.spread", o["spread"]),
                "theta": check_finite(self, "object.theta", o["theta"]),
                "height": check_positive(self, "object.height", o["height"]),
                "level": None if o["level"] is None else check_finite(self, "object.level", o["level"]),
                "floor": check_positive(self, "object.floor", o["floor"]),
            }
        c = _nested(self, "contact", {} if contact is None else contact, _DEFAULTS["contact"])
        self.kc = check_nonnegative(self, "contact.k", c["k"])
        self.cc = check_nonnegative(self, "contact.c", c["c"])
        self.mu = check_nonnegative(self, "contact.mu", c["mu"])
        self.kt = check_positive(self, "contact.k_t", c["k_t"])
        self.ct = check_nonnegative(self, "contact.c_t", c["c_t"])
        if support is None:
            self.support = None
        else:
            sp = _nested(self, "support", support, _DEFAULTS["support"])
            ra = sp["remove_at"]
            self.support = {"mu": check_nonnegative(self, "support.mu", sp["mu"]),
                            "remove_at": None if ra is None else check_finite(self, "support.remove_at", ra)}
        if disturbance is None:
            self.dist = None
        else:
            d = _nested(self, "disturbance", disturbance, _DEFAULTS["disturbance"])
            self.dist = {k: check_finite(self, f"disturbance.{k}", d[k]) for k in d}
            if self.dist["ramp"] < 0 or self.dist["direction_spread"] < 0:
                raise self.error("disturbance.ramp and disturbance.direction_spread must be >= 0")
            if self.dist["stop"] < self.dist["start"] + self.dist["ramp"]:
                raise self.error(f"disturbance.stop ({self.dist['stop']} s) must be >= start + ramp "
                                 f"({self.dist['start'] + self.dist['ramp']} s)")
        if isinstance(touches, dict) or isinstance(touches, str) or not hasattr(touches, "__iter__"):
            raise self.error(f"touches must be a list of {{finger, at, peak, duration}} mappings, got {touches!r}")
        self.touches = []
        for j, tch in enumerate(touches):
            tc = _nested(self, f"touches[{j}]", tch, _DEFAULTS["touch"])
            f = check_int(self, f"touches[{j}].finger", tc["finger"], minimum=1)
            if f > 3:
                raise self.error(f"touches[{j}].finger must be 1, 2 or 3, got {f}")
            self.touches.append({"finger": f - 1, "at": check_finite(self, f"touches[{j}].at", tc["at"]),
                                 "peak": check_finite(self, f"touches[{j}].peak", tc["peak"]),
                                 "duration": check_positive(self, f"touches[{j}].duration", tc["duration"])})
        rt = _nested(self, "rotation", {} if rotation is None else rotation, _DEFAULTS["rotation"])
        self.J_r = check_positive(self, "rotation.J", rt["J"]) * 1e3          # kg m^2 -> N mm s^2
        self.b_r = check_nonnegative(self, "rotation.b", rt["b"]) * 1e3       # N m s -> N mm s
        self.k_r = check_nonnegative(self, "rotation.k", rt["k"]) * 1e3       # N m/V -> N mm/V
        self.ur_max = check_positive(self, "rotation.u_max", rt["u_max"])
        self.phi_lo = check_finite(self, "rotation.lower", rt["lower"]) * DEG
        self.phi_hi = check_finite(self, "rotation.upper", rt["upper"]) * DEG
        self.mu_r = check_nonnegative(self, "rotation.mu_sl", rt["mu_sl"])
        self.Tc0_r = check_nonnegative(self, "rotation.T_c0", rt["T_c0"]) * 1e3      # N m -> N mm
        if not self.phi_lo < self.phi_hi:
            raise self.error(f"rotation.lower must be < rotation.upper, got {rt['lower']} >= {rt['upper']}")
        if np.any(self.phi0 * DEG < self.phi_lo) or np.any(self.phi0 * DEG > self.phi_hi):
            raise self.error(f"phi0 must lie in [{rt['lower']}, {rt['upper']}] deg, got {list(self.phi0)}")
        self.dt = None

    # ------------------------------------------------------------------ compile time
    def configure(self, dt: float) -> None:
        dt = check_positive(self, "sample time", dt)
        self.dt = dt
        self.h = dt / self.substeps
        self.a_s = self.m_eq * 1e-3 / self.h              # m_eq kg -> N s^2/mm, over h
        self.inv_s = 1.0 / (self.a_s + self.B_emf)
        m1, m2 = self.link_masses
        c1, c2 = self.link_centres
        # F_grav = A s1 dq1 + C s12 dq12 (virtual work of the two link weights)
        self.gA = (G * (m1 * c1 + m2 * self.L1))[None, :]
        self.gC = np.full((1, 3), G * m2 * c2)
        if self.obj is not None:
            self.m_o = self.obj["mass"] * 1e-3                 # kg -> N s^2/mm
            self.R_o = self.obj["radius"]
            self.I_o = 0.5 * self.obj["mass"] * self.R_o ** 2 * 1e-3   # N mm s^2
            self.W_o = self.obj["mass"] * G                    # weight, N
            self.H2_o = 0.5 * self.obj["height"]
            self.floor = self.obj["floor"]
            # the floor has the support's friction (the default one if there is no support)
            self.mu_rest = (self.support or _DEFAULTS["support"])["mu"]

    # ------------------------------------------------------------------ state
    def init(self, n, rng):
        if self.dt is None:
            self.configure(1e-3)
        det = self.deterministic
        S = lambda sd: 0.0 if det else sd  # noqa: E731
        streams = [g.spawn(5) for g in rng.generators]        # init, lock1..3, noise
        bounds = np.concatenate([np.full(3, TRUNC_SIGMA), np.full(3, _bound(self.lock_step_clip, self.lock_step_sd)),
                                 np.full(6, TRUNC_SIGMA), np.full(3, _bound(self.lock_clip, self.lock_sd))])
        draws = np.stack([truncated_normals(st[0], bounds) for st in streams])   # (n, 15), fixed layout
        unif = np.stack([st[0].random(8) for st in streams])              # (n, 8)
        x = {"n": n}
        x["lock_gen"] = [[st[1 + i] for i in range(3)] for st in streams]
        x["noise_gen"] = [st[4] for st in streams]
        x["ggain"] = self.gravity_gain * (1.0 + S(self.gravity_gain_sd) * draws[:, 0:3])
        x["lockf"] = self.lock_step * (1.0 + S(self.lock_step_sd) * draws[:, 3:6])
        x["o_run"] = S(self.zero_sd) * draws[:, 6:9]
        x["s_home"] = S(self.home_sd) * draws[:, 9:12]
        x["sL"] = self.lock_mean + S(self.lock_sd) * draws[:, 12:15]
        lo, hi = self.vibration_freq
        x["vib_w"] = (2 * math.pi * (lo + (hi - lo) * unif[:, 0:1])) * np.ones((1, 3))
        x["vib_ph"] = 2 * math.pi * unif[:, 1:4]
        x["vib_a"] = 0.0 if det else self.vibration
        x["s"] = np.tile(self.s0, (n, 1))
        x["v"] = np.zeros((n, 3))
        x["was_high"] = x["s"] >= self.rebend_below
        x["pending"] = np.zeros((n, 3), dtype=bool)
        x["phi"] = np.tile(self.phi0 * DEG, (n, 1))
        x["w"] = np.zeros((n, 2))
        x["zeros3"] = np.zeros((n, 3))
        x["ones3"] = np.ones((n, 3), dtype=bool)
        x["touch_in"] = x["zeros3"]
        x["touch_t0"] = np.full((n, len(self.touches)), np.nan)
        # noise: chunks of (chunk, n, 6) standard normals (3 white, 3 drift increments)
        x["chunk"] = 1000
        x["ni"] = x["chunk"]
        x["white"] = np.zeros((n, 3))
        x["drift"] = np.zeros((n, 3))
        self._draw_noise(x)
        # object
        if self.obj is not None:
            sp = 0.0 if det else self.obj["spread"]
            x["xo"] = self.obj["position"] + sp * (2.0 * unif[:, 4:6] - 1.0) * np.ones((n, 1))
            x["vo"] = np.zeros((n, 2))
            x["th"] = np.full(n, self.obj["theta"] * DEG)
            x["om"] = np.zeros(n)
            x["zo"] = np.zeros(n)
            x["vz"] = np.zeros(n)
            x["supported"] = np.full(n, self.support is not None)
            x["zlift"] = np.where(x["supported"], np.nan, 0.0)
            x["dropped"] = np.zeros(n, dtype=bool)
            x["xi"] = np.zeros((n, 3, 2))
        if self.dist is not None:
            ds = 0.0 if det else self.dist["direction_spread"]
            ang = (self.dist["direction"] + ds * (2.0 * unif[:, 6:7] - 1.0)) * DEG
            x["dist_dir"] = np.concatenate([np.cos(ang), np.sin(ang)], axis=1)   # (n, 2)
        self._kinematics(x)
        if self.obj is not None:
            lvl = self.obj["level"]
            x["zc0"] = np.full(n, float(np.mean(x["z"][0])) if lvl is None else lvl)
        else:
            x["dropped"] = np.zeros(n, dtype=bool)
        self._contact_end(x)
        return x

    def _draw_noise(self, x):
        """Advance the per-tick noise by one control step (white noise n(t) and the drift random walk d(t)).

        Each member's standard normals come from its own noise stream in chunks of ``chunk`` ticks
        (3 white, 3 drift increments per tick); the drift is the running sum of its increments.
        """
        if x["ni"] >= x["chunk"]:
            W = np.stack([g.standard_normal((x["chunk"], 6)) for g in x["noise_gen"]], axis=1)
            if self.deterministic:
                W[:] = 0.0
            x["wbuf"] = self.noise_sd * W[:, :, 0:3]
            x["dbuf"] = x["drift"] + np.cumsum(self.drift_step * W[:, :, 3:6], axis=0)
            x["ni"] = 0
        i = x["ni"]
        x["white"] = x["wbuf"][i]
        x["drift"] = x["dbuf"][i]
        x["ni"] = i + 1

    # ------------------------------------------------------------------ kinematics at a state
    def _kinematics(self, x, rotated=True):
        s, sL = x["s"], x["sL"]
        r, z, drds, dzds, q1, q12, smax, sig, dq1, dq12 = finger_kinematics(
            s, sL, self.L1, self.L2, self.k1, self.k2, self.w_s)
        x["r"], x["z"], x["drds"], x["dzds"], x["smax"] = r, z, drds, dzds, smax
        x["Fgrav"] = self.gA * np.sin(q1) * dq1 + self.gC * np.sin(q12) * dq12
        lam = 0.5 + 0.5 * np.tanh((s - sL) * (1.0 / self.w_L))
        x["lam"] = lam
        x["split"] = self.k_pre + (self.k_post - self.k_pre) * lam
        if rotated or "h" not in x:
            x["h"], x["dh"] = self._headings(x["phi"])
        x["X"] = _BASES + r[:, :, None] * x["h"]

    @staticmethod
    def _headings(phi):
        """h_i (n, 3, 2) and dh_i/dphi (n, 3, 2; zero for finger 2) from phi (n, 2)."""
        n = phi.shape[0]
        sp, cp = np.sin(phi), np.cos(phi)
        h = np.empty((n, 3, 2))
        dh = np.zeros((n, 3, 2))
        h[:, 0, 0], h[:, 0, 1] = sp[:, 0], -cp[:, 0]
        h[:, 1, 0], h[:, 1, 1] = 0.0, 1.0
        h[:, 2, 0], h[:, 2, 1] = -sp[:, 1], -cp[:, 1]
        dh[:, 0, 0], dh[:, 0, 1] = cp[:, 0], sp[:, 0]
        dh[:, 2, 0], dh[:, 2, 1] = -cp[:, 1], sp[:, 1]
        return h, dh

    # ------------------------------------------------------------------ contact forces
    def _contact_forces(self, X, Z, V, VZ, xo, vo, om, vz, xi, zc):
        """Contact forces of the three fingertips on the object at one sub-step state.

        X (n,3,2) fingertip centres, Z (n,3) their z, V (n,3,2) and VZ (n,3) their velocities, the object's
        position/velocities and the bristle deflections xi (n,3,2: tangent, vertical). Returns (Fp (n,3,2) planar
        force on the object, Fz (n,3) its vertical force on the object, fn (n,3), xi after this sub-step, ft (n,3)
        tangential friction magnitude along -t, touching: bool). Non-touching fingers give exact zeros.
        """
        d = xo[:, None, :] - X
        dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        delta = (self.R_o + self.r_t) - dist
        touching = (delta > 0.0) & (np.abs(Z - zc[:, None]) <= self.H2_o)
        if not touching.any():
            zero = np.zeros_like(delta)
            return np.zeros_like(X), zero, zero, np.zeros_like(xi), zero, False
        inv = 1.0 / np.maximum(dist, 1e-9)
        nx, ny = d[..., 0] * inv, d[..., 1] * inv
        rvx = vo[:, None, 0] - V[..., 0]
        rvy = vo[:, None, 1] - V[..., 1]
        ddelta = -(nx * rvx + ny * rvy)
        fn = np.maximum(self.kc * delta + self.cc * ddelta, 0.0) * touching
        # relative velocity of the object's surface point against the fingertip: tangent t = (-ny, nx), vertical
        vt = (-ny * rvx + nx * rvy) - self.R_o * om[:, None]
        vzr = vz[:, None] - VZ
        xt = xi[..., 0] * touching
        xz = xi[..., 1] * touching
        ft = self.kt * xt + self.ct * vt
        fz = self.kt * xz + self.ct * vzr
        mag = np.sqrt(ft * ft + fz * fz)
        cap = self.mu * fn
        scale = np.where(mag > cap, cap / np.maximum(mag, 1e-300), 1.0)
        ft, fz = ft * scale, fz * scale
        # bristle: the elastic part is scaled back while sliding, then the relative velocity is integrated
        xi_new = np.empty_like(xi)
        xi_new[..., 0] = (xt * scale + self.h * vt) * touching
        xi_new[..., 1] = (xz * scale + self.h * vzr) * touching
        # force on the object: normal push along n, friction opposing the relative motion (-ft along t)
        Fp = np.empty_like(X)
        Fp[..., 0] = fn * nx + ft * ny
        Fp[..., 1] = fn * ny - ft * nx
        return Fp, -fz, fn, xi_new, ft, True

    def _tip_velocity(self, x, v, w):
        h, dh, r = x["h"], x["dh"], x["r"]
        V = (x["drds"] * v)[:, :, None] * h
        V[:, 0, :] += (r[:, 0] * w[:, 0])[:, None] * dh[:, 0, :]
        V[:, 2, :] += (r[:, 2] * w[:, 1])[:, None] * dh[:, 2, :]
        return V

    def _contact_end(self, x):
        """Forces at the current (end-of-step) state, cached for the sensors."""
        if self.obj is None:
            x["Fp"], x["Fz"], x["fn"], x["contact"] = None, x["zeros3"], x["zeros3"], False
            x["touching"] = ~x["ones3"]
            return
        V = self._tip_velocity(x, x["v"], x["w"])
        zc = x["zc0"] + x["zo"]
        Fp, Fz, fn, _, _, touching = self._contact_forces(
            x["X"], x["z"], V, x["dzds"] * x["v"], x["xo"], x["vo"], x["om"], x["vz"], x["xi"], zc)
        x["Fp"], x["Fz"], x["fn"], x["contact"] = Fp, Fz, fn, touching
        d = x["xo"][:, None, :] - x["X"]
        x["touching"] = ((self.R_o + self.r_t) - np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) > 0.0) \
            & (np.abs(x["z"] - zc[:, None]) <= self.H2_o)
        x["dropped"] = x["dropped"] | (~x["supported"] & ~x["touching"].any(axis=1))

    # ------------------------------------------------------------------ outputs
    def _tip_load(self, x):
        """F_tip (force opposing the motion) and the load-cell contact term at the current state."""
        touch = x["touch_in"]
        if x["Fp"] is None or not x["contact"]:
            ftip = touch
            lc = x["split"] * x["drds"] * ftip
        else:
            fh = (x["Fp"] * x["h"]).sum(axis=2)
            ftip = fh + touch
            lc = x["split"] * (x["drds"] * ftip + x["dzds"] * x["Fz"])
        return ftip, lc

    def output(self, t, x, *u):
        s, v = x["s"], x["v"]
        Lgrav = x["ggain"] * x["Fgrav"]
        Llock = x["lam"] * (x["lockf"] + self.k_sp * x["smax"])
        Ldrag = self.b_L * v
        ftip, Lcontact = self._tip_load(x)
        Lnoise = x["o_run"] + x["drift"] + x["white"]
        if x["vib_a"]:
            Lnoise = Lnoise + x["vib_a"] * np.sin(x["vib_w"] * t + x["vib_ph"])
        Ltot = Lgrav + Llock + Ldrag + Lcontact + Lnoise
        rL, rE = self.res_L, self.res_E
        L = np.rint(np.minimum(np.maximum(Ltot, -self.L_range), self.L_range) * (1.0 / rL)) * rL
        E = np.rint((s - x["s_home"]) * (1.0 / rE)) * rE
        phid = x["phi"] * (1.0 / DEG)
        A = np.rint(phid * (1.0 / self.res_A)) * self.res_A
        big = np.concatenate([E, L, A, s, v, x["sL"], x["lam"], x["fn"], ftip, Lgrav, Llock, Ldrag, Lcontact,
                              Lnoise, phid], axis=1)
        X3 = np.concatenate([x["X"], x["z"][:, :, None]], axis=2)     # (n, 3, 3)
        if self.obj is not None:
            obj = np.stack([x["xo"][:, 0], x["xo"][:, 1], x["zo"], x["th"] * (1.0 / DEG)], axis=1)
        else:
            obj = np.zeros((x["n"], 4))
        if self.obj is not None:
            slip = np.where(np.isnan(x["zlift"]), 0.0, x["zo"] - x["zlift"])
        else:
            slip = np.zeros(x["n"])
        tch = x["touching"]
        if x["n"] == 1:
            return (*big[0].tolist(), X3[0, 0], X3[0, 1], X3[0, 2], obj[0], float(slip[0]), bool(x["dropped"][0]),
                    *(bool(b) for b in tch[0]))
        return (*big.T, X3[:, 0], X3[:, 1], X3[:, 2], obj, slip, x["dropped"].copy(), *tch.T.copy())

    # ------------------------------------------------------------------ update
    def _inputs(self, x, u):
        n = x["n"]
        U = np.empty((n, 3))
        U[:, 0], U[:, 1], U[:, 2] = u[0], u[1], u[2]
        um = self.u_max
        U = np.minimum(np.maximum(U, -um), um)
        return U

    def update(self, t, x, *u):
        n = x["n"]
        U = self._inputs(x, u)
        UR = None
        if not (is_zero(u[3]) and is_zero(u[4])):
            UR = np.empty((n, 2))
            UR[:, 0], UR[:, 1] = u[3], u[4]
            UR = np.minimum(np.maximum(UR, -self.ur_max), self.ur_max)
        # fingertip touches: the inputs plus the triggered half-sines
        touch = None
        if not (is_zero(u[7]) and is_zero(u[8]) and is_zero(u[9])):
            touch = np.empty((n, 3))
            touch[:, 0], touch[:, 1], touch[:, 2] = u[7], u[8], u[9]
        if self.touches:
            touch = self._touch_events(t, x, touch)
        x["touch_in"] = x["zeros3"] if touch is None else touch
        Fext = None
        if self.obj is not None:
            Fext = self._external_force(t, x, u[5], u[6])
            self._support_state(t, x, u[10])
        contact = self.obj is not None and self._contact_possible(x)
        rot = UR is not None or contact or bool(x["w"].any())
        obj_active = self.obj is not None and (contact or Fext is not None or self._object_moving(x))
        done = False
        if not (contact or rot or obj_active):
            # screws alone; redone on the full path if a screw would pass a hard stop during this step
            if n == 1:
                s_new, v_new = self._fast_steps_scalar(x, u, touch)
                lo, hi = min(s_new), max(s_new)
                if 0.0 <= lo and hi <= self.stroke:
                    x["s"], x["v"] = np.array([s_new]), np.array([v_new])
                    done = True
            else:
                s_new, v_new = self._fast_steps(x, U, touch)
                if 0.0 <= s_new.min() and s_new.max() <= self.stroke:
                    x["s"], x["v"] = s_new, v_new
                    done = True
        if not done:
            full = self._full_steps_scalar if n == 1 else self._full_steps
            full(x, U, UR, touch, Fext, contact, rot, obj_active)
        self._draw_noise(x)
        self._bends(x)
        self._kinematics(x, rot)
        self._contact_end(x)
        return x

    def _fast_steps(self, x, U, touch):
        """Sub-steps of the three screws alone (no contact, no rotation): returns (s, v) at the step's end.

        The arithmetic is exactly that of :meth:`_full_steps` for a finger without contact, so a member takes
        the same bits whichever path its ensemble needs.
        """
        Fload = x["Fgrav"] if touch is None else x["Fgrav"] + x["drds"] * touch
        c = self.G_F * U - Fload
        Fmax = self.mu_sl * np.abs(Fload) + self.F_c0
        a, inv, h = self.a_s, self.inv_s, self.h
        v, s = x["v"], x["s"]
        for _ in range(self.substeps):
            p = a * v + c
            v = np.copysign(np.maximum(np.abs(p) - Fmax, 0.0), p) * inv
            s = s + h * v
        return s, v

    def _fast_steps_scalar(self, x, u, touch):
        """:meth:`_fast_steps` for one member in Python floats: the same IEEE operations in the same order
        (multiply, add, abs, max, copysign are exact in both), hence the same bits, at a tenth of the cost."""
        a, inv, h, um, GF, mu, Fc0 = self.a_s, self.inv_s, self.h, self.u_max, self.G_F, self.mu_sl, self.F_c0
        Fg = x["Fgrav"][0].tolist()
        if touch is not None:
            Fg = (x["Fgrav"][0] + x["drds"][0] * touch[0]).tolist()
        S, V = x["s"][0].tolist(), x["v"][0].tolist()
        cs = math.copysign
        out_s, out_v = [], []
        for i in range(3):
            Fload = Fg[i]
            c = GF * min(max(u[i], -um), um) - Fload
            Fmax = mu * abs(Fload) + Fc0
            v, s = V[i], S[i]
            for _ in range(self.substeps):
                p = a * v + c
                v = cs(max(abs(p) - Fmax, 0.0), p) * inv
                s = s + h * v
            out_s.append(s)
            out_v.append(v)
        return out_s, out_v

    def _full_steps(self, x, U, UR, touch, Fext, contact, rot, obj_active):
        n = x["n"]
        h, a, inv = self.h, self.a_s, self.inv_s
        s0, phi0 = x["s"], x["phi"]
        s, v, phi, w = x["s"], x["v"], x["phi"], x["w"]
        Fgrav, drds, dzds, r = x["Fgrav"], x["drds"], x["dzds"], x["r"]
        hvec, dh = x["h"], x["dh"]
        F0 = Fgrav if touch is None else Fgrav + drds * touch
        GU = self.G_F * U
        if obj_active:
            xo, vo, th, om, zo, vz, xi = x["xo"], x["vo"], x["th"], x["om"], x["zo"], x["vz"], x["xi"]
            sup = x["supported"]
        touching = False
        for _ in range(self.substeps):
            if contact:
                # fingertips move along the step's Jacobians (first order inside the control step)
                ds = (s - s0) * drds
                X = x["X"] + ds[:, :, None] * hvec
                X[:, 0, :] += ((phi[:, 0] - phi0[:, 0]) * r[:, 0])[:, None] * dh[:, 0, :]
                X[:, 2, :] += ((phi[:, 1] - phi0[:, 1]) * r[:, 2])[:, None] * dh[:, 2, :]
                Z = x["z"] + (s - s0) * dzds
                V = self._tip_velocity(x, v, w)
                Fp, Fz, fn, xi, ft, touching = self._contact_forces(X, Z, V, dzds * v, xo, vo, om, vz, xi,
                                                                    x["zc0"] + zo)
            # screw: load = gravity + touch + contact (planar along h, and vertical); implicit friction
            Fload = F0
            if touching:
                Fload = Fload + drds * (Fp * hvec).sum(axis=2) + dzds * Fz
            p = a * v + (GU - Fload)
            Fmax = self.mu_sl * np.abs(Fload) + self.F_c0
            v = np.copysign(np.maximum(np.abs(p) - Fmax, 0.0), p) * inv
            s = s + h * v
            lo, hi = s < 0.0, s > self.stroke          # rigid hard stops
            if lo.any() or hi.any():
                s = np.minimum(np.maximum(s, 0.0), self.stroke)
                v = np.where(lo, np.maximum(v, 0.0), np.where(hi, np.minimum(v, 0.0), v))
            if rot:
                tau = np.zeros((n, 2)) if UR is None else self.k_r * UR
                if touching:
                    # generalized force of the contact on the finger: r dh/dphi . (-F_on_object)
                    tau = tau - np.stack([r[:, 0] * (Fp[:, 0, :] * dh[:, 0, :]).sum(axis=1),
                                          r[:, 2] * (Fp[:, 2, :] * dh[:, 2, :]).sum(axis=1)], axis=1)
                if self.rot_lock:
                    # self-locking drive: Karnopp friction mu_r |tau_c| + T_c0 against the contact torque tau_c,
                    # solved implicitly like the screw's
                    tau_c = tau - (np.zeros((n, 2)) if UR is None else self.k_r * UR)
                    pr = (self.J_r / h) * w + tau
                    Tmax = self.mu_r * np.abs(tau_c) + self.Tc0_r
                    w = np.copysign(np.maximum(np.abs(pr) - Tmax, 0.0), pr) * (1.0 / (self.J_r / h + self.b_r))
                else:
                    w = (w + (h / self.J_r) * tau) * (1.0 / (1.0 + h * self.b_r / self.J_r))
                phi = phi + h * w
                lo, hi = phi < self.phi_lo, phi > self.phi_hi
                if lo.any() or hi.any():
                    phi = np.minimum(np.maximum(phi, self.phi_lo), self.phi_hi)
                    w = np.where(lo, np.maximum(w, 0.0), np.where(hi, np.minimum(w, 0.0), w))
            if obj_active:
                Fx = np.zeros(n) if Fext is None else Fext[:, 0]
                Fy = np.zeros(n) if Fext is None else Fext[:, 1]
                Fzs = np.full(n, self.W_o)
                Tq = np.zeros(n)
                if touching:
                    Fx = Fx + Fp[..., 0].sum(axis=1)
                    Fy = Fy + Fp[..., 1].sum(axis=1)
                    Fzs = Fzs + Fz.sum(axis=1)
                    Tq = Tq + self.R_o * ft.sum(axis=1)
                vo, om, vz, zo = self._object_step(sup, vo, om, vz, zo, Fx, Fy, Fzs, Tq)
                xo = xo + h * vo
                th = th + h * om
        x["s"], x["v"], x["phi"], x["w"] = s, v, phi, w
        if obj_active:
            x["xo"], x["vo"], x["th"], x["om"], x["zo"], x["vz"], x["xi"] = xo, vo, th, om, zo, vz, xi

    def _full_steps_scalar(self, x, U, UR, touch, Fext, contact, rot, obj_active):
        """:meth:`_full_steps` for one member in Python floats: the same IEEE operations in the same order (+ - * /,
        sqrt, abs, min, max and copysign are exact in both), so the same bits as the member inside an ensemble, at a
        fraction of the cost of numpy on one-element arrays."""
        h, a, inv = self.h, self.a_s, self.inv_s
        cs = math.copysign
        s0 = x["s"][0].tolist()
        phi0 = x["phi"][0].tolist()
        s, v, phi, w = list(s0), x["v"][0].tolist(), list(phi0), x["w"][0].tolist()
        Fgrav, drds, dzds, r = (x[k][0].tolist() for k in ("Fgrav", "drds", "dzds", "r"))
        hv = x["h"][0].tolist()
        dh = x["dh"][0].tolist()
        X0 = x["X"][0].tolist()
        z0 = x["z"][0].tolist()
        if touch is None:
            F0 = Fgrav
        else:
            tc = touch[0].tolist()
            F0 = [Fgrav[i] + drds[i] * tc[i] for i in range(3)]
        GU = [self.G_F * u for u in U[0].tolist()]
        mu_sl, Fc0, stroke = self.mu_sl, self.F_c0, self.stroke
        if obj_active:
            xo, vo = x["xo"][0].tolist(), x["vo"][0].tolist()
            th, om, zo, vz = float(x["th"][0]), float(x["om"][0]), float(x["zo"][0]), float(x["vz"][0])
            xi = x["xi"][0].tolist()
            sup = bool(x["supported"][0])
            zc0 = float(x["zc0"][0])
            Fe = None if Fext is None else Fext[0].tolist()
        if rot:
            tau0 = [0.0, 0.0] if UR is None else [self.k_r * u for u in UR[0].tolist()]
            hJ, damp = h / self.J_r, 1.0 / (1.0 + h * self.b_r / self.J_r)
            plo, phh = self.phi_lo, self.phi_hi
        touching = False
        for _ in range(self.substeps):
            if contact:
                X, V, Z, VZ = [], [], [], []
                for i in range(3):
                    dsi = (s[i] - s0[i]) * drds[i]
                    Xi = [X0[i][0] + dsi * hv[i][0], X0[i][1] + dsi * hv[i][1]]
                    dvi = drds[i] * v[i]
                    Vi = [dvi * hv[i][0], dvi * hv[i][1]]
                    if i != 1:
                        m = 0 if i == 0 else 1
                        c = (phi[m] - phi0[m]) * r[i]
                        Xi = [Xi[0] + c * dh[i][0], Xi[1] + c * dh[i][1]]
                        cw = r[i] * w[m]
                        Vi = [Vi[0] + cw * dh[i][0], Vi[1] + cw * dh[i][1]]
                    X.append(Xi)
                    V.append(Vi)
                    Z.append(z0[i] + (s[i] - s0[i]) * dzds[i])
                    VZ.append(dzds[i] * v[i])
                Fp, Fz, fn, xi, ft, touching = self._contact_forces_scalar(X, Z, V, VZ, xo, vo, om, vz, xi,
                                                                           zc0 + zo)
            Fload = F0
            if touching:
                Fload = [(F0[i] + drds[i] * (Fp[i][0] * hv[i][0] + Fp[i][1] * hv[i][1])) + dzds[i] * Fz[i]
                         for i in range(3)]
            for i in range(3):
                p = a * v[i] + (GU[i] - Fload[i])
                Fmax = mu_sl * abs(Fload[i]) + Fc0
                vi = cs(max(abs(p) - Fmax, 0.0), p) * inv
                si = s[i] + h * vi
                if si < 0.0:
                    si, vi = 0.0, max(vi, 0.0)
                elif si > stroke:
                    si, vi = stroke, min(vi, 0.0)
                s[i], v[i] = si, vi
            if rot:
                tau = list(tau0)
                if touching:
                    tau = [tau[0] - r[0] * (Fp[0][0] * dh[0][0] + Fp[0][1] * dh[0][1]),
                           tau[1] - r[2] * (Fp[2][0] * dh[2][0] + Fp[2][1] * dh[2][1])]
                for m in range(2):
                    if self.rot_lock:
                        tau_c = tau[m] - tau0[m]
                        pr = (self.J_r / h) * w[m] + tau[m]
                        Tmax = self.mu_r * abs(tau_c) + self.Tc0_r
                        wm = cs(max(abs(pr) - Tmax, 0.0), pr) * (1.0 / (self.J_r / h + self.b_r))
                    else:
                        wm = (w[m] + hJ * tau[m]) * damp
                    pm = phi[m] + h * wm
                    if pm < plo:
                        pm, wm = plo, max(wm, 0.0)
                    elif pm > phh:
                        pm, wm = phh, min(wm, 0.0)
                    w[m], phi[m] = wm, pm
            if obj_active:
                Fx = 0.0 if Fe is None else Fe[0]
                Fy = 0.0 if Fe is None else Fe[1]
                Fzs = self.W_o
                Tq = 0.0
                if touching:
                    Fx = Fx + ((Fp[0][0] + Fp[1][0]) + Fp[2][0])
                    Fy = Fy + ((Fp[0][1] + Fp[1][1]) + Fp[2][1])
                    Fzs = Fzs + ((Fz[0] + Fz[1]) + Fz[2])
                    Tq = Tq + self.R_o * ((ft[0] + ft[1]) + ft[2])
                vo, om, vz, zo = self._object_step_scalar(sup, vo, om, vz, zo, Fx, Fy, Fzs, Tq)
                xo = [xo[0] + h * vo[0], xo[1] + h * vo[1]]
                th = th + h * om
        x["s"], x["v"] = np.array([s]), np.array([v])
        x["phi"], x["w"] = np.array([phi]), np.array([w])
        if obj_active:
            x["xo"], x["vo"] = np.array([xo]), np.array([vo])
            x["th"], x["om"], x["zo"], x["vz"] = np.array([th]), np.array([om]), np.array([zo]), np.array([vz])
            x["xi"] = np.array([xi], dtype=float).reshape(1, 3, 2)


    def _contact_forces_scalar(self, X, Z, V, VZ, xo, vo, om, vz, xi, zc):
        """:meth:`_contact_forces` for one member (lists of floats); returns lists."""
        sqrt = math.sqrt
        Rt = self.R_o + self.r_t
        geo = []
        any_touch = False
        for i in range(3):
            dx, dy = xo[0] - X[i][0], xo[1] - X[i][1]
            dist = sqrt(dx * dx + dy * dy)
            delta = Rt - dist
            t = delta > 0.0 and abs(Z[i] - zc) <= self.H2_o
            any_touch = any_touch or t
            geo.append((dx, dy, dist, delta, 1.0 if t else 0.0))
        if not any_touch:
            z2 = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
            return [list(p) for p in z2], [0.0] * 3, [0.0] * 3, [list(p) for p in z2], [0.0] * 3, False
        kc, cc, kt, ct, mu, h, R = self.kc, self.cc, self.kt, self.ct, self.mu, self.h, self.R_o
        Fp, Fz, fns, xin, fts = [], [], [], [], []
        for i in range(3):
            dx, dy, dist, delta, t = geo[i]
            inv = 1.0 / max(dist, 1e-9)
            nx, ny = dx * inv, dy * inv
            rvx = vo[0] - V[i][0]
            rvy = vo[1] - V[i][1]
            ddelta = -(nx * rvx + ny * rvy)
            fn = max(kc * delta + cc * ddelta, 0.0) * t
            vt = (-ny * rvx + nx * rvy) - R * om
            vzr = vz - VZ[i]
            xt = xi[i][0] * t
            xz = xi[i][1] * t
            ft = kt * xt + ct * vt
            fz = kt * xz + ct * vzr
            mag = sqrt(ft * ft + fz * fz)
            cap = mu * fn
            scale = cap / max(mag, 1e-300) if mag > cap else 1.0
            ft, fz = ft * scale, fz * scale
            xin.append([(xt * scale + h * vt) * t, (xz * scale + h * vzr) * t])
            Fp.append([fn * nx + ft * ny, fn * ny - ft * nx])
            Fz.append(-fz)
            fns.append(fn)
            fts.append(ft)
        return Fp, Fz, fns, xin, fts, True


    def _object_step_scalar(self, sup, vo, om, vz, zo, Fx, Fy, Fzs, Tq):
        """:meth:`_object_step` for one member in floats."""
        h, m, I = self.h, self.m_o, self.I_o
        vz_free = vz + (h / m) * Fzs
        on_table = vz_free >= 0.0 and ((sup and zo >= 0.0) or zo >= self.floor)
        vz = 0.0 if on_table else vz_free
        zo = zo + h * vz
        if sup:
            zo = min(zo, 0.0)
        zo = min(zo, self.floor)
        vx = vo[0] + (h / m) * Fx
        vy = vo[1] + (h / m) * Fy
        omf = om + (h / I) * Tq
        if on_table:
            N = max(Fzs, 0.0) * 1.0
            dv = (h / m) * self.mu_rest * N
            sp = math.sqrt(vx * vx + vy * vy)
            k = max(sp - dv, 0.0) / max(sp, 1e-300)
            vx, vy = vx * k, vy * k
            dw = (h / I) * self.mu_rest * N * (2.0 / 3.0) * self.R_o
            omf = math.copysign(max(abs(omf) - dw, 0.0), omf)
        return [vx, vy], omf, vz, zo

    def _object_step(self, sup, vo, om, vz, zo, Fx, Fy, Fzs, Tq):
        """One semi-implicit sub-step of the object's velocities (support friction solved implicitly)."""
        h, m, I = self.h, self.m_o, self.I_o
        vz_free = vz + (h / m) * Fzs
        on_table = (vz_free >= 0.0) & ((sup & (zo >= 0.0)) | (zo >= self.floor))
        vz = np.where(on_table, 0.0, vz_free)
        zo = zo + h * vz
        zo = np.where(sup, np.minimum(zo, 0.0), zo)
        zo = np.minimum(zo, self.floor)
        vx = vo[:, 0] + (h / m) * Fx
        vy = vo[:, 1] + (h / m) * Fy
        omf = om + (h / I) * Tq
        if on_table.any():
            N = np.maximum(Fzs, 0.0) * on_table
            dv = (h / m) * self.mu_rest * N
            sp = np.sqrt(vx * vx + vy * vy)
            k = np.maximum(sp - dv, 0.0) / np.maximum(sp, 1e-300)
            vx, vy = vx * k, vy * k
            dw = (h / I) * self.mu_rest * N * (2.0 / 3.0) * self.R_o
            omf = np.copysign(np.maximum(np.abs(omf) - dw, 0.0), omf)
        return np.stack([vx, vy], axis=1), omf, vz, zo

    # ------------------------------------------------------------------ helpers
    def _contact_possible(self, x):
        if x["contact"] or np.any(x["xi"]):
            return True
        d = x["xo"][:, None, :] - x["X"]
        dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        tip_speed = 3.0 * float(np.abs(x["v"]).max()) + 130.0 * float(np.abs(x["w"]).max()) \
            + float(np.abs(x["vo"]).max()) + 3.0 * self.G_F * self.u_max / max(self.B_emf, 1e-9) \
            + 130.0 * self.k_r * self.ur_max / max(self.b_r, 1e-9)
        margin = 2.0 * self.dt * tip_speed + 1e-6
        return bool((dist - (self.R_o + self.r_t)).min() < margin)

    def _object_moving(self, x):
        return bool(np.any(x["vo"]) or np.any(x["om"]) or np.any(x["vz"]) or not x["supported"].all())

    def _support_state(self, t, x, lift):
        if self.support is None:
            return
        ra = self.support["remove_at"]
        off = (ra is not None and t >= ra - 1e-6 * self.dt)
        was = x["supported"]
        if off:
            x["supported"] = np.zeros(x["n"], dtype=bool)
        elif not is_zero(lift):
            x["supported"] = x["supported"] & ~(np.asarray(lift) > 0.5)
        removed = was & ~x["supported"]
        if removed.any():
            x["zlift"] = np.where(removed, x["zo"], x["zlift"])

    def _external_force(self, t, x, fx, fy):
        F = None
        if self.dist is not None:
            d = self.dist
            t0, t1, rp = d["start"], d["stop"], d["ramp"]
            if rp > 0:
                prof = min(max((t - t0) / rp, 0.0), 1.0) - min(max((t - t1) / rp, 0.0), 1.0)
            else:
                prof = float(t0 <= t < t1)
            if prof != 0.0:
                F = d["force"] * prof * x["dist_dir"]
        if not (is_zero(fx) and is_zero(fy)):
            Fin = np.empty((x["n"], 2))
            Fin[:, 0], Fin[:, 1] = fx, fy
            F = Fin if F is None else F + Fin
        return F

    def _touch_events(self, t, x, touch):
        t0 = x["touch_t0"]
        s = x["s"]
        for j, ev in enumerate(self.touches):
            i = ev["finger"]
            trig = np.isnan(t0[:, j]) & (s[:, i] >= ev["at"])
            if trig.any():
                t0[:, j] = np.where(trig, t, t0[:, j])
            tau = (t - t0[:, j]) / ev["duration"]
            act = (tau >= 0.0) & (tau <= 1.0)
            if act.any():
                f = np.where(act, ev["peak"] * np.sin(math.pi * np.where(act, tau, 0.0)), 0.0)
                if touch is None:
                    touch = np.zeros((x["n"], 3))
                touch[:, i] += f
        return touch

    def _bends(self, x):
        """Per-bend lock draws: a bend starts when s rises again after having fallen below ``rebend_below``."""
        s = x["s"]
        if s.min() >= self.rebend_below:
            x["was_high"] = x["ones3"]
            return
        low = s < self.rebend_below
        fell = x["was_high"] & low
        if fell.any():
            x["pending"] = x["pending"] | fell
            x["was_high"] = x["was_high"] & ~fell
        start = x["pending"] & (x["v"] > 0.0)
        if start.any():
            det = self.deterministic
            sL, lockf = x["sL"].copy(), x["lockf"].copy()
            bounds = np.array([_bound(self.lock_clip, self.lock_sd), _bound(self.lock_step_clip, self.lock_step_sd)])
            for k, i in zip(*np.nonzero(start)):
                z1, z2 = truncated_normals(x["lock_gen"][k][i], bounds)
                if not det:
                    sL[k, i] = self.lock_mean[i] + self.lock_sd * z1
                    lockf[k, i] = self.lock_step[i] * (1.0 + self.lock_step_sd * z2)
            x["sL"], x["lockf"] = sL, lockf
            x["pending"] = x["pending"] & ~start
        x["was_high"] = x["was_high"] | ~low


#: every per-run Gaussian draw without its own bound is truncated at +- this many standard deviations
TRUNC_SIGMA = 3.0


def _bound(clip: float, sd: float) -> float:
    """A truncation of +-clip (in the draw's units) as a bound on the standard normal; inf if sd = 0."""
    return math.inf if sd == 0.0 else clip / sd


def truncated_normals(gen: np.random.Generator, bounds: np.ndarray) -> np.ndarray:
    """Standard normals z_j truncated to |z_j| <= bounds[j] by resampling (a true truncated normal: rejected draws
    are drawn again from the same stream, so nothing piles up at the bounds)."""
    z = gen.standard_normal(bounds.shape[0])
    bad = np.abs(z) > bounds
    while bad.any():
        z[bad] = gen.standard_normal(int(bad.sum()))
        bad = np.abs(z) > bounds
    return z


def is_zero(v) -> bool:
    """True if a port value (float or array) is zero everywhere."""
    if isinstance(v, np.ndarray):
        return not v.any()
    return not v


def _is_num_matrix(value) -> bool:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim == 2
