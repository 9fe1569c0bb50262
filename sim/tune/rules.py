"""The tuning rules in ideal form (kp, Ti, Td), the method names and the errors of :mod:`sim.tune`.

Each rule is a published formula (the package docstring and docs/tuning.md section 4 give them with their
sources); ``_parallel`` turns an ideal-form result into the parallel gains (kp, Ki = kp/Ti, Kd = kp Td).
"""

from __future__ import annotations

import math

from ..errors import UserError

METHODS = ("margin", "zn-step", "zn-ultimate", "cohen-coon", "simc", "amigo", "imc", "relay")
#: the rules built on an ultimate point (flagged when the sampling makes that point)
ULTIMATE_RULES = ("zn-ultimate", "relay")
#: a relay cycle shorter than this many samples is the sampling's and the sensor's, not the plant's
RELAY_MIN_SAMPLES = 10


def relay_cycle_too_short(Tu: float, Ts: float) -> bool:
    """Whether a relay cycle of period ``Tu`` lasts fewer than :data:`RELAY_MIN_SAMPLES` samples of ``Ts``.

    A sampled relay's period is a whole number of samples, measured as a mean of differences of sample times;
    a cycle of exactly 10 samples can read a rounding error short of 10 Ts and is not short (a relative
    tolerance of 1e-9)."""
    return Tu / Ts < RELAY_MIN_SAMPLES * (1.0 - 1e-9)


#: the step rules whose gains grow as 1/L (flagged when the model has next to no dead time of its own)
DELAY_RULES = ("zn-step", "cohen-coon", "amigo", "imc")
#: the rules built on the first-order-plus-dead-time (or integrating) description of a step response (skipped,
#: with the reason, when that description cannot represent the plant: a resonance)
STEP_RULES = ("zn-step", "cohen-coon", "simc", "amigo", "imc")


KINDS = ("P", "PI", "PD", "PID")



class Infeasible(UserError):
    """A design target cannot be met (exit code 1: the request was well formed, the answer is no)."""

    exit_code = 1


class NoRule(Exception):
    """A method has no rule for this controller kind or model structure."""


# ---------------------------------------------------------------------- the rules (ideal form: kp, Ti, Td)
def _ideal(kind, kp, Ti=math.inf, Td=0.0):
    if kind == "P":
        return kp, math.inf, 0.0
    if kind == "PI":
        return kp, Ti, 0.0
    if kind == "PD":
        return kp, math.inf, Td
    return kp, Ti, Td


def rule_zn_step(kind: str, K: float, T: float, L: float):
    """Ziegler-Nichols reaction-curve rule; ``T = inf`` with K = Kv for an integrating plant (a = Kv L)."""
    a = K * L / T if math.isfinite(T) else K * L
    if kind == "P":
        return _ideal(kind, 1.0 / a)
    if kind == "PI":
        return _ideal(kind, 0.9 / a, 3.0 * L)
    if kind == "PID":
        return _ideal(kind, 1.2 / a, 2.0 * L, 0.5 * L)
    raise NoRule("Ziegler-Nichols (step) gives no PD rule")


def rule_zn_ultimate(kind: str, Ku: float, Tu: float):
    if kind == "P":
        return _ideal(kind, 0.5 * Ku)
    if kind == "PI":
        return _ideal(kind, 0.45 * Ku, Tu / 1.2)
    if kind == "PID":
        return _ideal(kind, 0.6 * Ku, Tu / 2.0, Tu / 8.0)
    raise NoRule("Ziegler-Nichols (ultimate cycle) gives no PD rule")


def rule_cohen_coon(kind: str, K: float, T: float, L: float):
    if not math.isfinite(T):
        raise NoRule("Cohen-Coon is defined for self-regulating (first-order plus dead time) plants only")
    r = L / T
    if kind == "P":
        return _ideal(kind, (1 / r) * (1 + r / 3) / K)
    if kind == "PI":
        return _ideal(kind, (1 / r) * (0.9 + r / 12) / K, L * (30 + 3 * r) / (9 + 20 * r))
    if kind == "PD":
        return _ideal(kind, (1 / r) * (1.25 + r / 6) / K, Td=L * (6 - 2 * r) / (22 + 3 * r))
    return _ideal(kind, (1 / r) * (4 / 3 + r / 4) / K, L * (32 + 6 * r) / (13 + 8 * r), 4 * L / (11 + 2 * r))


def rule_simc(kind: str, K: float, T1: float, L: float, T2: float = 0.0, tau_c: float | None = None):
    """Skogestad's SIMC. T1 = inf means integrating (K is then Kv). PID uses the series form, returned ideal."""
    if kind in ("P", "PD"):
        raise NoRule(f"SIMC gives no {kind} rule")
    integrating = not math.isfinite(T1)
    if kind == "PI" and T2 > 0:
        L = L + T2 / 2.0                 # the half rule: half the neglected lag goes to the delay
        if not integrating:
            T1 = T1 + T2 / 2.0
        T2 = 0.0
    tc = L if tau_c is None else tau_c
    if integrating:
        kc, ti = 1.0 / (K * (tc + L)), 4.0 * (tc + L)
    else:
        kc, ti = T1 / (K * (tc + L)), min(T1, 4.0 * (tc + L))
    if kind == "PI" or T2 <= 0:
        return _ideal(kind, kc, ti) if kind == "PI" else _ideal(kind, kc, ti, 0.0)
    td = T2
    # series (kc, ti, td) -> ideal: kp = kc (1 + td/ti), Ti = ti + td, Td = ti td/(ti + td)
    return _ideal(kind, kc * (1 + td / ti), ti + td, ti * td / (ti + td))


def rule_amigo(kind: str, K: float, T: float, L: float):
    if kind in ("P", "PD"):
        raise NoRule(f"AMIGO gives no {kind} rule")
    if not math.isfinite(T):                      # integrating, K = Kv
        if kind == "PI":
            return _ideal(kind, 0.35 / (K * L), 13.4 * L)
        return _ideal(kind, 0.45 / (K * L), 8.0 * L, 0.5 * L)
    if kind == "PI":
        kp = 0.15 / K + (0.35 - L * T / (L + T) ** 2) * T / (K * L)
        return _ideal(kind, kp, 0.35 * L + 13 * L * T * T / (T * T + 12 * L * T + 7 * L * L))
    return _ideal(kind, (0.2 + 0.45 * T / L) / K, L * (0.4 * L + 0.8 * T) / (L + 0.1 * T), 0.5 * L * T / (0.3 * L + T))


def rule_imc(kind: str, K: float, T: float, L: float, lam: float | None = None):
    if kind in ("P", "PD"):
        raise NoRule(f"IMC gives no {kind} rule")
    if not math.isfinite(T):
        if kind != "PI":
            raise NoRule("IMC for integrating plants is given here for PI only")
        lam = max(1.7 * L, 1e-12) if lam is None else lam
        return _ideal(kind, (2 * lam + L) / (K * (lam + L) ** 2), 2 * lam + L)
    if lam is None:
        lam = max((1.7 if kind == "PI" else 0.8) * L, T / 5.0)
    if kind == "PI":
        return _ideal(kind, (2 * T + L) / (2 * lam * K), T + L / 2)
    return _ideal(kind, (2 * T + L) / (2 * (lam + L) * K), T + L / 2, T * L / (2 * T + L))


def rule_tyreus_luyben(kind: str, Ku: float, Tu: float):
    if kind == "PI":
        return _ideal(kind, Ku / 3.2, 2.2 * Tu)
    if kind == "PID":
        return _ideal(kind, Ku / 2.2, 2.2 * Tu, Tu / 6.3)
    raise NoRule(f"the relay (Tyreus-Luyben) rule gives no {kind} controller")


def _parallel(kp, Ti, Td):
    return kp, (0.0 if not math.isfinite(Ti) else kp / Ti), kp * Td



def simc_tau_c(K: float, T1: float, L: float, u_max: float | None, step_size: float = 1.0) -> float:
    """SIMC's closed-loop time constant: tau_c = L (tight control), raised so that the controller's first move on
    a reference step of ``step_size``, Kc step_size (series Kc), stays within the actuator limit ``u_max``.

    Skogestad (2003) picks tau_c = theta for tight control and, where theta is near zero, leaves tau_c to the
    other limits of the loop, the input's range first; with Kc = T1/(K (tau_c + theta)) (Kc = 1/(Kv (tau_c +
    theta)) integrating) the bound Kc step <= u_max gives tau_c >= T1 step/(|K| u_max) - theta. Without an
    actuator limit tau_c = theta, as published.
    """
    if u_max is None or not math.isfinite(u_max) or u_max <= 0:
        return L
    lag = T1 if math.isfinite(T1) else 1.0
    return max(L, lag * abs(step_size) / (abs(K) * u_max) - L)

