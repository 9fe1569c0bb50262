"""Grasp geometry and phase logic: forward kinematics, the virtual frame (Eqs. 7-10) and the phase logic (Figs. 18-20).

Conventions (docs/grasp.md states them in full)
-----------------------------------------------
- Palm plane (x, y) in mm, origin at the palm centre. Finger 2 is fixed and pushes along d2 = (0, 1); fingers 1
  and 3 push toward -y at rotation angle phi = 0 and open symmetrically as phi grows (phi in [0, 100] deg).
- *Force angle* A_m (m = 1, 3): the angle between fingertip m's force direction and finger 2's, in [0, 180] deg.
  It is obtuse in a grasp (typically 120-160 deg), not the deviation from anti-parallel. With the hand's geometry a
  rotation encoder reading phi_m maps to the force angle A_m = 180 deg - phi_m.
- Every block here has a Python-float path for a single run and a numpy path for ensembles that perform the same
  IEEE operations in the same order (+ - * /, sqrt, abs, sin, cos, log1p(exp(.)) in both; atan2 is numpy's in
  both, on a two-element array for a single run), which the tests check bit for bit, so member k of an ensemble
  equals member k run alone.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from sim.block import Block, Port, check_choice, check_finite, check_nonnegative, check_positive, check_vector

__all__ = ["ForwardKinematics", "VirtualFrame", "PhaseLogic", "PhaseSelect", "OnDelay", "SqueezeSchedule"]

DEG = math.pi / 180.0          # rad per deg
RAD2DEG = 180.0 / math.pi      # deg per rad
_LOGE2 = math.log(2.0)


def _hand_defaults() -> dict:
    """The hand plant's own geometry defaults (one source for the nominal model)."""
    from blocks.hand import FINGER_BASES, HandPlant
    p = HandPlant.parameters()
    return {"bases": tuple(tuple(map(float, b)) for b in FINGER_BASES),
            "link_lengths": tuple(tuple(map(float, ll)) for ll in p["link_lengths"].default),
            "kappa1": float(p["kappa1"].default), "kappa2": float(p["kappa2"].default),
            "smin_width": float(p["smin_width"].default)}


def _check_bool(block, pname, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise block.error(f"{pname} must be true or false, got {value!r}")
    return bool(value)


_KEEP = object()     # a stash meaning "the state does not change this tick"


def _same(a, b) -> bool:
    """True if the two input tuples hold the very same objects (an update called right after its output)."""
    return b is not None and len(a) == len(b) and all(map(operator.is_, a, b))


#: beyond this, log(1 + exp(t)) = t + log1p(exp(-t)) rounds to t itself (exp(-36) < 2.4e-16, less than half an
#: ulp of any t >= 36), so the kinematics skip the transcendental calls for the values this far out
_FAR = 36.0

#: atan2 of both paths: numpy's vectorized arctan2 can differ from the C library's (``math.atan2``) in the last bit
#: on some CPUs, but not between array lengths or strides, so the single run evaluates it on a two-element array
#: and member k of an ensemble gets the bits of member k run alone (and the ensemble avoids a per-member loop)
_ARCTAN2 = np.arctan2


# ====================================================================== forward kinematics
_HAND = None


def _hand():
    global _HAND
    if _HAND is None:
        _HAND = _hand_defaults()
    return _HAND


class ForwardKinematics(Block):
    """Nominal forward kinematics: lead-screw encoders and rotation encoders -> planar fingertip centres.

    The controller's model of the hand: the hand plant's own kinematics (the reach of
    ``blocks.hand.kinematics.finger_reach``, whose operations the block repeats inline, to the same bits, with the
    plant's default link lengths, joint gains and smooth-minimum width) evaluated at the
    *nominal* lock position (45.0 mm by default for every finger) with the encoder reading E taken as the screw
    position. The controller never sees the plant's per-bend random lock or its encoder zeroing error, so near
    45 mm the model is off by what the real lock differs from the nominal one (a realistic error).

    Inputs: ``E1, E2, E3`` (mm, lead-screw encoders), ``A1, A3`` (deg, rotation encoders phi_1, phi_3).
    Outputs: ``X1, X2, X3`` (mm, planar fingertip centres (x, y)); no state, feedthrough from the inputs.

    Equations
    ---------
    Per finger i, with s = E_i, s_L = ``lock``, w = ``smin_width``, L1, L2 = ``link_lengths[i]``,
    k1, k2 = ``kappa1``, ``kappa2`` in rad/mm::

        smin = s_L - w*log(1 + exp((s_L - s)/w))        (smooth min(s, s_L))
        q1   = k1*smin;   q12 = q1 + k2*(s - smin)
        r    = L1*sin(q1) + L2*sin(q12)                  (reach of the fingertip along its heading)
        X_i  = B_i + r*h_i

    with the rotation axes B_1 = (-45, 90), B_2 = (0, -90), B_3 = (45, 90) mm and the headings
    h_1 = (sin phi_1, -cos phi_1), h_2 = (0, 1), h_3 = (-sin phi_3, -cos phi_3), phi_m = A_m in rad.

    Parameters
    ----------
    lock : float or list
        Nominal lock position s_L, mm: one number for every finger or a list of three (default 45.0).
    link_lengths : list
        [[L1, L2], [L1, L2], [L1, L2]] proximal and distal link lengths per finger, mm (the plant's defaults).
    kappa1 : float
        Proximal joint gain before the lock, deg per mm of screw travel (the plant's default, 35/45).
    kappa2 : float
        Distal joint gain after the lock, deg/mm (the plant's default, 50/15).
    smin_width : float
        Width w of the smooth minimum, mm (the plant's default, 0.1).
    """

    inputs = {**{f"E{i}": Port(unit="mm", doc=f"finger {i} lead-screw encoder") for i in (1, 2, 3)},
              **{f"A{m}": Port(unit="deg", doc=f"finger {m} rotation encoder phi_{m}") for m in (1, 3)}}
    outputs = {"X1": Port(shape=(2,), feedthrough=("E1", "A1"), unit="mm", doc="fingertip 1 centre (x, y)"),
               "X2": Port(shape=(2,), feedthrough=("E2",), unit="mm", doc="fingertip 2 centre (x, y)"),
               "X3": Port(shape=(2,), feedthrough=("E3", "A3"), unit="mm", doc="fingertip 3 centre (x, y)")}

    def __init__(self, *, lock=45.0, link_lengths=None, kappa1: float | None = None, kappa2: float | None = None,
                 smin_width: float | None = None):
        hand = _hand()
        if isinstance(lock, (int, float, np.integer, np.floating)) and not isinstance(lock, bool):
            self.lock = np.full(3, check_positive(self, "lock", lock))
        else:
            self.lock = check_vector(self, "lock", lock, length=3)
            if np.any(self.lock <= 0):
                raise self.error(f"lock must be > 0 mm, got {list(self.lock)}")
        ll = hand["link_lengths"] if link_lengths is None else link_lengths
        try:
            arr = np.asarray(ll, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (3, 2) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
            raise self.error(f"link_lengths must be three [L1, L2] pairs of positive mm, got {ll!r}")
        self.link_lengths = arr
        self.kappa1 = check_positive(self, "kappa1", hand["kappa1"] if kappa1 is None else kappa1)
        self.kappa2 = check_positive(self, "kappa2", hand["kappa2"] if kappa2 is None else kappa2)
        self.smin_width = check_positive(self, "smin_width", hand["smin_width"] if smin_width is None
                                         else smin_width)
        self.bases = np.array(hand["bases"])
        # float constants of the scalar path, per finger: (s_L, 1/w, w, k1, k2, L1, L2, Bx, By)
        k1, k2, w = self.kappa1 * DEG, self.kappa2 * DEG, self.smin_width
        self._k1, self._k2 = k1, k2
        self._c = [(float(self.lock[i]), 1.0 / w, w, k1, k2, float(arr[i, 0]), float(arr[i, 1]),
                    float(self.bases[i, 0]), float(self.bases[i, 1])) for i in range(3)]
        self._memo = [(math.nan, math.nan, None)] * 3
        # (3, 1) columns of the ensemble path, one row per finger
        self._lock_col = self.lock.reshape(3, 1).copy()
        self._L1_col, self._L2_col = arr[:, 0:1].copy(), arr[:, 1:2].copy()
        self._c_bases = tuple((float(b[0]), float(b[1])) for b in self.bases)

    def _tip(self, i, E, A):
        """Fingertip i's planar centre for one member (floats, the operations of ``finger_reach``)."""
        sL, iw, w, k1, k2, L1, L2, bx, by = self._c[i]
        t = (sL - E) * iw
        if t >= _FAR:                   # log(1 + exp(t)) rounds to t
            sp = t
        elif t > 0.0:                   # numpy's logaddexp(0, t): the same operations
            sp = t + math.log1p(math.exp(-t))
        elif t == 0.0:
            sp = _LOGE2
        else:
            sp = math.log1p(math.exp(t))
        smin = sL - w * sp
        q1 = k1 * smin
        r = L1 * math.sin(q1) + L2 * math.sin(q1 + k2 * (E - smin))
        if i == 1:
            X = np.array((bx + r * 0.0, by + r))
        else:
            p = A * DEG
            # h_1 = (sin, -cos), h_3 = (-sin, -cos): b + r*(-c) is b - r*c exactly
            X = np.array((bx + r * math.sin(p) if i == 0 else bx - r * math.sin(p), by - r * math.cos(p)))
        # a pure function of (E, A): remember the last one (encoders are quantized, so a resting finger reads
        # the same values tick after tick); one tuple assignment, so a reader never sees a torn entry
        self._memo[i] = (E, A, X)
        return X

    def scalar_output(self, t, x, E1, E2, E3, A1, A3):
        m1, m2, m3 = self._memo
        return (m1[2] if m1[0] == E1 and m1[1] == A1 else self._tip(0, E1, A1),
                m2[2] if m2[0] == E2 else self._tip(1, E2, 0.0),
                m3[2] if m3[0] == E3 and m3[1] == A3 else self._tip(2, E3, A3))

    def output(self, t, x, E1, E2, E3, A1, A3):
        n = np.shape(E1)[0] if np.ndim(E1) else 1
        E = np.empty((3, n))                      # one row per finger
        E[0], E[1], E[2] = E1, E2, E3
        sL, iw, w = self._lock_col, 1.0 / self.smin_width, self.smin_width
        tt = (sL - E) * iw
        # as finger_reach, with log(1 + exp(t)) = t where t >= _FAR (the same bits, no transcendental call)
        near = tt < _FAR
        if near.all():
            sp = np.logaddexp(0.0, tt)
        else:
            sp = tt.copy()
            if near.any():
                sp[near] = np.logaddexp(0.0, tt[near])
        smin = sL - w * sp
        q1 = self._k1 * smin
        r = self._L1_col * np.sin(q1) + self._L2_col * np.sin(q1 + self._k2 * (E - smin))
        p = np.empty((2, n))
        p[0], p[1] = A1, A3
        p *= DEG
        sp, cp = np.sin(p), np.cos(p)
        (b1x, b1y), (b2x, b2y), (b3x, b3y) = self._c_bases
        X1, X2, X3 = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        r0, r1, r2 = r
        np.add(b1x, r0 * sp[0], out=X1[:, 0])
        np.subtract(b1y, r0 * cp[0], out=X1[:, 1])
        np.add(b2x, r1 * 0.0, out=X2[:, 0])
        np.add(b2y, r1, out=X2[:, 1])
        np.subtract(b3x, r2 * sp[1], out=X3[:, 0])
        np.subtract(b3y, r2 * cp[1], out=X3[:, 1])
        return X1, X2, X3


# ====================================================================== virtual frame
class VirtualFrame(Block):
    """The virtual frame (Eqs. 7-10): one user force F2 -> three desired fingertip forces that balance on the object.

    Inputs: ``X1, X2, X3`` (mm, planar fingertip centres), ``A1, A3`` (deg, rotation encoders phi_1, phi_3; read
    only with ``angles: measured``, and then they must be wired), ``F2`` (N, the user-set force of finger 2).
    Outputs: ``Fd1, Fd2, Fd3`` (N, desired force magnitudes), ``Ad1, Ad3`` (deg, desired force angles, always in
    the obtuse convention below), ``P`` (mm, the point the three forces aim at), ``valid`` (bool). When the
    geometry is not valid every output but ``valid`` holds its last valid value (before the first valid sample:
    Fd = 0, Ad = 180 deg, P = (0, 0)).

    Equations (d2 = (0, 1), finger 2's push direction; angles in deg, sin of deg means sin(angle*pi/180))
    --------------------------------------------------------------------------------------------------------
    ::

        X_G  = (X1 + X2 + X3)/3                                  Eq. 8, the centroid
        s    = (X_G - X2) . d2                                   signed distance along finger 2's line
        P    = X2 + s*d2            (projection: checked)        Eq. 7, the projection of X_G on that line
        P    = X2 + |s|*d2          (projection: abs)            Eq. 7 as printed (reflects X_G when s < 0)
        u_m  = (P - X_m)/|P - X_m|                               direction of fingertip m's force (m = 1, 3)
        Ad_m = atan2(|u_m x d2|, u_m . d2)  in [0, 180] deg      = arccos(u_m . d2): the obtuse force angle
        A_m  = Ad_m                        (angles: desired)     the angles that enter Eqs. 9-10
        A_m  = 180 - phi_m                 (angles: measured)    the encoders mapped to force angles
        A_m := 180 - A_m                   (convention: acute)   deviation from anti-parallel (ablation only)
        Fd1  = -F2*sin(A3)/sin(A1 + A3)                          Eq. 9  (= -F2/(sin A1/tan A3 + cos A1))
        Fd3  = -F2*sin(A1)/sin(A1 + A3)                          Eq. 10
        Fd2  = F2

    This is Lami's theorem: with the obtuse angles Fd1 u_1 + Fd2 d2 + Fd3 u_3 = 0, and the three lines of action
    meet at P, so the moments about P vanish too.

    Evaluation: Eqs. 9-10 are evaluated from sines and cosines without forming the angles. With a_m = P - X_m,
    sin A_m = |a_m x d2|/|a_m| and cos A_m = (a_m . d2)/|a_m|, so sin(A1 + A3) = sin A1 cos A3 + cos A1 sin A3 and::

        Fd1 = -F2*|a_3x|*|a_1| / (|a_1x|*a_3y + a_1y*|a_3x|)     (angles: desired; Fd3: swap 1 and 3)
        Fd1 =  F2*sin(phi_3) / (sin(phi_1)*cos(phi_3) + cos(phi_1)*sin(phi_3))   (angles: measured)

    (the acute convention negates both: it flips the cosines), and Ad_m = atan2(|a_mx|, a_my), the scale of a_m
    cancelling. The degrees-to-radians round trip of the printed form loses accuracy when sin(A1 + A3) is small
    (fingers 1 and 3 nearly opposite); this form does not.

    ``valid`` with ``projection: checked``: P strictly inside the triangle X1 X2 X3, i.e. P above X2 on finger 2's
    line (s > 0), X1 and X3 strictly on either side of that line and P strictly on the inner side of the edge X3 X1
    (then A1 + A3 > 180 deg and both magnitudes are > 0), |P - X_m| > 0, sin(A1 + A3) != 0, Fd1 > 0 and Fd3 > 0
    (measured angles can still give negative forces), every value finite (a fingertip at infinity is invalid). With
    ``projection: abs`` (the paper as printed, for the ablation) only the degenerate cases (|P - X_m| = 0,
    sin(A1 + A3) = 0, a non-finite value) are invalid, so negative forces pass through. The acute convention makes
    the minus sign of Eqs. 9-10 wrong: the symmetric 135 deg case gives -F instead of +F.

    Optional low-pass on the desired angles (``angle_tau`` > 0, with T the sample time): on a valid sample
    Ad_f = Ad_f,prev + a*(Ad - Ad_f,prev), a = T/(angle_tau + T), starting at Ad on the first valid sample; the
    outputs Ad1, Ad3 are the filtered angles (Eqs. 9-10 use the unfiltered ones, so the forces balance on the
    current geometry). The filter damps the fixed-point iteration between the angle loop and the geometry.

    Parameters
    ----------
    angles : str
        'measured' (the paper: Eqs. 9-10 use the rotation encoders, A_m = 180 - phi_m) or 'desired' (they use
        Ad_m; the two coincide once the angle loop has settled).
    projection : str
        'checked' (P from the signed projection, validity guards, hold the last valid targets) or 'abs' (Eq. 7 as
        printed, with |s|, and no guard but against degenerate geometry).
    convention : str
        'obtuse' (angles between the force vectors: correct) or 'acute' (deviation from anti-parallel; the sign
        trap, for the ablation).
    angle_tau : float
        Time constant of the low-pass on Ad1, Ad3, s (0: no filter).
    """

    outputs = {**{f"Fd{i}": Port(unit="N", doc=f"desired force magnitude of finger {i}") for i in (1, 2, 3)},
               **{f"Ad{m}": Port(unit="deg", doc=f"desired force angle of finger {m} (obtuse)") for m in (1, 3)},
               "P": Port(shape=(2,), unit="mm", doc="virtual frame point (projection of the centroid)"),
               "valid": Port(dtype=bool, doc="geometry valid (else every output holds)")}

    def __init__(self, *, angles: str = "measured", projection: str = "checked", convention: str = "obtuse",
                 angle_tau: float = 0.0):
        self.angles = check_choice(self, "angles", angles, ("measured", "desired"))
        self.projection = check_choice(self, "projection", projection, ("checked", "abs"))
        self.convention = check_choice(self, "convention", convention, ("obtuse", "acute"))
        self.angle_tau = check_nonnegative(self, "angle_tau", angle_tau)
        ins = {f"X{i}": Port(shape=(2,), unit="mm", doc=f"fingertip {i} centre (x, y)") for i in (1, 2, 3)}
        # the encoders are read only with measured angles; otherwise they may stay unwired (and are ignored)
        measured = self.angles == "measured"
        ins.update({f"A{m}": Port(unit="deg", default=None if measured else 0.0,
                                  doc=f"finger {m} rotation encoder phi_{m}" + ("" if measured else " (not read)"))
                    for m in (1, 3)})
        ins["F2"] = Port(unit="N", doc="user-set force of finger 2")
        self.inputs = ins
        self._measured = self.angles == "measured"
        self._abs = self.projection == "abs"
        self._acute = self.convention == "acute"
        # Eqs. 9-10 as Fd1 = nF*g1/d, Fd3 = nF*g3/d (class docstring) with nF = -F2 or +F2: the acute convention
        # flips the cosines, so the sign of sin(A1 + A3); the measured form's d is -sin(A1 + A3)
        self._negate_f2 = self._measured == self._acute
        self._alpha = 1.0
        self._abuf = (np.empty(2), np.empty(2), np.empty(2))

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        self._alpha = 1.0 if self.angle_tau == 0.0 else T / (self.angle_tau + T)

    # state: [Fd1, Fd2, Fd3, Ad1, Ad3, Px, Py, have_valid] then a stash (next state, the inputs it came from) and,
    # for a single run, the last (inputs, outputs)
    def init(self, n, rng):
        if n == 1:
            return [0.0, 0.0, 0.0, 180.0, 180.0, 0.0, 0.0, False, None, None, None]
        z = np.zeros(n)
        return [z, z.copy(), z.copy(), np.full(n, 180.0), np.full(n, 180.0), z.copy(), z.copy(),
                np.zeros(n, dtype=bool), None, None]

    # ------------------------------------------------------------------ single run
    def _scalar_eval(self, x, u):
        X1, X2, X3, A1, A3, F2 = u
        x1, y1 = X1.tolist()
        x2, y2 = X2.tolist()
        x3, y3 = X3.tolist()
        s = ((y1 + y2) + y3) / 3.0 - y2               # (X_G - X2) . d2 with d2 = (0, 1)
        if self._abs:
            s = abs(s)
        py = y2 + s                                   # P = (x2, py)
        ax, ay = x2 - x1, py - y1                     # P - X1
        bx, by = x2 - x3, py - y3                     # P - X3
        q1 = ax * ax + ay * ay
        q3 = bx * bx + by * by
        ok = 0.0 < q1 < math.inf and 0.0 < q3 < math.inf
        if ok:
            aax, abx = abs(ax), abs(bx)
            nF = -F2 if self._negate_f2 else F2
            if self._measured:
                ok = math.isfinite(A1) and math.isfinite(A3)
                if ok:
                    p1, p3 = A1 * DEG, A3 * DEG
                    s1, s3 = math.sin(p1), math.sin(p3)
                    d = s1 * math.cos(p3) + math.cos(p1) * s3
                    ok = d != 0.0
                    if ok:
                        f1 = nF * s3 / d
                        f3 = nF * s1 / d
            else:
                d = aax * by + ay * abx
                ok = d != 0.0
                if ok:
                    f1 = nF * abx * math.sqrt(q1) / d
                    f3 = nF * aax * math.sqrt(q3) / d
            ok = ok and math.isfinite(f1) and math.isfinite(f3)
            if ok and not self._abs:
                # P strictly inside the triangle: above X2, X1 and X3 strictly on either side of finger 2's line
                # and P strictly on the inner side of the edge X3 X1
                c3 = (x1 - x3) * by - (y1 - y3) * bx
                ok = py - y2 > 0.0 and ax * c3 > 0.0 and bx * c3 < 0.0 and f1 > 0.0 and f3 > 0.0
        if not ok:
            return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]), False
        # Ad_m = atan2(|u_m x d2|, u_m . d2) (the scale of P - X_m cancels): numpy's arctan2 on a two-element
        # array, the very function the ensemble path applies (see _ARCTAN2)
        yb, xb, ob = self._abuf
        yb[0] = aax
        yb[1] = abx
        xb[0] = ay
        xb[1] = by
        _ARCTAN2(yb, xb, ob)
        ad1, ad3 = ob.tolist()
        ad1 *= RAD2DEG
        ad3 *= RAD2DEG
        if x[7] and self._alpha != 1.0:
            al = self._alpha
            ad1 = x[3] + al * (ad1 - x[3])
            ad3 = x[4] + al * (ad3 - x[4])
        return (f1, F2, f3, ad1, ad3, x2, py, True), True

    def scalar_output(self, t, x, *u):
        m = x[10]
        if m is not None:
            mu = m[0]
            if mu[0] is u[0] and mu[1] is u[1] and mu[2] is u[2] and mu[3:] == u[3:]:
                # the same fingertip arrays (the kinematics reuse them while a finger rests) and the same
                # numbers: without the angle filter the outputs are a function of these, and the state stays
                x[8], x[9] = _KEEP, u
                return m[1]
        nxt, valid = self._scalar_eval(x, u)
        x[8], x[9] = nxt, u
        out = (nxt[0], nxt[1], nxt[2], nxt[3], nxt[4], np.array((nxt[5], nxt[6])), valid)
        if self._alpha == 1.0:
            x[10] = (u, out)
        return out

    def scalar_update(self, t, x, *u):
        nxt = x[8]
        if not _same(u, x[9]):
            nxt = self._scalar_eval(x, u)[0]
        elif nxt is _KEEP:
            x[8] = x[9] = None
            return x
        x[0:8] = nxt
        x[8] = x[9] = None
        return x

    # ------------------------------------------------------------------ ensembles
    def _array_eval(self, x, u):
        X1, X2, X3, A1, A3, F2 = u
        x1, y1 = X1[:, 0], X1[:, 1]
        x2, y2 = X2[:, 0], X2[:, 1]
        x3, y3 = X3[:, 0], X3[:, 1]
        F2 = np.asarray(F2, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            s = ((y1 + y2) + y3) / 3.0 - y2
            if self._abs:
                s = np.abs(s)
            py = y2 + s
            ax, ay = x2 - x1, py - y1
            bx, by = x2 - x3, py - y3
            q1 = ax * ax + ay * ay
            q3 = bx * bx + by * by
            aax, abx = np.abs(ax), np.abs(bx)
            nF = -F2 if self._negate_f2 else F2
            if self._measured:
                p1, p3 = np.asarray(A1, dtype=float) * DEG, np.asarray(A3, dtype=float) * DEG
                s1, s3 = np.sin(p1), np.sin(p3)
                d = s1 * np.cos(p3) + np.cos(p1) * s3
                f1 = nF * s3 / d
                f3 = nF * s1 / d
                ok = (q1 > 0.0) & (q3 > 0.0) & (q1 < math.inf) & (q3 < math.inf)
            else:
                d = aax * by + ay * abx
                f1 = nF * abx * np.sqrt(q1) / d
                f3 = nF * aax * np.sqrt(q3) / d
                ok = (q1 > 0.0) & (q3 > 0.0)        # (d = 0 or a non-finite coordinate: a non-finite force)
            ok &= np.isfinite(f1)
            ok &= np.isfinite(f3)
            if not self._abs:
                c3 = (x1 - x3) * by - (y1 - y3) * bx
                ok &= py - y2 > 0.0
                ok &= ax * c3 > 0.0
                ok &= bx * c3 < 0.0
                ok &= f1 > 0.0
                ok &= f3 > 0.0
            ad1 = _ARCTAN2(aax, ay)
            ad1 *= RAD2DEG
            ad3 = _ARCTAN2(abx, by)
            ad3 *= RAD2DEG
            if self._alpha != 1.0:
                al = self._alpha
                filt = ok & x[7]
                ad1 = np.where(filt, x[3] + al * (ad1 - x[3]), ad1)
                ad3 = np.where(filt, x[4] + al * (ad3 - x[4]), ad3)
        if np.count_nonzero(ok) == ok.shape[0]:     # the usual case: every member's new values
            F2c = np.empty(ok.shape)                # (copies of the inputs, not views)
            F2c[...] = F2
            return [f1, F2c, f3, ad1, ad3, x2.copy(), py, ok.copy()], ok
        w = np.where
        nxt = [w(ok, f1, x[0]), w(ok, F2, x[1]), w(ok, f3, x[2]), w(ok, ad1, x[3]), w(ok, ad3, x[4]),
               w(ok, x2, x[5]), w(ok, py, x[6]), ok | x[7]]
        return nxt, ok

    def output(self, t, x, *u):
        nxt, ok = self._array_eval(x, u)
        x[8], x[9] = nxt, u
        P = np.empty((ok.shape[0], 2))
        P[:, 0] = nxt[5]
        P[:, 1] = nxt[6]
        return nxt[0], nxt[1], nxt[2], nxt[3], nxt[4], P, ok

    def update(self, t, x, *u):
        nxt = x[8]
        if not _same(u, x[9]):
            nxt = self._array_eval(x, u)[0]
        x[0:8] = nxt
        x[8] = x[9] = None
        return x


# ====================================================================== phase logic
class PhaseLogic(Block):
    """The grasp's phase logic (Figs. 18-20): per-finger phase 1 (approach), 2 (stop), 3 (squeeze), never backwards.

    Inputs: ``contact1..3`` (bool, the contact detectors), ``E1..3`` (mm, lead-screw encoders), ``reset`` (bool,
    default false). Outputs: ``phase1..3`` (1.0, 2.0 or 3.0), ``latched1..3`` (bool, contact seen since the last
    reset), ``E_stop1..3`` (mm, E at the detection sample; E itself before it), one-tick pulses ``enter2_1..3``
    (the tick finger i enters Phase 2) and ``enter3`` (the tick all fingers enter Phase 3), for resetting the PIDs
    on phase entry. All outputs have feedthrough from the inputs (they act on the detection sample itself).

    Transitions at tick k, with the state (phase_i, latched_i, E_stop,i) before the tick
    ------------------------------------------------------------------------------------
    ::

        reset:                      phase_i = 1, latched_i = false, E_stop,i = E_i, no pulses (contact ignored)
        phase_i = 1 and contact_i:  phase_i = 2, latched_i = true, E_stop,i = E_i, enter2_i = true
        phase_i = 1, no contact:    E_stop,i = E_i (follows E until detection)
        all latched_i, not yet 3:   phase_i = 3 for every i, enter3 = true

    The last finger to touch goes 1 -> 2 -> 3 in one sample (enter2_i and enter3 both true, phase 3 out).
    Contacts are latched: a detector that drops its contact later changes nothing.
    """

    inputs = {**{f"contact{i}": Port(dtype=bool, doc=f"finger {i} contact detected") for i in (1, 2, 3)},
              **{f"E{i}": Port(unit="mm", doc=f"finger {i} lead-screw encoder") for i in (1, 2, 3)},
              "reset": Port(dtype=bool, default=False, doc="return every finger to Phase 1")}
    outputs = {**{f"phase{i}": Port(doc=f"finger {i} phase (1, 2, 3)") for i in (1, 2, 3)},
               **{f"latched{i}": Port(dtype=bool, doc=f"finger {i} contact latched") for i in (1, 2, 3)},
               **{f"E_stop{i}": Port(unit="mm", doc=f"finger {i} E at detection") for i in (1, 2, 3)},
               **{f"enter2_{i}": Port(dtype=bool, doc=f"finger {i} enters Phase 2 (one tick)") for i in (1, 2, 3)},
               "enter3": Port(dtype=bool, doc="all fingers enter Phase 3 (one tick)")}

    def __init__(self):
        pass

    # state: [phase (3), latched (3), E_stop (3), in3] then a stash (next state, inputs) and, once in Phase 3,
    # the constant output tuple
    def init(self, n, rng):
        if n == 1:
            return [(1.0, 1.0, 1.0), (False, False, False), (0.0, 0.0, 0.0), False, None, None, None]
        return [np.ones((n, 3)), np.zeros((n, 3), dtype=bool), np.zeros((n, 3)), np.zeros(n, dtype=bool),
                None, None, None]

    def _scalar_eval(self, x, c1, c2, c3, E1, E2, E3, reset):
        """(next state, output tuple) for one member."""
        if reset:
            nxt = ((1.0, 1.0, 1.0), (False, False, False), (E1, E2, E3), False)
            return nxt, (1.0, 1.0, 1.0, False, False, False, E1, E2, E3, False, False, False, False)
        (p1, p2, p3), (l1, l2, l3), (s1, s2, s3) = x[0], x[1], x[2]
        n1 = c1 and not l1
        n2 = c2 and not l2
        n3 = c3 and not l3
        if not l1:
            s1 = E1
            if c1:
                l1, p1 = True, 2.0
        if not l2:
            s2 = E2
            if c2:
                l2, p2 = True, 2.0
        if not l3:
            s3 = E3
            if c3:
                l3, p3 = True, 2.0
        e3 = not x[3] and l1 and l2 and l3
        if e3:
            p1 = p2 = p3 = 3.0
        nxt = ((p1, p2, p3), (l1, l2, l3), (s1, s2, s3), x[3] or e3)
        return nxt, (p1, p2, p3, l1, l2, l3, s1, s2, s3, bool(n1), bool(n2), bool(n3), e3)

    def scalar_output(self, t, x, *u):
        if x[3] and not u[6]:           # Phase 3 until a reset: nothing changes any more
            return x[6]
        nxt, out = self._scalar_eval(x, *u)
        x[4], x[5] = nxt, u
        return out

    def scalar_update(self, t, x, *u):
        if x[3] and not u[6]:
            return x
        nxt = x[4] if _same(u, x[5]) else self._scalar_eval(x, *u)[0]
        x[0], x[1], x[2], x[3] = nxt
        x[4] = x[5] = None
        if nxt[3]:
            p, lat, Es = nxt[0], nxt[1], nxt[2]
            x[6] = (*p, *lat, *Es, False, False, False, False)
        return x

    def _array_eval(self, x, c1, c2, c3, E1, E2, E3, reset):
        n = x[0].shape[0]
        C = np.empty((n, 3), dtype=bool)
        C[:, 0], C[:, 1], C[:, 2] = c1, c2, c3
        E = np.empty((n, 3))
        E[:, 0], E[:, 1], E[:, 2] = E1, E2, E3
        R = np.broadcast_to(np.asarray(reset, dtype=bool), (n,))[:, None]
        lat0 = x[1] & ~R
        new = C & ~lat0 & ~R
        lat = lat0 | new
        phase = np.where(R, 1.0, np.where(new, 2.0, x[0]))
        Es = np.where(lat0, x[2], E)
        all3 = lat[:, 0] & lat[:, 1] & lat[:, 2]
        in3_0 = x[3] & ~R[:, 0]
        enter3 = all3 & ~in3_0
        in3 = in3_0 | enter3
        phase = np.where(enter3[:, None], 3.0, phase)
        return (phase, lat, Es, in3), new, enter3

    def output(self, t, x, *u):
        nxt, new, enter3 = self._array_eval(x, *u)
        x[4], x[5] = nxt, u
        p, lat, Es = nxt[0], nxt[1], nxt[2]
        return (p[:, 0], p[:, 1], p[:, 2], lat[:, 0], lat[:, 1], lat[:, 2], Es[:, 0], Es[:, 1], Es[:, 2],
                new[:, 0], new[:, 1], new[:, 2], enter3)

    def update(self, t, x, *u):
        nxt = x[4]
        if not _same(u, x[5]):
            nxt = self._array_eval(x, *u)[0]
        x[0], x[1], x[2], x[3] = nxt
        x[4] = x[5] = None
        return x


# ====================================================================== phase selection
class PhaseSelect(Block):
    """Selects one of its inputs by a phase number (a multi-way switch, as Simulink's Multiport Switch).

    ``y_k = u{j}_k`` with j = round(phase_k) clamped to 1..n_inputs. Inputs: ``phase`` then ``u1 .. un``.

    Parameters
    ----------
    n_inputs : int
        Number of data inputs u1 .. un (>= 1; 3 for the grasp's phases).
    """

    outputs = {"y": Port()}

    def __init__(self, n_inputs: int = 3):
        from sim.block import check_int
        self.n_inputs = check_int(self, "n_inputs", n_inputs, minimum=1)
        names = tuple(f"u{i + 1}" for i in range(self.n_inputs))
        self.inputs = {"phase": Port(doc="phase number (1 .. n_inputs)"), **{nm: Port() for nm in names}}
        self.outputs = {"y": Port(feedthrough=("phase",) + names)}

    def _index(self, phase):
        j = int(phase + 0.5) if phase >= 0.5 else 1
        return min(j, self.n_inputs) - 1

    def scalar_output(self, t, x, phase, *u):
        if phase != phase:      # NaN: the first input (the engine's guard reports non-finite signals anyway)
            return u[0]
        return u[self._index(phase)]

    def output(self, t, x, phase, *u):
        if not isinstance(phase, np.ndarray):
            return self.scalar_output(t, x, phase, *u)
        j = np.clip(np.floor(np.nan_to_num(phase, nan=1.0) + 0.5), 1, self.n_inputs).astype(np.intp) - 1
        y = np.broadcast_to(np.asarray(u[0], dtype=float), j.shape).copy()
        for i in range(1, self.n_inputs):
            y = np.where(j == i, u[i], y)
        return y


# ====================================================================== on-delay timer
class OnDelay(Block):
    """On-delay timer: true once its input has stayed at or above a threshold for a given time (a PLC's TON).

    With T the sample time and c_k = (u_k >= threshold): n_k = n_{k-1} + 1 if c_k else 0 (n_{-1} = 0), the
    samples of the current streak, and ``y_k = (n_k - 1)*T >= delay - T/2``: y turns on at the sample ``delay``
    s after the first sample of the streak (delay rounded to samples), so delay 0 passes c_k through. With
    ``latch: true`` y stays true once on. The grasp uses it to remove the object's support a set time after
    Phase 3 begins.

    Parameters
    ----------
    delay : float
        Time the condition must hold, s (>= 0).
    threshold : float
        The condition is u >= threshold.
    latch : bool
        Stay on once on (default true).
    """

    inputs = {"u": Port(doc="the signal tested against the threshold")}
    outputs = {"y": Port(dtype=bool, feedthrough=("u",), doc="condition held for delay s")}

    def __init__(self, *, delay: float = 1.0, threshold: float = 0.5, latch: bool = True):
        self.delay = check_nonnegative(self, "delay", delay)
        self.threshold = check_finite(self, "threshold", threshold)
        self.latch = _check_bool(self, "latch", latch)
        self._need = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        # samples of the streak (counting the current one) needed: (n - 1)*T >= delay - T/2
        self._need = int(math.floor(self.delay / T + 0.5)) + 1

    # state: [count (the streak in samples, held at the need), on]
    def init(self, n, rng):
        if n == 1:
            return [0, False]
        return [np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)]

    def _need_count(self):
        if self._need is None:
            raise self.error("configure(dt) must be called before the block runs")
        return self._need

    def scalar_output(self, t, x, u):
        if x[1]:
            return True
        return u >= self.threshold and x[0] + 1 >= self._need_count()

    def scalar_update(self, t, x, u):
        if x[1]:
            return x
        c = x[0] + 1 if u >= self.threshold else 0
        x[0] = min(c, self._need_count())
        x[1] = self.latch and x[0] >= self._need
        return x

    def output(self, t, x, u):
        need = self._need_count()
        return x[1] | ((np.asarray(u) >= self.threshold) & (x[0] + 1 >= need))

    def update(self, t, x, u):
        need = self._need_count()
        c = np.where(np.asarray(u) >= self.threshold, np.minimum(x[0] + 1, need), 0)
        on = x[1] | ((c >= need) & self.latch)
        return [np.where(x[1], x[0], c), on]


# ====================================================================== the squeeze schedule of Phase 3
class SqueezeSchedule(Block):
    """The user force of Phase 3, staged: a light grip while fingers 1 and 3 rotate to their targets, then a ramp.

    At the Phase 3 entry fingers 1 and 3 still point where they approached from, and the virtual frame asks them to
    rotate. Turning a finger moves its tip into the object, so the tip can only slide round it while its screw backs
    off; squeezed at once (or at a grip of a few N) the force loop's target is met and the screw holds, the rotation
    stalls and the grasp settles far from its target. So the force handed to the virtual frame is ``grip`` (small:
    a tip pressed in by its rotation then exceeds its target and the screw gives way; the fingertip controllers also
    retreat faster until ``aligned``) until both rotations are within ``tol`` of their
    setpoints for ``hold`` s (or ``timeout`` s have passed in Phase 3), then rises linearly to F2 over ``ramp`` s.
    The virtual frame scales all three targets with it, so they balance at every step (docs/grasp.md).

    Inputs: ``phase`` (the phase, 1..3; the schedule restarts whenever it is below 3), ``A1``, ``ref1``, ``A3``,
    ``ref3`` (deg: rotation encoders and the angle loops' setpoints), ``F2`` (N, the user force). Outputs: ``F``
    (N, the force for the virtual frame; feedthrough from ``phase`` and ``F2`` only, so the loop through the
    frame's angle targets needs no delay) and ``aligned`` (bool, the ramp has begun).

    Equations (T the sample time; g_k = min(grip, F2_k); counts n, c and the fraction r start at 0, on false)
    ----------------------------------------------------------------------------------------------------------
    ::

        output:  F_k = g_k + r_k (F2_k - g_k) and aligned_k = on_k    if phase_k >= 2.5 (F_k = F2_k once r_k = 1)
                 F_k = g_k                   and aligned_k = false   otherwise
        update:  phase_k < 2.5:  n = c = 0, on = false, r = 0
                 else:  n = n + 1;  c = c + 1 if max(|A1 - ref1|, |A3 - ref3|) <= tol else 0
                        on = on or c >= N_hold or n >= N_timeout
                        r = min(1, r + T/ramp) if on (r = 1 with ramp 0)

    with N_hold = max(1, round(hold/T)) and N_timeout = max(1, round(timeout/T)) samples. ``grip: .inf`` hands F2
    over from the Phase 3 entry (the paper's step).

    Parameters
    ----------
    grip : float
        Force of finger 2 while the fingers rotate, N (>= 0; .inf: no schedule, F = F2). Default 0.5: light enough
        that a tip pressed into the object by its rotation makes its screw back off (docs/grasp.md).
    tol : float
        Rotation error below which a finger counts as aligned, deg (> 0).
    hold : float
        Time both rotations must stay within ``tol``, s (>= 0).
    timeout : float
        Time in Phase 3 after which the ramp begins regardless, s (>= 0).
    ramp : float
        Duration of the rise from the grip to F2, s (>= 0; 0: a step).
    """

    inputs = {"phase": Port(doc="phase number (1, 2, 3)"),
              "A1": Port(unit="deg", doc="finger 1 rotation encoder"), "ref1": Port(unit="deg", doc="its setpoint"),
              "A3": Port(unit="deg", doc="finger 3 rotation encoder"), "ref3": Port(unit="deg", doc="its setpoint"),
              "F2": Port(unit="N", doc="the user-set force of finger 2")}
    outputs = {"F": Port(feedthrough=("phase", "F2"), unit="N", doc="the force handed to the virtual frame"),
               "aligned": Port(dtype=bool, feedthrough=("phase",), doc="the rotations have settled: the ramp began")}

    def __init__(self, *, grip: float = 0.5, tol: float = 2.0, hold: float = 0.05, timeout: float = 1.0,
                 ramp: float = 0.5):
        self.grip = check_nonnegative(self, "grip", grip, allow_inf=True)
        self.tol = check_positive(self, "tol", tol)
        self.hold = check_nonnegative(self, "hold", hold)
        self.timeout = check_nonnegative(self, "timeout", timeout)
        self.ramp = check_nonnegative(self, "ramp", ramp)
        self._consts = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        self._consts = (max(1, int(math.floor(self.hold / T + 0.5))), max(1, int(math.floor(self.timeout / T + 0.5))),
                        1.0 if self.ramp == 0.0 else T / self.ramp)

    def _c(self):
        if self._consts is None:
            raise self.error("configure(dt) must be called before the block runs")
        return self._consts

    # state: [n (samples in Phase 3), c (samples aligned in a row), on, r (ramp fraction)]
    def init(self, n, rng):
        if n == 1:
            return [0, 0, False, 0.0]
        return [np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool), np.zeros(n)]

    def scalar_output(self, t, x, phase, A1, ref1, A3, ref3, F2):
        if phase >= 2.5:
            r = x[3]
            if r == 1.0:
                return F2, x[2]
            g = self.grip if self.grip < F2 else F2
            return g + r * (F2 - g), x[2]
        return (self.grip if self.grip < F2 else F2), False

    def scalar_update(self, t, x, phase, A1, ref1, A3, ref3, F2):
        if phase < 2.5:
            x[0], x[1], x[2], x[3] = 0, 0, False, 0.0
            return x
        if x[3] == 1.0:                 # the ramp is done: nothing the outputs read changes any more
            return x
        n_hold, n_to, dr = self._c()
        e1, e3 = abs(A1 - ref1), abs(A3 - ref3)
        x[0] += 1
        x[1] = x[1] + 1 if (e1 if e1 > e3 else e3) <= self.tol else 0
        x[2] = x[2] or x[1] >= n_hold or x[0] >= n_to
        if x[2]:
            r = x[3] + dr
            x[3] = 1.0 if r > 1.0 else r
        return x

    def output(self, t, x, phase, A1, ref1, A3, ref3, F2):
        F2 = np.asarray(F2, dtype=float)
        g = np.minimum(self.grip, F2)
        in3 = np.asarray(phase) >= 2.5
        return np.where(in3, np.where(x[3] == 1.0, F2, g + x[3] * (F2 - g)), g), in3 & x[2]

    def update(self, t, x, phase, A1, ref1, A3, ref3, F2):
        n_hold, n_to, dr = self._c()
        in3 = np.asarray(phase) >= 2.5
        ok = np.maximum(np.abs(np.asarray(A1) - ref1), np.abs(np.asarray(A3) - ref3)) <= self.tol
        n = np.where(in3, x[0] + 1, 0)
        c = np.where(in3 & ok, x[1] + 1, 0)
        on = in3 & (x[2] | (c >= n_hold) | (n >= n_to))
        r = np.where(on, np.minimum(1.0, x[3] + dr), 0.0)
        return [n, c, on, r]
