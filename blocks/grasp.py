"""Grasp geometry and phase logic: forward kinematics, the virtual frame (Eqs. 7-10) and the phase logic (Figs. 18-20).

Conventions (docs/grasp.md states them in full)
-----------------------------------------------
- Palm plane (x, y) in mm, origin at the palm centre. Finger 2 is fixed and pushes along d2 = (0, 1); fingers 1
  and 3 push toward -y at rotation angle phi = 0 and open symmetrically as phi grows (phi in [0, 100] deg).
- *Force angle* A_m (m = 1, 3): the angle between fingertip m's force direction and finger 2's, in [0, 180] deg.
  It is obtuse in a grasp (typically 120-160 deg), not the deviation from anti-parallel. With the hand's geometry a
  rotation encoder reading phi_m maps to the force angle A_m = 180 deg - phi_m.
- Every block here is written once, to the compiled contract of ``sim/block.py``: module-level kernels over one
  member's named float state (phases, counters and flags as floats), parameters in a namedtuple, scalar ``math``
  (sin, cos, sqrt, atan2, log1p(exp(.))) so the interpreted and the compiled backends give the same bits.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from sim.block import (MAX_INPUTS, Block, Port, check_choice, check_finite, check_int, check_nonnegative,
                       check_positive, check_vector, kernel_function, samples)

__all__ = ["ForwardKinematics", "VirtualFrame", "PhaseLogic", "PhaseSelect", "OnDelay", "SqueezeSchedule"]

DEG = math.pi / 180.0          # rad per deg
RAD2DEG = 180.0 / math.pi      # deg per rad
_LOGE2 = math.log(2.0)

#: beyond this, log(1 + exp(t)) = t + log1p(exp(-t)) rounds to t itself (exp(-36) < 2.4e-16, less than half an
#: ulp of any t >= 36), so the kinematics skip the transcendental calls for the values this far out
_FAR = 36.0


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


def _need_configure(block):
    return block.error("configure(dt) must be called before the block runs")


# ====================================================================== forward kinematics
_HAND = None


def _hand():
    global _HAND
    if _HAND is None:
        _HAND = _hand_defaults()
    return _HAND


FKParams = namedtuple("FKParams", "iw w k1 k2 sL1 L11 L12 sL2 L21 L22 sL3 L31 L32 b1x b1y b2x b2y b3x b3y")


@kernel_function
def fk_reach(E, sL, iw, w, k1, k2, L1, L2):
    """The reach r of one finger at screw position E (mm): the operations of ``finger_reach``, in floats."""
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
    return L1 * math.sin(q1) + L2 * math.sin(q1 + k2 * (E - smin))


def fk_output(t, x, p, E1, E2, E3, A1, A3):
    """(X1, X2, X3): three new (2,) arrays, the fingertip centres (the equations of the class docstring)."""
    iw, w, k1, k2 = p.iw, p.w, p.k1, p.k2
    r = fk_reach(E1, p.sL1, iw, w, k1, k2, p.L11, p.L12)
    a = A1 * DEG
    # h_1 = (sin, -cos), h_3 = (-sin, -cos): b + r*(-c) is b - r*c exactly
    X1 = np.array((p.b1x + r * math.sin(a), p.b1y - r * math.cos(a)))
    r = fk_reach(E2, p.sL2, iw, w, k1, k2, p.L21, p.L22)
    X2 = np.array((p.b2x + r * 0.0, p.b2y + r))
    r = fk_reach(E3, p.sL3, iw, w, k1, k2, p.L31, p.L32)
    a = A3 * DEG
    X3 = np.array((p.b3x - r * math.sin(a), p.b3y - r * math.cos(a)))
    return X1, X2, X3


class ForwardKinematics(Block):
    """Nominal forward kinematics: lead-screw encoders and rotation encoders -> planar fingertip centres.

    The controller's model of the hand: the hand plant's own kinematics (the reach of
    ``blocks.hand.kinematics.finger_reach``, whose operations the block repeats inline, to the same bits, with the
    plant's default link lengths, joint gains and smooth-minimum width) evaluated at the
    *nominal* lock position (45.0 mm by default for every finger) with the encoder reading E taken as the screw
    position. The controller never sees the plant's per-bend random lock or its encoder zeroing error, so near
    45 mm the model is off by what the real lock differs from the nominal one (a realistic error).

    Inputs: ``E1, E2, E3`` (mm, lead-screw encoders), ``A1, A3`` (deg, rotation encoders phi_1, phi_3).
    Outputs: ``X1, X2, X3`` (mm, planar fingertip centres (x, y)); no state (``state_names`` is empty),
    feedthrough from the inputs.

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
    state_names = ()
    output_kernel = staticmethod(fk_output)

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
        self._k1, self._k2 = self.kappa1 * DEG, self.kappa2 * DEG       # rad/mm

    def params(self) -> FKParams:
        w, L, B, s = self.smin_width, self.link_lengths, self.bases, self.lock
        f = float
        return FKParams(iw=1.0 / w, w=f(w), k1=f(self._k1), k2=f(self._k2),
                        sL1=f(s[0]), L11=f(L[0, 0]), L12=f(L[0, 1]), sL2=f(s[1]), L21=f(L[1, 0]), L22=f(L[1, 1]),
                        sL3=f(s[2]), L31=f(L[2, 0]), L32=f(L[2, 1]),
                        b1x=f(B[0, 0]), b1y=f(B[0, 1]), b2x=f(B[1, 0]), b2y=f(B[1, 1]), b3x=f(B[2, 0]),
                        b3y=f(B[2, 1]))


# ====================================================================== virtual frame
#: state slots: the held outputs, whether a valid sample was seen, then the next values the output kernel leaves
#: for the update (written only on a valid sample) and whether this tick's sample was valid
(VF_FD1, VF_FD2, VF_FD3, VF_AD1, VF_AD3, VF_PX, VF_PY, VF_HAVE,
 VF_NFD1, VF_NFD3, VF_NAD1, VF_NAD3, VF_NPY, VF_VALID, VF_NPX) = range(15)

VFParams = namedtuple("VFParams", "measured abs_ negate_f2 alpha filt")


@kernel_function
def vf_circumcentre(x1, y1, x2, y2, x3, y3):
    """(px, py, ok): the centre of the circle through (x1, y1), (x2, y2), (x3, y3), computed relative to X2
    (ok false for collinear or non-finite points)."""
    bx, by = x1 - x2, y1 - y2
    cx, cy = x3 - x2, y3 - y2
    d = 2.0 * (bx * cy - by * cx)
    if not (d != 0.0 and math.isfinite(d)):
        return 0.0, 0.0, False
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / d
    uy = (bx * c2 - cx * b2) / d
    px, py = x2 + ux, y2 + uy
    return px, py, math.isfinite(px) and math.isfinite(py)


def vf_output_circ(t, x, p, X1, X2, X3, A1, A3, F2):
    """``point: circumcentre``: P the centre of the circle through the fingertips; finger 2's force along P - X2
    with F2 its component along d2; Fd1, Fd3 balance it along u_1, u_3 (desired) or the headings (measured)."""
    x1 = float(X1[0])
    y1 = float(X1[1])
    x2 = float(X2[0])
    y2 = float(X2[1])
    x3 = float(X3[0])
    y3 = float(X3[1])
    px, py, ok = vf_circumcentre(x1, y1, x2, y2, x3, y3)
    ax, ay = px - x1, py - y1                     # P - X1
    bx, by = px - x3, py - y3                     # P - X3
    cx, cy = px - x2, py - y2                     # P - X2
    q1 = ax * ax + ay * ay
    q2 = cx * cx + cy * cy
    q3 = bx * bx + by * by
    ok = ok and 0.0 < q1 < math.inf and 0.0 < q2 < math.inf and 0.0 < q3 < math.inf and cy > 0.0
    f1 = f3 = 0.0
    if ok:
        # finger 2 pushes along w2 = (P - X2)/|P - X2| with F2 = G2 (w2 . d2): G2 w2 = (F2/cy) (cx, cy)
        g = F2 / cy
        wx, wy = -g * cx, -g * cy                 # -G2 w2, which Fd1 v1 + Fd3 v3 must equal
        if p.measured:
            ok = math.isfinite(A1) and math.isfinite(A3)
            if ok:
                p1, p3 = A1 * DEG, A3 * DEG
                v1x, v1y = math.sin(p1), -math.cos(p1)        # finger 1's heading at phi_1
                v3x, v3y = -math.sin(p3), -math.cos(p3)       # finger 3's heading at phi_3
                d = v1x * v3y - v1y * v3x
                ok = d != 0.0
                if ok:
                    f1 = (wx * v3y - wy * v3x) / d
                    f3 = (v1x * wy - v1y * wx) / d
        else:
            r1, r3 = math.sqrt(q1), math.sqrt(q3)
            d = ax * by - ay * bx                 # (P - X1) x (P - X3)
            ok = d != 0.0
            if ok:
                f1 = (wx * by - wy * bx) / d * r1
                f3 = (ax * wy - ay * wx) / d * r3
        # P strictly inside the triangle X1 X2 X3 (same side of each edge as the third vertex), positive forces
        e12 = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)
        e23 = (x3 - x2) * (py - y2) - (y3 - y2) * (px - x2)
        e31 = (x1 - x3) * (py - y3) - (y1 - y3) * (px - x3)
        ok = (ok and math.isfinite(f1) and math.isfinite(f3) and f1 > 0.0 and f3 > 0.0
              and ((e12 > 0.0 and e23 > 0.0 and e31 > 0.0) or (e12 < 0.0 and e23 < 0.0 and e31 < 0.0)))
    if not ok:
        x[VF_VALID] = 0.0
        return x[VF_FD1], x[VF_FD2], x[VF_FD3], x[VF_AD1], x[VF_AD3], np.array((x[VF_PX], x[VF_PY])), False
    ad1 = math.atan2(abs(ax), ay) * RAD2DEG
    ad3 = math.atan2(abs(bx), by) * RAD2DEG
    if p.filt and x[VF_HAVE] != 0.0:
        al = p.alpha
        a1, a3 = x[VF_AD1], x[VF_AD3]
        ad1 = a1 + al * (ad1 - a1)
        ad3 = a3 + al * (ad3 - a3)
    x[VF_NFD1] = f1
    x[VF_NFD3] = f3
    x[VF_NAD1] = ad1
    x[VF_NAD3] = ad3
    x[VF_NPX] = px
    x[VF_NPY] = py
    x[VF_VALID] = 1.0
    return f1, F2, f3, ad1, ad3, np.array((px, py)), True


def vf_output(t, x, p, X1, X2, X3, A1, A3, F2):
    """(Fd1, Fd2, Fd3, Ad1, Ad3, P, valid) from the fingertips and the state (the class docstring's equations);
    leaves the next state for :func:`vf_update`."""
    x1 = float(X1[0])
    y1 = float(X1[1])
    x2 = float(X2[0])
    y2 = float(X2[1])
    x3 = float(X3[0])
    y3 = float(X3[1])
    absp = p.abs_
    s = ((y1 + y2) + y3) / 3.0 - y2               # (X_G - X2) . d2 with d2 = (0, 1)
    if absp:
        s = abs(s)
    py = y2 + s                                   # P = (x2, py)
    ax, ay = x2 - x1, py - y1                     # P - X1
    bx, by = x2 - x3, py - y3                     # P - X3
    q1 = ax * ax + ay * ay
    q3 = bx * bx + by * by
    ok = 0.0 < q1 < math.inf and 0.0 < q3 < math.inf
    f1 = f3 = aax = abx = 0.0
    if ok:
        aax, abx = abs(ax), abs(bx)
        nF = -F2 if p.negate_f2 else F2
        if p.measured:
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
        if ok and not absp:
            # P strictly inside the triangle: above X2, X1 and X3 strictly on either side of finger 2's line
            # and P strictly on the inner side of the edge X3 X1
            c3 = (x1 - x3) * by - (y1 - y3) * bx
            ok = py - y2 > 0.0 and ax * c3 > 0.0 and bx * c3 < 0.0 and f1 > 0.0 and f3 > 0.0
    if not ok:
        x[VF_VALID] = 0.0
        return x[VF_FD1], x[VF_FD2], x[VF_FD3], x[VF_AD1], x[VF_AD3], np.array((x[VF_PX], x[VF_PY])), False
    # Ad_m = atan2(|u_m x d2|, u_m . d2) (the scale of P - X_m cancels)
    ad1 = math.atan2(aax, ay) * RAD2DEG
    ad3 = math.atan2(abx, by) * RAD2DEG
    if p.filt and x[VF_HAVE] != 0.0:
        al = p.alpha
        a1, a3 = x[VF_AD1], x[VF_AD3]
        ad1 = a1 + al * (ad1 - a1)
        ad3 = a3 + al * (ad3 - a3)
    x[VF_NFD1] = f1
    x[VF_NFD3] = f3
    x[VF_NAD1] = ad1
    x[VF_NAD3] = ad3
    x[VF_NPY] = py
    x[VF_VALID] = 1.0
    return f1, F2, f3, ad1, ad3, np.array((x2, py)), True


def vf_update(t, x, p, X1, X2, X3, A1, A3, F2):
    """x+ : the values :func:`vf_output` left on a valid sample; the state holds on an invalid one."""
    if x[VF_VALID] != 0.0:
        x[VF_FD1] = x[VF_NFD1]
        x[VF_FD2] = F2
        x[VF_FD3] = x[VF_NFD3]
        x[VF_AD1] = x[VF_NAD1]
        x[VF_AD3] = x[VF_NAD3]
        x[VF_PX] = float(X2[0])
        x[VF_PY] = x[VF_NPY]
        x[VF_HAVE] = 1.0


def vf_update_circ(t, x, p, X1, X2, X3, A1, A3, F2):
    """x+ of ``point: circumcentre``: as :func:`vf_update`, P's x from the output kernel's scratch."""
    if x[VF_VALID] != 0.0:
        x[VF_FD1] = x[VF_NFD1]
        x[VF_FD2] = F2
        x[VF_FD3] = x[VF_NFD3]
        x[VF_AD1] = x[VF_NAD1]
        x[VF_AD3] = x[VF_NAD3]
        x[VF_PX] = x[VF_NPX]
        x[VF_PY] = x[VF_NPY]
        x[VF_HAVE] = 1.0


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

    ``point: circumcentre`` replaces Eq. 7 by the centre of the circle through the three fingertips (for a
    cylinder touched by three spherical tips every tip centre lies R_o + r_tip from the object's axis, so this is
    the object's centre and the contact normals meet there, wherever the object stands)::

        P    = X2 + ((|b|^2 c - |c|^2 b) x e_z) / (2 b x c)    b = X1 - X2, c = X3 - X2 (the circumcentre)
        w_2  = (P - X2)/|P - X2|                                finger 2's force direction (its contact normal)
        G2   = F2/(w_2 . d2)                                     its magnitude, so that its d2 component is F2
        Fd1 v_1 + Fd3 v_3 = -G2 w_2                              solved by Cramer's rule (cross products)
        Fd2  = F2

    with v_m = u_m (``angles: desired``) or the headings h_m(phi_m) (``angles: measured``), and Ad_m from u_m
    as above. With w_2 = d2 (P on finger 2's line) this is Eqs. 9-10. ``valid``: the tips not collinear, P
    strictly inside the triangle X1 X2 X3, w_2 . d2 > 0, Fd1 > 0, Fd3 > 0, every value finite; ``P`` is the
    circumcentre. State: one more scratch slot, ``next_Px``.

    Optional low-pass on the desired angles (``angle_tau`` > 0, with T the sample time): on a valid sample
    Ad_f = Ad_f,prev + a*(Ad - Ad_f,prev), a = T/(angle_tau + T), starting at Ad on the first valid sample; the
    outputs Ad1, Ad3 are the filtered angles (Eqs. 9-10 use the unfiltered ones, so the forces balance on the
    current geometry). The filter damps the fixed-point iteration between the angle loop and the geometry.

    State slots: ``Fd1, Fd2, Fd3, Ad1, Ad3, Px, Py`` (the last valid outputs, held), ``have_valid`` (1.0 once a
    valid sample was seen), then scratch the output kernel leaves for the update at the same tick:
    ``next_Fd1, next_Fd3, next_Ad1, next_Ad3, next_Py`` (this tick's values on a valid sample) and ``valid``
    (1.0 if this tick's sample is valid).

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
    point : str
        'projection' (Eq. 7, the paper: P on finger 2's line) or 'circumcentre' (P the centre of the circle through
        X1, X2, X3: for a cylinder touched by three spherical tips, the object's centre, where the contact normals
        meet; finger 2's force then runs along P - X2 and Fd2 = F2 is its component along d2). Needs
        ``projection: checked`` and ``convention: obtuse``.
    """

    outputs = {**{f"Fd{i}": Port(unit="N", doc=f"desired force magnitude of finger {i}") for i in (1, 2, 3)},
               **{f"Ad{m}": Port(unit="deg", doc=f"desired force angle of finger {m} (obtuse)") for m in (1, 3)},
               "P": Port(shape=(2,), unit="mm", doc="virtual frame point (projection of the centroid)"),
               "valid": Port(dtype=bool, doc="geometry valid (else every output holds)")}
    state_names = ("Fd1", "Fd2", "Fd3", "Ad1", "Ad3", "Px", "Py", "have_valid",
                   "next_Fd1", "next_Fd3", "next_Ad1", "next_Ad3", "next_Py", "valid")
    output_kernel = staticmethod(vf_output)
    update_kernel = staticmethod(vf_update)

    def __init__(self, *, angles: str = "measured", projection: str = "checked", convention: str = "obtuse",
                 angle_tau: float = 0.0, point: str = "projection"):
        self.angles = check_choice(self, "angles", angles, ("measured", "desired"))
        self.projection = check_choice(self, "projection", projection, ("checked", "abs"))
        self.convention = check_choice(self, "convention", convention, ("obtuse", "acute"))
        self.angle_tau = check_nonnegative(self, "angle_tau", angle_tau)
        self.point = check_choice(self, "point", point, ("projection", "circumcentre"))
        if self.point == "circumcentre":
            if self.projection != "checked":
                raise self.error(f"projection: {self.projection} applies to point: projection only (Eq. 7); "
                                 f"point: circumcentre is always checked")
            if self.convention != "obtuse":
                raise self.error("convention: acute (the sign-trap ablation) applies to point: projection only")
            self.state_names = VirtualFrame.state_names + ("next_Px",)
            self.output_kernel = vf_output_circ
            self.update_kernel = vf_update_circ
        ins = {f"X{i}": Port(shape=(2,), unit="mm", doc=f"fingertip {i} centre (x, y)") for i in (1, 2, 3)}
        # the encoders are read only with measured angles; otherwise they may stay unwired (and are ignored)
        measured = self.angles == "measured"
        ins.update({f"A{m}": Port(unit="deg", default=None if measured else 0.0,
                                  doc=f"finger {m} rotation encoder phi_{m}" + ("" if measured else " (not read)"))
                    for m in (1, 3)})
        ins["F2"] = Port(unit="N", doc="user-set force of finger 2")
        self.inputs = ins
        self._alpha = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        self._alpha = 1.0 if self.angle_tau == 0.0 else T / (self.angle_tau + T)

    def params(self) -> VFParams:
        if self._alpha is None:
            raise _need_configure(self)
        measured, acute = self.angles == "measured", self.convention == "acute"
        # Eqs. 9-10 as Fd1 = nF*g1/d, Fd3 = nF*g3/d (class docstring) with nF = -F2 or +F2: the acute convention
        # flips the cosines, so the sign of sin(A1 + A3); the measured form's d is -sin(A1 + A3)
        return VFParams(measured=measured, abs_=self.projection == "abs", negate_f2=measured == acute,
                        alpha=float(self._alpha), filt=self._alpha != 1.0)

    def init(self, n, rng=None) -> np.ndarray:
        """Fd = 0, Ad = 180 deg, P = (0, 0), no valid sample yet."""
        x = np.zeros((n, len(self.state_names)))
        x[:, VF_AD1] = 180.0
        x[:, VF_AD3] = 180.0
        return x


# ====================================================================== phase logic
#: state slots: per finger its phase (1.0, 2.0, 3.0), latched (0.0/1.0), E_stop (mm), then in3 (0.0/1.0), per
#: finger the samples it has spent at P_approach without contact, and failed (0.0, or the finger 1.0-3.0)
(PL_PH1, PL_PH2, PL_PH3, PL_LAT1, PL_LAT2, PL_LAT3, PL_ES1, PL_ES2, PL_ES3, PL_IN3,
 PL_AT1, PL_AT2, PL_AT3, PL_FAIL) = range(14)

PhaseLogicParams = namedtuple("PhaseLogicParams", "reach n_reach")


@kernel_function
def _at_end(x, slot, E, p) -> float:
    """Samples this finger has been at the end of its approach (E >= reach), counting this one; 0 below it."""
    return x[slot] + 1.0 if E >= p.reach else 0.0


@kernel_function
def phase_transition(x, p, contact1, contact2, contact3, E1, E2, E3, reset):
    """The 14 outputs at this tick (the transitions of PhaseLogic's docstring); the state is not written."""
    if reset:
        return 1.0, 1.0, 1.0, False, False, False, E1, E2, E3, False, False, False, False, 0.0
    p1, p2, p3 = x[PL_PH1], x[PL_PH2], x[PL_PH3]
    l1, l2, l3 = x[PL_LAT1] != 0.0, x[PL_LAT2] != 0.0, x[PL_LAT3] != 0.0
    s1, s2, s3 = x[PL_ES1], x[PL_ES2], x[PL_ES3]
    failed = x[PL_FAIL]
    if x[PL_IN3] != 0.0 or failed != 0.0:       # Phase 3, or a failed attempt: nothing changes until a reset
        return p1, p2, p3, l1, l2, l3, s1, s2, s3, False, False, False, False, failed
    n1 = n2 = n3 = False
    if not l1:
        s1 = E1
        if contact1:
            l1, p1, n1 = True, 2.0, True
        elif _at_end(x, PL_AT1, E1, p) >= p.n_reach:
            failed = 1.0
    if not l2:
        s2 = E2
        if contact2:
            l2, p2, n2 = True, 2.0, True
        elif failed == 0.0 and _at_end(x, PL_AT2, E2, p) >= p.n_reach:
            failed = 2.0
    if not l3:
        s3 = E3
        if contact3:
            l3, p3, n3 = True, 2.0, True
        elif failed == 0.0 and _at_end(x, PL_AT3, E3, p) >= p.n_reach:
            failed = 3.0
    if failed != 0.0:                           # every finger still approaching stops where it is
        if not l1:
            p1, n1 = 2.0, True
        if not l2:
            p2, n2 = 2.0, True
        if not l3:
            p3, n3 = 2.0, True
        return p1, p2, p3, l1, l2, l3, s1, s2, s3, n1, n2, n3, False, failed
    e3 = l1 and l2 and l3
    if e3:
        p1 = p2 = p3 = 3.0
    return p1, p2, p3, l1, l2, l3, s1, s2, s3, n1, n2, n3, e3, 0.0


def phase_logic_output(t, x, p, contact1, contact2, contact3, E1, E2, E3, reset):
    """The 14 outputs at this tick (:func:`phase_transition`)."""
    return phase_transition(x, p, contact1, contact2, contact3, E1, E2, E3, reset)


def phase_logic_update(t, x, p, contact1, contact2, contact3, E1, E2, E3, reset):
    """x+ by the same transitions (the outputs of this tick, written back)."""
    if reset:
        x[PL_PH1] = 1.0
        x[PL_PH2] = 1.0
        x[PL_PH3] = 1.0
        x[PL_LAT1] = 0.0
        x[PL_LAT2] = 0.0
        x[PL_LAT3] = 0.0
        x[PL_ES1] = E1
        x[PL_ES2] = E2
        x[PL_ES3] = E3
        x[PL_IN3] = 0.0
        x[PL_AT1] = 0.0
        x[PL_AT2] = 0.0
        x[PL_AT3] = 0.0
        x[PL_FAIL] = 0.0
        return
    if x[PL_IN3] != 0.0 or x[PL_FAIL] != 0.0:
        return
    y = phase_transition(x, p, contact1, contact2, contact3, E1, E2, E3, reset)
    x[PL_AT1] = 0.0 if y[3] else _at_end(x, PL_AT1, E1, p)
    x[PL_AT2] = 0.0 if y[4] else _at_end(x, PL_AT2, E2, p)
    x[PL_AT3] = 0.0 if y[5] else _at_end(x, PL_AT3, E3, p)
    x[PL_PH1] = y[0]
    x[PL_PH2] = y[1]
    x[PL_PH3] = y[2]
    x[PL_LAT1] = 1.0 if y[3] else 0.0
    x[PL_LAT2] = 1.0 if y[4] else 0.0
    x[PL_LAT3] = 1.0 if y[5] else 0.0
    x[PL_ES1] = y[6]
    x[PL_ES2] = y[7]
    x[PL_ES3] = y[8]
    x[PL_IN3] = 1.0 if y[12] else 0.0
    x[PL_FAIL] = y[13]


class PhaseLogic(Block):
    """The grasp's phase logic (Figs. 18-20): per-finger phase 1 (approach), 2 (stop), 3 (squeeze), never backwards;
    and the end of an attempt that cannot succeed: a finger that reaches P_approach without a contact.

    Inputs: ``contact1..3`` (bool, the contact detectors), ``E1..3`` (mm, lead-screw encoders), ``reset`` (bool,
    default false). Outputs: ``phase1..3`` (1.0, 2.0 or 3.0), ``latched1..3`` (bool, contact seen since the last
    reset), ``E_stop1..3`` (mm, E at the detection sample; E itself before it), one-tick pulses ``enter2_1..3``
    (the tick finger i enters Phase 2) and ``enter3`` (the tick all fingers enter Phase 3), for resetting the PIDs
    on phase entry, and ``failed`` (0.0, or the finger 1.0, 2.0 or 3.0 that reached P_approach without contact:
    the object is beyond its reach). All outputs have feedthrough from the inputs (they act on the detection sample
    itself).

    Transitions at tick k, with the state (phase_i, latched_i, E_stop,i, at_i, failed) before the tick
    -------------------------------------------------------------------------------------------------
    ::

        reset:                      phase_i = 1, latched_i = false, E_stop,i = E_i, at_i = 0, failed = 0,
                                    no pulses (contact ignored)
        in Phase 3, or failed:      nothing changes until a reset
        phase_i = 1 and contact_i:  phase_i = 2, latched_i = true, E_stop,i = E_i, enter2_i = true
        phase_i = 1, no contact:    E_stop,i = E_i (follows E until detection);
                                    at_i = at_i + 1 if E_i >= P_approach - reach_tol, else 0;
                                    at_i >= n_reach (counting this sample): failed = i (the lowest such i)
        failed (this tick):         every finger still in Phase 1 enters Phase 2 where it is (enter2_i = true):
                                    the controllers hold, the self-locking screws keep the posture; no Phase 3
        all latched_i, not yet 3:   phase_i = 3 for every i, enter3 = true

    n_reach = max(1, round(reach_hold / dt)) samples. The last finger to touch goes 1 -> 2 -> 3 in one sample
    (enter2_i and enter3 both true, phase 3 out). Contacts are latched: a detector that drops its contact later
    changes nothing. With the default P_approach = inf nothing ever fails (the paper's logic).

    State slots: ``phase1..3`` (1.0, 2.0, 3.0), ``latched1..3`` (0.0 or 1.0), ``E_stop1..3`` (mm), ``in3`` (1.0
    once every finger is in Phase 3), ``at1..3`` (samples at P_approach without contact) and ``failed``, before the
    tick.

    Parameters
    ----------
    P_approach : float
        mm, the end of the fingers' approach (the fingertip controllers' P_approach); inf: never fail.
    reach_tol : float
        mm: a finger at E >= P_approach - reach_tol has reached the end of its approach.
    reach_hold : float
        s a finger stays there without contact before the attempt fails (a contact met at the very end is detected
        within it: post-lock detections take up to 60 samples).

    """

    inputs = {**{f"contact{i}": Port(dtype=bool, doc=f"finger {i} contact detected") for i in (1, 2, 3)},
              **{f"E{i}": Port(unit="mm", doc=f"finger {i} lead-screw encoder") for i in (1, 2, 3)},
              "reset": Port(dtype=bool, default=False, doc="return every finger to Phase 1")}
    outputs = {**{f"phase{i}": Port(doc=f"finger {i} phase (1, 2, 3)") for i in (1, 2, 3)},
               **{f"latched{i}": Port(dtype=bool, doc=f"finger {i} contact latched") for i in (1, 2, 3)},
               **{f"E_stop{i}": Port(unit="mm", doc=f"finger {i} E at detection") for i in (1, 2, 3)},
               **{f"enter2_{i}": Port(dtype=bool, doc=f"finger {i} enters Phase 2 (one tick)") for i in (1, 2, 3)},
               "enter3": Port(dtype=bool, doc="all fingers enter Phase 3 (one tick)"),
               "failed": Port(doc="0, or the finger (1, 2, 3) that reached P_approach without contact")}
    state_names = ("phase1", "phase2", "phase3", "latched1", "latched2", "latched3", "E_stop1", "E_stop2",
                   "E_stop3", "in3", "at1", "at2", "at3", "failed")
    output_kernel = staticmethod(phase_logic_output)
    update_kernel = staticmethod(phase_logic_update)

    def __init__(self, *, P_approach: float = math.inf, reach_tol: float = 0.3, reach_hold: float = 0.1):
        self.P_approach = check_positive(self, "P_approach", P_approach, allow_inf=True)
        self.reach_tol = check_nonnegative(self, "reach_tol", reach_tol)
        self.reach_hold = check_nonnegative(self, "reach_hold", reach_hold)
        self._n_reach = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        self._n_reach = max(1, samples(self, "reach_hold", self.reach_hold, T))

    def params(self) -> PhaseLogicParams:
        if self._n_reach is None:
            raise _need_configure(self)
        return PhaseLogicParams(reach=float(self.P_approach - self.reach_tol), n_reach=float(self._n_reach))

    def init(self, n, rng=None) -> np.ndarray:
        """Every finger in Phase 1, nothing latched, E_stop = 0, nothing failed."""
        x = np.zeros((n, len(self.state_names)))
        x[:, PL_PH1:PL_PH3 + 1] = 1.0
        return x


# ====================================================================== phase selection
PhaseSelectParams = namedtuple("PhaseSelectParams", "n_inputs")


def phase_select_output(t, x, p, phase, *u):
    """u{j} with j = round(phase) clamped to 1..n_inputs (u1 for a NaN phase)."""
    if phase != phase:      # NaN: the first input (the engine's guard reports non-finite signals anyway)
        return u[0]
    n = p.n_inputs
    h = phase + 0.5
    if phase < 0.5:
        return u[0]
    if h >= n:              # (min(int(h), n) without int() of a huge or infinite phase)
        return u[n - 1]
    return u[int(h) - 1]


class PhaseSelect(Block):
    """Selects one of its inputs by a phase number (a multi-way switch, as Simulink's Multiport Switch).

    ``y_k = u{j}_k`` with j = round(phase_k) clamped to 1..n_inputs (u1 for a NaN phase). Inputs: ``phase`` then
    ``u1 .. un``. No state.

    Parameters
    ----------
    n_inputs : int
        Number of data inputs u1 .. un (>= 1; 3 for the grasp's phases).
    """

    outputs = {"y": Port()}
    state_names = ()
    output_kernel = staticmethod(phase_select_output)

    def __init__(self, n_inputs: int = 3):
        self.n_inputs = check_int(self, "n_inputs", n_inputs, minimum=1, maximum=MAX_INPUTS, unit="inputs")
        names = tuple(f"u{i + 1}" for i in range(self.n_inputs))
        self.inputs = {"phase": Port(doc="phase number (1 .. n_inputs)"), **{nm: Port() for nm in names}}
        self.outputs = {"y": Port(feedthrough=("phase",) + names)}

    def params(self) -> PhaseSelectParams:
        return PhaseSelectParams(n_inputs=int(self.n_inputs))


# ====================================================================== on-delay timer
OD_COUNT, OD_ON = 0, 1

OnDelayParams = namedtuple("OnDelayParams", "threshold need latch")


def on_delay_output(t, x, p, u):
    if x[OD_ON] != 0.0:
        return True
    return u >= p.threshold and x[OD_COUNT] + 1.0 >= p.need


def on_delay_update(t, x, p, u):
    if x[OD_ON] != 0.0:
        return
    need = p.need
    c = x[OD_COUNT] + 1.0 if u >= p.threshold else 0.0
    if c > need:
        c = need
    x[OD_COUNT] = c
    if p.latch and c >= need:
        x[OD_ON] = 1.0


class OnDelay(Block):
    """On-delay timer: true once its input has stayed at or above a threshold for a given time (a PLC's TON).

    With T the sample time and c_k = (u_k >= threshold): n_k = n_{k-1} + 1 if c_k else 0 (n_{-1} = 0), the
    samples of the current streak, and ``y_k = (n_k - 1)*T >= delay - T/2``: y turns on at the sample ``delay``
    s after the first sample of the streak (delay rounded to samples), so delay 0 passes c_k through. With
    ``latch: true`` y stays true once on. The grasp uses it to remove the object's support a set time after
    Phase 3 begins. State slots: ``count`` (n, the streak in samples, held at the samples needed) and ``on``
    (1.0 once latched on).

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
    state_names = ("count", "on")
    output_kernel = staticmethod(on_delay_output)
    update_kernel = staticmethod(on_delay_update)

    def __init__(self, *, delay: float = 1.0, threshold: float = 0.5, latch: bool = True):
        self.delay = check_nonnegative(self, "delay", delay)
        self.threshold = check_finite(self, "threshold", threshold)
        self.latch = _check_bool(self, "latch", latch)
        self._need = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        # samples of the streak (counting the current one) needed: (n - 1)*T >= delay - T/2
        self._need = samples(self, "delay", self.delay, T) + 1

    def params(self) -> OnDelayParams:
        if self._need is None:
            raise _need_configure(self)
        return OnDelayParams(threshold=float(self.threshold), need=float(self._need), latch=bool(self.latch))


# ====================================================================== the squeeze schedule of Phase 3
SQ_N, SQ_C, SQ_ON, SQ_R = 0, 1, 2, 3

SqueezeParams = namedtuple("SqueezeParams", "grip tol n_hold n_timeout dr")


def squeeze_output(t, x, p, phase, A1, ref1, A3, ref3, F2):
    if phase >= 2.5:
        r = x[SQ_R]
        if r == 1.0:
            return F2, x[SQ_ON] != 0.0
        grip = p.grip
        g = grip if grip < F2 else F2
        return g + r * (F2 - g), x[SQ_ON] != 0.0
    grip = p.grip
    return (grip if grip < F2 else F2), False


def squeeze_update(t, x, p, phase, A1, ref1, A3, ref3, F2):
    if phase < 2.5:
        x[SQ_N] = 0.0
        x[SQ_C] = 0.0
        x[SQ_ON] = 0.0
        x[SQ_R] = 0.0
        return
    if x[SQ_R] == 1.0:              # the ramp is done: nothing the outputs read changes any more
        return
    e1, e3 = abs(A1 - ref1), abs(A3 - ref3)
    n = x[SQ_N] + 1.0
    c = x[SQ_C] + 1.0 if (e1 if e1 > e3 else e3) <= p.tol else 0.0
    x[SQ_N] = n
    x[SQ_C] = c
    if x[SQ_ON] != 0.0 or c >= p.n_hold or n >= p.n_timeout:
        x[SQ_ON] = 1.0
        r = x[SQ_R] + p.dr
        x[SQ_R] = 1.0 if r > 1.0 else r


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
    over from the Phase 3 entry (the paper's step). State slots: ``n``, ``c`` (the counts, in samples), ``on``
    (0.0 or 1.0) and ``r`` (the ramp fraction).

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
    state_names = ("n", "c", "on", "r")
    output_kernel = staticmethod(squeeze_output)
    update_kernel = staticmethod(squeeze_update)

    def __init__(self, *, grip: float = 0.5, tol: float = 2.0, hold: float = 0.05, timeout: float = 1.0,
                 ramp: float = 0.5):
        self.grip = check_nonnegative(self, "grip", grip, allow_inf=True)
        self.tol = check_positive(self, "tol", tol)
        self.hold = check_nonnegative(self, "hold", hold)
        self.timeout = check_nonnegative(self, "timeout", timeout)
        self.ramp = check_nonnegative(self, "ramp", ramp)
        self._p = None

    def configure(self, dt: float) -> None:
        T = check_positive(self, "sample time", dt)
        self._p = SqueezeParams(grip=float(self.grip), tol=float(self.tol),
                                n_hold=float(max(1, samples(self, "hold", self.hold, T))),
                                n_timeout=float(max(1, samples(self, "timeout", self.timeout, T))),
                                dr=1.0 if self.ramp == 0.0 else T / self.ramp)

    def params(self) -> SqueezeParams:
        if self._p is None:
            raise _need_configure(self)
        return self._p
