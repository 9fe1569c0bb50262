"""Sources: blocks with no inputs (Constant, Step, Ramp, RampTo, Pulse, Noise).

Every source has an output ``y`` (RampTo also its rate, ``rate``) and no feedthrough. The deterministic sources
are functions of the tick time
``t`` only and return Python floats. :class:`Noise` takes one random draw per tick from the member's own stream
(``draws_per_tick``, see ``sim/block.py``), so member ``k`` of an ensemble sees exactly the sequence it sees when
run alone. All of them are written once, as kernels over one member (the compiled contract of ``sim/block.py``);
none has state.

Edges at a given time (Step, Pulse) happen at the first tick with ``t >= edge - 1e-6*dt``: ``t_k = k*dt`` carries
round-off, and without that tolerance a step at 0.3 s with dt = 0.1 s could fire a tick late (``3*0.1 < 0.3``).
"""

import math
from collections import namedtuple

import numpy as np

from sim.block import Block, Port, check_choice, check_finite, check_nonnegative, check_positive, check_vector

__all__ = ["Constant", "Step", "Ramp", "RampTo", "Pulse", "Noise"]

#: edge tolerance as a fraction of the sample time (see the module docstring)
_EDGE_TOL = 1e-6


# ---------------------------------------------------------------------- kernels (one member; see sim/block.py)
ConstantParams = namedtuple("ConstantParams", "value")
ConstantVectorParams = namedtuple("ConstantVectorParams", "value")


def const_output(t, x, p):
    return p.value


def const_vector_output(t, x, p):
    return p.value.copy()          # a vector output is a new array (the engine computes it once)


StepParams = namedtuple("StepParams", "edge initial final")


def step_output(t, x, p):
    return p.final if t >= p.edge else p.initial


RampParams = namedtuple("RampParams", "slope start_time initial")


def ramp_output(t, x, p):
    d = t - p.start_time
    return p.initial + p.slope * d if d > 0.0 else p.initial


RampToParams = namedtuple("RampToParams", "start_time initial final slope end_time")


def ramp_to_output(t, x, p):
    """(y, rate): initial before start_time, then a ramp at slope to final, which it holds from end_time on."""
    if t < p.start_time:
        return p.initial, 0.0
    if t >= p.end_time:
        return p.final, 0.0
    return p.initial + p.slope * (t - p.start_time), p.slope


PulseParams = namedtuple("PulseParams", "delay tol baseline high pulse_period width")


def pulse_output(t, x, p):
    tau = t - p.delay + p.tol
    if tau < 0.0:
        return p.baseline
    phase = tau % p.pulse_period     # = math.fmod(tau, period) for tau >= 0 (numba compiles %, not fmod)
    return p.high if phase < p.width else p.baseline


NoiseParams = namedtuple("NoiseParams", "mean std")
UniformNoiseParams = namedtuple("UniformNoiseParams", "mean low span")


def noise_normal_output(t, x, p, w):
    """y = mean + std*w, w ~ N(0, 1)."""
    return p.mean + p.std * w[0]


def noise_uniform_output(t, x, p, w):
    """y = mean + (low + span*w), w ~ U[0, 1): numpy's ``Generator.uniform(low, high)`` formula, span = high - low."""
    return p.mean + (p.low + p.span * w[0])


# ---------------------------------------------------------------------- blocks
class Constant(Block):
    """A constant signal.

    ``y_k = value`` for every tick. A list gives a vector output port of that length. No state.

    Parameters
    ----------
    value : float or list of float
        The output value (a list makes ``y`` a vector port of that length), in the signal's unit.
    """

    inputs: dict = {}
    constant_output = True
    state_names = ()
    output_kernel = staticmethod(const_output)

    def __init__(self, value: float | list = 0.0):
        if isinstance(value, (list, tuple, np.ndarray)):
            arr = check_vector(self, "value", value)
            arr.flags.writeable = False          # shared by every run: nobody may write into it
            self.value = arr
            self.outputs = {"y": Port(shape=arr.shape, feedthrough=())}
            self.output_kernel = const_vector_output
        else:
            self.value = check_finite(self, "value", value)
            self.outputs = {"y": Port(feedthrough=())}

    def params(self):
        if isinstance(self.value, np.ndarray):
            return ConstantVectorParams(value=np.ascontiguousarray(self.value, dtype=np.float64))
        return ConstantParams(value=float(self.value))


class Step(Block):
    """A step.

    ``y_k = initial`` for ``t_k < step_time``, ``y_k = final`` for ``t_k >= step_time`` (see the module
    docstring for the round-off tolerance). No state.

    Parameters
    ----------
    step_time : float
        Time of the step, s.
    initial : float
        Value before the step.
    final : float
        Value from the step on.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(step_output)

    def __init__(self, step_time: float = 0.0, initial: float = 0.0, final: float = 1.0):
        self.step_time = check_finite(self, "step_time", step_time)
        self.initial = check_finite(self, "initial", initial)
        self.final = check_finite(self, "final", final)
        self._edge = self.step_time

    def configure(self, dt):
        self._edge = self.step_time - _EDGE_TOL * dt

    def params(self):
        return StepParams(edge=float(self._edge), initial=self.initial, final=self.final)


class Ramp(Block):
    """A ramp that starts at ``start_time``.

    ``y_k = initial + slope * max(0, t_k - start_time)``. No state.

    Parameters
    ----------
    slope : float
        Rate of change after the start, signal unit per s.
    start_time : float
        Time at which the ramp starts, s.
    initial : float
        Value up to the start.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(ramp_output)

    def __init__(self, slope: float = 1.0, start_time: float = 0.0, initial: float = 0.0):
        self.slope = check_finite(self, "slope", slope)
        self.start_time = check_finite(self, "start_time", start_time)
        self.initial = check_finite(self, "initial", initial)

    def params(self):
        return RampParams(slope=self.slope, start_time=self.start_time, initial=self.initial)


class RampTo(Block):
    """A ramp from one value to another at a given speed, and its rate (a setpoint profile with its feedforward).

    With ``t1 = start_time + |final - initial| / rate`` and ``slope = +-rate`` toward ``final``::

        y_k    = initial                            for t_k < start_time
               = initial + slope * (t_k - start_time)   for start_time <= t_k < t1
               = final                              for t_k >= t1
        rate_k = slope while ramping, 0 otherwise

    Both are functions of the tick time only (no state). ``rate`` is the ramp's exact derivative, for a feedforward
    (``diagrams/lib/grasp.yaml``'s approach: ff x rate volts), where a difference of ``y`` would carry round-off.

    Parameters
    ----------
    start_time : float
        Time the ramp starts, s.
    initial : float
        Value before the ramp.
    final : float
        Value the ramp ends at and holds.
    rate : float
        Speed of the ramp, signal unit per s (> 0; the sign follows final - initial).
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=(), doc="the ramp"),
               "rate": Port(feedthrough=(), doc="its rate, signal unit per s (0 before and after)")}
    state_names = ()
    output_kernel = staticmethod(ramp_to_output)

    def __init__(self, start_time: float = 0.0, initial: float = 0.0, final: float = 1.0, rate: float = 1.0):
        self.start_time = check_finite(self, "start_time", start_time)
        self.initial = check_finite(self, "initial", initial)
        self.final = check_finite(self, "final", final)
        self.rate = check_positive(self, "rate", rate)

    def params(self):
        span = self.final - self.initial
        return RampToParams(start_time=self.start_time, initial=self.initial, final=self.final,
                            slope=math.copysign(self.rate, span) if span else 0.0,
                            end_time=self.start_time + abs(span) / self.rate)


class Pulse(Block):
    """A periodic rectangular pulse train.

    With ``tau = t_k - delay``: ``y_k = baseline + amplitude`` if ``tau >= 0`` and ``tau mod pulse_period <
    width``, else ``y_k = baseline``. Edges fire at the first tick at or after the edge time (module docstring).
    The high phase lasts ``width`` seconds, or ``duty * pulse_period`` when ``width`` is not given. No state.

    The period is named ``pulse_period`` because ``period`` is every block's sample time in base steps.

    Parameters
    ----------
    amplitude : float
        Height of the pulse above the baseline.
    pulse_period : float
        Period of the pulse train, s (> 0).
    width : float or None
        Duration of the high phase, s (0 <= width <= pulse_period); overrides ``duty``.
    duty : float
        Fraction of the period that is high (0..1), used when ``width`` is None.
    delay : float
        Time of the first rising edge, s.
    baseline : float
        Value between pulses.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(pulse_output)

    def __init__(self, amplitude: float = 1.0, pulse_period: float = 1.0, width: float | None = None,
                 duty: float = 0.5, delay: float = 0.0, baseline: float = 0.0):
        self.amplitude = check_finite(self, "amplitude", amplitude)
        self.pulse_period = check_positive(self, "pulse_period", pulse_period)
        self.duty = check_finite(self, "duty", duty)
        if not 0.0 <= self.duty <= 1.0:
            raise self.error(f"duty must be between 0 and 1, got {self.duty}")
        if width is None:
            self.width = self.duty * self.pulse_period
        else:
            self.width = check_nonnegative(self, "width", width)
            if self.width > self.pulse_period:
                raise self.error(f"width must be <= pulse_period, got {self.width} > {self.pulse_period}")
        self.delay = check_finite(self, "delay", delay)
        self.baseline = check_finite(self, "baseline", baseline)
        self._high = self.baseline + self.amplitude
        self._tol = 0.0

    def configure(self, dt):
        self._tol = _EDGE_TOL * dt

    def params(self):
        return PulseParams(delay=self.delay, tol=float(self._tol), baseline=self.baseline, high=float(self._high),
                           pulse_period=self.pulse_period, width=float(self.width))


class Noise(Block):
    """Discrete white noise, independent for every ensemble member.

    ``y_k = mean + std * w_k`` with ``w_k`` i.i.d. N(0, 1) (``kind: gaussian``) or uniform on
    [-sqrt(3), sqrt(3)] (``kind: uniform``, the same standard deviation; computed as ``mean + (-a + 2a*v_k)``,
    ``a = sqrt(3)*std``, ``v_k`` ~ U[0, 1)). One draw per tick of the block (``draws_per_tick = 1``), from the
    member's own stream: member k's sequence depends only on the run's seed, the block's name and k (not on the
    ensemble size or the backend). No state.

    Parameters
    ----------
    mean : float
        Mean of the noise, in the signal's unit.
    std : float
        Standard deviation, in the signal's unit (>= 0).
    kind : str
        'gaussian' (normal) or 'uniform' (flat, same mean and std).
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    KINDS = ("gaussian", "uniform")
    state_names = ()
    draws_per_tick = 1
    output_kernel = staticmethod(noise_normal_output)

    def __init__(self, mean: float = 0.0, std: float = 1.0, kind: str = "gaussian"):
        self.mean = check_finite(self, "mean", mean)
        self.std = check_nonnegative(self, "std", std)
        self.kind = check_choice(self, "kind", kind, self.KINDS)
        if self.kind == "uniform":
            self.draw_kind = "uniform"
            self.output_kernel = noise_uniform_output
        else:
            self.draw_kind = "normal"

    def params(self):
        if self.kind == "uniform":
            a = math.sqrt(3.0) * self.std
            low, high = -a, a
            return UniformNoiseParams(mean=self.mean, low=float(low), span=float(high - low))
        return NoiseParams(mean=self.mean, std=self.std)
