"""PID tuning for the PID block's exact discretization, analysed with python-control.

    from sim.tune import tune
    results = tune(diagram, "pid", methods=["margin", "simc"], kind="PI")
    results[0].kp, results[0].ki, results[0].kd, results[0].pm_deg, results[0].ms

The loop is the PID block's own: C(z) is the block's linear model (:func:`sim.linearize.pid_state_space`, for its
form, integrator and filter methods and N), P(z) the plant the block drives (linearized, or identified from an
experiment: :mod:`sim.identify`), L(z) = C(z) P(z) with negative feedback. The gains returned plug into the block
unchanged (in its own ``form``).

Methods (``kind`` P, PI, PD or PID; a method without a rule for that kind is skipped with a note):

- ``margin``: the loop's phase margin is placed at the target (default 60 deg) at the crossover wc, as MATLAB's
  pidtune does: L(e^{j wc Ts}) = e^{j(PM - 180 deg)}, solved exactly for the block's discrete C(z) (its gains
  enter C linearly); a PID also keeps Ti = 4 Td. Without a given wc the fastest wc on a grid is chosen whose design
  is stable, has a single gain crossover, Ms <= ``ms_max`` and keeps the control effort of the linear loop's
  response to a reference step of ``step_size`` (default 1, in the measurement's unit) within the actuator
  limit ``u_max`` (default: the PID's own output limit, else that of a Saturation block it drives directly;
  no limit, no constraint). A P controller places the phase margin only (wc follows from it).
- ``zn-step`` (Ziegler-Nichols 1942, reaction curve): a = K L / T; P kp = 1/a; PI kp = 0.9/a, Ti = 3L;
  PID kp = 1.2/a, Ti = 2L, Td = L/2.
- ``zn-ultimate`` (Ziegler-Nichols 1942, ultimate cycle): P kp = 0.5 Ku; PI kp = 0.45 Ku, Ti = Tu/1.2;
  PID kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8.
- ``cohen-coon`` (Cohen and Coon 1953), r = L/T: P kp K = (1/r)(1 + r/3); PI kp K = (1/r)(0.9 + r/12),
  Ti = L (30 + 3r)/(9 + 20r); PD kp K = (1/r)(1.25 + r/6), Td = L (6 - 2r)/(22 + 3r); PID kp K = (1/r)(4/3 + r/4),
  Ti = L (32 + 6r)/(13 + 8r), Td = 4L/(11 + 2r).
- ``simc`` (Skogestad 2003), tau_c = L, raised where needed so that the first move Kc * ``step_size`` stays
  within the actuator limit (:func:`simc_tau_c`; a plant with almost no delay otherwise gets absurd gains):
  FOPDT PI kp = T/(K (tau_c + L)), Ti = min(T, 4 (tau_c + L));
  SOPDT PID (series) kp = T1/(K (tau_c + L)), Ti = min(T1, 4 (tau_c + L)), Td = T2; integrating
  Kv e^{-Ls}/s: kp = 1/(Kv (tau_c + L)), Ti = 4 (tau_c + L) (with a lag T as Td for PID, or half of it added to
  L for PI).
- ``amigo`` (Astrom and Hagglund 2004): PI kp = 0.15/K + (0.35 - L T/(L + T)^2) T/(K L),
  Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2); PID kp = (0.2 + 0.45 T/L)/K, Ti = L (0.4 L + 0.8 T)/(L + 0.1 T),
  Td = 0.5 L T/(0.3 L + T); integrating plants (the limits T -> inf): PI kp = 0.35/(Kv L), Ti = 13.4 L;
  PID kp = 0.45/(Kv L), Ti = 8 L, Td = 0.5 L.
- ``imc`` (Rivera, Morari and Skogestad 1986, first-order Pade of the delay), closed-loop time constant lambda:
  PI kp K = (2T + L)/(2 lambda), Ti = T + L/2; PID kp K = (2T + L)/(2 (lambda + L)), Ti = T + L/2,
  Td = T L/(2T + L); integrating (Chien and Fruehauf 1990) PI kp = (2 lambda + L)/(Kv (lambda + L)^2),
  Ti = 2 lambda + L. Default lambda = max(1.7 L, T/5) for PI, max(0.8 L, T/5) for PID (their smallest
  recommended lambda/L, and at most five times faster than the open loop).
- ``relay`` (Tyreus and Luyben 1992, on the ultimate point of a relay test on the nonlinear diagram):
  PI kp = Ku/3.2, Ti = 2.2 Tu; PID kp = Ku/2.2, Ti = 2.2 Tu, Td = Tu/6.3.

The step-response rules use a first-order-plus-dead-time (or integrating) description of the plant: the fitted
model itself, or, for a linearized plant, a fit of its own step response. Their dead time L gets half a sample
added for the zero-order hold of the discrete loop (Skogestad's advice for sampled control): a sampled step
response shows the continuous one exactly, so the fit cannot see that delay of the loop.
Ideal-form results (kp, Ti, Td) become the parallel gains Ki = kp/Ti, Kd = kp Td (series SIMC first goes to
ideal form), then the block's form.

Analysis of each design (python-control, ``stability_margins(..., method='frd')`` on the discrete loop): gain
margin (dB) and its frequency, phase margin (deg) at the crossover wc, Ms = max |1/(1 + L)|, the delay margin
PM/wc (s), the closed-loop bandwidth (the first frequency where |T| falls 3 dB below |T(1)|), closed-loop
stability from the poles, and the step metrics of the linear closed loop r -> y (with the block's setpoint
weights b, c): 10-90 % rise time (first samples at or above each level), 2 % settling time, overshoot (% of
the step). The same step is then run on the nonlinear diagram with the gains (its own reference and limits).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import UserError

__all__ = ["METHODS", "KINDS", "TuneResult", "Infeasible", "LoopForm", "tune", "design_margin", "analyze",
           "step_metrics", "rule_zn_step", "rule_zn_ultimate", "rule_cohen_coon", "rule_simc", "rule_amigo",
           "rule_imc", "rule_tyreus_luyben", "simc_tau_c", "with_gains", "plant_model"]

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


def sampling_made_dead_time(lm, Ts: float) -> str | None:
    """Why the delay-based step rules are outside their validity on this model, or None.

    Their gains grow as 1/L. The delay they see is the model's own (with a second lag folded in by the half rule)
    plus the zero-order hold's half sample. When the model's own part is under half a sample, the sampling
    makes up most of that L and sets the gains (the force loop: an integrator with a 0.1 ms lag and no dead
    time gives AMIGO kp = 0.35/(Kv L) = 92 V/N at Kv = 6.4 N/(V s)). SIMC is not flagged: its tau_c keeps the first move within the
    actuator limit (docs/tuning.md section 4).
    """
    if lm.fopdt is None:
        return None
    _, _, L_own = _fopdt_view(lm.fopdt)
    if L_own >= 0.5 * Ts:
        return None
    return (f"the model has next to no dead time of its own ({L_own:.3g} s, under half a sample): the delay these "
            f"rules see is the zero-order hold's half sample, which then sets their gains (they grow as 1/L), "
            f"outside their validity")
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


# ---------------------------------------------------------------------- the PID block's discretization
@dataclass
class LoopForm:
    """What fixes C(z) besides the gains: the PID block's sample time, N, methods, form and weights."""

    Ts: float
    N: float | None
    integrator: str = "forward_euler"
    filter_method: str = "forward_euler"
    form: str = "parallel"
    b: float = 1.0
    c: float = 1.0
    lower: float = -math.inf
    upper: float = math.inf

    @classmethod
    def of(cls, block, Ts: float) -> "LoopForm":
        return cls(Ts, block.N, block.integrator, block.filter_method, block.form, block.b, block.c,
                   block.lower, block.upper)

    def matrices(self, kp, Ki, Kd, inputs="e"):
        from .linearize import pid_state_space
        return pid_state_space(kp, Ki, Kd, self.N, self.Ts, self.integrator, self.filter_method, self.b, self.c,
                               inputs)

    def controller(self, kp, Ki, Kd):
        import control
        return control.ss(*self.matrices(kp, Ki, Kd), self.Ts)

    def basis(self, z):
        """C(z) = kp + Ki FI(z) + Kd GD(z): returns (FI, GD) at the complex points z."""
        Ts = self.Ts
        FI = {"forward_euler": Ts / (z - 1), "backward_euler": Ts * z / (z - 1),
              "trapezoidal": Ts / 2 * (z + 1) / (z - 1)}[self.integrator]
        if self.N is None:
            GD = (z - 1) / (Ts * z)
        else:
            FD = {"forward_euler": Ts / (z - 1), "backward_euler": Ts * z / (z - 1),
                  "trapezoidal": Ts / 2 * (z + 1) / (z - 1)}[self.filter_method]
            GD = self.N / (1 + self.N * FD)
        return FI, GD

    def block_gains(self, kp, Ki, Kd) -> tuple[float, float, float]:
        """Parallel gains -> the block's (kp, ki, kd) for its form."""
        if self.form == "ideal":
            if kp == 0:
                raise UserError("the PID block's ideal form cannot hold a design with kp = 0")
            return kp, Ki / kp, Kd / kp
        return kp, Ki, Kd


def _parallel(kp, Ti, Td):
    return kp, (0.0 if not math.isfinite(Ti) else kp / Ti), kp * Td


# ---------------------------------------------------------------------- analysis
def step_metrics(t, y, y0: float, target: float) -> dict:
    """10-90 % rise time (first samples at or above each level), 2 % settling time, overshoot in % of the step.

    Times are measured from t[0]. A level never reached, or a response that never stays in the band, gives None.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    step = target - y0
    if step == 0 or not np.all(np.isfinite(y)):
        return {"rise_time": None, "settling_time": None, "overshoot": None}
    g = (y - y0) / step
    i10 = np.flatnonzero(g >= 0.1)
    i90 = np.flatnonzero(g >= 0.9)
    rise = float(t[i90[0]] - t[i10[0]]) if i10.size and i90.size else None
    out = np.flatnonzero(np.abs(g - 1.0) > 0.02)
    if not out.size:
        settle = 0.0
    elif out[-1] + 1 < t.size:
        settle = float(t[out[-1] + 1] - t[0])
    else:
        settle = None
    overshoot = max(0.0, float(np.max(g) - 1.0) * 100.0)
    return {"rise_time": rise, "settling_time": settle, "overshoot": overshoot}


def _freq_grid(Ts: float, n: int = 3000) -> np.ndarray:
    return np.logspace(-4, math.log10(math.pi / Ts), n)[:-1]


#: largest phase step of a delay's factor e^{-j w Ts d} between neighbouring analysis frequencies, rad
DELAY_PHASE_STEP = 0.05


def _analysis_grid(Ts: float, d: int = 0) -> np.ndarray:
    """The frequencies (rad/s) of the margins, Ms and the bandwidth: 3000 log-spaced ones up to Nyquist, plus, for a
    loop with a dead time of d samples, a linear grid fine enough that the delay turns the phase by at most
    :data:`DELAY_PHASE_STEP` between neighbours (its response circles the origin d/2 times up to Nyquist)."""
    w = _freq_grid(Ts)
    if d > 0:
        step = DELAY_PHASE_STEP / (d * Ts)
        w = np.union1d(w, np.arange(step, math.pi / Ts, step))
    return w


def _delay_of(P) -> int:
    from .linearize import Delayed
    return P.d if isinstance(P, Delayed) else 0


def closed_loop(P, form: LoopForm, kp, Ki, Kd):
    """The discrete closed loop r -> (y, u) with the block's setpoint weights; state [plant, controller]."""
    import control
    from .linearize import Delayed
    if isinstance(P, Delayed):
        P = P.realization()          # the delay inside the loop: its shift states are closed-loop states
    Ac, Bc, Cc, Dc = form.matrices(kp, Ki, Kd, inputs="ry")
    Ap, Bp, Cp, Dp = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    dr, dy = Dc[0, 0], Dc[0, 1]
    dp = Dp[0, 0]
    den = 1.0 - dp * dy
    if den == 0:
        raise UserError("the loop has an algebraic loop (plant and controller both have feedthrough)")
    # y = (Cp xp + dp (Cc xc + dr r)) / den ; u = Cc xc + dr r + dy y
    Ky_x = np.hstack([Cp, dp * Cc]) / den
    Ky_r = dp * dr / den
    Ku_x = np.hstack([np.zeros_like(Cp), Cc]) + dy * Ky_x
    Ku_r = dr + dy * Ky_r
    nx_p = Ap.shape[0]
    A = np.block([[Ap, np.zeros((nx_p, Ac.shape[0]))], [np.zeros((Ac.shape[0], nx_p)), Ac]])
    A = A + np.vstack([Bp @ Ku_x, Bc[:, 1:2] @ Ky_x])
    B = np.vstack([Bp * Ku_r, Bc[:, 0:1] + Bc[:, 1:2] * Ky_r])
    C = np.vstack([Ky_x, Ku_x])
    D = np.array([[Ky_r], [Ku_r]])
    return control.ss(A, B, C, D, form.Ts)


def simulate(sys, u) -> np.ndarray:
    """Outputs (n_outputs, n) of the discrete single-input StateSpace ``sys`` from rest under the input ``u``.

    The same numbers as python-control's ``forced_response`` (x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k), but
    for an input that is piecewise constant (steps: what the tuner simulates) without a Python step per sample:
    over a run where u = v the augmented state z = [x; 1] obeys z_{k+1} = M z_k with M = [[A, B v], [0, 1]]. The
    first m = 256 states of a run are stepped one by one; every later block of m is the block before it times
    M^m (by repeated squaring), one matrix product per block. A loop with a long dead time has a state per
    sample of delay (157 on the grasp's angle loop), which this costs only as matrix products. An input with
    many changes falls back to ``forced_response``.
    """
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    u = np.asarray(u, float).ravel()
    n, nx = u.size, A.shape[0]
    change = np.flatnonzero(np.diff(u)) + 1
    if change.size > 50 or nx == 0:
        import control
        with np.errstate(all="ignore"):
            return np.atleast_2d(np.asarray(control.forced_response(sys, T=np.arange(n) * sys.dt, U=u).outputs))
    X = np.empty((n, nx))
    x = np.zeros(nx)
    bounds = np.concatenate([[0], change, [n]])
    with np.errstate(all="ignore"):
        for s, e in zip(bounds[:-1], bounds[1:]):
            M = np.zeros((nx + 1, nx + 1))
            M[:nx, :nx] = A
            M[:nx, nx] = B[:, 0] * u[s]
            M[nx, nx] = 1.0
            m = int(min(e - s, 256))
            Z = np.empty((m, nx + 1))                      # z_s ... z_{s+m-1}
            Z[0, :nx], Z[0, nx] = x, 1.0
            for i in range(1, m):
                Z[i] = M @ Z[i - 1]
            Mm_T = np.linalg.matrix_power(M, m).T if e - s > m else None
            for k in range(s, e, m):
                j = min(m, e - k)
                X[k:k + j] = Z[:j, :nx]
                if k + m < e:
                    Z = Z @ Mm_T                           # the next block: z_{k+m+i} = M^m z_{k+i}
            x = (M @ Z[j - 1])[:nx]                        # the state at e
        return C @ X.T + D[:, :1] * u


@dataclass
class Analysis:
    gm_db: float
    w_gm: float
    pm_deg: float
    wc: float
    ms: float
    w_ms: float
    delay_margin: float
    bandwidth: float
    stable: bool
    poles: np.ndarray
    crossings: int
    step: dict
    t: np.ndarray = None
    y: np.ndarray = None
    u: np.ndarray = None


def analyze(P, form: LoopForm, kp, Ki, Kd, horizon: float, with_step: bool = True) -> Analysis:
    import control
    from .linearize import freqresp
    C = form.controller(kp, Ki, Kd)
    d = _delay_of(P)
    w = _analysis_grid(form.Ts, d)
    if d:
        # R(z) z^-d: the loop's frequency response with the exact delay factor; python-control's margins of it
        L = P.series(C)
        Lw = freqresp(L, w)
        with np.errstate(all="ignore"):
            gm, pm, sm, wpc, wgc, wms = control.stability_margins(control.frd(Lw, w), method="frd")
    else:
        L = C * P
        with np.errstate(all="ignore"):
            gm, pm, sm, wpc, wgc, wms = control.stability_margins(L, method="frd")
        Lw = freqresp(L, w)
    mag = np.abs(Lw)
    crossings = int(np.count_nonzero(np.diff(mag > 1.0)))
    S = 1.0 / (1.0 + Lw)
    ms = float(np.max(np.abs(S)))
    w_ms = float(w[int(np.argmax(np.abs(S)))])
    T = Lw * S
    cl = closed_loop(P, form, kp, Ki, Kd)
    poles = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
    stable = bool(np.all(np.abs(poles) < 1.0 - 1e-12))
    Tabs = np.abs(T)
    ref = Tabs[0]
    below = np.flatnonzero(Tabs < ref / math.sqrt(2.0))
    bandwidth = float(w[below[0]]) if below.size else math.nan
    pm = float(pm)
    wgc = float(wgc)
    dm = math.radians(pm) / wgc if (math.isfinite(pm) and wgc > 0 and pm > 0) else math.nan
    gm = float(gm)
    gm_db = 20 * math.log10(gm) if gm > 0 and math.isfinite(gm) else (math.inf if not math.isfinite(gm) else
                                                                        -math.inf)
    an = Analysis(gm_db, float(wpc), pm, wgc, max(ms, 1.0 / sm if sm > 0 else math.inf), w_ms, dm, bandwidth,
                  stable, poles, crossings, {})
    if with_step:
        n = max(int(round(horizon / form.Ts)), 10)
        t = np.arange(n) * form.Ts
        if stable:
            y, u = simulate(cl, np.ones(n))
            dc = float(np.ravel(control.dcgain(cl))[0])
            an.step = step_metrics(t, y, 0.0, dc)
        else:
            y = u = np.full(n, np.nan)
            an.step = {"rise_time": None, "settling_time": None, "overshoot": None}
        an.t, an.y, an.u = t, y, u
    return an


# ---------------------------------------------------------------------- margin design
def _solve_gains(kind, form: LoopForm, Pz, z, pm_rad):
    """Gains (kp, Ki, Kd) with L(z) = e^{j(pm - pi)} at the points z (arrays), NaN where none is positive."""
    c = np.exp(1j * (pm_rad - math.pi)) / Pz
    FI, GD = form.basis(z)
    n = np.size(z)
    kp = np.full(n, np.nan)
    Ki = np.zeros(n)
    Kd = np.zeros(n)
    with np.errstate(all="ignore"):
        if kind == "PI":
            Ki = c.imag / FI.imag
            kp = c.real - Ki * FI.real
            ok = (kp > 0) & (Ki > 0)
        elif kind == "PD":
            Kd = c.imag / GD.imag
            kp = c.real - Kd * GD.real
            ok = (kp > 0) & (Kd > 0)
        elif kind == "PID":
            # Kd = (Im c - Ki Im FI)/Im GD, kp = Re c - Ki Re FI - Kd Re GD, and Ti = 4 Td: 4 Ki Kd = kp^2
            d0, d1 = c.imag / GD.imag, -FI.imag / GD.imag
            a0 = c.real - d0 * GD.real
            a1 = -FI.real - d1 * GD.real
            # (a0 + a1 Ki)^2 = 4 Ki (d0 + d1 Ki)
            qa, qb, qc = a1 * a1 - 4 * d1, 2 * a0 * a1 - 4 * d0, a0 * a0
            disc = qb * qb - 4 * qa * qc
            best = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
            for sgn in (1.0, -1.0):
                ki = (-qb + sgn * np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * qa)
                kd = d0 + d1 * ki
                k_p = a0 + a1 * ki
                good = (ki > 0) & (kd > 0) & (k_p > 0)
                take = good & ~np.isfinite(best[0])
                best[0][take], best[1][take], best[2][take] = k_p[take], ki[take], kd[take]
            kp, Ki, Kd = best
            ok = np.isfinite(kp)
        else:
            raise ValueError(kind)
    kp = np.where(ok, kp, np.nan)
    return kp, np.where(ok, Ki, np.nan), np.where(ok, Kd, np.nan)


def _screen(P, form: LoopForm, kp, Ki, Kd, w, Pw):
    """Fast checks on the frequency grid: (Ms, number of gain crossings)."""
    FI, GD = form.basis(np.exp(1j * w * form.Ts))
    Lw = (kp + Ki * FI + Kd * GD) * Pw
    ms = float(np.max(np.abs(1.0 / (1.0 + Lw))))
    crossings = int(np.count_nonzero(np.diff(np.abs(Lw) > 1.0)))
    return ms, crossings


def _stable(P, form, kp, Ki, Kd) -> bool:
    cl = closed_loop(P, form, kp, Ki, Kd)
    return bool(np.all(np.abs(np.linalg.eigvals(np.asarray(cl.A))) < 1.0 - 1e-12)) if cl.nstates else True


def _candidates(kind, P, form, pm_deg, wcs, ms_max, w, Pw):
    """Feasible (wc, kp, Ki, Kd, ms) at the target PM for each crossover in ``wcs``."""
    from .linearize import freqresp
    z = np.exp(1j * wcs * form.Ts)
    Pz = freqresp(P, wcs)
    out = []
    if kind == "P":
        return out
    kp, Ki, Kd = _solve_gains(kind, form, Pz, z, math.radians(pm_deg))
    for i in range(wcs.size):
        if not np.isfinite(kp[i]):
            continue
        ms, cross = _screen(P, form, kp[i], Ki[i], Kd[i], w, Pw)
        if cross != 1 or ms > ms_max:
            continue
        if not _stable(P, form, kp[i], Ki[i], Kd[i]):
            continue
        out.append((float(wcs[i]), float(kp[i]), float(Ki[i]), float(Kd[i]), ms))
    return out


def _p_design(P, form, pm_deg, ms_max, w, Pw):
    """P control: kp = 1/|P| at the frequency where arg P = PM - 180 deg (the first such frequency)."""
    from .linearize import freqresp
    ph = np.unwrap(np.angle(Pw))
    target = math.radians(pm_deg) - math.pi
    # allow for whole turns at low frequency (an integrator starts at -90 deg)
    k = np.flatnonzero((ph[:-1] > target) & (ph[1:] <= target))
    out = []
    for i in k[:1]:
        f = (target - ph[i]) / (ph[i + 1] - ph[i])
        wc = float(w[i] * (w[i + 1] / w[i]) ** f)
        kp = 1.0 / abs(freqresp(P, [wc])[0])
        ms, cross = _screen(P, form, kp, 0.0, 0.0, w, Pw)
        if cross == 1 and ms <= ms_max and _stable(P, form, kp, 0.0, 0.0):
            out.append((wc, kp, 0.0, 0.0, ms))
    return out


def design_margin(P, form: LoopForm, kind: str = "PI", pm_deg: float = 60.0, wc: float | None = None,
                  ms_max: float = 2.0, u_max: float | None = None, step_size: float = 1.0,
                  horizon: float = 10.0):
    """(kp, Ki, Kd, wc, note) placing the phase margin ``pm_deg`` at crossover ``wc`` (None: automatic)."""
    from .linearize import freqresp
    if not 0 < pm_deg < 180:
        raise UserError(f"--pm must lie between 0 and 180 deg, got {pm_deg:g}")
    w = _analysis_grid(form.Ts, _delay_of(P))
    Pw = freqresp(P, w)
    if kind == "P":
        if wc is not None:
            raise UserError("a P controller cannot place both the crossover and the phase margin; omit --wc")
        cands = _p_design(P, form, pm_deg, ms_max, w, Pw)
    else:
        if wc is not None:
            if not (math.isfinite(wc) and 0 < wc < math.pi / form.Ts):
                raise UserError(f"--wc must lie between 0 and the Nyquist frequency {math.pi / form.Ts:.4g} rad/s, "
                                f"got {wc:g}")
            wcs = np.array([float(wc)])
        else:
            wcs = np.logspace(-3, math.log10(0.5 * math.pi / form.Ts), 240)
        cands = _candidates(kind, P, form, pm_deg, wcs, ms_max, w, Pw)
    if u_max is not None:
        cands = _within_effort(P, form, cands, u_max, step_size, horizon)
    if not cands:
        best = _best_pm(kind, P, form, pm_deg, wc, ms_max, w, Pw, u_max, step_size, horizon)
        where = f" at wc = {wc:g} rad/s" if wc is not None else ""
        limits = f" with Ms <= {ms_max:g}" + (f" and |u| <= {u_max:g}" if u_max is not None else "")
        if best is None:
            raise Infeasible(f"cannot meet PM {pm_deg:g} deg{where}{limits} with a {kind} controller; no phase "
                             f"margin is reachable (try another --type or relax --ms)")
        raise Infeasible(f"cannot meet PM {pm_deg:g} deg{where}{limits} with a {kind} controller; best is "
                         f"{best:.0f} deg")
    wc_, kp, Ki, Kd, ms = max(cands, key=lambda c: c[0])      # the fastest feasible crossover
    return kp, Ki, Kd, wc_


def _effort(P, form, cand, step_size, horizon):
    """Peak |u| of the linear loop's response to a reference step, after the derivative kick has decayed.

    The kick (Kd N on the first sample, decaying with the filter's time constant 1/N) lasts a few samples and
    saturating it costs nothing, so the first 5/N s (2 samples without a filter) are not counted; the
    proportional step kp b r is.
    """
    cl = closed_loop(P, form, cand[1], cand[2], cand[3])
    n = max(int(round(horizon / form.Ts)), 10)
    u_resp = simulate(cl, np.full(n, step_size))[1]
    skip = 0
    if cand[3] != 0:
        skip = 2 if form.N is None else max(2, int(math.ceil(5.0 / (form.N * form.Ts))))
    return max(abs(cand[1] * form.b * step_size), float(np.max(np.abs(u_resp[skip:]))))


def _within_effort(P, form, cands, u_max, step_size, horizon):
    """[the fastest candidate whose control effort fits], found by bisection (the effort grows with wc)."""
    cands = sorted(cands, key=lambda c: c[0])
    ok = lambda c: _effort(P, form, c, step_size, min(horizon, 50.0 / c[0])) <= u_max  # noqa: E731
    lo, hi = -1, len(cands)          # cands[lo] fits (or none), cands[hi] does not (or none)
    if cands and ok(cands[-1]):
        lo = len(cands) - 1
    else:
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ok(cands[mid]):
                lo = mid
            else:
                hi = mid
    return [cands[lo]] if lo >= 0 else []


def _best_pm(kind, P, form, pm_deg, wc, ms_max, w, Pw, u_max=None, step_size=1.0, horizon=10.0):
    """The reachable phase margin nearest to ``pm_deg`` (1 deg steps, every constraint kept), or None."""
    wcs = np.array([wc]) if wc is not None else np.logspace(-3, math.log10(0.5 * math.pi / form.Ts), 60)
    for pm in sorted(range(1, 180), key=lambda p: (abs(p - pm_deg), p)):
        if pm == pm_deg:
            continue
        c = _p_design(P, form, pm, ms_max, w, Pw) if kind == "P" else \
            _candidates(kind, P, form, pm, wcs, ms_max, w, Pw)
        if c and u_max is not None:
            c = _within_effort(P, form, c, u_max, step_size, horizon)
        if c:
            return pm
    return None


# ---------------------------------------------------------------------- results
@dataclass
class TuneResult:
    pid: str
    method: str
    type: str
    kp: float                  # the block's own gains (its form)
    ki: float
    kd: float
    N: float | None
    Kp: float                  # parallel gains
    Ki: float
    Kd: float
    analysis: Analysis
    nonlinear: dict = field(default_factory=dict)   # {"t", "y", "r", "step"}
    note: str = ""
    valid: bool = True         # False: the rule is applied outside its validity (``note`` says why)

    def as_json(self) -> dict:
        a = self.analysis
        return {"pid": self.pid, "method": self.method, "type": self.type, "kp": _num(self.kp),
                "ki": _num(self.ki), "kd": _num(self.kd), "N": _num(self.N),
                "pm_deg": _num(a.pm_deg), "gm_db": _num(a.gm_db), "wc_rad_s": _num(a.wc), "ms": _num(a.ms),
                "step": {k: _num(v) for k, v in a.step.items()},
                "delay_margin_s": _num(a.delay_margin), "bandwidth_rad_s": _num(a.bandwidth),
                "stable": a.stable,
                "nonlinear_step": {k: _num(v) for k, v in self.nonlinear.get("step", {}).items()},
                "valid": self.valid, "note": self.note}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def actuator_limit(diagram, pid_path: str) -> float | None:
    """The loop's actuator limit: the PID's own output limit, else that of a Saturation it drives directly."""
    from .linearize import find_block
    pid = find_block(diagram, pid_path)
    lim = min(abs(pid.lower), abs(pid.upper))
    if math.isfinite(lim):
        return lim
    flat = diagram.flatten()
    for dst, src in flat.drivers.items():
        if src == f"{pid_path}.u":
            blk = flat.blocks[dst.rpartition(".")[0]]
            if type(blk).type_name() == "Saturation":
                lim = min(abs(blk.lower), abs(blk.upper))
                if math.isfinite(lim):
                    return lim
    return None


def with_gains(diagram, pid_path: str, kp: float, ki: float, kd: float):
    """A copy of ``diagram`` whose PID block at ``pid_path`` has these gains (in the block's form)."""
    from .identify import replace_block
    from .linearize import find_block
    pid = copy.copy(find_block(diagram, pid_path))
    pid.kp, pid.ki, pid.kd = float(kp), float(ki), float(kd)
    pid._k = None
    pid.Ts = None
    return replace_block(diagram, pid_path, pid)


def nonlinear_step(diagram, pid_path: str, kp, ki, kd) -> dict:
    """Run the diagram with these gains; the PID's measurement against its reference, with step metrics."""
    from .engine import run
    from .errors import SimulationError
    flat = diagram.flatten()
    ysrc = flat.drivers[f"{pid_path}.y"]
    rsrc = flat.drivers.get(f"{pid_path}.r")
    reset = flat.drivers.get(f"{pid_path}.reset")
    log = [ysrc] + ([rsrc] if rsrc else []) + ([reset] if reset else [])
    try:
        res = run(with_gains(diagram, pid_path, kp, ki, kd), log=log)
    except SimulationError as e:
        res = e.result
    t, y = res.t, np.asarray(res[ysrc], float)
    r = np.asarray(res[rsrc], float) if rsrc else np.zeros_like(y)
    # a PID that restarts on a pulse (a phase's entry) takes over there: the step is measured from its first
    # restart; otherwise from the first change of the reference
    pulses = np.flatnonzero(np.asarray(res[reset], float) != 0) if reset else np.zeros(0, int)
    moves = np.flatnonzero(r != r[0])
    k0 = int(pulses[0]) if pulses.size else (int(moves[0]) if moves.size else 0)
    step = step_metrics(t[k0:], y[k0:], float(y[k0]), float(r[-1]))
    return {"t": t, "y": y, "r": r, "k0": k0, "step": step, "signal": ysrc}


# ---------------------------------------------------------------------- the plant for tuning
@dataclass
class LoopModel:
    """The plant a PID drives, as the tuner sees it."""

    P: object                 # discrete StateSpace, u -> y
    source: str               # linearize | step | relay
    model: object = None      # sim.identify.PlantModel when identified or fitted
    fopdt: object = None      # the step-rule description (PlantModel of kind fopdt/sopdt/integrating)
    ultimate: tuple = None    # (Ku, wu, where)
    relay: object = None      # sim.identify.RelayResult
    op_time: float = None


def plant_model(diagram, pid_path: str, source: str = "linearize", at: float | None = None,
                amplitude: float | None = None) -> LoopModel:
    """The loop's plant for tuning: linearized at ``at`` (None: the end of the run) or identified (a step test of
    ``amplitude`` from the operating point at ``at``, or from rest at a tenth of the run when ``at`` is None)."""
    from . import identify
    from .linearize import find_block, freqresp, operating_point, plant_seen_by
    block = find_block(diagram, pid_path)
    if type(block).type_name() != "PID":
        raise UserError(f"--pid {pid_path}: block is a {type(block).type_name()}, not a PID")
    if source == "linearize":
        op = operating_point(diagram, at)
        P = plant_seen_by(diagram, pid_path, op=op)
        w = _freq_grid(diagram.dt, 400)
        if P.nstates == 0 or not np.any(np.abs(freqresp(P, w)) > 1e-12):
            raise UserError(f"the linearized loop of {pid_path} has zero gain at t = {op.t:g} s (the plant sticks, "
                            f"saturates or quantizes small signals there); identify a model instead: --model step "
                            f"or --model relay")
        lm = LoopModel(P, "linearize", op_time=op.t)
        lm.fopdt = _fit_linear_step(P, diagram.dt, diagram.duration)
        return lm
    if source in ("step", "relay"):
        exp = identify.step_test(diagram, pid_path, amplitude=amplitude, at=at)
        model = identify.fit_step(exp)
        lm = LoopModel(model.sysd, source, model=model, fopdt=model)
        if source == "relay":
            lm.relay = identify.relay_test(diagram, pid_path)
            lm.ultimate = (lm.relay.Ku, lm.relay.wu, "relay test")
        return lm
    raise UserError(f"--model must be linearize, step or relay, got {source!r}")


def _fit_linear_step(P, dt, duration):
    """A step-rule description of a linear model: its own step response fitted like an experiment."""
    import control
    from . import identify
    horizon = duration
    n = max(int(round(horizon / dt)), 50)
    t = np.arange(n) * dt
    t0 = 0.1 * horizon
    u = (t >= t0 - 1e-9).astype(float)
    y = simulate(P, u)[0]
    exp = identify.StepExperiment(t, u, y, t0, 0.0, 1.0, "linear model")
    return identify.fit_step(exp)


def _rule_inputs(m):
    """(K, T, L, T2) for the step rules from a fitted model; T = inf for an integrating one (K = Kv)."""
    p = m.params
    if m.kind == "fopdt":
        return p["K"], p["T"], p["L"], 0.0
    if m.kind == "sopdt":
        return p["K"], p["T1"], p["L"], p["T2"]
    return p["Kv"], math.inf, p["L"], p["T"]


def _fopdt_view(m):
    """(K, T, L) of a single-lag description (the half rule folds a second lag or an integrator's lag)."""
    K, T, L, T2 = _rule_inputs(m)
    if math.isfinite(T):
        return K, T + T2 / 2, L + T2 / 2
    return K, math.inf, L + T2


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


def _ideal_for(method, kind, lm: LoopModel, pm_deg, diagram, pid_path, u_max=None, step_size=1.0):
    K, T, L, T2 = _rule_inputs(lm.fopdt)
    K1, T1, L1 = _fopdt_view(lm.fopdt)
    half = 0.5 * diagram.dt                       # the zero-order hold's delay (docs/tuning.md section 4)
    L, Lpos = L + half, L1 + half
    if method == "zn-step":
        return rule_zn_step(kind, K1, T1, Lpos)
    if method == "cohen-coon":
        return rule_cohen_coon(kind, K1, T1, Lpos)
    if method == "simc":
        if kind == "PI" and T2 > 0:           # the half rule, as rule_simc applies it, before the input bound
            Ts_, Ls_ = (T + T2 / 2 if math.isfinite(T) else T), L + T2 / 2
        else:
            Ts_, Ls_ = T, L
        return rule_simc(kind, K, T, L, T2, tau_c=simc_tau_c(K, Ts_, Ls_, u_max, step_size))
    if method == "amigo":
        return rule_amigo(kind, K1, T1, Lpos)
    if method == "imc":
        return rule_imc(kind, K1, T1, Lpos)
    if method == "zn-ultimate":
        Ku, wu = _ultimate(lm)
        return rule_zn_ultimate(kind, Ku, 2 * math.pi / wu)
    if method == "relay":
        if lm.relay is None:
            from . import identify
            lm.relay = identify.relay_test(diagram, pid_path)
        return rule_tyreus_luyben(kind, lm.relay.Ku, lm.relay.Tu)
    raise UserError(f"unknown method {method!r}")


def _ultimate(lm: LoopModel):
    from .identify import ultimate_point
    if lm.ultimate is None:
        Ku, wu = ultimate_point(lm.P)
        lm.ultimate = (Ku, wu, "model")
    return lm.ultimate[0], lm.ultimate[1]


def tune(diagram, pid_path: str, methods=("margin",), kind: str = "PI", pm_deg: float = 60.0,
         wc: float | None = None, source: str = "linearize", ms_max: float = 2.0, u_max: float | None = None,
         step_size: float = 1.0, at: float | None = None, loop: LoopModel | None = None,
         amplitude: float | None = None,
         run_nonlinear: bool = True) -> tuple[list[TuneResult], LoopModel, list[str]]:
    """Tune PID ``pid_path`` of ``diagram`` by each method; returns (results, the loop model, skipped notes)."""
    from .linearize import find_block
    if kind not in KINDS:
        raise UserError(f"--type must be one of {', '.join(KINDS)}, got {kind!r}")
    for m in methods:
        if m not in METHODS:
            import difflib
            near = difflib.get_close_matches(m, METHODS, n=1)
            raise UserError(f"--method {m!r} is not a method" + (f"; did you mean {near[0]!r}?" if near else
                            f" (methods: {', '.join(METHODS)}, all)"))
    block = find_block(diagram, pid_path)
    if type(block).type_name() != "PID":
        raise UserError(f"--pid {pid_path}: block is a {type(block).type_name()}, not a PID")
    if block.period != 1:
        raise UserError(f"--pid {pid_path}: the PID runs every {block.period} steps; tuning needs it at the "
                        f"base step")
    form = LoopForm.of(block, diagram.dt)
    if kind in ("PD", "PID") and form.N is not None and form.filter_method == "forward_euler" \
            and form.N * form.Ts >= 2:
        raise UserError(f"PID {pid_path}: N*Ts >= 2 makes the forward-Euler derivative filter unstable")
    lm = loop or plant_model(diagram, pid_path, source, at, amplitude)
    if u_max is None:
        u_max = actuator_limit(diagram, pid_path)
    elif u_max <= 0 or not math.isfinite(u_max):
        u_max = None                       # no actuator constraint
    results, skipped = [], []
    invalid_ultimate = invalid_delay = None
    for method in methods:
        try:
            if method == "margin":
                kp, Ki, Kd, _ = design_margin(lm.P, form, kind, pm_deg, wc, ms_max, u_max, step_size,
                                              diagram.duration)
                note = f"PM {pm_deg:g} deg placed at the crossover"
            else:
                kp_i, Ti, Td = _ideal_for(method, kind, lm, pm_deg, diagram, pid_path, u_max, step_size)
                kp, Ki, Kd = _parallel(kp_i, Ti, Td)
                note = ""
        except NoRule as e:
            skipped.append(f"{method}: {e}")
            continue
        except UserError as e:          # Infeasible, or a model this method cannot use (no ultimate point)
            if len(methods) == 1:
                raise
            skipped.append(f"{method}: {e.message}")
            continue
        if not all(math.isfinite(v) for v in (kp, Ki, Kd)):
            skipped.append(f"{method}: the rule gives non-finite gains for this model")
            continue
        bk = form.block_gains(kp, Ki, Kd)
        an = analyze(lm.P, form, kp, Ki, Kd, diagram.duration)
        res = TuneResult(pid_path, method, kind, *bk, form.N, kp, Ki, Kd, an, note=note)
        if method in DELAY_RULES:
            if invalid_delay is None:
                invalid_delay = sampling_made_dead_time(lm, diagram.dt) or ""
            if invalid_delay:
                res.valid, res.note = False, invalid_delay
        if method in ULTIMATE_RULES:
            if invalid_ultimate is None:
                from .identify import sampling_made_ultimate_point
                invalid_ultimate = sampling_made_ultimate_point(lm.P) or ""
            if invalid_ultimate:
                res.valid, res.note = False, invalid_ultimate
            elif method == "relay" and lm.relay is not None and relay_cycle_too_short(lm.relay.Tu, diagram.dt):
                res.valid, res.note = False, (
                    f"the relay's cycle lasts {lm.relay.Tu / diagram.dt:.3g} samples (Tu = {lm.relay.Tu:.4g} s): "
                    f"a cycle that short is set by the sampling and the sensor's resolution, not by the plant, so "
                    f"the relay rule is outside its validity here")
        if run_nonlinear:
            res.nonlinear = nonlinear_step(diagram, pid_path, *bk)
        results.append(res)
    return results, lm, skipped


def current_design(diagram, pid_path: str, lm: LoopModel, kind: str) -> TuneResult:
    """The gains the diagram has now, analysed like a design (method 'current')."""
    from .linearize import find_block, pid_model_parameters
    block = find_block(diagram, pid_path)
    form = LoopForm.of(block, diagram.dt)
    p = pid_model_parameters(block)
    an = analyze(lm.P, form, p["kp"], p["Ki"], p["Kd"], diagram.duration)
    res = TuneResult(pid_path, "current", kind, block.kp, block.ki, block.kd, form.N, p["kp"], p["Ki"], p["Kd"], an,
                     note="the gains in the diagram file")
    res.nonlinear = nonlinear_step(diagram, pid_path, block.kp, block.ki, block.kd)
    return res


def recommend(results: list[TuneResult], ms_max: float = 2.0, overshoot_max: float = 10.0):
    """(result, reason): the fastest nonlinear settling among the stable designs within Ms and overshoot."""
    results = [r for r in results if r.method != "current" and r.valid]
    def nl(r, k):
        return (r.nonlinear.get("step") or r.analysis.step).get(k)
    ok = [r for r in results if r.analysis.stable and r.analysis.ms <= ms_max
          and (nl(r, "overshoot") is not None and nl(r, "overshoot") <= overshoot_max)
          and nl(r, "settling_time") is not None]
    if ok:
        fastest = min(nl(r, "settling_time") for r in ok)
        # designs that settle within 2 % of the fastest are a tie (a saturated approach sets the time for all):
        # then the smaller overshoot, then the smaller Ms
        tied = [r for r in ok if nl(r, "settling_time") <= 1.02 * fastest]
        best = min(tied, key=lambda r: (round(nl(r, "overshoot"), 1), r.analysis.ms))
        why = (f"{best.method}: the fastest settling on the nonlinear diagram ({nl(best, 'settling_time'):.3g} s) "
               f"among the {len(ok)} stable designs with Ms <= {ms_max:g} and overshoot <= {overshoot_max:g} %")
        if len(tied) > 1:
            why += (f"; {len(tied)} of them settle within 2 % of each other, and this one has the smallest "
                    f"overshoot there ({nl(best, 'overshoot'):.3g} %), then Ms ({best.analysis.ms:.3g})")
        return best, why
    stable = [r for r in results if r.analysis.stable]
    if stable:
        best = min(stable, key=lambda r: r.analysis.ms)
        return best, (f"{best.method}: no design settles within Ms <= {ms_max:g} and {overshoot_max:g} % "
                      f"overshoot; this one has the smallest Ms ({best.analysis.ms:.3g})")
    return None, "no design gives a stable linear loop"
