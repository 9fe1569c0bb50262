"""Discrete-time dynamics: DiscreteIntegrator, DiscreteDerivative and TransportDelay.

Every block is written once, as kernels over one member (the compiled contract of ``sim/block.py``). ``dt`` below
is the block's own sample time in seconds (the diagram's ``dt`` times the block's ``period``), which the engine
passes to ``configure``; a "sample" is one tick of the block.

Feedthrough is declared exactly, so loops closed through these blocks are not taken for algebraic loops: the
forward-Euler integrator's output and a TransportDelay of one sample or more do not read their ``u`` at the same
tick.
"""

import math
from collections import namedtuple

import numpy as np

from blocks.force import push_encoder_ring
from blocks.pid import _BETA, _METHODS
from sim.block import (MAX_BUFFER, Block, Port, check_choice, check_finite, check_int, check_nonnegative,
                       check_positive, kernel_function)
from sim.block import samples as to_samples

__all__ = ["DiscreteIntegrator", "DiscreteDerivative", "TransportDelay"]


def _need_configure(block):
    return block.error("configure(dt) must be called before the block runs")


# ---------------------------------------------------------------------- DiscreteIntegrator
X_STATE = 0

#: x0: the initial condition; kff, kst: beta*gain*dt and (1-beta)*gain*dt, the shares of the step taken on the
#: current sample and after it; has_ff/has_st: whether they are non-zero (a 0*u term is left out, not added)
IntegratorParams = namedtuple("IntegratorParams", "x0 kff has_ff kst has_st lo hi")


@kernel_function
def clamp(v, lo, hi):
    """lo if v < lo, hi if v > hi, else v (nan passes through)."""
    return lo if v < lo else (hi if v > hi else v)


@kernel_function
def integrator_value(x, p, u, reset):
    """y_k: the state (the initial condition on a reset), plus the current sample's share of the step, clamped."""
    xi = p.x0 if reset else x[X_STATE]
    if p.has_ff:
        xi = clamp(xi + p.kff * u, p.lo, p.hi)
    return xi


def integrator_output(t, x, p, u, reset):
    return integrator_value(x, p, u, reset)


def integrator_update(t, x, p, u, reset):
    y = integrator_value(x, p, u, reset)
    x[X_STATE] = clamp(y + p.kst * u, p.lo, p.hi) if p.has_st else y


class DiscreteIntegrator(Block):
    """Discrete-time integrator y = gain * integral(u dt) (Simulink's Discrete-Time Integrator, state form).

    With state ``x`` (``x_0 = initial``), ``K = gain``, ``dt`` the block's sample time and ``sat(v) =
    min(max(v, lower), upper)``, at tick k::

        forward_euler:   y_k = x_k                       x_{k+1} = sat(x_k + K*dt*u_k)
        backward_euler:  y_k = sat(x_k + K*dt*u_k)       x_{k+1} = y_k
        trapezoidal:     y_k = sat(x_k + K*dt/2*u_k)     x_{k+1} = sat(y_k + K*dt/2*u_k)

    so without limits ``Y(z)/U(z) = K*dt/(z - 1)``, ``K*dt*z/(z - 1)`` and ``K*dt/2*(z + 1)/(z - 1)``
    respectively (the integrators of the PID block), i.e. ``y_k = y_{k-1} + K*dt*u_{k-1}``, ``y_{k-1} + K*dt*u_k``
    and ``y_{k-1} + K*dt/2*(u_k + u_{k-1})``. The initial condition is the state's: ``y_0 = initial`` (forward
    Euler), ``sat(initial + K*dt*u_0)`` (backward Euler) and ``sat(initial + K*dt/2*u_0)`` (trapezoidal, as if
    ``u_{-1} = 0``).

    **Limits.** The state itself is clamped to [lower, upper] (it never winds up): an output at a limit leaves
    it on the first sample whose input points back inside.

    **Reset.** On a tick whose ``reset`` input is true, ``x_k`` is replaced by ``initial`` before the equations
    above: the output and everything after is as if the block started at that tick (forward Euler: ``y_k =
    initial``).

    Inputs: ``u`` (the integrand), ``reset`` (bool, default false). Output ``y``, with feedthrough from
    ``reset`` only (forward Euler: a loop closed through ``u`` is not algebraic) or from ``u`` and ``reset``
    (backward Euler, trapezoidal). State: ``x``.

    Parameters
    ----------
    method : str
        'forward_euler' (default, as Simulink), 'backward_euler' or 'trapezoidal'.
    gain : float
        Gain K, output unit per (input unit * s).
    initial : float
        Initial condition of the state x_0, and its value after a reset, in the output's unit (within the
        limits).
    lower : float
        Lower limit of the state and the output, in the output's unit (may be -inf, the default).
    upper : float
        Upper limit of the state and the output, in the output's unit (may be inf, the default; >= lower).
    """

    inputs = {"u": Port(doc="integrand"),
              "reset": Port(dtype=bool, default=False, doc="restart from the initial condition at this tick")}
    outputs = {"y": Port(feedthrough=("reset",), doc="integral (clamped)")}
    state_names = ("x",)
    output_kernel = staticmethod(integrator_output)
    update_kernel = staticmethod(integrator_update)

    def __init__(self, method: str = "forward_euler", gain: float = 1.0, initial: float = 0.0,
                 lower: float = -math.inf, upper: float = math.inf):
        self.method = check_choice(self, "method", method, _METHODS)
        self.gain = check_finite(self, "gain", gain)
        self.initial = check_finite(self, "initial", initial)
        self.lower = check_finite(self, "lower", lower, allow_inf=True)
        self.upper = check_finite(self, "upper", upper, allow_inf=True)
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got lower={self.lower:g} > upper={self.upper:g}")
        if not self.lower <= self.initial <= self.upper:
            raise self.error(f"initial must lie within [lower, upper] = [{self.lower:g}, {self.upper:g}], "
                             f"got {self.initial:g}")
        if self.method != "forward_euler":
            self.outputs = {"y": Port(feedthrough=("u", "reset"), doc="integral (clamped)")}
        self._k = None

    def configure(self, dt):
        kdt = self.gain * check_positive(self, "sample time", dt)
        beta = _BETA[self.method]
        kff, kst = beta * kdt, (1.0 - beta) * kdt
        self._k = IntegratorParams(x0=self.initial, kff=float(kff), has_ff=beta != 0.0, kst=float(kst),
                                   has_st=beta != 1.0, lo=self.lower, hi=self.upper)

    def params(self):
        if self._k is None:
            raise _need_configure(self)
        return self._k

    def init(self, n, rng=None):
        return np.full((n, 1), self.initial)


# ---------------------------------------------------------------------- DiscreteDerivative
U_PREV, STARTED = 0, 1

DerivativeParams = namedtuple("DerivativeParams", "gain dt")


def derivative_output(t, x, p, u):
    up = x[U_PREV] if x[STARTED] != 0.0 else u
    return p.gain * (u - up) / p.dt


def derivative_update(t, x, p, u):
    x[U_PREV] = u
    x[STARTED] = 1.0


class DiscreteDerivative(Block):
    """Backward-difference derivative: ``y_k = gain * (u_k - u_{k-1}) / dt``.

    ``dt`` is the block's sample time (s), and the expression is evaluated as written (``gain*(u_k - u_{k-1})``,
    then ``/ dt``), so ``Y(z)/U(z) = gain*(z - 1)/(dt*z)``. The first output: with ``initial_input`` None (the
    default) the block takes ``u_{-1} = u_0``, so ``y_0 = 0`` (no kick from a non-zero first sample); with a
    number, ``u_{-1} = initial_input`` and ``y_0 = gain*(u_0 - initial_input)/dt``. Feedthrough from ``u``. State:
    ``u_prev`` (u_{k-1}) and ``started`` (0.0 until the first update: u_prev holds no sample yet).
    ``sim.linearize`` gets ``gain*(z - 1)/(dt*z)`` from :meth:`linearization`, at any operating point.

    Parameters
    ----------
    gain : float
        Gain, output unit per (input unit / s).
    initial_input : float or None
        The input assumed before the first tick, u_{-1}, in the input's unit; None: the first input (y_0 = 0).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ("u_prev", "started")
    output_kernel = staticmethod(derivative_output)
    update_kernel = staticmethod(derivative_update)

    def __init__(self, gain: float = 1.0, initial_input: float | None = None):
        self.gain = check_finite(self, "gain", gain)
        self.initial_input = None if initial_input is None else check_finite(self, "initial_input", initial_input)
        self._dt = None

    def configure(self, dt):
        self._dt = check_positive(self, "sample time", dt)

    def params(self):
        if self._dt is None:
            raise _need_configure(self)
        return DerivativeParams(gain=self.gain, dt=float(self._dt))

    def linearization(self, t, x, inputs):
        """(A, B, C, D) of ``gain*(z - 1)/(dt*z)`` for ``sim.linearize``: the block from its second sample on (the
        first sample's ``y_0 = 0`` has no small-signal gain, so it is not what a loop sees)."""
        g = self.params().gain / self.params().dt
        return [[0.0]], [[1.0]], [[-g]], [[g]]

    def init(self, n, rng=None):
        x = np.zeros((n, 2))
        if self.initial_input is not None:
            x[:, U_PREV] = self.initial_input
            x[:, STARTED] = 1.0
        return x


# ---------------------------------------------------------------------- TransportDelay
#: slots: the ring's write position, the output (the oldest sample), then the ring of d samples
TD_POS, TD_OUT, TD_RING = 0, 1, 2

#: the fields ``push_encoder_ring`` (blocks/force.py) reads: speed0 = the ring's first slot, m = its length
TransportDelayParams = namedtuple("TransportDelayParams", "speed0 m")


def transport_delay_output(t, x, p, u):
    return x[TD_OUT]


def transport_delay_update(t, x, p, u):
    push_encoder_ring(x, p, u, TD_POS, TD_OUT)


def transport_delay_passthrough(t, x, p, u):
    return u


class TransportDelay(Block):
    """Delays its input by a whole number of samples d: ``y_k = u_{k-d}``, ``y_k = initial`` for ``k < d``.

    So ``Y(z)/U(z) = z^-d``. Give either ``delay_samples`` (d itself, >= 0) or ``delay`` in seconds, which is
    rounded to the nearest sample with halves up, ``d = floor(delay/dt + 0.5)`` (the OnDelay block's rounding;
    ``dt`` the block's sample time, known when the diagram is compiled). A ``delay`` > 0 that rounds to 0 samples
    is refused (use ``delay_samples: 0`` for no delay). The samples in flight are a ring buffer in the state.

    Feedthrough: none when d >= 1 (``delay_samples`` >= 1 or ``delay`` > 0), so a feedback loop through the
    block is not an algebraic loop; with d = 0 the block passes ``u`` through (feedthrough from ``u``, no
    state). State: ``pos`` (the ring's next write slot), ``out`` (the next output, u_{k-d}), then ``ring[0]`` ..
    ``ring[d-1]`` (initially ``initial``). ``sim.linearize`` gets the exact ``z^-d`` from :meth:`linearization`.

    Parameters
    ----------
    delay_samples : int or None
        The delay in samples (0 .. 1,000,000: the ring is that many state slots per member). Exactly one of
        delay_samples and delay is given.
    delay : float or None
        The delay in s (>= 0), rounded to samples as above (at most 1,000,000 samples).
    initial : float
        The output during the first d samples, in the signal's unit.
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=())}
    state_names = ("pos", "out")
    output_kernel = staticmethod(transport_delay_output)
    update_kernel = staticmethod(transport_delay_update)

    def __init__(self, delay_samples: int | None = None, delay: float | None = None, initial: float = 0.0):
        if (delay_samples is None) == (delay is None):
            raise self.error(f"give exactly one of delay_samples (samples) and delay (s), got "
                             f"delay_samples={delay_samples!r}, delay={delay!r}")
        self.delay_samples = None if delay_samples is None else check_int(self, "delay_samples", delay_samples,
                                                                          minimum=0, maximum=MAX_BUFFER,
                                                                          unit="samples")
        self.delay = None if delay is None else check_nonnegative(self, "delay", delay)
        self.initial = check_finite(self, "initial", initial)
        self._d = self.delay_samples
        if self.delay_samples == 0 or self.delay == 0.0:
            self._d = 0
            self.outputs = {"y": Port(feedthrough=("u",))}
            self.state_names = ()
            self.output_kernel = transport_delay_passthrough
            self.update_kernel = None
        elif self._d is not None:
            self._set_ring(self._d)

    def _set_ring(self, d):
        self._d = d
        self.state_names = ("pos", "out") + tuple(f"ring[{i}]" for i in range(d))

    def configure(self, dt):
        if self.delay is None or self.delay == 0.0:
            return
        T = check_positive(self, "sample time", dt)
        d = to_samples(self, "delay", self.delay, T, maximum=MAX_BUFFER)
        if d < 1:
            raise self.error(f"delay {self.delay:g} s rounds to 0 samples at the sample time {T:g} s; "
                             f"use delay_samples: 0 for no delay, or a delay of at least half a sample")
        self._set_ring(d)

    @property
    def samples(self) -> int:
        """The delay d in samples (for ``delay`` in seconds: known once configured)."""
        if self._d is None:
            raise _need_configure(self)
        return self._d

    def params(self):
        return TransportDelayParams(speed0=TD_RING, m=int(self.samples))

    def linearization(self, t, x, inputs):
        """(A, B, C, D) of ``z^-d`` for ``sim.linearize``, a shift register of d states (finite differences over the
        ring and its integer write position would not see the delay)."""
        d = self.samples
        B, C = np.zeros((d, 1)), np.zeros((1, d))
        if d:
            B[0, 0], C[0, d - 1] = 1.0, 1.0
        return np.eye(d, k=-1), B, C, np.array([[0.0 if d else 1.0]])

    def init(self, n, rng=None):
        d = self.samples
        if d == 0:
            return np.zeros((n, 0))
        x = np.full((n, TD_RING + d), self.initial)
        x[:, TD_POS] = 0.0
        return x
