"""Fingertip force estimation from the load cell once contact is detected: Algorithm 3 and a Kalman-filter variant.

The load cell far from the fingertip reads L = L_challenges + L_contact, where L_challenges (gravity, the lock step
and return spring after the self-lock, linkage drag, zeroing error, drift, noise) is hard to model and L_contact =
K(E) * F_tip is the part due to the fingertip force. Both estimators learn L_challenges from the samples *before*
contact, hold it (or extrapolate it) during contact, and convert the rest with the statics gain:

    F = (L - L_ch) / K^(E)

``ForceEstimator`` is the paper's Algorithm 3 (a weighted average of the last samples before detection, frozen
while in contact). ``KalmanForceEstimator`` tracks L_challenges before contact as a local linear trend in E (a
level and a slope per mm) with a Kalman filter, and during contact predicts it from that trend at the current E.
docs/force.md states every convention and compares the two on plant data.

K^(E) (``statics: nominal``) is the plant's contact-gain curve K_c(E) = split(E) * dr/ds(E) evaluated with the
*nominal* parameters a controller may know: lock at 45.0 mm for every finger, k_pre = 1.0, k_post = 0.7, and the
plant's default geometry (``blocks.hand.finger_kinematics`` with HandPlant's default link lengths, joint gains,
smooth-min width and lock-ramp width), never a random draw of the plant. See :func:`nominal_contact_gain`.

Both blocks follow the compiled contract (``sim/block.py``): module-level kernels over one member's named state
(``alg3_output``/``alg3_update``, ``kalman_output``/``kalman_update``), parameters as a namedtuple of data. The
kernels read K^(E) from a table of :func:`nominal_contact_gain` on the 0.01-mm encoder lattice (the plant's encoder
writes lattice values) and evaluate it with ``math`` elsewhere (:func:`contact_gain`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from sim.block import (MAX_BUFFER, Block, Port, check_choice, check_int, check_nonnegative, check_positive,
                       kernel_function, samples)

__all__ = ["ForceEstimator", "KalmanForceEstimator"]

#: nominal self-lock position, mm, and the nominal load-cell shares of the screw's contact load before/after it
NOMINAL_LOCK = 45.0
NOMINAL_K_PRE = 1.0
NOMINAL_K_POST = 0.7

WEIGHTS = ("uniform", "linear", "exponential")
LOCK_MODES = ("none", "detect")
#: lock detection (``lock: detect``; docs/force.md "Lock-aware estimation" says why each value)
LOCK_ZONE = 2.0        # mm: the search zone starts at 45.0 - 2.0 (the true locks lie within 45.0 +- 1.2)
LOCK_CROSS = 0.5       # the lock is crossed when the smoothed L rises half the nominal step above the baseline
LOCK_PARTIAL = 0.15    # ... a rise of 0.15 steps at contact is a ramp begun (s_L from the rise)
LOCK_SMOOTH = 0.2      # one-pole smoothing of the learned L and E (time constant 5 samples)
LOCK_SETTLE = 1.0      # mm past the crossing (4 w_L) where the step is measured
LOCK_REARM = 1.0       # mm below the zone: a finger that opens back there searches again (a new bend)
LOCK_FAR = 2.5         # mm (10 w_L): farther from the lock, lam is 0 or 1 to 2e-9
LOCK_PRIOR_SD = 0.5    # mm: the controller's spread of s_L about 45.0 (per-bend 0.4, finger means +-0.4)
LOCK_SPAN = 1.2        # mm: ... truncated to 45.0 +- 1.2 (the plant's means 44.6 .. 45.4, each +- 0.8)
LOCK_NODES = 9         # nodes of the lock position's mixture when no rise was seen (at most 0.3 mm apart)
_NO_E = -1e300         # an E no encoder reads: the K^ memo is empty
#: the weight tare at the lift (``tare``; docs/force.md "The weight at the lift")
TARE_SLOTS = ("tare_phase", "tare_count", "tare_L_mean", "tare_L_pre", "tare_sum", "tare_offset", "lift_prev")
TR_PH, TR_CNT, TR_AVG, TR_PRE, TR_SUM, TR_OFF, TR_LP = range(7)
STARTS = ("zero", "first", "count_aware")
SHIFTS = ("fifo", "literal")
#: the encoder lattice of the K^ table, mm
_LATTICE = 0.01
_LN2 = 0.6931471805599453          # numpy's NPY_LOGE2 (logaddexp(0, 0))


# ---------------------------------------------------------------------- the nominal statics gain
def _plant_defaults() -> dict:
    """HandPlant's constructor defaults (the single source of the nominal geometry and noise figures)."""
    from blocks.hand import HandPlant
    return {k: p.default for k, p in HandPlant.parameters().items()}


_GEOMETRY: dict = {}
_TABLES: dict = {}


def _geometry(finger: int) -> tuple:
    g = _GEOMETRY.get(finger)
    if g is None:
        d = _plant_defaults()
        L1, L2 = (float(v) for v in d["link_lengths"][finger - 1])
        deg = math.pi / 180.0
        g = (L1, L2, float(d["kappa1"]) * deg, float(d["kappa2"]) * deg, float(d["smin_width"]),
             float(d["lock_width"]), float(d["stroke"]))
        _GEOMETRY[finger] = g
    return g


def nominal_contact_gain(E, finger: int, vertical: float = 0.0) -> np.ndarray:
    """K^(E) = [k_pre (1 - lam) + k_post lam] * (dr/ds + vertical * dz/ds) at s = clip(E, 0, stroke), nominal
    parameters, N per N.

    lam = (1 + tanh((s - 45.0)/w_L))/2, k_pre = 1.0, k_post = 0.7; dr/ds and dz/ds from
    ``blocks.hand.finger_kinematics`` with the lock at 45.0 mm and HandPlant's default geometry of ``finger`` (1, 2,
    3). ``vertical`` (kappa) is the assumed ratio of the tip's vertical friction to its normal force, F_z / F_tip
    (docs/force.md, "The vertical friction in the statics"); 0 (the default) leaves dz/ds out, the very bits of the
    plain curve. E is clipped to the screw's travel [0, stroke]. Works on arrays; returns an array of E's shape.
    """
    from blocks.hand import finger_kinematics
    L1, L2, k1, k2, w, wL, stroke = _geometry(finger)
    s = np.minimum(np.maximum(np.asarray(E, dtype=float), 0.0), stroke)
    kin = finger_kinematics(s, NOMINAL_LOCK, L1, L2, k1, k2, w)
    drds = kin[2]
    if vertical != 0.0:
        drds = drds + vertical * kin[3]
    lam = 0.5 + 0.5 * np.tanh((s - NOMINAL_LOCK) * (1.0 / wL))
    return (NOMINAL_K_PRE + (NOMINAL_K_POST - NOMINAL_K_PRE) * lam) * drds


def _gain_data(statics, finger: int, vertical: float = 0.0) -> tuple:
    """(K_const, table, geom) for the kernels: a constant K^ (table and geom empty), or K_const = 0 with the
    table nominal_contact_gain(k * 0.01, finger, vertical), k = 0 .. stroke/0.01, and geom = [L1, L2, k1, k2, w,
    w_L, stroke, s_lock, k_pre, k_post - k_pre, vertical] for values off the lattice. The table is shared by the
    blocks of one finger and ``vertical``."""
    if not isinstance(statics, str):
        return float(statics), np.zeros(0), np.zeros(0)
    key = (finger, float(vertical))
    t = _TABLES.get(key)
    if t is None:
        L1, L2, k1, k2, w, wL, stroke = _geometry(finger)
        table = nominal_contact_gain(np.arange(int(round(stroke / _LATTICE)) + 1) * _LATTICE, finger, vertical)
        geom = np.array([L1, L2, k1, k2, w, wL, stroke, NOMINAL_LOCK, NOMINAL_K_PRE,
                         NOMINAL_K_POST - NOMINAL_K_PRE, float(vertical)])
        t = _TABLES[key] = (table, geom)
    return 0.0, t[0], t[1]


@kernel_function
def contact_gain(E, K_const, table, geom):
    """K^(E) inside a kernel: ``K_const`` when > 0 (``statics: <number>``), else the nominal curve at
    s = clip(E, 0, stroke): ``table[k]`` where s is exactly the lattice value k * 0.01 (the very bits of
    :func:`nominal_contact_gain`), else evaluated with ``math`` in the order of ``finger_kinematics`` (within an ulp
    or so of numpy's evaluation: numpy's SIMD tanh and math.tanh differ in the last bit on a few values)."""
    if K_const > 0.0:
        return K_const
    stroke = geom[6]
    s = E
    if s < 0.0:
        s = 0.0
    if s > stroke:
        s = stroke
    k = round(s * 100.0)
    if k >= 0 and k < table.shape[0] and k * 0.01 == s:
        return float(table[k])
    return lock_gain(s, geom[7], geom)      # the curve itself, with the nominal lock


@kernel_function
def memo_contact_gain(x, p, E, e_slot, k_slot):
    """K^(E) through the memo slots x[e_slot] (the last E at which K^ was evaluated) and x[k_slot] (K^ there)."""
    if E == x[e_slot]:
        return x[k_slot]
    K = contact_gain(E, p.K_const, p.table, p.geom)
    x[e_slot] = E
    x[k_slot] = K
    return K


@kernel_function
def push_encoder_ring(x, p, E, pos_slot, old_slot):
    """Push E into the encoder ring from ``p.speed0`` (slot x[pos_slot]: the oldest value), then x[old_slot] :=
    E_{k+1-m}, for the next tick's v^."""
    r0 = p.speed0
    j = int(x[pos_slot])
    x[r0 + j] = E
    j = 0 if j + 1 == p.m else j + 1
    x[pos_slot] = float(j)
    x[old_slot] = x[r0 + j]


# ---------------------------------------------------------------------- shared validation
def _check_bool(block, name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise block.error(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _check_finger(block, finger) -> int:
    f = check_int(block, "finger", finger, minimum=1)
    if f > 3:
        raise block.error(f"finger must be 1, 2 or 3, got {f}")
    return f


def _check_statics(block, statics):
    if isinstance(statics, str):
        return check_choice(block, "statics", statics, ("nominal",))
    return check_positive(block, "statics", statics)


def _check_drag(block, drag, window) -> tuple[float, int]:
    """(b, m): linkage-drag compensation, N per mm/s ('nominal': the plant's b_L), and the speed window, ticks.

    L_ch is learned on L - b v^ and predicted as (that) + b v^_k, so the drag the finger had while approaching
    does not stay in L_ch once it stops; v^_k = (E_k - E_{k-m}) / (m dt) from the encoder (a ring of the last m
    encoder values in the state, pushed every tick)."""
    if isinstance(drag, str):
        check_choice(block, "drag", drag, ("nominal",))
        drag = float(_plant_defaults()["b_L"])
    return check_nonnegative(block, "drag", drag), _check_samples(block, "speed_window", window, 1)


def _check_lock_step(block, lock_step, finger: int) -> float:
    """The nominal lock step dL_lock, N: 'nominal' (HandPlant's default step of ``finger``) or a number > 0."""
    if isinstance(lock_step, str):
        check_choice(block, "lock_step", lock_step, ("nominal",))
        return float(_plant_defaults()["lock_step"][finger - 1])
    return check_positive(block, "lock_step", lock_step)


def _check_vertical(block, vertical) -> float:
    """kappa, the assumed F_z / F_tip of the statics' vertical term (a finite number; 0: off)."""
    if isinstance(vertical, (bool, np.bool_)) or not isinstance(vertical, (int, float, np.integer, np.floating)):
        raise block.error(f"vertical must be a number, got {vertical!r}")
    v = float(vertical)
    if not math.isfinite(v) or abs(v) > 2.0:
        raise block.error(f"vertical must lie in [-2, 2] (a friction ratio F_z / F_tip), got {v}")
    return v


def _check_samples(block, pname, value, minimum) -> int:
    """A count of samples the block keeps in its state (a window, a guard): ``minimum`` .. MAX_BUFFER."""
    return check_int(block, pname, value, minimum=minimum, maximum=MAX_BUFFER, unit="samples")


def _prefix_fsums(w) -> list:
    """``[math.fsum(w[:k]) for k in range(len(w) + 1)]`` in linear time: the exact running sum kept as
    non-overlapping partials (Shewchuk's algorithm, the one ``math.fsum`` uses), each prefix rounded once by
    ``math.fsum`` of its few partials, so every value is the correctly rounded sum, the very bits of fsum(w[:k])."""
    partials: list = []
    out = [0.0]
    for x in w:
        i = 0
        for y in partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                partials[i] = lo
                i += 1
            x = hi
        partials[i:] = [x]
        out.append(math.fsum(partials))
    return out


def _sample_time(block, dt) -> float:
    return check_positive(block, "sample time", dt)


_INPUTS = {
    "contact": Port(dtype=bool, doc="contact detected (e.g. ContactDetector.contact)"),
    "L": Port(unit="N", doc="load cell"),
    "E": Port(unit="mm", doc="lead-screw encoder"),
    "reset": Port(dtype=bool, default=False, doc="clear the latch (latch: true)"),
}
_OUTPUTS = {
    "F": Port(feedthrough=None, unit="N", doc="estimated fingertip force (signed; 0 while not in contact)"),
    "L_ch": Port(feedthrough=("L", "E"), unit="N",
                 doc="estimated L_challenges (held from detection; before it, the value that would be held)"),
    "active": Port(dtype=bool, feedthrough=("contact", "reset"), doc="estimating (contact, latched if latch)"),
}
_ALG3_INPUTS = {**_INPUTS, "lift": Port(dtype=bool, default=False,
                                        doc="the support is removed (its rising edge starts the tare, tare > 0)")}


# ---------------------------------------------------------------------- Algorithm 3
class ForceEstimator(Block):
    """Algorithm 3: fingertip force from the load cell, L_challenges a weighted average of the samples before contact.

    Inputs ``contact`` (bool), ``L`` (N), ``E`` (mm), ``reset`` (bool, default false), ``lift`` (bool, default
    false: read only with ``tare`` > 0). Outputs ``F`` (N, signed), ``L_ch`` (N) and ``active`` (bool).

    Equations, at tick k with the buffer b_a = L_{k-a} (a = 1 is the newest sample pushed, a = 1 .. N+g):

        active_k = contact_k or (latch and active_{k-1} and not reset_k)
        L_ch,k   = sum_{i=1..N} w_i b_{g+i} / sum_{i=1..n} w_i         (n = N, or the count-aware n below)
        F_k      = (L_k - L_ch,k) / K^(E_k)   if active_k,   0 otherwise
        update:  if not active_k: push L_k (b_1 := L_k, every other sample one older), else the buffer is frozen
        with drag b > 0: push L_k - b v^_k instead, and add b v^_k to L_ch,k (v^_k = (E_k - E_{k-m})/(m dt))

    So at the first contact sample the average covers L_{T-g-1} .. L_{T-g-N} (the current sample is excluded, and
    the guard g skips the newest g samples, which already carry contact force because detection lags contact),
    and L_ch stays constant while active. Before contact L_ch is the value that would be held if contact came now.

    Weights (i = 1 is the newest sample in the window): uniform w_i = 1; linear w_i = N + 1 - i; exponential
    w_i = decay**(i - 1). Start: ``zero`` (every slot 0 at the first tick: the paper), ``first`` (every slot = the
    first L), ``count_aware`` (the average covers only samples actually pushed: n = min(N, pushed - g), and
    L_ch = 0 while n <= 0). ``shift: literal`` is the paper's lines 9-12 as printed (b_1 := L, then b_2 := b_1,
    ...): every slot ends up holding the newest L, so L_ch = L_{T-1}; for the ablation only. ``latch: false`` is
    the paper's stateless form (contact dropping to false resets F to 0 and refills the buffer with contaminated
    samples). K^ is a constant (``statics: <number>``) or the nominal contact-gain curve (``statics: nominal``):
    K^(E) = [1.0 (1 - lam) + 0.7 lam] dr/ds with the lock at 45.0 mm (docs/force.md).

    Implementation: a ring of N + g slots and running sums updated in O(1) per push (uniform: W += enter - leave;
    linear: W += N enter - S, S += enter - leave; exponential: W = enter + decay (W - decay**(N-1) leave)), with
    an exact re-summation every N + g pushes so rounding never accumulates.

    State slots (one layout for a single run and every ensemble member; constants of this module): ``latched``
    (LATCHED, 0/1), ``W`` (W_SUM, the weighted window sum), ``S`` (S_SUM, the plain window sum, linear weights),
    ``pos`` (POS, the ring's write slot), ``full`` (FULL, 0/1: every slot holds a pushed sample, after N + g
    pushes or a fill; until then ``pos`` is the number of samples pushed), ``speed_pos``
    (SPEED_POS, the encoder ring's slot of E_{k-m}, drag only), ``speed_E_old`` (SPEED_OLD, E_{k-m}), ``gain_E``,
    ``gain`` (GAIN_E, GAIN: the last E at which K^ was evaluated, and K^ there: a memo), then ``ring[0]`` ..
    ``ring[N+g-1]`` (from RING: the buffer; :meth:`buffer` gives it in age order) and, with drag, ``speed_E[0]``
    .. ``speed_E[m-1]`` (the last m encoder values, from ``params().speed0``).

    Parameters
    ----------
    N : int
        Samples averaged (1 .. 1,000,000: the ring holds N + g samples per member, 8 bytes each). Default 10.
    weights : str
        'uniform', 'linear' (newest weighted most) or 'exponential' (see ``decay``).
    decay : float
        Ratio of successive exponential weights, in (0, 1] (used with weights='exponential').
    guard : int
        Skip the newest g samples before detection (0 .. 1,000,000). Default 20: on the hand plant detection lags
        the first contact force by 4-12 samples before the lock and 9-34 after it, and those samples carry contact
        force (docs/force.md).
    start : str
        Buffer start: 'zero' (the paper), 'first' (first L) or 'count_aware'.
    latch : bool
        True: stay active (and keep L_ch) from the first contact until ``reset``; false: the paper's stateless form.
    shift : str
        'fifo' (the intended shift register) or 'literal' (the printed lines 9-12: all slots equal; ablation).
    statics : str or float
        'nominal' (K^(E), the nominal contact-gain curve of ``finger``) or a positive constant K^, N per N.
    finger : int
        Which finger's nominal geometry K^(E) uses (1, 2, 3).
    drag : float or str
        Linkage-drag compensation b, N per mm/s (>= 0; 'nominal': the plant's nominal 0.02). 0 (default, the
        paper): none. Otherwise the buffer holds L - b v^ and L_ch = (the average) + b v^_k, with the encoder
        speed v^_k = (E_k - E_{k-m})/(m dt), so the drag of the approach does not stay in L_ch once the finger
        stops (docs/force.md).
    speed_window : int
        m, ticks of the encoder-speed estimate used by ``drag`` (1 .. 1,000,000).
    lock : str
        'none' (default: Algorithm 3 as above, bit for bit) or 'detect': lock-aware estimation (docs/force.md,
        "Lock-aware estimation"). The self-lock is detected from the learned samples (E, L), the window's oldest
        (N + g ticks old): from 43.0 mm (45.0 - 2.0) the window's mean L is the baseline; the lock s (mm) is where
        the smoothed L (one pole, 0.2 per sample, on L and E alike) rises half the nominal step above it; 1 mm
        later the rise is the step D (N) and s is corrected for it. At a contact before that: a rise of >= 0.15
        steps is a ramp begun (s from the rise), else the lock is a 9-node mixture of the prior N(45.0, 0.5^2) mm
        truncated to [max(bound, 43.8), 46.2] (the bound: where the rise would have reached 0.15). Then
        L_ch = mean_w(L_j - D lam(E_j - s)) + D lam(E_k - s), lam(d) = (1 + tanh(d/0.25))/2, and
        K^ = K^(E; s), the nominal curve with the lock at s (the mixture's means). Frozen while active; a finger
        that opens back below 42 mm before contact searches again. Needs statics 'nominal' and shift 'fifo'.
        Extra state: the LOCK_SLOTS (see :meth:`lock_estimate`) and ``ring_E[0..N+g-1]``, the E of each sample.
    lock_step : float or str
        The nominal lock step dL_lock, N (> 0), used by ``lock: detect`` for its thresholds and until the step
        is measured; 'nominal' (default): HandPlant's default step of ``finger`` (1.5, 1.8, 1.3 N).
    tare : float or None
        The weight tare at the lift, s (>= 0; 0 or null: off, the default, and ``lift`` is not read). On the
        rising edge of ``lift`` while active, for n = round(tare/T) samples: with ``tare_hold`` F is held at
        (L_pre - L_ch)/K^(E), L_pre the mean L before the edge (one pole, a = 2/(n_m + 1), n_m = max(1,
        round(n/2)), updated every active tick); then the mean of the window's last n_m samples minus L_pre is
        added to L_ch (the output L_ch includes it) and estimation resumes. Once per contact; cleared when not
        active. Either lock mode. Extra state: TARE_SLOTS (docs/force.md, "The weight at the lift": measured on
        the stable grasp it does not help, the vertical friction term is in L before the lift; hence off).
    tare_hold : bool
        True (default): hold F during the tare window (the force loop then keeps the self-locking screw still);
        false: F is estimated as usual during the window and only the offset is added at its end (a re-latch).
    vertical : float
        kappa, the assumed ratio F_z / F_tip of the tip's vertical friction to its normal force (the plant's Fzo
        sign), in [-2, 2]: K^ = split (dr/ds + kappa dz/ds) from the same nominal kinematics, in both lock modes
        (docs/force.md, "The vertical friction in the statics"). 0 (default): K^ = split dr/ds, bit for bit.
        Needs statics 'nominal'.
    """

    inputs = _ALG3_INPUTS
    outputs = _OUTPUTS
    # output_kernel = alg3_output, update_kernel = alg3_update (lock: detect: alg3_lock_output,
    # alg3_lock_update): set below the kernels' definitions

    def __init__(self, *, N: int = 10, weights: str = "uniform", decay: float = 0.8, guard: int = 20,
                 start: str = "zero", latch: bool = True, shift: str = "fifo", statics: str | float = "nominal",
                 finger: int = 1, drag: float | str = 0.0, speed_window: int = 10, lock: str = "none",
                 lock_step: float | str = "nominal", tare: float | None = None, tare_hold: bool = True,
                 vertical: float = 0.0):
        self.N = _check_samples(self, "N", N, 1)
        self.weights = check_choice(self, "weights", weights, WEIGHTS)
        self.decay = check_positive(self, "decay", decay)
        if self.decay > 1.0:
            raise self.error(f"decay must lie in (0, 1], got {self.decay}")
        self.guard = _check_samples(self, "guard", guard, 0)
        self.start = check_choice(self, "start", start, STARTS)
        self.latch = _check_bool(self, "latch", latch)
        self.shift = check_choice(self, "shift", shift, SHIFTS)
        self.finger = _check_finger(self, finger)
        self.statics = _check_statics(self, statics)
        self.drag, self.speed_window = _check_drag(self, drag, speed_window)
        self.lock = check_choice(self, "lock", lock, LOCK_MODES)
        self.lock_step = _check_lock_step(self, lock_step, self.finger)
        if self.lock == "detect" and self.statics != "nominal":
            raise self.error(f"lock: detect needs statics: nominal (it shifts the nominal curve to the detected "
                             f"lock), got statics {self.statics!r}")
        if self.lock == "detect" and self.shift != "fifo":
            raise self.error("lock: detect needs shift: fifo (the literal shift keeps no window to detect the lock "
                             "in)")
        N_, g = self.N, self.guard
        self.M = N_ + g
        if self.weights == "uniform":
            w = [1.0] * N_
        elif self.weights == "linear":
            w = [float(N_ + 1 - i) for i in range(1, N_ + 1)]
        else:
            w = [self.decay ** (i - 1) for i in range(1, N_ + 1)]
        self.w = w
        # den[c]: the weight sum after c pushes (c = 0 .. M); inf (L_ch = 0) when the window holds no pushed sample
        full = math.fsum(w)
        if self.start == "count_aware":
            prefix = _prefix_fsums(w)     # prefix[k] = fsum(w[:k]), in linear time (N may be a million)
            den = [prefix[min(N_, c - g)] if c - g >= 1 else math.inf for c in range(self.M + 1)]
        else:
            den = [full] * (self.M + 1)
        self.den = den
        m = self.speed_window if self.drag > 0.0 else 0
        self.state_names = (("latched", "W", "S", "pos", "full", "speed_pos", "speed_E_old", "gain_E", "gain")
                            + tuple(f"ring[{i}]" for i in range(self.M))
                            + tuple(f"speed_E[{i}]" for i in range(m)))
        if self.lock == "detect":
            self.state_names += LOCK_SLOTS + tuple(f"ring_E[{i}]" for i in range(self.M))
            self.output_kernel = alg3_lock_output
            self.update_kernel = alg3_lock_update
        self.vertical = _check_vertical(self, vertical)
        if self.vertical != 0.0 and self.statics != "nominal":
            raise self.error(f"vertical needs statics: nominal (it adds kappa dz/ds to the nominal curve), got "
                             f"statics {self.statics!r}")
        self.tare = 0.0 if tare is None else check_nonnegative(self, "tare", tare)
        self.tare_hold = _check_bool(self, "tare_hold", tare_hold)
        self.tr0 = len(self.state_names)
        if self.tare > 0.0:
            self.state_names += TARE_SLOTS
        self._dt = 1e-3
        self._p = None

    def configure(self, dt: float) -> None:
        self._dt = _sample_time(self, dt)
        self._p = None
        if self.tare > 0.0 and samples(self, "tare", self.tare, self._dt) < 1:
            raise self.error(f"tare must be 0 (off) or at least one sample ({self._dt:g} s), got {self.tare:g} s")

    def params(self) -> "ForceEstimatorParams":
        """The kernels' data (the sample time defaults to 1 ms when ``configure`` was not called)."""
        if self._p is None:
            K_const, table, geom = _gain_data(self.statics, self.finger, self.vertical)
            drag = self.drag > 0.0
            self._p = ForceEstimatorParams(
                N=self.N, M=self.M, guard=self.guard, wmode=WEIGHTS.index(self.weights), decay=float(self.decay),
                decay_last=float(self.decay ** (self.N - 1)), w=np.array(self.w, dtype=np.float64),
                count_aware=self.start == "count_aware", den=np.array(self.den, dtype=np.float64),
                den_full=float(math.fsum(self.w)),
                first=self.start == "first", literal=self.shift == "literal",
                fill=self.start == "first" or self.shift == "literal", latch=self.latch,
                plain=self.start == "zero" and not drag,
                K_const=K_const, table=table, geom=geom, drag=drag, b=float(self.drag), m=int(self.speed_window),
                inv=float(1.0 / (self.speed_window * self._dt)), speed0=RING + self.M,
                **self._tare_params())
            if self.lock == "detect":
                lk0 = RING + self.M + (self.speed_window if drag else 0)
                wL = float(geom[5])
                self._p = ForceEstimatorLockParams(
                    *self._p, lk0=lk0, lkE=lk0 + len(LOCK_SLOTS), lk_E0=NOMINAL_LOCK - LOCK_ZONE,
                    lk_mu=NOMINAL_LOCK, lk_sd=LOCK_PRIOR_SD, lk_D=float(self.lock_step), lk_a=LOCK_SMOOTH,
                    lk_thr=LOCK_CROSS, lk_thrp=LOCK_PARTIAL, lk_settle=LOCK_SETTLE, lk_rearm=LOCK_REARM,
                    lk_far=LOCK_FAR, lk_hw=0.5 * wL, lk_inv_wL=1.0 / wL,
                    lk_bound=0.5 * wL * math.log((1.0 - LOCK_PARTIAL) / LOCK_PARTIAL), lk_span=LOCK_SPAN,
                    lk_nodes=LOCK_NODES)
        return self._p

    def _tare_params(self) -> dict:
        n = samples(self, "tare", self.tare, self._dt) if self.tare > 0.0 else 0
        n_m = max(1, int(math.floor(n / 2.0 + 0.5)))
        return {"tare": n > 0, "tr0": int(self.tr0), "tare_n": int(n), "tare_nm": int(n_m),
                "tare_inv": float(1.0 / n_m), "tare_a": float(2.0 / (n_m + 1.0)), "tare_hold": self.tare_hold}

    def tare_estimate(self, x, member: int = 0) -> dict:
        """The weight tare's state of a state row (``tare`` > 0 only): ``phase`` (0 armed, 1 in the window, 2
        done), ``offset`` (N, added to L_ch), ``L_pre`` (N, the mean L before the lift)."""
        if self.tare <= 0.0:
            raise ValueError("tare_estimate needs tare > 0")
        x = np.asarray(x, dtype=float)
        if x.ndim == 2:
            x = x[member]
        b = self.tr0
        return {"phase": int(x[b + TR_PH]), "offset": float(x[b + TR_OFF]), "L_pre": float(x[b + TR_PRE])}

    def init(self, n: int, rng=None) -> np.ndarray:
        """Every slot 0 (the buffer starts empty; ``start: first`` fills it at the first tick), the K^ memo
        holding (0, K^(0)). With ``lock: detect``: the lock assumed at the prior's mean 45.0 mm with the nominal
        step, and the memo empty (its E slot -1e300)."""
        x = np.zeros((n, len(self.state_names)))
        x[:, GAIN] = self.gain(0.0)
        if self.lock == "detect":
            p = self.params()
            x[:, p.lk0 + LK_S] = p.lk_mu
            x[:, p.lk0 + LK_D] = p.lk_D
            x[:, p.lk0 + LK_SD] = p.lk_mu
            x[:, p.lk0 + LK_DD] = p.lk_D
            x[:, GAIN_E] = _NO_E
            x[:, p.lk0 + LK_SHE] = _NO_E
        return x

    def lock_estimate(self, x, member: int = 0) -> dict:
        """The lock detector's state of a state row (or row ``member`` of an (n, nx) array), ``lock: detect``
        only: ``state`` (0 below the search zone, 1 searching, 2 crossed, 3 step measured), ``s`` (mm) and ``D``
        (N) the lock position and step the estimator uses now, ``detected`` (state >= 2), ``s_detected`` and
        ``D_detected`` (the detector's own figures, meaningful once detected)."""
        if self.lock != "detect":
            raise ValueError("lock_estimate needs lock: detect")
        x = np.asarray(x, dtype=float)
        if x.ndim == 2:
            x = x[member]
        b = self.params().lk0
        st = int(x[b + LK_ST])
        return {"state": st, "detected": st >= 2, "s": float(x[b + LK_S]), "D": float(x[b + LK_D]),
                "s_detected": float(x[b + LK_SD]), "D_detected": float(x[b + LK_DD])}

    def buffer(self, x, member: int = 0) -> list:
        """The buffer in age order [L_{T-1}, L_{T-2}, ..., L_{T-N-g}] of a state row (or of row ``member`` of an
        (n, nx) state array), for inspection and tests."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 2:
            x = x[member]
        R, p, M = x[RING:RING + self.M].tolist(), int(x[POS]), self.M
        return [R[(p - a) % M] for a in range(1, M + 1)]

    def gain(self, E: float) -> float:
        """K^(E) as the kernels compute it (:func:`contact_gain` with this block's statics)."""
        p = self.params()
        return contact_gain(float(E), p.K_const, p.table, p.geom)


# ---------------------------------------------------------------------- Algorithm 3 kernels (one member)
LATCHED, W_SUM, S_SUM, POS, FULL, SPEED_POS, SPEED_OLD, GAIN_E, GAIN, RING = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
UNIFORM, LINEAR, EXPONENTIAL = 0, 1, 2

#: plain: start 'zero' and no drag (L_ch = W / sum(w)); fill: start 'first' or the literal shift
ForceEstimatorParams = namedtuple(
    "ForceEstimatorParams", "N M guard wmode decay decay_last w count_aware den den_full first literal fill latch "
                            "plain K_const table geom drag b m inv speed0 "
                            "tare tr0 tare_n tare_nm tare_inv tare_a tare_hold")


@kernel_function
def alg3_average(x, p, L, E):
    """Algorithm 3's L_challenges from the window before this tick: the weighted average (with the drag term)."""
    if p.plain:                     # start 'zero', no drag: W / sum(w)
        return x[W_SUM] / p.den_full
    full = x[FULL] != 0.0
    if full or x[POS] != 0.0 or not p.first:
        if p.count_aware:           # the weights of the samples pushed so far: c = N + g once full, else pos
            lch = x[W_SUM] / float(p.den[p.M if full else int(x[POS])])
        else:
            lch = x[W_SUM] / p.den_full
        if p.drag:
            lch = lch + p.b * ((E - x[SPEED_OLD]) * p.inv)
        return lch
    return L


def alg3_output(t, x, p, contact, L, E, reset, lift=False):
    """(F, L_ch, active) from the state before this tick's update (the equations of the class docstring)."""
    lch = alg3_average(x, p, L, E)
    if contact or (x[LATCHED] != 0.0 and not reset):
        K = memo_contact_gain(x, p, E, GAIN_E, GAIN)   # the memo slots; E moves by lattice steps
        if p.tare:
            return _tare_output(x, p, L, lch, K, lift)
        return (L - lch) / K, lch, True
    if p.tare:
        lch = lch + x[p.tr0 + TR_OFF]
    return 0.0, lch, False


@kernel_function
def _tare_output(x, p, L, lch, K, lift):
    """(F, L_ch, True) in contact with the tare: L_ch plus the offset; F held at (L_pre - L_ch)/K^ in the window
    (from the rising edge of ``lift``) with tare_hold."""
    b = p.tr0
    ph = x[b + TR_PH]
    if p.tare_hold:
        if ph == 1.0:
            return (x[b + TR_PRE] - lch) / K, lch + x[b + TR_OFF], True
        if ph == 0.0 and lift and x[b + TR_LP] == 0.0:
            return (x[b + TR_AVG] - lch) / K, lch, True
    lch = lch + x[b + TR_OFF]
    return (L - lch) / K, lch, True


@kernel_function
def _tare_update(x, p, active, L, lift):
    """The tare's update: armed (phase 0) it follows the mean L and waits for the rising edge of ``lift``; in the
    window (1) it sums the last n_m samples of L; at the window's end the offset += their mean - L_pre (2: done).
    Not active: everything cleared (the next contact learns a new L_ch)."""
    b = p.tr0
    if not active:
        x[b + TR_PH] = 0.0
        x[b + TR_OFF] = 0.0
        x[b + TR_AVG] = L
        x[b + TR_LP] = 1.0 if lift else 0.0
        return
    ph = x[b + TR_PH]
    if ph == 0.0:
        if lift and x[b + TR_LP] == 0.0:
            x[b + TR_PH] = 1.0
            x[b + TR_PRE] = x[b + TR_AVG]
            x[b + TR_CNT] = 0.0
            x[b + TR_SUM] = 0.0
    elif ph == 1.0:
        c = x[b + TR_CNT] + 1.0
        x[b + TR_CNT] = c
        if c > p.tare_n - p.tare_nm:
            x[b + TR_SUM] = x[b + TR_SUM] + L
        if c >= p.tare_n:
            x[b + TR_OFF] = x[b + TR_OFF] + (x[b + TR_SUM] * p.tare_inv - x[b + TR_PRE])
            x[b + TR_PH] = 2.0
    x[b + TR_AVG] = x[b + TR_AVG] + p.tare_a * (L - x[b + TR_AVG])
    x[b + TR_LP] = 1.0 if lift else 0.0


def alg3_update(t, x, p, contact, L, E, reset, lift=False):
    """Push L (or L - b v^) into the ring unless active; the running sums, re-summed every N + g pushes. With
    the tare, its update first (on the raw L)."""
    if p.tare:
        _tare_update(x, p, contact or (x[LATCHED] != 0.0 and not reset), L, lift)
    if p.drag:                      # learn L - b v^; push E into the encoder ring (slot: the oldest value)
        L = L - p.b * ((E - x[SPEED_OLD]) * p.inv)
        push_encoder_ring(x, p, E, SPEED_POS, SPEED_OLD)
    if contact or (x[LATCHED] != 0.0 and not reset):       # active: the buffer is frozen
        x[LATCHED] = 1.0 if p.latch else 0.0
        if p.first and x[FULL] == 0.0:
            _alg3_fill(x, p, L)
        return
    if reset:                       # not active: latched already 0 unless this reset releases it
        x[LATCHED] = 0.0
    if p.fill and (p.literal or x[FULL] == 0.0):
        _alg3_fill(x, p, L)         # start 'first' at the first tick; 'literal': every slot := the newest L
        return
    pos = int(x[POS])
    M = p.M
    g = p.guard
    ri = RING + pos
    leave = x[ri]
    if g == 0:
        enter = L
    else:                           # the slot of age g: (pos - g) mod M
        enter = x[ri - g] if pos >= g else x[ri - g + M]
    x[ri] = L
    wmode = p.wmode
    if wmode == UNIFORM:
        x[W_SUM] = x[W_SUM] + enter - leave
    elif wmode == LINEAR:
        S = x[S_SUM]
        x[W_SUM] = x[W_SUM] + p.N * enter - S
        x[S_SUM] = S + enter - leave
    else:
        x[W_SUM] = enter + p.decay * (x[W_SUM] - p.decay_last * leave)
    if pos + 1 == M:
        x[POS] = 0.0
        x[FULL] = 1.0
        _alg3_resum(x, p, 0)
    else:
        x[POS] = pos + 1.0


@kernel_function
def _alg3_fill(x, p, L):
    """Every slot of the ring := L (the ring full), and the sums re-summed."""
    M = p.M
    for i in range(M):
        x[RING + i] = L
    x[FULL] = 1.0
    _alg3_resum(x, p, int(x[POS]))


@kernel_function
def _alg3_resum(x, p, pos):
    """Exact window sums from the ring (oldest sample first), so the running sums never drift. The weights are
    1.0 (uniform: W = S), N + 1 - i (linear) or p.w[i - 1] (exponential), the products the same bits as w_i * b."""
    M, N, wmode = p.M, p.N, p.wmode
    j = (pos - p.guard - N) % M     # the oldest slot of the window: age g + N
    S = 0.0
    W = 0.0
    for i in range(N, 0, -1):
        b = x[RING + j]
        S = S + b
        if wmode == LINEAR:
            W = W + float(N + 1 - i) * b
        elif wmode != UNIFORM:
            W = W + float(p.w[i - 1]) * b
        j += 1
        if j == M:
            j = 0
    x[W_SUM] = S if wmode == UNIFORM else W
    x[S_SUM] = S


ForceEstimator.output_kernel = staticmethod(alg3_output)
ForceEstimator.update_kernel = staticmethod(alg3_update)
kernel_function(alg3_update)        # also a helper: the lock-aware update runs it first


# ---------------------------------------------------------------------- lock-aware Algorithm 3 (lock: detect)
#: the lock detector's slots, from params().lk0 (then ring_E[0 .. N+g-1] from params().lkE)
LOCK_SLOTS = (("lock_state", "lock_base", "lock_L_smooth", "lock_E_smooth", "lock_cross", "lock_s_detected",
               "lock_D_detected", "lock_s", "lock_D", "lock_window_share", "lock_mixture", "share_E", "share")
              + tuple(f"lock_node[{i}]" for i in range(LOCK_NODES))
              + tuple(f"lock_weight[{i}]" for i in range(LOCK_NODES)))
LK_ST, LK_B0, LK_LS, LK_ES, LK_XC, LK_SD, LK_DD, LK_S, LK_D, LK_WIN, LK_MIX, LK_SHE, LK_SH = range(13)
LK_NODE = 13
LK_WEIGHT = LK_NODE + LOCK_NODES
_INV_SQRT2 = 0.7071067811865476
_INV_SQRT2PI = 0.3989422804014327

ForceEstimatorLockParams = namedtuple(
    "ForceEstimatorLockParams", ForceEstimatorParams._fields + (
        "lk0", "lkE", "lk_E0", "lk_mu", "lk_sd", "lk_D", "lk_a", "lk_thr", "lk_thrp", "lk_settle", "lk_rearm",
        "lk_far", "lk_hw", "lk_inv_wL", "lk_bound", "lk_span", "lk_nodes"))


@kernel_function
def lock_gain(E, s_lock, geom):
    """K^(E) = [k_pre (1 - lam) + k_post lam] (dr/ds + kappa dz/ds) with the lock at ``s_lock`` (mm) instead of
    45.0: the nominal curve of :func:`contact_gain` (the same operations) shifted to a detected lock, s = clip(E, 0,
    stroke); kappa = geom[10] (``vertical``; 0 leaves dz/ds out)."""
    stroke = geom[6]
    s = E
    if s < 0.0:
        s = 0.0
    if s > stroke:
        s = stroke
    L1, L2, k1, k2, w, wL = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5]
    t = (s_lock - s) * (1.0 / w)
    if t == 0.0:                            # numpy's logaddexp(0, t), branch by branch
        sp = _LN2
    elif t < 0.0:
        sp = 0.0 + math.log1p(math.exp(t))
    else:
        sp = t + math.log1p(math.exp(-t))
    smin = s_lock - w * sp
    sig = math.exp(t - sp)
    q1 = k1 * smin
    q12 = q1 + k2 * (s - smin)
    dq1 = k1 * sig
    dq12 = k2 + (k1 - k2) * sig
    drds = L1 * math.cos(q1) * dq1 + L2 * math.cos(q12) * dq12
    kappa = geom[10]
    if kappa != 0.0:                        # the vertical friction's share: + kappa dz/ds
        drds = drds + kappa * -(L1 * math.sin(q1) * dq1 + L2 * math.sin(q12) * dq12)
    lam = 0.5 + 0.5 * math.tanh((s - s_lock) * (1.0 / wL))
    return float((geom[8] + geom[9] * lam) * drds)


@kernel_function
def _lock_prepare(x, p, pos, j):
    """The lock the next tick assumes: a point (s, D) once detected or once a rise has begun, else a mixture of
    LOCK_NODES lock positions (the prior N(45.0, sd) truncated to [max(bound, 45.0 - span), 45.0 + span], where
    ``bound`` is the least lock position consistent with no rise so far); and the window's lock share. ``pos``:
    the ring's write slot (the oldest sample of the window), ``j``: the slot of its newest sample."""
    b = p.lk0
    st = x[b + LK_ST]
    D = p.lk_D
    mix = 0.0
    if st >= 2.0:                               # detected: the detector's figures
        s = x[b + LK_SD]
        D = x[b + LK_DD]
    else:
        r = x[b + LK_LS] - x[b + LK_B0]
        if st == 1.0 and r >= p.lk_thrp * D:    # a ramp begun: s_L from the rise, lam(E_s - s_L) = r / D
            lam = r / D
            s = x[b + LK_ES] - p.lk_hw * math.log(lam / (1.0 - lam))
        else:                                   # not seen: the truncated prior, above the bound of no rise
            Ec = x[b + LK_ES] if st == 1.0 else x[p.lkE + j]
            lo = Ec + p.lk_bound
            if lo < p.lk_mu - p.lk_span:
                lo = p.lk_mu - p.lk_span
            hi = p.lk_mu + p.lk_span
            if lo >= hi:                        # past every lock without a rise: the nominal lock
                s = p.lk_mu
            else:
                mix = 1.0
                n = p.lk_nodes
                h = (hi - lo) / n
                tot = 0.0
                acc = 0.0
                for i in range(n):
                    si = lo + (i + 0.5) * h
                    z = (si - p.lk_mu) / p.lk_sd
                    wi = math.exp(-0.5 * z * z)
                    x[b + LK_NODE + i] = si
                    x[b + LK_WEIGHT + i] = wi
                    tot = tot + wi
                    acc = acc + wi * si
                for i in range(n):
                    x[b + LK_WEIGHT + i] = x[b + LK_WEIGHT + i] / tot
                s = acc / tot                   # the mixture's mean (for the far tests below)
    if s != x[b + LK_S] or mix != x[b + LK_MIX]:
        x[GAIN_E] = _NO_E                       # the memos belong to the previous lock
        x[b + LK_SHE] = _NO_E
        x[b + LK_S] = s
        x[b + LK_MIX] = mix
    elif mix != 0.0:
        x[GAIN_E] = _NO_E
        x[b + LK_SHE] = _NO_E
    x[b + LK_D] = D
    # the window's weighted mean lock share, as the window's weighted mean of L (the mixture: at the window's
    # weighted mean E)
    e = p.lkE
    Eo = x[e + pos]
    En = x[e + j]
    lo = Eo if Eo < En else En
    hi = En if Eo < En else Eo
    far = p.lk_far + (p.lk_span if mix != 0.0 else 0.0)
    if hi < s - far:
        win = 0.0
    elif lo > s + far:
        win = D
    else:
        M = p.M
        k = j
        acc = 0.0
        if mix != 0.0:
            for i in range(p.N):
                acc = acc + float(p.w[i]) * x[e + k]
                k = k - 1 if k > 0 else M - 1
            win = _lock_share(x, p, acc / p.den_full)
        else:
            for i in range(p.N):
                acc = acc + float(p.w[i]) * (0.5 + 0.5 * math.tanh((x[e + k] - s) * p.lk_inv_wL))
                k = k - 1 if k > 0 else M - 1
            win = D * (acc / p.den_full)
    x[b + LK_WIN] = win


@kernel_function
def _lock_share(x, p, E):
    """The lock share D lam(E - s) at E, over the mixture's nodes when there is one."""
    b = p.lk0
    if x[b + LK_MIX] == 0.0:
        return x[b + LK_D] * (0.5 + 0.5 * math.tanh((E - x[b + LK_S]) * p.lk_inv_wL))
    acc = 0.0
    for i in range(p.lk_nodes):
        acc = acc + x[b + LK_WEIGHT + i] * (0.5 + 0.5 * math.tanh((E - x[b + LK_NODE + i]) * p.lk_inv_wL))
    return x[b + LK_D] * acc


@kernel_function
def _lock_gain(x, p, E):
    """K^(E) with the lock assumed (the mixture's mean K^ when there is one), through the K^ memo."""
    if E == x[GAIN_E]:
        return x[GAIN]
    b = p.lk0
    if x[b + LK_MIX] == 0.0:
        K = lock_gain(E, x[b + LK_S], p.geom)
    else:
        K = 0.0
        for i in range(p.lk_nodes):
            K = K + x[b + LK_WEIGHT + i] * lock_gain(E, x[b + LK_NODE + i], p.geom)
    x[GAIN_E] = E
    x[GAIN] = K
    return K


def alg3_lock_output(t, x, p, contact, L, E, reset, lift=False):
    """(F, L_ch, active): Algorithm 3's L_ch with the window's lock share replaced by the share at the current E,
    and K^ from the nominal curve shifted to the lock (the equations of docs/force.md, lock-aware estimation)."""
    lch = alg3_average(x, p, L, E)   # Algorithm 3's average, as alg3_output
    b = p.lk0
    if E == x[b + LK_SHE]:          # the share memo (E moves by lattice steps)
        share = x[b + LK_SH]
    elif x[b + LK_MIX] == 0.0 and E < x[b + LK_S] - p.lk_far:
        share = 0.0                 # lam < 2e-9 there
    else:
        share = _lock_share(x, p, E)
        x[b + LK_SHE] = E
        x[b + LK_SH] = share
    lch = lch - x[b + LK_WIN] + share
    if contact or (x[LATCHED] != 0.0 and not reset):
        if p.tare:
            return _tare_output(x, p, L, lch, _lock_gain(x, p, E), lift)
        return (L - lch) / _lock_gain(x, p, E), lch, True
    if p.tare:
        lch = lch + x[p.tr0 + TR_OFF]
    return 0.0, lch, False


def alg3_lock_update(t, x, p, contact, L, E, reset, lift=False):
    """Algorithm 3's update (E pushed beside L); then, unless active, the lock detector on the window's oldest
    sample (E_w, L_w): the baseline at the zone's entry, the smoothed rise, the crossing, the step measured 1 mm
    later; and the figures the next tick uses."""
    active = contact or (x[LATCHED] != 0.0 and not reset)
    if not active:
        x[p.lkE + int(x[POS])] = E  # the slot alg3_update writes L into
    alg3_update(t, x, p, contact, L, E, reset, lift)
    if active:
        return                      # in contact the detector is frozen with the window
    M = p.M
    pos = int(x[POS])
    if x[FULL] == 0.0:
        return                      # the window not full yet (the first N + g ticks)
    j = pos - p.guard - 1
    if j < 0:
        j += M
    Lw = x[RING + pos]              # the detector learns the window's oldest sample (N + g ticks old), clear of
    Ew = x[p.lkE + pos]             # the contact force that a detection lagging the guard leaves in the newest
    b = p.lk0
    st = x[b + LK_ST]
    if st == 0.0 and Ew < p.lk_E0 - p.lk_rearm - p.lk_far and x[b + LK_MIX] == 0.0 and x[b + LK_S] == p.lk_mu \
            and x[b + LK_WIN] == 0.0:
        return                      # far below the zone, the nominal lock assumed already: nothing to do
    if st == 0.0:
        if Ew >= p.lk_E0:           # entering the zone: the baseline is the window's mean
            b0 = x[W_SUM] / p.den_full
            x[b + LK_B0] = b0
            x[b + LK_LS] = b0
            x[b + LK_ES] = Ew
            st = 1.0
    elif Ew < p.lk_E0 - p.lk_rearm:  # opened back below the zone: a new bend, search again
        st = 0.0
    else:
        a = p.lk_a
        x[b + LK_LS] = x[b + LK_LS] + a * (Lw - x[b + LK_LS])
        x[b + LK_ES] = x[b + LK_ES] + a * (Ew - x[b + LK_ES])
        rise = x[b + LK_LS] - x[b + LK_B0]
        if st == 1.0:
            if rise >= p.lk_thr * p.lk_D:       # crossed: s_L where the rise is half the nominal step
                x[b + LK_XC] = x[b + LK_ES]
                x[b + LK_SD] = x[b + LK_ES]
                x[b + LK_DD] = p.lk_D
                st = 2.0
        elif st == 2.0 and x[b + LK_ES] >= x[b + LK_XC] + p.lk_settle:
            D = rise                            # the step measured; the crossing was at lam = thr D_nom / D
            if D < 0.5 * p.lk_D:
                D = 0.5 * p.lk_D
            if D > 2.0 * p.lk_D:
                D = 2.0 * p.lk_D
            lam = p.lk_thr * p.lk_D / D
            if lam > 0.95:
                lam = 0.95
            x[b + LK_DD] = D
            x[b + LK_SD] = x[b + LK_XC] - p.lk_hw * math.log(lam / (1.0 - lam))
            st = 3.0
    x[b + LK_ST] = st
    _lock_prepare(x, p, pos, j)


# ---------------------------------------------------------------------- Kalman-filter estimator
def _plant_noise() -> tuple[float, float]:
    """(one-sigma load-cell measurement noise, drift step) from HandPlant's defaults, N: the white noise, the
    vibration (a sine of amplitude a has variance a^2/2) and the quantization (res^2/12), and the drift's
    random-walk step per tick."""
    d = _plant_defaults()
    var = float(d["noise_sd"]) ** 2 + float(d["vibration"]) ** 2 / 2.0 + float(d["res_L"]) ** 2 / 12.0
    return math.sqrt(var), float(d["drift_step"])


_MEAS_SD, _DRIFT_SD = _plant_noise()


class KalmanForceEstimator(Block):
    """Fingertip force with L_challenges tracked by a Kalman filter as a local linear trend in E before contact.

    Same ports as ForceEstimator plus ``F_std`` (N, the one-sigma uncertainty of F). The filter is filterpy's
    ``KalmanFilter`` model (state x = [level l (N, L_challenges at E_f), slope b (N/mm)], H = [1, 0], R =
    meas_sd^2; :meth:`make_filter` and :meth:`transition` build it), its predict/update written out in the kernel
    for the 2-state case (the tests run filterpy beside it on the same data).

    Before contact, each tick feeds the filter the sample (E_f, L_f) from g ticks earlier (the guard: the newest g
    samples before detection already carry contact force and are never learned). One filter step, with
    d = E_f - E_prev (the trend's "time" is E, so a finger at rest only drifts):

        predict:  l = l + b d;   P = F P F' + Q,   F = [[1, d], [0, 1]],
                  Q = q [[|d|^3/3, d|d|/2], [d|d|/2, |d|]] + [[drift_sd^2, 0], [0, 0]]     (q = slope_q)
        update:   s = P11 + R;  k = P[:, 0] / s;  [l, b] += k (L_f - l);  P = (I - k H) P

    (the integrated random walk of the slope in E plus the load cell's per-tick drift). At tick k, with the filter
    last updated at E_f and ``age`` ticks ago:

        L_ch  = l + b (E_k - E_f)                                     (the trend, predicted at the current E)
        F     = (L_k - L_ch) / K^(E_k)   if active, else 0
        F_std = sqrt(h P h' + q |D|^3/3 + drift_sd^2 age + R) / K^(E_k),  h = [1, D], D = E_k - E_f; 0 if not active

    While active the filter is frozen (no updates), so the prediction follows the posture: L_ch moves along the
    learned slope as E changes during the grasp, where Algorithm 3 holds a constant. active, latch, reset and
    K^ (``statics``, ``finger``) are as in ForceEstimator. The filter starts at l = b = 0 (the load cell and the
    encoder are zeroed with the finger straight) with P = diag(level_sd0^2, slope_sd0^2) at E = 0.

    State slots (one layout for a single run and every ensemble member; constants of this module): ``latched``
    (KF_LATCHED, 0/1), ``level``, ``slope`` (KF_LEVEL, KF_SLOPE), ``P11``, ``P12``, ``P22`` (KF_P11 ..: the
    covariance), ``E_f`` (KF_EF, the E of the last filter update), ``age`` (KF_AGE, ticks since that sample),
    ``held`` (KF_HELD, samples in the guard's delay line, at most g), ``delay_pos`` (KF_DPOS), ``speed_pos``,
    ``speed_E_old`` (KF_SPEED_POS, KF_SPEED_OLD: as in ForceEstimator, drag only), ``gain_E``, ``gain`` (KF_GAIN_E,
    KF_GAIN: the K^ memo), then ``delay_E[0..g-1]`` (from KF_DELAY), ``delay_L[0..g-1]`` (from KF_DELAY + g) and,
    with drag, ``speed_E[0..m-1]`` (from ``params().speed0``).

    Parameters
    ----------
    guard : int
        Learn only samples older than g ticks (0 .. 1,000,000). Default 20, as ForceEstimator.
    meas_sd : float
        Measurement noise R = meas_sd^2, N (> 0). Default: the plant's white noise, vibration and quantization
        combined, sqrt(0.03^2 + 0.015^2/2 + 0.01^2/12) = 0.0319 N.
    drift_sd : float
        Level random walk per tick, N (>= 0). Default: the plant's load-cell drift step, 5e-4 N.
    slope_q : float
        Spectral density q of the slope's random walk in E, N^2/mm^3 (>= 0): how fast the slope of L_challenges
        may change with posture. Default 3e-4 (tuned on plant touches, docs/force.md).
    level_sd0 : float
        Initial one-sigma uncertainty of the level, N (> 0).
    slope_sd0 : float
        Initial one-sigma uncertainty of the slope, N/mm (> 0).
    latch : bool
        True: stay active (and frozen) from the first contact until ``reset``; false: the stateless form.
    statics : str or float
        'nominal' (K^(E), the nominal contact-gain curve of ``finger``) or a positive constant K^, N per N.
    finger : int
        Which finger's nominal geometry K^(E) uses (1, 2, 3).
    drag : float or str
        Linkage-drag compensation b, N per mm/s, as in ForceEstimator: the filter learns L - b v^ and
        L_ch = l + b D + b v^_k (0: none, the default; 'nominal': the plant's nominal 0.02).
    speed_window : int
        m, ticks of the encoder-speed estimate v^_k = (E_k - E_{k-m})/(m dt) used by ``drag`` (1 .. 1,000,000).
    """

    inputs = _INPUTS
    outputs = {**_OUTPUTS, "F_std": Port(feedthrough=None, unit="N", doc="one-sigma uncertainty of F")}
    # output_kernel = kalman_output, update_kernel = kalman_update: set below the kernels' definitions

    def __init__(self, *, guard: int = 20, meas_sd: float = _MEAS_SD, drift_sd: float = _DRIFT_SD,
                 slope_q: float = 3e-4, level_sd0: float = 1.0, slope_sd0: float = 0.1, latch: bool = True,
                 statics: str | float = "nominal", finger: int = 1, drag: float | str = 0.0,
                 speed_window: int = 10):
        self.guard = _check_samples(self, "guard", guard, 0)
        self.meas_sd = check_positive(self, "meas_sd", meas_sd)
        self.drift_sd = check_nonnegative(self, "drift_sd", drift_sd)
        self.slope_q = check_nonnegative(self, "slope_q", slope_q)
        self.level_sd0 = check_positive(self, "level_sd0", level_sd0)
        self.slope_sd0 = check_positive(self, "slope_sd0", slope_sd0)
        self.latch = _check_bool(self, "latch", latch)
        self.finger = _check_finger(self, finger)
        self.statics = _check_statics(self, statics)
        self.drag, self.speed_window = _check_drag(self, drag, speed_window)
        self.r = self.meas_sd ** 2
        self.qd = self.drift_sd ** 2
        self.qs = self.slope_q
        self.q2 = self.slope_q / 2.0
        self.q3 = self.slope_q / 3.0
        g = self.guard
        m = self.speed_window if self.drag > 0.0 else 0
        self.state_names = (("latched", "level", "slope", "P11", "P12", "P22", "E_f", "age", "held", "delay_pos",
                             "speed_pos", "speed_E_old", "gain_E", "gain")
                            + tuple(f"delay_E[{i}]" for i in range(g)) + tuple(f"delay_L[{i}]" for i in range(g))
                            + tuple(f"speed_E[{i}]" for i in range(m)))
        self._dt = 1e-3
        self._p = None

    # ------------------------------------------------------------------ the filter, as filterpy sees it
    def make_filter(self):
        """A filterpy KalmanFilter with this block's initial state, H and R (F and Q are set per step)."""
        from filterpy.kalman import KalmanFilter
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.zeros((2, 1))
        kf.P = np.diag([self.level_sd0 ** 2, self.slope_sd0 ** 2])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[self.r]])
        return kf

    def transition(self, d: float):
        """(F, Q) of one filter step over an encoder change d, mm."""
        a = abs(d)
        F = np.array([[1.0, d], [0.0, 1.0]])
        Q = np.array([[self.q3 * (a * a * a) + self.qd, self.q2 * (d * a)], [self.q2 * (d * a), self.qs * a]])
        return F, Q

    # ------------------------------------------------------------------ the contract
    def configure(self, dt: float) -> None:
        self._dt = _sample_time(self, dt)
        self._p = None

    def params(self) -> "KalmanForceEstimatorParams":
        """The kernels' data (the sample time defaults to 1 ms when ``configure`` was not called)."""
        if self._p is None:
            K_const, table, geom = _gain_data(self.statics, self.finger)
            g = self.guard
            self._p = KalmanForceEstimatorParams(
                guard=g, age0=float(g + 1), r=float(self.r), qd=float(self.qd), qs=float(self.qs), q2=float(self.q2),
                q3=float(self.q3), latch=self.latch, K_const=K_const, table=table, geom=geom,
                drag=self.drag > 0.0, b=float(self.drag), m=int(self.speed_window),
                inv=float(1.0 / (self.speed_window * self._dt)), speed0=KF_DELAY + 2 * g)
        return self._p

    def init(self, n: int, rng=None) -> np.ndarray:
        """l = b = 0, P = diag(level_sd0^2, slope_sd0^2) at E_f = 0, empty delay line, the K^ memo holding
        (0, K^(0)); every other slot 0."""
        x = np.zeros((n, len(self.state_names)))
        x[:, KF_P11] = self.level_sd0 ** 2
        x[:, KF_P22] = self.slope_sd0 ** 2
        x[:, KF_GAIN] = self.gain(0.0)
        return x

    def gain(self, E: float) -> float:
        """K^(E) as the kernels compute it (:func:`contact_gain` with this block's statics)."""
        p = self.params()
        return contact_gain(float(E), p.K_const, p.table, p.geom)


# ---------------------------------------------------------------------- Kalman kernels (one member)
KF_LATCHED, KF_LEVEL, KF_SLOPE, KF_P11, KF_P12, KF_P22, KF_EF, KF_AGE, KF_HELD, KF_DPOS = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
KF_SPEED_POS, KF_SPEED_OLD, KF_GAIN_E, KF_GAIN, KF_DELAY = 10, 11, 12, 13, 14

KalmanForceEstimatorParams = namedtuple(
    "KalmanForceEstimatorParams", "guard age0 r qd qs q2 q3 latch K_const table geom drag b m inv speed0")


def kalman_output(t, x, p, contact, L, E, reset):
    """(F, L_ch, active, F_std): the trend predicted at the current E (the equations of the class docstring)."""
    d = E - x[KF_EF]
    lch = x[KF_LEVEL] + x[KF_SLOPE] * d
    if p.drag:
        lch = lch + p.b * ((E - x[KF_SPEED_OLD]) * p.inv)
    if contact or (x[KF_LATCHED] != 0.0 and not reset):
        K = memo_contact_gain(x, p, E, KF_GAIN_E, KF_GAIN)
        a = abs(d)
        var = x[KF_P11] + d * (2.0 * x[KF_P12] + d * x[KF_P22]) + p.q3 * (a * a * a) + p.qd * x[KF_AGE] + p.r
        return (L - lch) / K, lch, True, math.sqrt(var) / K
    return 0.0, lch, False, 0.0


def kalman_update(t, x, p, contact, L, E, reset):
    """Unless active: the sample g ticks old through the delay line, then one predict + update of the trend."""
    if p.drag:                      # learn L - b v^; push E into the encoder ring (slot: the oldest value)
        L = L - p.b * ((E - x[KF_SPEED_OLD]) * p.inv)
        push_encoder_ring(x, p, E, KF_SPEED_POS, KF_SPEED_OLD)
    if contact or (x[KF_LATCHED] != 0.0 and not reset):     # active: the filter is frozen
        x[KF_LATCHED] = 1.0 if p.latch else 0.0
        x[KF_AGE] = x[KF_AGE] + 1.0
        return
    x[KF_LATCHED] = 0.0
    g = p.guard
    if g:
        j = int(x[KF_DPOS])
        ie = KF_DELAY + j
        il = ie + g                 # delay_L[j]
        Ef = x[ie]
        Lf = x[il]
        x[ie] = E
        x[il] = L
        x[KF_DPOS] = 0.0 if j + 1 == g else j + 1.0
        if x[KF_HELD] < g:
            x[KF_HELD] = x[KF_HELD] + 1.0
            x[KF_AGE] = x[KF_AGE] + 1.0
            return
    else:
        Ef = E
        Lf = L
    # predict over d = Ef - E_prev, then update with Lf (the inlined 2-state predict/update)
    d = Ef - x[KF_EF]
    a = abs(d)
    lev = x[KF_LEVEL] + x[KF_SLOPE] * d
    p22 = x[KF_P22]
    dp = d * p22
    p12 = x[KF_P12] + dp + p.q2 * (d * a)
    p11 = x[KF_P11] + d * (2.0 * x[KF_P12] + dp) + p.q3 * (a * a * a) + p.qd
    p22 = p22 + p.qs * a
    r = p.r
    s = p11 + r
    k1 = p11 / s
    k2 = p12 / s
    y = Lf - lev
    x[KF_LEVEL] = lev + k1 * y
    x[KF_SLOPE] = x[KF_SLOPE] + k2 * y
    x[KF_P11] = k1 * r
    x[KF_P12] = k2 * r
    x[KF_P22] = p22 - k2 * p12
    x[KF_EF] = Ef
    x[KF_AGE] = p.age0


KalmanForceEstimator.output_kernel = staticmethod(kalman_output)
KalmanForceEstimator.update_kernel = staticmethod(kalman_update)
