"""Nonlinear blocks: Saturation, Quantizer, DeadZone, RateLimiter, Switch, Abs, MinMax.

Each block has a ``scalar_*`` kernel in plain Python float arithmetic (used for a single run) and an array kernel
(numpy, for ensembles) that returns bit-identical values member by member: both select among the same exactly
computed candidates (a bound, the input, ``x + step``), never different formulas.
"""

import math

import numpy as np

from sim.block import Block, MemberStreams, Port, check_choice, check_finite, check_int, check_positive

__all__ = ["Saturation", "Quantizer", "DeadZone", "RateLimiter", "Switch", "Abs", "MinMax"]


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

    def __init__(self, lower: float = -1.0, upper: float = 1.0):
        self.lower = check_finite(self, "lower", lower, allow_inf=True)
        self.upper = check_finite(self, "upper", upper, allow_inf=True)
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got {self.lower:g} > {self.upper:g}")

    def scalar_output(self, t, x, u):
        lo, hi = self.lower, self.upper
        return lo if u < lo else (hi if u > hi else u)

    def output(self, t, x, u):
        return np.minimum(np.maximum(u, self.lower), self.upper)   # np.clip costs twice as much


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

    def __init__(self, interval: float = 1.0, origin: float = 0.0):
        self.interval = check_positive(self, "interval", interval)
        self.origin = check_finite(self, "origin", origin)

    def scalar_output(self, t, x, u):
        v = (u - self.origin) / self.interval
        try:
            r = math.floor(v)        # v - floor(v) is exact, so the tie test is exact
        except (OverflowError, ValueError):
            return u                 # inf or nan passes through (the engine's guard reports it), as in numpy
        d = v - r
        if d > 0.5 or (d == 0.5 and v > 0.0):
            r += 1
        return self.origin + self.interval * float(r)

    def output(self, t, x, u):
        v = (u - self.origin) / self.interval
        r = np.floor(v)
        d = v - r
        r = r + ((d > 0.5) | ((d == 0.5) & (v > 0.0)))
        return self.origin + self.interval * r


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

    def __init__(self, lower: float = -0.5, upper: float = 0.5):
        self.lower = check_finite(self, "lower", lower)
        self.upper = check_finite(self, "upper", upper)
        if self.lower > self.upper:
            raise self.error(f"lower must be <= upper, got {self.lower:g} > {self.upper:g}")

    def scalar_output(self, t, x, u):
        if u > self.upper:
            return u - self.upper
        if u < self.lower:
            return u - self.lower
        return 0.0

    def output(self, t, x, u):
        return np.where(u > self.upper, u - self.upper, np.where(u < self.lower, u - self.lower, 0.0))


class RateLimiter(Block):
    """Limits the rate of change of its input.

    With ``dt`` the block's sample time and ``x_k = y_{k-1}`` (``x_0 = initial``):
    ``y_k = x_k + falling*dt if u_k - x_k < falling*dt; x_k + rising*dt if u_k - x_k > rising*dt; else u_k``;
    ``x_{k+1} = y_k``. Feedthrough from ``u``.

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

    def init(self, n, rng: MemberStreams):
        return self.initial if n == 1 else np.full(n, self.initial)

    def scalar_output(self, t, x, u):
        d = u - x
        return x + self._down if d < self._down else (x + self._up if d > self._up else u)

    scalar_update = scalar_output

    def output(self, t, x, u):
        d = u - x
        return np.where(d < self._down, x + self._down, np.where(d > self._up, x + self._up, u))

    update = output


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
    CRITERIA = ("control >= threshold", "control > threshold", "control != 0")

    def __init__(self, threshold: float = 0.0, criterion: str = "control >= threshold"):
        self.threshold = check_finite(self, "threshold", threshold)
        self.criterion = check_choice(self, "criterion", criterion, self.CRITERIA)
        self._mode = self.CRITERIA.index(self.criterion)

    def scalar_output(self, t, x, u1, control, u2):
        m = self._mode
        if m == 0:
            return u1 if control >= self.threshold else u2
        if m == 1:
            return u1 if control > self.threshold else u2
        return u1 if control != 0 else u2

    def output(self, t, x, u1, control, u2):
        if not isinstance(control, np.ndarray):
            return self.scalar_output(t, x, u1, control, u2)
        m = self._mode
        cond = control >= self.threshold if m == 0 else (control > self.threshold if m == 1 else control != 0)
        return np.where(cond, u1, u2)


class Abs(Block):
    """Absolute value.

    ``y_k = |u_k|``.
    """

    inputs = {"u": Port()}
    outputs = {"y": Port(feedthrough=("u",))}

    def __init__(self):
        pass

    def scalar_output(self, t, x, u):
        return abs(u)

    def output(self, t, x, u):
        return np.abs(u)


class MinMax(Block):
    """Smallest or largest of its inputs.

    ``y_k = min(u1_k, ..., un_k)`` (``function: min``) or ``max(...)`` (``function: max``). Inputs u1 .. un.

    Parameters
    ----------
    function : str
        'min' or 'max'.
    n_inputs : int
        Number of inputs (>= 1).
    """

    outputs = {"y": Port()}

    def __init__(self, function: str = "min", n_inputs: int = 2):
        self.function = check_choice(self, "function", function, ("min", "max"))
        self.n_inputs = check_int(self, "n_inputs", n_inputs, minimum=1)
        names = tuple(f"u{i + 1}" for i in range(self.n_inputs))
        self.inputs = {nm: Port() for nm in names}
        self.outputs = {"y": Port(feedthrough=names)}
        self._lt = self.function == "min"

    def scalar_output(self, t, x, *u):
        y = u[0]
        if self._lt:
            for v in u[1:]:
                if v < y:
                    y = v
        else:
            for v in u[1:]:
                if v > y:
                    y = v
        return y

    def output(self, t, x, *u):
        y = u[0]
        for v in u[1:]:
            y = np.where(v < y, v, y) if self._lt else np.where(v > y, v, y)
        return y
