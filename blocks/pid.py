"""The discrete PID controller (Eqs. 11-13; docs/method.md section 2), with Simulink's Discrete PID Controller
conventions."""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from sim.block import Block, Port, check_choice, check_finite, check_nonnegative

__all__ = ["PID"]

_METHODS = ("forward_euler", "backward_euler", "trapezoidal")
#: share of the integration step taken on the current sample: I_k = x_k + beta*Ts*w_k
_BETA = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}


class PID(Block):
    """Discrete PID controller: two-degree-of-freedom, filtered derivative, output limits, anti-windup, reset, tracking.

    The block of Eqs. 11-13 (docs/method.md section 2). It follows Simulink's Discrete PID Controller (2DOF) where the
    paper is silent. In the linear regime (no limits reached, no reset, no tracking) it is exactly the discrete
    transfer function

        U(z) = kp*(b R - Y) + Ki*F_I(z)*(R - Y) + Kd*G_D(z)*(c R - Y)

    with Ki = ki, Kd = kd in the ``parallel`` form and Ki = kp*ki, Kd = kp*kd in the ``ideal`` form
    (u = kp*(e_P + ki*integral(e) + kd*de_D/dt)), the integrator F_I(z) = Ts/(z-1) (forward_euler),
    Ts*z/(z-1) (backward_euler) or Ts/2*(z+1)/(z-1) (trapezoidal), and the derivative G_D(z) = N/(1 + N*F_D(z))
    with F_D the ``filter_method``'s integrator, or (z-1)/(Ts*z) (the plain difference (e_k - e_{k-1})/Ts of
    the paper's loops) when ``N`` is None or inf.

    Inputs: ``r`` (setpoint, default 0.0), ``y`` (measurement, must be wired), ``reset`` (bool, default False),
    ``track`` (tracking signal, default 0.0; read only when ``tracking`` is True). Output: ``u``. The output has
    feedthrough from every input. States: x_I (integrator, output units), x_D (derivative, output units: it rests
    at Kd*e_D), u_prev (the previous output, for bumpless reset).

    Parameters
    ----------
    kp : float
        Proportional gain (output unit per error unit), e.g. V/mm. Default 1.0, as in Simulink.
    ki : float
        Integral gain (1/s in the ideal form; output unit per error unit per second in the parallel form).
    kd : float
        Derivative gain (s in the ideal form; output unit per error unit times s in the parallel form).
    N : float or None
        Derivative filter coefficient, 1/s (Tf = 1/N). None or inf: no filter, the plain difference
        (e_D,k - e_D,k-1)/Ts of the paper's loops; then ``filter_method`` is not used. Default 100.0 (Simulink).
    form : str
        'parallel' (u = kp*e_P + ki*I + kd*D) or 'ideal' (u = kp*(e_P + ki*I + kd*D)).
    integrator : str
        Integrator method: 'forward_euler' (Simulink's default, no feedthrough), 'backward_euler' or 'trapezoidal'.
    filter_method : str
        Integrator method inside the derivative filter: 'forward_euler', 'backward_euler' or 'trapezoidal'.
        Forward Euler needs N*Ts < 2 (checked at compile time).
    b : float
        Setpoint weight of the proportional term: e_P = b*r - y.
    c : float
        Setpoint weight of the derivative term: e_D = c*r - y. c = 0 is derivative on measurement (no kick on
        setpoint steps).
    derivative_on : str
        'error' (use ``c``) or 'measurement' (shorthand for c = 0; then ``c`` must be left at 1 or be 0).
    lower : float
        Lower output limit, in output units; -inf for none.
    upper : float
        Upper output limit, in output units; +inf for none. Must be >= lower.
    anti_windup : str
        'none', 'clamping' (stop integrating while the output is at or beyond a limit and the integrator input
        pushes further into it: the paper's loops' rule, docs/method.md section 2) or 'back_calculation' (feed
        kb*(u - v) back to the integrator).
    kb : float
        Back-calculation gain, 1/s (used with anti_windup='back_calculation'). Default 1.0.
    tracking : bool
        Tracking mode: feed kt*(track - u) back to the integrator, so that u follows the ``track`` input.
    kt : float
        Tracking gain, 1/s (used when tracking is True). Default 1.0.
    initial_integrator : float
        Initial integrator state x_I(0), in output units (the integrator's contribution to u).
    initial_derivative : float
        Initial derivative state x_D(0), in output units: the filter's integrator output, or without a filter
        Kd*e_D,-1. The default 0 matches the transfer function from rest; a reset at the first tick avoids the
        derivative kick of a nonzero first error.
    reset_mode : str
        What a True ``reset`` does to the integrator: 'zero' (x_I := 0, the paper's loops' "reset I on every phase
        entry") or 'bumpless' (x_I chosen so that u_k = u_{k-1}). In both modes the derivative restarts without a
        kick (D_k = 0 on the reset sample).

    Difference equations
    --------------------
    At tick k, with inputs r, y, reset, track and state x_I, x_D, u_prev (Ts the sample time; beta_I, beta_D = 0,
    1, 1/2 for forward_euler, backward_euler, trapezoidal)::

        e   = r - y;   e_P = b*r - y;   e_D = c*r - y                  (e_P = e when b = 1, e_D = e when c = 1)
        if reset:  x_D := Kd*e_D;   x_I := 0  ('zero' mode)
        D   = g*(Kd*e_D - x_D),  g = N/(1 + N*beta_D*Ts)  (filter)  or  g = 1/Ts  (no filter)
        P   = kp*e_P
        I   = x_I + beta_I*Ki*Ts*e
        v   = (P + I) + D                                               (pre-saturation output)
        if reset and 'bumpless':  v := u_prev;  I := (u_prev - P) - D   (and no beta_I term below)
        clamping:  the test uses the output without this tick's step, v0 = (P + x_I) + D (v0 := u_prev on a
                   bumpless reset): if (v0 >= upper and Ki*Ts*e > 0) or (v0 <= lower and Ki*Ts*e < 0), do not
                   integrate this tick (I := x_I, v := v0, and no (1 - beta_I) term below); otherwise I and v
                   as above. With forward_euler, v0 = v: the clamping rule of docs/method.md section 2.
        u   = min(max(v, lower), upper)                                 (output)
        x_I+ = I + (1 - beta_I)*Ki*Ts*e  [+ kb*Ts*(u - v)]  [+ kt*Ts*(track - u)]
        x_D+ = x_D + Ts*D  (filter)   or   Kd*e_D  (no filter)
        u_prev+ = u

    (Ki, Kd: the effective gains above.) So x_I+ = x_I + Ki*Ts*e for every integrator method in the linear regime,
    and D = 0 on the first sample after a reset. The back-calculation and tracking corrections enter the state
    only (they act on the next sample, as with forward Euler), which keeps the block free of algebraic loops for
    every method. In the reference configuration (parallel, forward Euler for both, N = 100) this is
    e = r - y; d = N*(Kd*e - xf); u = Kp*e + xi + d; xi+ = xi + Ki*Ts*e; xf+ = xf + Ts*d. The paper's loops
    (docs/method.md) are N = None, anti_windup='clamping', lower = -u_max, upper = u_max, reset_mode='zero'. The first
    output after a bumpless reset at tick 0 continues u_prev = min(max(initial_integrator, lower), upper).
    """

    inputs = {
        "r": Port(default=0.0, doc="setpoint"),
        "y": Port(doc="measurement"),
        "reset": Port(dtype=bool, default=False, doc="re-initialise the integrator and derivative at this tick"),
        "track": Port(default=0.0, doc="tracking signal (tracking mode)"),
    }
    outputs = {"u": Port(feedthrough=None, doc="controller output (saturated)")}
    state_names = ("x_I", "x_D", "u_prev", "next_I", "next_D", "next_u")
    # output_kernel = pid_output, update_kernel = pid_update: set below the kernels' definitions

    def __init__(self, *, kp: float = 1.0, ki: float = 1.0, kd: float = 0.0, N: float | None = 100.0,
                 form: str = "parallel", integrator: str = "forward_euler", filter_method: str = "forward_euler",
                 b: float = 1.0, c: float = 1.0, derivative_on: str = "error",
                 lower: float = -math.inf, upper: float = math.inf, anti_windup: str = "none", kb: float = 1.0,
                 tracking: bool = False, kt: float = 1.0, initial_integrator: float = 0.0,
                 initial_derivative: float = 0.0, reset_mode: str = "zero"):
        self.kp = check_finite(self, "kp", kp)
        self.ki = check_finite(self, "ki", ki)
        self.kd = check_finite(self, "kd", kd)
        if N is None:
            self.N = None
        else:
            n_ = check_finite(self, "N", N, allow_inf=True)
            if not n_ > 0:
                raise self.error(f"N must be > 0 (or None/inf for no derivative filter), got {n_}")
            self.N = None if math.isinf(n_) else n_
        self.form = check_choice(self, "form", form, ("parallel", "ideal"))
        self.integrator = check_choice(self, "integrator", integrator, _METHODS)
        self.filter_method = check_choice(self, "filter_method", filter_method, _METHODS)
        self.b = check_finite(self, "b", b)
        c = check_finite(self, "c", c)
        self.derivative_on = check_choice(self, "derivative_on", derivative_on, ("error", "measurement"))
        if self.derivative_on == "measurement":
            if c not in (0.0, 1.0):
                raise self.error(f"c = {c} contradicts derivative_on='measurement' (which means c = 0)")
            c = 0.0
        self.c = c
        self.lower = check_finite(self, "lower", lower, allow_inf=True)
        self.upper = check_finite(self, "upper", upper, allow_inf=True)
        if self.lower == math.inf:
            raise self.error("lower must be < inf, got inf")
        if self.upper == -math.inf:
            raise self.error("upper must be > -inf, got -inf")
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got lower={self.lower} > upper={self.upper}")
        self.anti_windup = check_choice(self, "anti_windup", anti_windup, ("none", "clamping", "back_calculation"))
        self.kb = check_nonnegative(self, "kb", kb)
        if not isinstance(tracking, (bool, np.bool_)):
            raise self.error(f"tracking must be true or false, got {tracking!r}")
        self.tracking = bool(tracking)
        self.kt = check_nonnegative(self, "kt", kt)
        self.initial_integrator = check_finite(self, "initial_integrator", initial_integrator)
        self.initial_derivative = check_finite(self, "initial_derivative", initial_derivative)
        self.reset_mode = check_choice(self, "reset_mode", reset_mode, ("zero", "bumpless"))
        self.Ts = None
        self._k = None

    # ------------------------------------------------------------------ compile time
    def configure(self, dt: float) -> None:
        Ts = check_finite(self, "sample time", dt)
        if not Ts > 0:
            raise self.error(f"sample time must be > 0, got {Ts}")
        self.Ts = Ts
        ideal = self.form == "ideal"
        Ki = self.kp * self.ki if ideal else self.ki
        Kd = self.kp * self.kd if ideal else self.kd
        kiTs = Ki * Ts
        beta_i = _BETA[self.integrator]
        kff = beta_i * kiTs             # share of the step on the current sample (feedthrough)
        kst = (1.0 - beta_i) * kiTs     # share added to the state after the sample
        if self.N is None:
            g = 1.0 / Ts
        else:
            N = self.N
            if self.filter_method == "forward_euler" and N * Ts >= 2.0:
                raise self.error(f"the forward_euler derivative filter is unstable for N*Ts >= 2 "
                                 f"(N={N}, Ts={Ts}); lower N or use filter_method='backward_euler'")
            g = N / (1.0 + N * _BETA[self.filter_method] * Ts)
        has_lim = self.lower != -math.inf or self.upper != math.inf
        self._k = PIDParams(
            kp=float(self.kp), b=float(self.b), has_b=self.b != 1.0, c=float(self.c), has_c=self.c != 1.0,
            Kd=float(Kd), has_d=Kd != 0.0 or self.initial_derivative != 0.0, g=float(g), filt=self.N is not None,
            Ts=float(Ts), kiTs=float(kiTs), kff=float(kff), has_ff=kff != 0.0, kst=float(kst), has_st=kst != 0.0,
            clamp=self.anti_windup == "clamping" and has_lim, lo=float(self.lower), hi=float(self.upper),
            has_lim=has_lim, backcalc=self.anti_windup == "back_calculation" and has_lim, kbTs=float(self.kb * Ts),
            tracking=self.tracking, ktTs=float(self.kt * Ts), bumpless=self.reset_mode == "bumpless",
        )

    def params(self) -> "PIDParams":
        if self._k is None:
            raise self.error("configure(dt) must be called before the block runs")
        return self._k

    def init(self, n: int, rng=None) -> np.ndarray:
        """x_I, x_D, u_prev, then the scratch slots next_I, next_D, next_u the output leaves for the update."""
        x = np.zeros((n, len(self.state_names)))
        x[:, X_I] = self.initial_integrator
        x[:, X_D] = self.initial_derivative
        x[:, U_PREV] = min(max(self.initial_integrator, self.lower), self.upper)
        return x


# ---------------------------------------------------------------------- kernels (one member; see sim/block.py)
X_I, X_D, U_PREV, NEXT_I, NEXT_D, NEXT_U = 0, 1, 2, 3, 4, 5

PIDParams = namedtuple("PIDParams", "kp b has_b c has_c Kd has_d g filt Ts kiTs kff has_ff kst has_st clamp lo hi "
                                    "has_lim backcalc kbTs tracking ktTs bumpless")


def pid_output(t, x, p, r, y, reset, track):
    """u_k from x-(t_k) and the inputs (the difference equations of the class docstring); leaves x_I+ and x_D+ in
    the scratch slots for :func:`pid_update`."""
    xi, xd, up = x[X_I], x[X_D], x[U_PREV]
    e = r - y
    if reset and not p.bumpless:
        xi = 0.0
    d = 0.0
    kde = 0.0
    if p.has_d:
        kde = p.Kd * (p.c * r - y if p.has_c else e)
        if reset:
            xd = kde
        d = p.g * (kde - xd)
    P = p.kp * (p.b * r - y if p.has_b else e)
    ff = False
    if reset and p.bumpless:
        v = up
        I = (up - P) - d if p.has_d else up - P
    elif p.clamp:
        I = xi
        v = (P + I) + d if p.has_d else P + I
        ff = p.has_ff
    else:
        I = xi + p.kff * e if p.has_ff else xi
        v = (P + I) + d if p.has_d else P + I
    integrate = True
    if p.clamp:
        ie = p.kiTs * e
        if (v >= p.hi and ie > 0.0) or (v <= p.lo and ie < 0.0):
            integrate = False
        elif ff:
            I = xi + p.kff * e
            v = (P + I) + d if p.has_d else P + I
    u = v
    if p.has_lim:
        if v > p.hi:
            u = p.hi
        elif v < p.lo:
            u = p.lo
    xin = I + p.kst * e if (integrate and p.has_st) else I
    if p.backcalc:
        xin = xin + p.kbTs * (u - v)
    if p.tracking:
        xin = xin + p.ktTs * (track - u)
    x[NEXT_I] = xin
    if p.has_d:
        x[NEXT_D] = xd + p.Ts * d if p.filt else kde
    else:
        x[NEXT_D] = xd
    x[NEXT_U] = u
    return u


def pid_update(t, x, p, r, y, reset, track):
    """x+ from the scratch slots :func:`pid_output` wrote at this tick (the engine always calls it first)."""
    x[X_I] = x[NEXT_I]
    x[X_D] = x[NEXT_D]
    x[U_PREV] = x[NEXT_U]


PID.output_kernel = staticmethod(pid_output)
PID.update_kernel = staticmethod(pid_update)
