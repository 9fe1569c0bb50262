"""Finger kinematics in numpy (the nominal form of docs/model.md), for code outside the plant's kernels.

The plant evaluates the same equations inside its generated kernels (``physics.KINEMATICS``); this module keeps
the public ``finger_kinematics`` used by other blocks and by ``nominal``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FINGER_BASES", "finger_kinematics", "finger_reach", "headings"]

#: rotation-axis positions B_1, B_2, B_3 in the palm plane (mm)
FINGER_BASES = ((-45.0, 90.0), (0.0, -90.0), (45.0, 90.0))


def finger_kinematics(s, s_lock, L1, L2, k1, k2, w):
    """Finger kinematics: returns (r, z, dr/ds, dz/ds, q1, q12, smax, dsmin/ds, dq1/ds, dq12/ds).

    ``s`` screw position and ``s_lock`` lock position (mm), ``L1, L2`` link lengths (mm), ``k1, k2`` joint gains
    (rad/mm), ``w`` width of the smooth minimum (mm). q1 = k1 smin(s, s_L), q12 = q1 + k2 (s - smin) with
    smin = s_L - w log(1 + exp((s_L - s)/w)); r = L1 sin q1 + L2 sin q12 along the heading, z = L1 cos q1 +
    L2 cos q12 the depth below the palm. ``smax`` is the smooth max(0, s - s_L). Works on numpy arrays
    (broadcasting); angles in rad.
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


def finger_reach(s, s_lock, L1, L2, k1, k2, w):
    """The reach r = L1 sin q1 + L2 sin q12 alone (the first result of ``finger_kinematics``, the same operations
    in the same order, so the same bits), for code that needs only the fingertip's position in the palm plane:
    one log-add-exp and two sines per value instead of the full set of derivatives."""
    t = (s_lock - s) * (1.0 / w)
    smin = s_lock - w * np.logaddexp(0.0, t)
    q1 = k1 * smin
    return L1 * np.sin(q1) + L2 * np.sin(q1 + k2 * (s - smin))


def headings(finger: int, phi):
    """Heading h_i (unit vector of finger i's bending plane in the palm plane) and dh_i/dphi, phi in rad.

    Finger 1: h = (sin phi1, -cos phi1); finger 2: h = (0, 1), fixed; finger 3: h = (-sin phi3, -cos phi3)."""
    sp, cp = np.sin(phi), np.cos(phi)
    if finger == 1:
        return np.stack([sp, -cp], axis=-1), np.stack([cp, sp], axis=-1)
    if finger == 2:
        z = np.zeros_like(np.asarray(phi, dtype=float))
        return np.stack([z, z + 1.0], axis=-1), np.stack([z, z], axis=-1)
    return np.stack([-sp, -cp], axis=-1), np.stack([-cp, sp], axis=-1)
