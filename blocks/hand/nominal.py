"""The plant's nominal model, for controllers and estimators that need one (not the plant's random draws).

    from blocks.hand import nominal
    nominal.fingertip(1, E=41.3)            # (x, y, z) mm of fingertip 1 at screw position 41.3 mm, phi = 20 deg
    nominal.contact_gain(E=30.0)            # K_c: load-cell N per N of fingertip force, nominal lock at 45.0 mm

The numbers are HandPlant's parameter defaults (``HandParams``): link lengths, joint gains, the smooth-minimum and
lock-ramp widths, and the load shares k_pre / k_post. ``finger=None`` uses the nominal finger (L1 = 70, L2 = 50 mm,
k_pre = 1.0, k_post = 0.70, lock at 45.0 mm); ``finger=1..3`` that finger's defaults with its mean lock position.
See docs/model.md for the equations.
"""

from __future__ import annotations

import math

import numpy as np

from .kinematics import FINGER_BASES, finger_kinematics, headings
from .params import HandParams

__all__ = ["NOMINAL_LOCK", "fingertip", "contact_gain", "finger_geometry"]

DEG = math.pi / 180.0
#: the nominal lock position, mm
NOMINAL_LOCK = 45.0
_P = HandParams()


def finger_geometry(finger=None) -> dict:
    """Nominal constants of one finger: L1, L2 (mm), k1, k2 (rad/mm), w (mm), w_L (mm), k_pre, k_post, lock (mm)."""
    if finger is None:
        L1, L2, kpre, kpost, lock = 70.0, 50.0, 1.0, 0.70, NOMINAL_LOCK
    else:
        if finger not in (1, 2, 3):
            raise ValueError(f"finger must be 1, 2, 3 or None, got {finger!r}")
        i = finger - 1
        (L1, L2), kpre, kpost, lock = _P.link_lengths[i], _P.k_pre[i], _P.k_post[i], _P.lock_mean[i]
    return {"L1": L1, "L2": L2, "k1": _P.kappa1 * DEG, "k2": _P.kappa2 * DEG, "w": _P.smin_width,
            "w_L": _P.lock_width, "k_pre": kpre, "k_post": kpost, "lock": lock}


def fingertip(finger: int, E, phi=20.0, lock=None):
    """Fingertip centre (x, y, z) in mm (z: depth below the palm) of finger 1, 2 or 3 at screw position ``E`` (mm)
    and rotation angle ``phi`` (deg; fingers 1 and 3). Arrays broadcast; the last axis of the result is (x, y, z)."""
    g = finger_geometry(finger)
    sl = g["lock"] if lock is None else lock
    r, z, *_ = finger_kinematics(np.asarray(E, dtype=float), sl, g["L1"], g["L2"], g["k1"], g["k2"], g["w"])
    h, _ = headings(finger, np.asarray(phi, dtype=float) * DEG)
    b = np.asarray(FINGER_BASES[finger - 1])
    xy = b + r[..., None] * h
    return np.concatenate([xy, np.asarray(z)[..., None] * np.ones_like(xy[..., :1])], axis=-1)


def contact_gain(E, lock=None, finger=None):
    """K_c(E) = (dr/ds) [k_pre (1 - lam) + k_post lam], lam = (1 + tanh((E - lock)/w_L))/2: the load-cell reading
    per N of fingertip force opposing the motion (about 1.6 before the lock, 1.67 just after it, falling to 0.4 by
    58 mm)."""
    g = finger_geometry(finger)
    sl = g["lock"] if lock is None else lock
    E = np.asarray(E, dtype=float)
    _, _, drds, *_ = finger_kinematics(E, sl, g["L1"], g["L2"], g["k1"], g["k2"], g["w"])
    lam = 0.5 + 0.5 * np.tanh((E - sl) / g["w_L"])
    return drds * (g["k_pre"] * (1.0 - lam) + g["k_post"] * lam)
