"""Sources: blocks with no inputs (Constant, Step, Ramp, Pulse, Noise).

Every source has one output ``y`` and no feedthrough. The deterministic sources are functions of the tick time
``t`` only and return Python floats (numpy broadcasting spreads a float over an ensemble). :class:`Noise` draws
its values from the per-member random streams, so member ``k`` of an ensemble sees exactly the sequence it sees
when run alone.

Edges at a given time (Step, Pulse) happen at the first tick with ``t >= edge - 1e-6*dt``: ``t_k = k*dt`` carries
round-off, and without that tolerance a step at 0.3 s with dt = 0.1 s could fire a tick late (``3*0.1 < 0.3``).
"""

import math

import numpy as np

from sim.block import (Block, MemberStreams, Port, check_choice, check_finite, check_nonnegative, check_positive,
                       check_vector)

__all__ = ["Constant", "Step", "Ramp", "Pulse", "Noise"]

#: edge tolerance as a fraction of the sample time (see the module docstring)
_EDGE_TOL = 1e-6


class Constant(Block):
    """A constant signal.

    ``y_k = value`` for every tick. A list gives a vector output port of that length.

    Parameters
    ----------
    value : float or list of float
        The output value (a list makes ``y`` a vector port of that length), in the signal's unit.
    """

    inputs: dict = {}
    constant_output = True

    def __init__(self, value: float | list = 0.0):
        if isinstance(value, (list, tuple, np.ndarray)):
            arr = check_vector(self, "value", value)
            arr.flags.writeable = False          # shared by every tick and member: nobody may write into it
            self.value = arr
            self.outputs = {"y": Port(shape=arr.shape, feedthrough=())}
        else:
            self.value = check_finite(self, "value", value)
            self.outputs = {"y": Port(feedthrough=())}

    def output(self, t, x):
        return self.value


class Step(Block):
    """A step.

    ``y_k = initial`` for ``t_k < step_time``, ``y_k = final`` for ``t_k >= step_time`` (see the module
    docstring for the round-off tolerance).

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

    def __init__(self, step_time: float = 0.0, initial: float = 0.0, final: float = 1.0):
        self.step_time = check_finite(self, "step_time", step_time)
        self.initial = check_finite(self, "initial", initial)
        self.final = check_finite(self, "final", final)
        self._edge = self.step_time

    def configure(self, dt):
        self._edge = self.step_time - _EDGE_TOL * dt

    def output(self, t, x):
        return self.final if t >= self._edge else self.initial


class Ramp(Block):
    """A ramp that starts at ``start_time``.

    ``y_k = initial + slope * max(0, t_k - start_time)``.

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

    def __init__(self, slope: float = 1.0, start_time: float = 0.0, initial: float = 0.0):
        self.slope = check_finite(self, "slope", slope)
        self.start_time = check_finite(self, "start_time", start_time)
        self.initial = check_finite(self, "initial", initial)

    def output(self, t, x):
        d = t - self.start_time
        return self.initial + self.slope * d if d > 0.0 else self.initial


class Pulse(Block):
    """A periodic rectangular pulse train.

    With ``tau = t_k - delay``: ``y_k = baseline + amplitude`` if ``tau >= 0`` and ``tau mod pulse_period <
    width``, else ``y_k = baseline``. Edges fire at the first tick at or after the edge time (module docstring).
    The high phase lasts ``width`` seconds, or ``duty * pulse_period`` when ``width`` is not given.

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

    def output(self, t, x):
        tau = t - self.delay + self._tol
        if tau < 0.0:
            return self.baseline
        phase = math.fmod(tau, self.pulse_period)
        return self._high if phase < self.width else self.baseline


# ---------------------------------------------------------------------- noise
class _ChunkedUniform:
    """Per-tick U(low, high) noise for every member, drawn ``chunk`` ticks at a time from each member's stream
    (same scheme as :class:`sim.block.ChunkedNormal`, so member k's sequence does not depend on n)."""

    def __init__(self, generators, low, high, chunk=1024):
        self.generators, self.low, self.high, self.chunk = generators, float(low), float(high), int(chunk)
        self.i = self.chunk
        self.buf = None

    def next(self) -> np.ndarray:
        if self.i >= self.chunk:
            self.buf = np.stack([g.uniform(self.low, self.high, self.chunk) for g in self.generators], axis=1)
            self.i = 0
        v = self.buf[self.i]
        self.i += 1
        return v


class _NoiseState:
    """Noise state: the member streams and the value of the current tick (a float for a single run)."""

    __slots__ = ("src", "cur", "vals", "j")

    def __init__(self, src, scalar: bool):
        self.src = src
        self.vals: list = []
        self.j = 0
        self.cur = self.next_scalar() if scalar else src.next()

    def next_scalar(self) -> float:
        """Next value of a single run as a Python float: a whole chunk is converted to floats at once."""
        if self.j >= len(self.vals):
            src = self.src
            first = src.next()                      # the source draws a new chunk when it is due
            if hasattr(src, "buf") and hasattr(src, "i") and hasattr(src, "chunk"):
                self.vals = src.buf[src.i - 1:, 0].tolist()   # the rest of its chunk, the same values next() gives
                src.i = src.chunk
            else:                                   # unknown source: one value at a time
                self.vals = [float(first[0])]
            self.j = 0
        v = self.vals[self.j]
        self.j += 1
        return v


class Noise(Block):
    """Discrete white noise, independent for every ensemble member.

    ``y_k = mean + std * w_k`` with ``w_k`` i.i.d. N(0, 1) (``kind: gaussian``) or uniform on
    [-sqrt(3), sqrt(3)] (``kind: uniform``, the same standard deviation). One value per tick of the block; member
    k's sequence depends only on the run's seed, the block's name and k (not on the ensemble size).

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

    def __init__(self, mean: float = 0.0, std: float = 1.0, kind: str = "gaussian"):
        self.mean = check_finite(self, "mean", mean)
        self.std = check_nonnegative(self, "std", std)
        self.kind = check_choice(self, "kind", kind, self.KINDS)

    def init(self, n, rng: MemberStreams):
        if self.kind == "gaussian":
            src = rng.noise_source(self.std)
        else:
            a = math.sqrt(3.0) * self.std
            src = _ChunkedUniform(rng.generators, -a, a)
        return _NoiseState(src, scalar=(n == 1))

    def scalar_output(self, t, x):
        return self.mean + x.cur

    def output(self, t, x):
        return self.mean + x.cur

    def scalar_update(self, t, x):
        x.cur = x.next_scalar()
        return x

    def update(self, t, x):
        x.cur = x.src.next()
        return x
