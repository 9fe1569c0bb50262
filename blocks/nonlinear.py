"""Nonlinear blocks: Saturation, Quantizer, DeadZone, RateLimiter, Switch, Abs, MinMax.

Every block is written once, as kernels over one member (the compiled contract of ``sim/block.py``): plain float
arithmetic that selects among exactly computed candidates (a bound, the input, ``x + step``). Only the
RateLimiter has state.
"""

import math
from collections import namedtuple

import numpy as np

from sim.block import MAX_INPUTS, Block, Port, check_choice, check_finite, check_int, check_positive

#: floats at or beyond this magnitude are integers (the Quantizer's rounding leaves them as they are)
_TWO52 = 4503599627370496.0

__all__ = ["Saturation", "Quantizer", "DeadZone", "RateLimiter", "Switch", "Abs", "MinMax"]


SaturationParams = namedtuple("SaturationParams", "lower upper")


def saturation_output(t, x, p, u):
    return p.lower if u < p.lower else (p.upper if u > p.upper else u)


class Saturation(Block):
    """Limits its input to [lower, upper].

    ``y_k = lower if u_k < lower; upper if u_k > upper; else u_k``.

    Parameters
    ----------
    lower : float
        Lower limit, in the signal's unit (may be -inf).
    upper : float
        Upper limit, in the signal's unit (may be inf; lower <= upper).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(saturation_output)

    def __init__(self, lower: float = -1.0, upper: float = 1.0):
        self.lower = check_finite(self, "lower", lower, allow_inf=True)
        self.upper = check_finite(self, "upper", upper, allow_inf=True)
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got {self.lower:g} > {self.upper:g}")

    def params(self):
        return SaturationParams(lower=self.lower, upper=self.upper)


QuantizerParams = namedtuple("QuantizerParams", "interval origin")


def quantizer_output(t, x, p, u):
    origin, interval = p.origin, p.interval
    v = (u - origin) / interval
    if math.isnan(v) or math.isinf(v):
        return u                     # inf or nan passes through (the engine's guard reports it)
    if abs(v) >= _TWO52:
        return origin + interval * v     # already an integer
    r = float(math.floor(v))         # v - floor(v) is exact, so the tie test is exact
    d = v - r
    if d > 0.5 or (d == 0.5 and v > 0.0):
        r = r + 1.0
    return origin + interval * r


class Quantizer(Block):
    """Rounds its input to the nearest point of the grid ``origin + interval * j`` (j integer).

    ``y_k = origin + interval * round((u_k - origin) / interval)``, ``round`` to nearest with ties away from
    zero (as MATLAB/Simulink ``round``: 0.5 -> 1, -0.5 -> -1). (The grid's shift is called ``origin``, not
    ``offset``: ``offset`` is every block's first tick.)

    Parameters
    ----------
    interval : float
        Quantization step, in the signal's unit (> 0).
    origin : float
        A grid point (the grid is shifted by it), in the signal's unit.
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(quantizer_output)

    def __init__(self, interval: float = 1.0, origin: float = 0.0):
        self.interval = check_positive(self, "interval", interval)
        self.origin = check_finite(self, "origin", origin)

    def params(self):
        return QuantizerParams(interval=self.interval, origin=self.origin)


DeadZoneParams = namedtuple("DeadZoneParams", "lower upper")


def dead_zone_output(t, x, p, u):
    if u > p.upper:
        return u - p.upper
    if u < p.lower:
        return u - p.lower
    return 0.0


class DeadZone(Block):
    """Zero output inside [lower, upper], shifted input outside (as Simulink's Dead Zone).

    ``y_k = u_k - upper if u_k > upper; u_k - lower if u_k < lower; else 0``.

    Parameters
    ----------
    lower : float
        Start of the dead zone, in the signal's unit.
    upper : float
        End of the dead zone, in the signal's unit (lower <= upper).
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(dead_zone_output)

    def __init__(self, lower: float = -0.5, upper: float = 0.5):
        self.lower = check_finite(self, "lower", lower)
        self.upper = check_finite(self, "upper", upper)
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got {self.lower:g} > {self.upper:g}")

    def params(self):
        return DeadZoneParams(lower=self.lower, upper=self.upper)


RateLimiterParams = namedtuple("RateLimiterParams", "up down")
Y_PREV = 0


def rate_limiter_output(t, x, p, u):
    xp, up, down = x[Y_PREV], p.up, p.down
    d = u - xp
    return xp + down if d < down else (xp + up if d > up else u)


def rate_limiter_update(t, x, p, u):
    xp, up, down = x[Y_PREV], p.up, p.down
    d = u - xp
    x[Y_PREV] = xp + down if d < down else (xp + up if d > up else u)


class RateLimiter(Block):
    """Limits the rate of change of its input.

    With ``dt`` the block's sample time and ``x_k = y_{k-1}`` (``x_0 = initial``):
    ``y_k = x_k + falling*dt if u_k - x_k < falling*dt; x_k + rising*dt if u_k - x_k > rising*dt; else u_k``;
    ``x_{k+1} = y_k``. Feedthrough from ``u``. State: ``y_prev`` (x_k).

    Parameters
    ----------
    rising : float
        Largest rate of increase, signal unit per s (>= 0, may be inf).
    falling : float
        Largest rate of decrease, signal unit per s, as a negative number (<= 0, may be -inf), as in Simulink.
    initial : float
        The previous output assumed at the first tick, ``y_{-1}``.
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ("y_prev",)
    output_kernel = staticmethod(rate_limiter_output)
    update_kernel = staticmethod(rate_limiter_update)

    def __init__(self, rising: float = 1.0, falling: float = -1.0, initial: float = 0.0):
        self.rising = check_finite(self, "rising", rising, allow_inf=True)
        self.falling = check_finite(self, "falling", falling, allow_inf=True)
        if self.rising < 0:
            raise self.error(f"rising must be >= 0, got {self.rising:g}")
        if self.falling > 0:
            raise self.error(f"falling must be <= 0 (a negative slew rate, as in Simulink), got {self.falling:g}")
        self.initial = check_finite(self, "initial", initial)
        self._up = self._down = None

    def configure(self, dt):
        self._up = self.rising * dt
        self._down = self.falling * dt

    def params(self):
        if self._up is None:
            raise self.error("configure(dt) must be called before running the block")
        return RateLimiterParams(up=float(self._up), down=float(self._down))

    def init(self, n, rng=None):
        return np.full((n, 1), self.initial)


#: mode: the index of the criterion in Switch.CRITERIA
SwitchParams = namedtuple("SwitchParams", "threshold mode")


def switch_output(t, x, p, u1, control, u2):
    m = p.mode
    if m == 0:
        return u1 if control >= p.threshold else u2
    if m == 1:
        return u1 if control > p.threshold else u2
    return u1 if control != 0 else u2


class Switch(Block):
    """Passes ``u1`` or ``u2`` depending on ``control`` (Simulink's Switch, inputs in its order).

    ``y_k = u1_k if criterion(control_k) else u2_k``, with criterion 'control >= threshold' (default),
    'control > threshold' or 'control != 0'. Input order: u1, control, u2.

    Parameters
    ----------
    threshold : float
        The threshold the control input is compared with.
    criterion : str
        'control >= threshold', 'control > threshold' or 'control != 0'.
    """

    inputs = {"u1": Port(), "control": Port(), "u2": Port()}
    outputs = {"y": Port(feedthrough=("u1", "control", "u2"))}
    state_names = ()
    output_kernel = staticmethod(switch_output)
    CRITERIA = ("control >= threshold", "control > threshold", "control != 0")

    def __init__(self, threshold: float = 0.0, criterion: str = "control >= threshold"):
        self.threshold = check_finite(self, "threshold", threshold)
        self.criterion = check_choice(self, "criterion", criterion, self.CRITERIA)
        self._mode = self.CRITERIA.index(self.criterion)

    def params(self):
        return SwitchParams(threshold=self.threshold, mode=self._mode)


AbsParams = namedtuple("AbsParams", "")


def abs_output(t, x, p, u):
    return abs(u)


class Abs(Block):
    """Absolute value.

    ``y_k = |u_k|``.
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}
    state_names = ()
    output_kernel = staticmethod(abs_output)

    def __init__(self):
        pass

    def params(self):
        return AbsParams()


MinMaxParams = namedtuple("MinMaxParams", "is_min")


def minmax_output(t, x, p, *u):
    y = u[0]
    if p.is_min:
        for i in range(1, len(u)):
            if u[i] < y:
                y = u[i]
    else:
        for i in range(1, len(u)):
            if u[i] > y:
                y = u[i]
    return y


def minmax2_output(t, x, p, u1, u2):
    if p.is_min:
        return u2 if u2 < u1 else u1
    return u2 if u2 > u1 else u1


class MinMax(Block):
    """Smallest or largest of its inputs.

    ``y_k = min(u1_k, ..., un_k)`` (``function: min``) or ``max(...)`` (``function: max``). Inputs u1 .. un.

    Parameters
    ----------
    function : str
        'min' or 'max'.
    n_inputs : int
        Number of inputs (1 .. 10,000).
    """

    outputs = {"y": Port()}
    state_names = ()
    output_kernel = staticmethod(minmax_output)

    def __init__(self, function: str = "min", n_inputs: int = 2):
        self.function = check_choice(self, "function", function, ("min", "max"))
        self.n_inputs = check_int(self, "n_inputs", n_inputs, minimum=1, maximum=MAX_INPUTS, unit="inputs")
        names = tuple(f"u{i + 1}" for i in range(self.n_inputs))
        self.inputs = {nm: Port() for nm in names}
        self.outputs = {"y": Port(feedthrough=names)}
        self._lt = self.function == "min"
        if self.n_inputs == 2:
            self.output_kernel = minmax2_output

    def params(self):
        return MinMaxParams(is_min=self._lt)
