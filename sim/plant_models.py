"""The hand plant's nominal linear models, one per control loop (docs/tuning.md derives them).

    from sim.plant_models import hand_loop_model
    P = hand_loop_model("position")                  # E_i / u_i, mm/V, continuous python-control TransferFunction
    P = hand_loop_model("force", s=41.3)             # F_tip / u_i in contact at screw position s, N/V
    P = hand_loop_model("angle")                     # A_m / ur_m, deg/V
    P = hand_loop_model("position", block=hand)      # with a HandPlant instance's own parameters

They are the small-signal models of the lumped plant with its nonlinearities taken at a nominal point, in the
units of the sensors the PIDs read. With m = m_eq / 1000 (N s^2/mm), G_F (N/V), B_emf (N per mm/s):

- position (screw moving freely): E/u = G_F / (s (m s + B_emf)). The Coulomb and self-locking friction only
  subtract a constant force while the screw moves in one direction; at rest they stop it for |u| below the
  breakaway (F_c0 + mu_sl |F_load|)/G_F, so the model holds while the screw moves.
- force (fingertip pressing on an object of contact stiffness k_c, screw moving forward): the tip force is
  F = k_c rho s with rho = dr/ds the fingertip's lever at the screw position s; the screw sees the load
  rho F plus the self-locking friction mu_sl rho F against forward motion, so
  F/u = k_c rho G_F / (m s^2 + B_emf s + (1 + mu_sl) k_c rho^2). (Retracting, the friction changes sign and the
  stiffness term becomes (1 - mu_sl) k_c rho^2 < 0: the screw has to be driven back; the loop is not linear
  across a reversal.) rho from the nominal kinematics: before the lock r = (L1 + L2) sin(k1 s), after it
  r = L1 sin(k1 s_L) + L2 sin(k1 s_L + k2 (s - s_L)).
- angle (rotation joint, backdrivable, no contact torque): phi/u_r = k_r / (s (J_r s + b_r)) rad/V, times
  180/pi for the angle sensor in degrees.
"""

from __future__ import annotations

import math

__all__ = ["hand_loop_model", "hand_parameters", "lever"]

LOOPS = ("position", "force", "angle")


def hand_parameters(block=None) -> dict:
    """The numbers the nominal models use, from a HandPlant instance (default: one with default parameters)."""
    if block is None:
        from .registry import lookup
        block = lookup("HandPlant")()
    p = block.config                       # the block's validated parameters (HandParams)
    deg = math.pi / 180.0
    rot = p.rotation
    return {
        "G_F": p.G_F, "B_emf": p.B_emf, "m": p.m_eq * 1e-3, "mu_sl": p.mu_sl, "k_c": p.contact.k,
        "L1": [ll[0] for ll in p.link_lengths], "L2": [ll[1] for ll in p.link_lengths],
        "k1": p.kappa1 * deg, "k2": p.kappa2 * deg, "lock": list(p.lock_mean),
        "J_r": rot.J, "b_r": rot.b, "k_r": rot.k,     # SI: kg m^2, N m s/rad, N m/V (their ratios are unit-free)
    }


def lever(s: float, finger: int = 1, params: dict | None = None) -> float:
    """rho = dr/ds (mm of fingertip travel per mm of screw) at screw position s, nominal lock position."""
    p = params or hand_parameters()
    i = finger - 1
    L1, L2, k1, k2, sL = p["L1"][i], p["L2"][i], p["k1"], p["k2"], p["lock"][i]
    if s <= sL:
        return (L1 + L2) * k1 * math.cos(k1 * s)
    return L2 * k2 * math.cos(k1 * sL + k2 * (s - sL))


def hand_loop_model(loop: str, s: float = 41.3, finger: int = 1, block=None):
    """The nominal continuous model of one loop: 'position' (mm/V), 'force' (N/V) or 'angle' (deg/V)."""
    import control
    from .errors import UserError
    if loop not in LOOPS:
        raise UserError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    p = hand_parameters(block)
    if loop == "position":
        return control.tf([p["G_F"]], [p["m"], p["B_emf"], 0.0])
    if loop == "force":
        rho = lever(s, finger, p)
        return control.tf([p["k_c"] * rho * p["G_F"]], [p["m"], p["B_emf"], (1 + p["mu_sl"]) * p["k_c"] * rho ** 2])
    gain = p["k_r"] * 180.0 / math.pi
    return control.tf([gain], [p["J_r"], p["b_r"], 0.0])
