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
"""

from __future__ import annotations

import math

import numpy as np

from sim.block import Block, Port, check_choice, check_finite, check_int, check_nonnegative, check_positive

__all__ = ["ForceEstimator", "KalmanForceEstimator"]

#: nominal self-lock position, mm, and the nominal load-cell shares of the screw's contact load before/after it
NOMINAL_LOCK = 45.0
NOMINAL_K_PRE = 1.0
NOMINAL_K_POST = 0.7

WEIGHTS = ("uniform", "linear", "exponential")
STARTS = ("zero", "first", "count_aware")
SHIFTS = ("fifo", "literal")
KERNELS = ("inline", "filterpy")
_CACHE_MAX = 1 << 16      # entries of the per-finger K^(E) cache (E is quantized, so a run needs a few thousand)


# ---------------------------------------------------------------------- the nominal statics gain
def _plant_defaults() -> dict:
    """HandPlant's constructor defaults (the single source of the nominal geometry and noise figures)."""
    from blocks.hand import HandPlant
    return {k: p.default for k, p in HandPlant.parameters().items()}


_GEOMETRY: dict = {}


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


def nominal_contact_gain(E, finger: int) -> np.ndarray:
    """K^(E) = [k_pre (1 - lam) + k_post lam] * dr/ds at s = clip(E, 0, stroke), nominal parameters, N per N.

    lam = (1 + tanh((s - 45.0)/w_L))/2, k_pre = 1.0, k_post = 0.7; dr/ds from ``blocks.hand.finger_kinematics``
    with the lock at 45.0 mm and HandPlant's default geometry of ``finger`` (1, 2, 3). E is clipped to the screw's
    travel [0, stroke] (K^ stays positive there). Works on arrays; returns an array of E's shape.
    """
    from blocks.hand import finger_kinematics
    L1, L2, k1, k2, w, wL, stroke = _geometry(finger)
    s = np.minimum(np.maximum(np.asarray(E, dtype=float), 0.0), stroke)
    drds = finger_kinematics(s, NOMINAL_LOCK, L1, L2, k1, k2, w)[2]
    lam = 0.5 + 0.5 * np.tanh((s - NOMINAL_LOCK) * (1.0 / wL))
    return (NOMINAL_K_PRE + (NOMINAL_K_POST - NOMINAL_K_PRE) * lam) * drds


class _Statics:
    """K^(E): a constant, or the nominal curve with a per-value cache for single runs and a changed-only update for
    ensembles. Both paths evaluate :func:`nominal_contact_gain` on arrays, element by element the same bits."""

    def __init__(self, block, statics, finger):
        if isinstance(statics, str):
            check_choice(block, "statics", statics, ("nominal",))
            self.constant = None
        else:
            self.constant = check_positive(block, "statics", statics)
        self.finger = finger
        self.cache: dict = {}
        self.table = None

    def scalar(self, E: float) -> float:
        if self.constant is not None:
            return self.constant
        k = self.cache.get(E)
        if k is None:
            if len(self.cache) >= _CACHE_MAX:
                self.cache.clear()
            k = float(nominal_contact_gain(np.array([E]), self.finger)[0])
            self.cache[E] = k
        return k

    def array(self, E, need, last_E, last_K):
        """K^ for the members in ``need`` (bool array): re-evaluated only where E changed since ``last_E``."""
        if self.constant is not None:
            return self.constant
        changed = need & (E != last_E)
        if changed.any():
            idx = np.flatnonzero(changed)
            Ec = E[idx]
            last_K[idx] = self._lookup(Ec)
            last_E[idx] = Ec
        return last_K

    def _lookup(self, E):
        """K^ of an array: from a table on the 0.01-mm encoder lattice where E is exactly a lattice value k*0.01
        (the plant's encoder output), else evaluated. The table holds nominal_contact_gain(arange*0.01), the same
        element-wise evaluation, so both give the same bits."""
        if self.table is None:
            stroke = _geometry(self.finger)[6]
            self.table = nominal_contact_gain(np.arange(int(round(stroke / 0.01)) + 1) * 0.01, self.finger)
        k = np.rint(E * 100.0)
        ok = (k * 0.01 == E) & (k >= 0.0) & (k < self.table.size)
        if ok.all():
            return self.table[k.astype(np.int64)]
        out = nominal_contact_gain(E, self.finger)
        out[ok] = self.table[k[ok].astype(np.int64)]
        return out


class _Drag:
    """Linkage-drag compensation: L_ch is learned on L - b v^ and predicted as (that) + b v^_k, so the drag the
    finger had while approaching does not stay in L_ch once it stops. v^_k = (E_k - E_{k-m}) / (m dt) from the
    encoder (m = speed_window ticks; a ring of the last m encoder values, pushed every tick)."""

    def __init__(self, block, drag, window):
        if isinstance(drag, str):
            check_choice(block, "drag", drag, ("nominal",))
            drag = float(_plant_defaults()["b_L"])
        self.b = check_nonnegative(block, "drag", drag)
        self.m = check_int(block, "speed_window", window, minimum=1)
        self.configure(1e-3)

    def configure(self, dt):
        self.inv = 1.0 / (self.m * dt)

    def init(self, n):
        return [[0.0] * self.m, 0] if n == 1 else [np.zeros((self.m, n)), 0]

    def speed(self, st, E):
        """v^ at this tick (E minus the encoder value m ticks ago, over m dt); floats or arrays."""
        return (E - st[0][st[1]]) * self.inv

    def push(self, st, E):
        st[0][st[1]] = E
        j = st[1] + 1
        st[1] = 0 if j == self.m else j


def _check_bool(block, name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise block.error(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _check_finger(block, finger) -> int:
    f = check_int(block, "finger", finger, minimum=1)
    if f > 3:
        raise block.error(f"finger must be 1, 2 or 3, got {f}")
    return f


def _active(contact, lat, reset, latch, n):
    """Ensemble: contact or (latch and latched and not reset), as a bool array of shape (n,).

    The common cases cost one numpy operation: an unconnected ``reset`` arrives as the Python constant False."""
    if not latch:
        c = contact
    elif isinstance(reset, np.ndarray):
        c = np.logical_or(contact, np.logical_and(lat, np.logical_not(reset)))
    elif reset:
        c = contact
    else:
        c = np.logical_or(contact, lat)
    if not isinstance(c, np.ndarray) or c.shape != (n,):
        c = np.broadcast_to(np.asarray(c, dtype=bool), (n,))
    return c


def _stashed_active(x, slot, contact, reset, latch, n):
    """The ``active`` array ``output`` computed this tick from the same inputs (the engine passes update the very
    objects it passed output), or a fresh one."""
    st = x[slot]
    if st is not None and st[0] is contact and st[1] is reset:
        return st[2]
    return _active(contact, x[0], reset, latch, n)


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


# ---------------------------------------------------------------------- Algorithm 3
class ForceEstimator(Block):
    """Algorithm 3: fingertip force from the load cell, L_challenges as a weighted average of the samples before contact.

    Inputs ``contact`` (bool), ``L`` (N), ``E`` (mm), ``reset`` (bool, default false). Outputs ``F`` (N, signed),
    ``L_ch`` (N) and ``active`` (bool).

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
    an exact re-summation every N + g pushes so rounding never accumulates; ensemble members keep their own ring
    position and are bit-identical to single runs.

    Parameters
    ----------
    N : int
        Samples averaged (>= 1). Default 10.
    weights : str
        'uniform', 'linear' (newest weighted most) or 'exponential' (see ``decay``).
    decay : float
        Ratio of successive exponential weights, in (0, 1] (used with weights='exponential').
    guard : int
        Skip the newest g samples before detection (>= 0). Default 20: on the hand plant detection lags the first
        contact force by 4-12 samples before the lock and 9-34 after it, and those samples carry contact force
        (docs/force.md).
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
        m, ticks of the encoder-speed estimate used by ``drag``.
    """

    inputs = _INPUTS
    outputs = _OUTPUTS

    def __init__(self, *, N: int = 10, weights: str = "uniform", decay: float = 0.8, guard: int = 20,
                 start: str = "zero", latch: bool = True, shift: str = "fifo", statics: str | float = "nominal",
                 finger: int = 1, drag: float | str = 0.0, speed_window: int = 10):
        self.N = check_int(self, "N", N, minimum=1)
        self.weights = check_choice(self, "weights", weights, WEIGHTS)
        self.decay = check_positive(self, "decay", decay)
        if self.decay > 1.0:
            raise self.error(f"decay must lie in (0, 1], got {self.decay}")
        self.guard = check_int(self, "guard", guard, minimum=0)
        self.start = check_choice(self, "start", start, STARTS)
        self.latch = _check_bool(self, "latch", latch)
        self.shift = check_choice(self, "shift", shift, SHIFTS)
        self.finger = _check_finger(self, finger)
        self.K = _Statics(self, statics, self.finger)
        d = _Drag(self, drag, speed_window)
        self.drag = d if d.b > 0.0 else None
        N_, g = self.N, self.guard
        self.M = N_ + g
        if self.weights == "uniform":
            w = [1.0] * N_
        elif self.weights == "linear":
            w = [float(N_ + 1 - i) for i in range(1, N_ + 1)]
        else:
            w = [self.decay ** (i - 1) for i in range(1, N_ + 1)]
        self.w = w
        self.decay_last = self.decay ** (N_ - 1)
        # den[c]: the weight sum after c pushes (c = 0 .. M); inf (L_ch = 0) when the window holds no pushed sample
        full = math.fsum(w)
        if self.start == "count_aware":
            den = [math.fsum(w[:min(N_, c - g)]) if c - g >= 1 else math.inf for c in range(self.M + 1)]
        else:
            den = [full] * (self.M + 1)
        self.den = den
        self.den_arr = np.array(den)
        self.first = self.start == "first"
        self.literal = self.shift == "literal"

    def configure(self, dt: float) -> None:
        if self.drag is not None:
            self.drag.configure(check_positive(self, "sample time", dt))

    # ------------------------------------------------------------------ state
    def init(self, n, rng=None):
        """[latched, W (weighted window sum), S (window sum), write position, pushes (<= N+g), ring, ...,
        drag state (the encoder ring, or None)]."""
        dr = None if self.drag is None else self.drag.init(n)
        if n == 1:
            return [False, 0.0, 0.0, 0, 0, [0.0] * self.M, dr]
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        ring = np.zeros((self.M, n))          # slot-major: ring[slot] is one row over the members
        # ensemble extras: K^ cache (last E, last K), member indices, the entering slot (p - g) mod M per member,
        # the ring as a flat view, the stash of output's ``active``, and the shared write slot while every member
        # has pushed on every tick (None once members diverge: then x[3], x[9] hold per-member slots)
        return [np.zeros(n, dtype=bool), z, z.copy(), zi, zi.copy(), ring, np.full(n, np.nan), np.ones(n),
                np.arange(n, dtype=np.int64), (zi - self.guard) % self.M, ring.reshape(-1), None, 0, dr]

    def buffer(self, x, member: int = 0) -> list:
        """The buffer in age order [L_{T-1}, L_{T-2}, ..., L_{T-N-g}] (for inspection and tests)."""
        if isinstance(x[5], list):
            R, p = x[5], x[3]
        else:
            R, p = x[5][:, member].tolist(), int(x[3][member] if x[12] is None else x[12])
        return [R[(p - a) % self.M] for a in range(1, self.M + 1)]

    # ------------------------------------------------------------------ single run: Python floats
    def scalar_output(self, t, x, contact, L, E, reset):
        c = x[4]
        if c or not self.first:
            lch = x[1] / self.den[c]
            if self.drag is not None:
                lch = lch + self.drag.b * self.drag.speed(x[-1], E)
        else:
            lch = L
        if contact or (x[0] and not reset):
            return (L - lch) / self.K.scalar(E), lch, True
        return 0.0, lch, False

    def scalar_update(self, t, x, contact, L, E, reset):
        if self.drag is not None:          # learn L - b v^; the encoder ring advances every tick
            dr, st = self.drag, x[-1]
            L = L - dr.b * dr.speed(st, E)
            dr.push(st, E)
        active = contact or (x[0] and not reset)
        x[0] = active and self.latch
        R = x[5]
        M = self.M
        if (self.first and x[4] == 0) or (self.literal and not active):
            R[:] = [L] * M          # start 'first' at the first tick; 'literal': every slot := the newest L
            x[4] = M
            self._resum(x, R, x[3])
            return x
        if active:
            return x
        p = x[3]
        leave = R[p]
        enter = R[p - self.guard] if self.guard else L     # a negative index wraps: the slot of age g
        R[p] = L
        wts = self.weights
        if wts == "uniform":
            x[1] = x[1] + enter - leave
        elif wts == "linear":
            S = x[2]
            x[1] = x[1] + self.N * enter - S
            x[2] = S + enter - leave
        else:
            x[1] = enter + self.decay * (x[1] - self.decay_last * leave)
        p += 1
        if p == M:
            p = 0
            self._resum(x, R, 0)
        x[3] = p
        if x[4] < M:
            x[4] += 1
        return x

    def _resum(self, x, R, p):
        """Exact window sums from the ring (oldest sample first), so the running sums never drift."""
        g, M, w = self.guard, self.M, self.w
        S = 0.0
        W = 0.0
        for i in range(self.N, 0, -1):
            b = R[(p - g - i) % M]
            S = S + b
            W = W + w[i - 1] * b
        x[1] = W
        x[2] = S

    # ------------------------------------------------------------------ ensembles: arrays of shape (n,)
    def output(self, t, x, contact, L, E, reset):
        n = x[1].shape[0]
        active = _active(contact, x[0], reset, self.latch, n)
        x[11] = (contact, reset, active)
        c = x[4]
        lch = x[1] / self.den_arr[c] if self.start == "count_aware" else x[1] / self.den[0]
        if self.drag is not None:
            lch = lch + self.drag.b * self.drag.speed(x[-1], E)
        if self.first:
            lch = np.where(c == 0, L, lch)
        if not active.any():
            return np.zeros(n), lch, active
        K = self.K.array(np.asarray(E, dtype=float), active, x[6], x[7])
        F = (L - lch) / K
        if active.all():
            return F, lch, active
        return np.where(active, F, 0.0), lch, active

    def update(self, t, x, contact, L, E, reset):
        n = x[1].shape[0]
        if self.drag is not None:
            dr, st = self.drag, x[-1]
            L = L - dr.b * dr.speed(st, E)
            dr.push(st, E)
        active = _stashed_active(x, 11, contact, reset, self.latch, n)
        x[11] = None
        if self.latch:
            x[0] = active
        M, g = self.M, self.guard
        some_active = active.any()
        push = ~active
        fill = None
        if self.first:
            fill = x[4] == 0
        if self.literal:
            fill = push if fill is None else fill | push
        if fill is not None and fill.any():
            L = _as_members(L, n)
            idx = np.flatnonzero(fill)
            x[5][:, idx] = L[idx]
            x[4][idx] = M
            self._resum_members(x, idx, self._slots(x)[idx])
            push = push & ~fill
            some_active = True
        if some_active and not push.any():
            return x
        L = _as_members(L, n)
        W, S = x[1], x[2]
        wts = self.weights
        sp = x[12]
        if sp is not None and not some_active:
            # every member pushes at every tick so far: one shared slot, whole rows of the ring
            R = x[5]
            leave = R[sp]
            enter = R[sp - g] if g else L              # a negative index wraps: the slot of age g
            if wts == "uniform":
                x[1] = W + enter - leave
            elif wts == "linear":
                x[1] = W + self.N * enter - S
                x[2] = S + enter - leave
            else:
                x[1] = enter + self.decay * (W - self.decay_last * leave)
            R[sp] = L
            if self.start == "count_aware":
                x[4] = np.minimum(x[4] + 1, M)
            sp += 1
            if sp == M:
                sp = 0
                self._resum_members(x, x[8], np.zeros(n, dtype=np.int64))
            x[12] = sp
            return x
        if sp is not None:               # members diverge from here on: per-member slots
            x[3] = np.full(n, sp, dtype=np.int64)
            x[9] = (x[3] - g) % M
            x[12] = None
        Rf, p = x[10], x[3]
        idx = p * n + x[8]
        leave = Rf.take(idx)
        enter = Rf.take(x[9] * n + x[8]) if g else L
        if wts == "uniform":
            Wn = W + enter - leave
        elif wts == "linear":
            Wn = W + self.N * enter - S
            Sn = S + enter - leave
        else:
            Wn = enter + self.decay * (W - self.decay_last * leave)
        Rf[idx] = np.where(push, L, leave)       # frozen members keep their slot, sums and counters
        x[1] = np.where(push, Wn, W)
        if wts == "linear":
            x[2] = np.where(push, Sn, S)
        p = p + push
        if g:
            e = x[9] + push
            e[e == M] = 0
            x[9] = e
        if self.start == "count_aware":
            x[4] = np.minimum(x[4] + push, M)
        wrap = p == M
        x[3] = p
        if wrap.any():
            p[wrap] = 0
            w = np.flatnonzero(wrap)
            self._resum_members(x, w, p[w])
        return x

    def _slots(self, x):
        """Per-member write slots (the shared one broadcast while the members are in step)."""
        return x[3] if x[12] is None else np.full(x[1].shape[0], x[12], dtype=np.int64)

    def _resum_members(self, x, idx, p):
        """:meth:`_resum` for the members ``idx`` (write slots ``p``), in the same order of operations."""
        g, M, w = self.guard, self.M, self.w
        R = x[5]
        S = np.zeros(idx.size)
        W = np.zeros(idx.size)
        for i in range(self.N, 0, -1):
            b = R[(p - g - i) % M, idx]
            S = S + b
            W = W + w[i - 1] * b
        x[1][idx] = W
        x[2][idx] = S


def _as_members(v, n):
    """An input as a float array of shape (n,) (a constant input arrives as a Python float)."""
    if isinstance(v, np.ndarray) and v.shape == (n,) and v.dtype == np.float64:
        return v
    return np.broadcast_to(np.asarray(v, dtype=float), (n,))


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

    Same ports as ForceEstimator plus ``F_std`` (N, the one-sigma uncertainty of F). Built on filterpy's
    ``KalmanFilter`` (state x = [level l (N, L_challenges at E_f), slope b (N/mm)], H = [1, 0], R = meas_sd^2);
    ``kernel: inline`` runs the same equations hand-inlined (tests check them against filterpy step by step).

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

    Parameters
    ----------
    guard : int
        Learn only samples older than g ticks (>= 0). Default 20, as ForceEstimator.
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
    kernel : str
        'inline' (hand-inlined filter step, default) or 'filterpy' (filterpy's KalmanFilter.predict/update per
        member and tick; slow, for verification).
    drag : float or str
        Linkage-drag compensation b, N per mm/s, as in ForceEstimator: the filter learns L - b v^ and
        L_ch = l + b D + b v^_k (0: none, the default; 'nominal': the plant's nominal 0.02).
    speed_window : int
        m, ticks of the encoder-speed estimate v^_k = (E_k - E_{k-m})/(m dt) used by ``drag``.
    """

    inputs = _INPUTS
    outputs = {**_OUTPUTS, "F_std": Port(feedthrough=None, unit="N", doc="one-sigma uncertainty of F")}

    def __init__(self, *, guard: int = 20, meas_sd: float = _MEAS_SD, drift_sd: float = _DRIFT_SD,
                 slope_q: float = 3e-4, level_sd0: float = 1.0, slope_sd0: float = 0.1, latch: bool = True,
                 statics: str | float = "nominal", finger: int = 1, kernel: str = "inline",
                 drag: float | str = 0.0, speed_window: int = 10):
        self.guard = check_int(self, "guard", guard, minimum=0)
        self.meas_sd = check_positive(self, "meas_sd", meas_sd)
        self.drift_sd = check_nonnegative(self, "drift_sd", drift_sd)
        self.slope_q = check_nonnegative(self, "slope_q", slope_q)
        self.level_sd0 = check_positive(self, "level_sd0", level_sd0)
        self.slope_sd0 = check_positive(self, "slope_sd0", slope_sd0)
        self.latch = _check_bool(self, "latch", latch)
        self.finger = _check_finger(self, finger)
        self.K = _Statics(self, statics, self.finger)
        self.kernel = check_choice(self, "kernel", kernel, KERNELS)
        d = _Drag(self, drag, speed_window)
        self.drag = d if d.b > 0.0 else None
        self.r = self.meas_sd ** 2
        self.qd = self.drift_sd ** 2
        self.qs = self.slope_q
        self.q2 = self.slope_q / 2.0
        self.q3 = self.slope_q / 3.0
        self._age = None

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

    def configure(self, dt: float) -> None:
        if self.drag is not None:
            self.drag.configure(check_positive(self, "sample time", dt))

    # ------------------------------------------------------------------ state
    def init(self, n, rng=None):
        """[latched, l, b, P11, P12, P22, E_f, age, delayed samples held, delay position, delay E, delay L, ...,
        drag state (the encoder ring, or None)]."""
        dr = None if self.drag is None else self.drag.init(n)
        g = self.guard
        P11, P22 = self.level_sd0 ** 2, self.slope_sd0 ** 2
        kfs = [self.make_filter() for _ in range(n)] if self.kernel == "filterpy" else None
        if n == 1:
            return [False, 0.0, 0.0, P11, 0.0, P22, 0.0, 0, 0, 0, [0.0] * g, [0.0] * g, kfs, dr]
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        DE, DL = np.zeros((g, n)), np.zeros((g, n))      # slot-major delay rings
        # ensemble extras: K^ cache (last E, last K), member indices, flat views of the delay rings, the stash of
        # output's ``active``, whether every member's delay ring is full, and the shared delay slot while every
        # member has pushed on every tick (None once they diverge: then x[9] holds per-member slots)
        return [np.zeros(n, dtype=bool), z, z.copy(), np.full(n, P11), z.copy(), np.full(n, P22), z.copy(),
                zi, zi.copy(), zi.copy(), DE, DL, kfs, np.full(n, np.nan), np.ones(n),
                np.arange(n, dtype=np.int64), DE.reshape(-1), DL.reshape(-1), None, g == 0, 0, dr]

    # ------------------------------------------------------------------ single run: Python floats
    def scalar_output(self, t, x, contact, L, E, reset):
        d = E - x[6]
        lch = x[1] + x[2] * d
        if self.drag is not None:
            lch = lch + self.drag.b * self.drag.speed(x[-1], E)
        if contact or (x[0] and not reset):
            K = self.K.scalar(E)
            a = abs(d)
            var = x[3] + d * (2.0 * x[4] + d * x[5]) + self.q3 * (a * a * a) + self.qd * x[7] + self.r
            return (L - lch) / K, lch, True, math.sqrt(var) / K
        return 0.0, lch, False, 0.0

    def scalar_update(self, t, x, contact, L, E, reset):
        if self.drag is not None:          # learn L - b v^; the encoder ring advances every tick
            dr, st = self.drag, x[-1]
            L = L - dr.b * dr.speed(st, E)
            dr.push(st, E)
        active = contact or (x[0] and not reset)
        x[0] = active and self.latch
        if active:
            x[7] += 1
            return x
        g = self.guard
        if g:
            j = x[9]
            DE, DL = x[10], x[11]
            Ef, Lf = DE[j], DL[j]
            DE[j] = E
            DL[j] = L
            j += 1
            x[9] = 0 if j == g else j
            if x[8] < g:
                x[8] += 1
                x[7] += 1
                return x
        else:
            Ef, Lf = E, L
        if x[12] is not None:
            self._filterpy_step(x[12][0], x, 0, Ef, Lf)
        else:
            x[1:6] = self._trend_step(x, Ef, Lf)
        x[6] = Ef
        x[7] = g + 1
        return x

    def _trend_step(self, x, Ef, Lf):
        """The inlined Kalman predict + update of the (level, slope) trend, for floats and member arrays alike.

        Returns the new (level, slope, P11, P12, P22) from the state slots x[1..6] (x[6]: the E of the last
        update), the encoder reading Ef (mm) and the load cell Lf (N). ``abs`` serves both float and array
        inputs, so one expression gives the single run and every ensemble member the same bits.
        """
        d = Ef - x[6]
        a = abs(d)
        lev = x[1] + x[2] * d
        p22 = x[5]
        dp = d * p22
        p12 = x[4] + dp + self.q2 * (d * a)
        p11 = x[3] + d * (2.0 * x[4] + dp) + self.q3 * (a * a * a) + self.qd
        p22 = p22 + self.qs * a
        r = self.r
        s = p11 + r
        k1 = p11 / s
        k2 = p12 / s
        y = Lf - lev
        return lev + k1 * y, x[2] + k2 * y, k1 * r, k2 * r, p22 - k2 * p12

    def _filterpy_step(self, kf, x, i, Ef, Lf):
        """One filterpy predict/update of member i; its state is copied into the block's state slots."""
        scalar = not isinstance(x[1], np.ndarray)
        Ep = x[6] if scalar else float(x[6][i])
        F, Q = self.transition(Ef - Ep)
        kf.predict(F=F, Q=Q)
        kf.update(Lf)
        vals = (float(kf.x[0, 0]), float(kf.x[1, 0]), float(kf.P[0, 0]), float(kf.P[0, 1]), float(kf.P[1, 1]))
        if scalar:
            x[1:6] = vals
        else:
            for slot, v in zip(range(1, 6), vals):
                x[slot][i] = v

    # ------------------------------------------------------------------ ensembles: arrays of shape (n,)
    def output(self, t, x, contact, L, E, reset):
        n = x[1].shape[0]
        active = _active(contact, x[0], reset, self.latch, n)
        x[18] = (contact, reset, active)
        d = E - x[6]
        lch = x[1] + x[2] * d
        if self.drag is not None:
            lch = lch + self.drag.b * self.drag.speed(x[-1], E)
        if not active.any():
            z = np.zeros(n)
            return z, lch, active, z
        K = self.K.array(np.asarray(E, dtype=float), active, x[13], x[14])
        a = np.abs(d)
        var = x[3] + d * (2.0 * x[4] + d * x[5]) + self.q3 * (a * a * a) + self.qd * x[7] + self.r
        F, Fs = (L - lch) / K, np.sqrt(var) / K
        if active.all():
            return F, lch, active, Fs
        return np.where(active, F, 0.0), lch, active, np.where(active, Fs, 0.0)

    def update(self, t, x, contact, L, E, reset):
        n, g = x[1].shape[0], self.guard
        if self.drag is not None:
            dr, st = self.drag, x[-1]
            L = L - dr.b * dr.speed(st, E)
            dr.push(st, E)
        active = _stashed_active(x, 18, contact, reset, self.latch, n)
        x[18] = None
        if self.latch:
            x[0] = active
        some_active = bool(active.any())
        push = ~active
        if some_active and not push.any():
            x[7] = x[7] + 1
            return x
        E = _as_members(E, n)
        L = _as_members(L, n)
        if g:
            sj = x[20]
            if sj is not None and not some_active:      # members in step: one shared slot, whole rows
                Ef, Lf = x[10][sj].copy(), x[11][sj].copy()
                x[10][sj] = E
                x[11][sj] = L
                sj += 1
                x[20] = 0 if sj == g else sj
            else:
                if sj is not None:
                    x[9] = np.full(n, sj, dtype=np.int64)
                    x[20] = None
                j = x[9]
                idx = j * n + x[15]
                Ef, Lf = x[16].take(idx), x[17].take(idx)
                x[16][idx] = np.where(push, E, Ef)
                x[17][idx] = np.where(push, L, Lf)
                j = j + push
                j[j == g] = 0
                x[9] = j
            if x[19]:
                ready = push
            else:
                ready = push & (x[8] >= g)
                x[8] = np.minimum(x[8] + push, g)
                x[19] = bool(x[8].min() >= g)
            masked = some_active or not x[19] or not ready.all()
        else:
            Ef, Lf, ready = E, L, push
            masked = some_active
        if x[12] is not None:
            for i in np.flatnonzero(ready):
                self._filterpy_step(x[12][i], x, i, float(Ef[i]), float(Lf[i]))
        else:
            new = self._trend_step(x, Ef, Lf)
            if masked:
                for slot, v in zip(range(1, 6), new):
                    x[slot] = np.where(ready, v, x[slot])
            else:
                x[1:6] = new
        if masked:
            x[6] = np.where(ready, Ef, x[6])
            x[7] = np.where(ready, g + 1, x[7] + 1)
        else:
            x[6] = Ef
            x[7] = self._age_after_update(n)
        return x

    def _age_after_update(self, n):
        """The age array g + 1 of members just updated (shared: every later change makes a new array)."""
        a = self._age
        if a is None or a.shape[0] != n:
            a = self._age = np.full(n, self.guard + 1, dtype=np.int64)
        return a
