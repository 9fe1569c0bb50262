"""An independent reference model of the hand plant for the tests and the accuracy study (bench/plant_accuracy.py).

Written from the equations of docs/model.md, not from blocks/hand: the finger kinematics re-derived with finite
differences, gravity from the links' potential energy, and scipy's solve_ivp on the continuous-time equations of
a few scenarios (contact, squeeze, lift, push), each chosen so the reference stays on a smooth branch (screws
sliding forward or held by the self-lock, joints self-locked, friction sticking or absent).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp

from blocks.hand import HandPlant
from sim.block import MemberStreams

G = 9.81
DEG = math.pi / 180
K1, K2, W = 35 / 45 * DEG, 50 / 15 * DEG, 0.1
GF = 0.01 * (2 * math.pi * 4 / 1e-3) / 2            # N/V (G_F = k_t G/R, docs/model.md "Actuator")
BEMF = 1e-4 * (2 * math.pi * 4 / 1e-3) ** 2 / 2 / 1000    # N/(mm/s)
MEQ = 2e-6 * (2 * math.pi * 4 / 1e-3) ** 2 * 1e-3    # N s^2/mm
MU, FC0 = 1.1, 5.0
L12 = ((70.0, 50.0), (71.0, 49.0), (69.0, 51.0))


# -------------------------------- independent kinematics (docs/model.md "Geometry and kinematics")
def smin(a, b, w=W):
    return b - w * np.log1p(np.exp((b - a) / w))


def angles(s, sl):
    q1 = K1 * smin(s, sl)
    return q1, q1 + K2 * (s - smin(s, sl))


def tip_rz(s, sl, finger=0):
    L1, L2 = L12[finger]
    q1, q12 = angles(s, sl)
    return L1 * np.sin(q1) + L2 * np.sin(q12), L1 * np.cos(q1) + L2 * np.cos(q12)


def potential(s, sl, finger=0):
    """Gravitational potential energy of the two links (N mm), palm down: PE = -g sum m_j z_cj."""
    L1 = L12[finger][0]
    q1, q12 = angles(s, sl)
    zc1 = 35.0 * np.cos(q1)
    zc2 = L1 * np.cos(q1) + 25.0 * np.cos(q12)
    return -G * (0.08 * zc1 + 0.05 * zc2)


def dds(f, s, *a, e=1e-5):
    return (f(s + e, *a) - f(s - e, *a)) / (2 * e)


def fgrav(s, sl, finger=0):
    return dds(potential, s, sl, finger)


def drds(s, sl, finger=0):
    return dds(lambda q, *a: tip_rz(q, *a)[0], s, sl, finger)


# ---------------------------------------------------------------------- driving the block directly
IN = ("u1", "u2", "u3", "ur1", "ur3", "Fx", "Fy", "touch1", "touch2", "touch3", "lift")


class Members:
    """The state of some members of one plant, as the engine keeps it: one state row per member (``rows``, (n,
    nx)) and each member's per-tick draws (from ``HandPlant.draw_generators``, continued from call to call)."""

    def __init__(self, plant, rng):
        self.plant = plant
        self.rows = np.asarray(plant.init(rng.n, rng), dtype=float)
        self.draws = plant.draw_generators(rng)

    @property
    def n(self) -> int:
        return self.rows.shape[0]

    def get(self, group, name):
        """One slot's values, (n,) (``group`` names the state group, for the reader)."""
        return self.rows[:, self.plant.slot(name)].copy()

    def set(self, group, name, value):
        self.rows[:, self.plant.slot(name)] = value

    def refresh(self):
        """The kinematic map and contact forces recomputed after ``set``."""
        for k in range(self.n):
            row = self.rows[k].tolist()
            self.plant.refresh(row)
            self.rows[k] = row


def make(n=1, seed=0, dt=1e-3, **kw):
    p = HandPlant(**kw)
    p.name = "hand"
    p.configure(dt)
    return p, Members(p, MemberStreams(seed, "hand", range(n)))


def member(p, seed, k):
    """Member ``k`` of ``p`` (a configured plant) alone."""
    return Members(p, MemberStreams(seed, "hand", [k]))


def simulate(p, x, ticks, dt=1e-3, inputs=lambda k, t: {}, outs=("s1", "v1"), backend="interpreted"):
    """Run ``ticks`` steps of every member of ``x`` (one after another, as the engine does; ``inputs(k, t)`` may
    give per-member arrays); returns ({port: array (ticks,) for one member, (ticks, n) for several; vector ports
    with a trailing axis}, x), the outputs *before* each update. ``backend='compiled'`` runs the kernels compiled."""
    names = list(p.outputs)
    idx = [names.index(o) for o in outs]
    kp = p.params()
    fo, fu = p.output_kernel, p.update_kernel
    if backend == "compiled":
        from sim.jit import jit_kernel
        fo, fu = jit_kernel(fo), jit_kernel(fu)
    rec = {o: [[] for _ in range(x.n)] for o in outs}
    U = []
    for k in range(ticks):
        u = {name: 0.0 for name in IN}
        u.update(inputs(k, k * dt))
        U.append(u)
    for m in range(x.n):
        W = x.draws[m].standard_normal((ticks, p.draws_per_tick))
        row = x.rows[m].copy() if backend == "compiled" else x.rows[m].tolist()
        if backend != "compiled":
            W = W.tolist()
        for k in range(ticks):
            t = k * dt
            args = [float(np.asarray(U[k][name]).reshape(-1)[m if np.ndim(U[k][name]) else 0]) for name in IN]
            y = fo(t, row, kp, W[k], *args)
            for o, i in zip(outs, idx):
                rec[o][m].append(np.array(y[i], dtype=float))
            fu(t, row, kp, W[k], *args)
        x.rows[m] = row
    out = {}
    for o in outs:
        a = np.array(rec[o])                        # (n, ticks, ...)
        out[o] = a[0] if x.n == 1 else np.moveaxis(a, 0, 1)
    return out, x


QUIET = dict(deterministic=True, object=None)


def per_finger(x, group, name):
    """A per-finger slot of the state as an (n, 3) array (``x.get`` reads one slot)."""
    return np.column_stack([x.get(group, f"{name}_{i}") for i in range(3)])


# ---------------------------------------------------------------------- the accuracy scenarios
R_O, R_T, M_O = 30.0, 8.0, 0.3            # object radius, tip radius (mm), mass (kg)
KC, CC, KT, CT = 5.0, 0.02, 2.0, 0.01      # contact defaults (N/mm, N s/mm)
LOCKS = (44.6, 45.4, 45.0)
PHI = 20.0 * DEG


def tip_xy(finger, s):
    """Fingertip centre (x, y) in the palm plane at screw position s (nominal lock, phi = 20 deg), and h."""
    r = float(tip_rz(s, LOCKS[finger], finger)[0])
    if finger == 1:
        return np.array([0.0, -90.0 + r]), np.array([0.0, 1.0])
    b = np.array([-45.0, 90.0]) if finger == 0 else np.array([45.0, 90.0])
    h = np.array([math.sin(PHI), -math.cos(PHI)]) if finger == 0 else np.array([-math.sin(PHI), -math.cos(PHI)])
    return b + r * h, h


def solve_s(finger, depth):
    """Screw position at which fingertip ``finger`` presses ``depth`` mm into the object at the origin."""
    lo, hi = 20.0, 58.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if R_O + R_T - np.linalg.norm(tip_xy(finger, mid)[0]) < depth:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def balanced_squeeze(depth13=0.5, k=KC):
    """Screw positions of a balanced three-finger squeeze on the object at the origin, and the normal forces:
    fingers 1 and 3 press ``depth13`` mm, finger 2 so that the three normal forces add up to zero in the plane."""
    s1 = solve_s(0, depth13)
    X1, _ = tip_xy(0, s1)
    n1 = -X1 / np.linalg.norm(X1)                   # direction of finger 1's push on the object
    f1 = k * depth13
    f2 = -2.0 * f1 * n1[1]                          # finger 2 pushes along +y: balance the y components
    return [s1, solve_s(1, f2 / k), s1], np.array([f1, f2, f1])


def _normal_forces(s, v, xo, vo):
    """Frictionless contact of the three fingertips (phi fixed): forces on the object (3, 2) and tip loads (3,)."""
    F, load = np.zeros((3, 2)), np.zeros(3)
    for i in range(3):
        X, h = tip_xy(i, s[i])
        J = float(drds(s[i], LOCKS[i], i))
        d = xo - X
        dist = np.linalg.norm(d)
        delta = R_O + R_T - dist
        if delta > 0:
            n = d / dist
            fn = max(0.0, KC * delta + CC * -(n @ (vo - J * v[i] * h)))
            F[i] = fn * n
            load[i] = F[i] @ h
    return F, load


def _plant(substeps, s0, obj, ticks, inputs, outs, **kw):
    p, x = make(**{**QUIET, "object": obj, "substeps": substeps, "rotation_self_lock": True, **kw}, s0=s0)
    out, _ = simulate(p, x, ticks + 1, inputs=inputs, outs=outs)
    return out


def scenario_approach(substeps, T=0.6):
    """One screw from rest at 43 mm under 2 V, across the lock ramp (free finger)."""
    ticks = int(round(T / 1e-3))
    out = _plant(substeps, [43.0, 0.0, 0.0], None, ticks, lambda k, t: {"u1": 2.0}, ("s1",))
    return {"s (mm)": np.max(np.abs(out["s1"] - _ref_approach(T)[0]))}


@lru_cache(maxsize=None)
def _ref_approach(T):
    ticks = int(round(T / 1e-3))
    t = np.arange(ticks + 1) * 1e-3

    def f(t, y):
        Fg = fgrav(y[0], LOCKS[0], 0)
        return [y[1], (GF * 2.0 - BEMF * y[1] - Fg - (MU * abs(Fg) + FC0)) / MEQ]
    return solve_ivp(f, (0, T), [43.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t).y


def scenario_squeeze(substeps, T=0.3):
    """Three fingers closing at 0.6 V on a free, frictionless object from first touch (screws + object)."""
    ticks = int(round(T / 1e-3))
    s0 = [solve_s(i, 0.0) for i in range(3)]
    obj = {"radius": R_O, "spread": 0.0, "height": 1e6, "floor": 1e6}
    u = lambda k, t: {"u1": 0.6, "u2": 0.6, "u3": 0.6}  # noqa: E731
    out = _plant(substeps, s0, obj, ticks, u, ("s1", "s2", "s3", "fn1", "fn2", "obj"), support=None,
                 contact={"mu": 0.0})
    ref = _ref_squeeze(T)
    return {"s (mm)": max(np.max(np.abs(out[f"s{i + 1}"] - ref[i])) for i in range(3)),
            "object (mm)": np.max(np.abs(out["obj"][:, :2] - ref[6:8].T))}


@lru_cache(maxsize=None)
def _ref_squeeze(T):
    ticks = int(round(T / 1e-3))
    s0 = [solve_s(i, 0.0) for i in range(3)]
    m = M_O * 1e-3

    def f(t, y):
        s, v, xo, vo = y[0:3], y[3:6], y[6:8], y[8:10]
        F, load = _normal_forces(s, v, xo, vo)
        acc = [(GF * 0.6 - BEMF * v[i] - (fgrav(s[i], LOCKS[i], i) + float(drds(s[i], LOCKS[i], i)) * load[i])
                - (MU * abs(fgrav(s[i], LOCKS[i], i) + float(drds(s[i], LOCKS[i], i)) * load[i]) + FC0)) / MEQ
               for i in range(3)]
        return [*v, *acc, *vo, *(F.sum(axis=0) / m)]
    t = np.arange(ticks + 1) * 1e-3
    ref = solve_ivp(f, (0, T), [*s0, 0, 0, 0, 0, 0, 0, 0], method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t)
    assert ref.success and ref.y[3:6, 5:].min() > 0                # the screws keep sliding forward
    return ref.y


def scenario_lift(substeps, T=0.3):
    """The balanced squeeze with the support gone at t = 0: the weight settles on the sticking bristles."""
    ticks = int(round(T / 1e-3))
    s0, _ = balanced_squeeze(0.5)
    obj = {"radius": R_O, "spread": 0.0}
    out = _plant(substeps, s0, obj, ticks, lambda k, t: {}, ("obj",), support=None, contact={"mu": 10.0})
    return {"object z (mm)": np.max(np.abs(out["obj"][:, 2] - _ref_lift(T)[0]))}


@lru_cache(maxsize=None)
def _ref_lift(T):
    ticks = int(round(T / 1e-3))
    m = M_O * 1e-3

    def f(t, y):                              # z down; three bristles k_t xi + c_t vz hold it up
        z, vz, xi = y
        return [vz, (M_O * G - 3 * (KT * xi + CT * vz)) / m, vz]
    t = np.arange(ticks + 1) * 1e-3
    return solve_ivp(f, (0, T), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t).y


def scenario_push(substeps, T=0.3):
    """The balanced squeeze, frictionless, pushed by 1 N along x: the object moves against the contact springs."""
    ticks = int(round(T / 1e-3))
    s0, _ = balanced_squeeze(0.5)
    obj = {"radius": R_O, "spread": 0.0, "height": 1e6, "floor": 1e6}
    out = _plant(substeps, s0, obj, ticks, lambda k, t: {"Fx": 1.0}, ("obj", "s1", "s2", "s3"), support=None,
                 contact={"mu": 0.0})
    assert all(np.all(out[f"s{i + 1}"] == out[f"s{i + 1}"][0]) for i in range(3))   # the screws hold
    return {"object (mm)": np.max(np.abs(out["obj"][:, :2] - _ref_push(T)[0:2].T))}


@lru_cache(maxsize=None)
def _ref_push(T):
    ticks = int(round(T / 1e-3))
    s0, _ = balanced_squeeze(0.5)
    m = M_O * 1e-3

    def f(t, y):
        F, _ = _normal_forces(s0, np.zeros(3), y[0:2], y[2:4])
        return [y[2], y[3], (1.0 + F[:, 0].sum()) / m, F[:, 1].sum() / m]
    t = np.arange(ticks + 1) * 1e-3
    return solve_ivp(f, (0, T), [0.0, 0.0, 0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t).y


SCENARIOS = {"approach": scenario_approach, "squeeze": scenario_squeeze, "lift": scenario_lift,
             "push": scenario_push}
