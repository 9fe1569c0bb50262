"""Test waveforms: Sine, Chirp (a linear swept sine) and DisturbanceStep (a load-disturbance pulse).

Like the sources of ``blocks/sources.py``, every block here has no inputs, one output ``y`` without feedthrough and
no state, and is a function of the tick time ``t`` only (``t_k = k*dt``, in seconds), written once as a kernel over
one member (the compiled contract of ``sim/block.py``). Edges at a given time (the Chirp's window, the
DisturbanceStep's start and stop) fire at the first tick with ``t >= edge - 1e-6*dt``, the tolerance of
``blocks/sources.py``, so an edge at a whole number of samples never fires a tick late through round-off in
``k*dt``.

The sines are evaluated with ``math.sin`` of the phase as written in each docstring. A frequency above the Nyquist
frequency ``1/(2*dt)`` is not refused, but it aliases: the samples are those of a lower frequency.
"""

import math
from collections import namedtuple

from blocks.sources import _EDGE_TOL
from sim.block import Block, Port, check_finite, check_nonnegative, check_positive

__all__ = ["Sine", "Chirp", "DisturbanceStep"]


# ---------------------------------------------------------------------- kernels (one member; see sim/block.py)
#: w = 2*pi*frequency (rad/s)
SineParams = namedtuple("SineParams", "amplitude w phase bias")


def sine_output(t, x, p):
    return p.bias + p.amplitude * math.sin(p.w * t + p.phase)


#: on/off: the window's edges with the tolerance; two_pi = 2*pi; half_rate = (f1 - f0) / (2*duration) (Hz/s)
ChirpParams = namedtuple("ChirpParams", "start on off amplitude bias two_pi f0 half_rate")


def chirp_output(t, x, p):
    if t < p.on or t >= p.off:
        return p.bias
    tau = t - p.start
    if tau < 0.0:                  # a tick within the edge tolerance before start_time: the sweep's first sample
        tau = 0.0
    return p.bias + p.amplitude * math.sin(p.two_pi * (tau * (p.f0 + p.half_rate * tau)))


#: on/off: start and stop with the edge tolerance (off = inf: no stop)
DisturbanceStepParams = namedtuple("DisturbanceStepParams", "on off size")


def disturbance_step_output(t, x, p):
    return p.size if (t >= p.on and t < p.off) else 0.0


# ---------------------------------------------------------------------- blocks
class Sine(Block):
    """A sine wave.

    ``y_k = bias + amplitude * sin(2*pi*frequency*t_k + phase)``, with ``t_k = k*dt`` in seconds (computed as
    ``bias + amplitude*sin(w*t_k + phase)``, ``w = 2*pi*frequency``). No inputs, no feedthrough, no state.

    Parameters
    ----------
    amplitude : float
        Peak value above the bias, in the signal's unit.
    frequency : float
        Frequency, Hz (>= 0; 0 gives the constant bias + amplitude*sin(phase)).
    phase : float
        Phase at t = 0, rad.
    bias : float
        Offset added to the sine, in the signal's unit.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(sine_output)

    def __init__(self, amplitude: float = 1.0, frequency: float = 1.0, phase: float = 0.0, bias: float = 0.0):
        self.amplitude = check_finite(self, "amplitude", amplitude)
        self.frequency = check_nonnegative(self, "frequency", frequency)
        self.phase = check_finite(self, "phase", phase)
        self.bias = check_finite(self, "bias", bias)

    def params(self):
        return SineParams(amplitude=self.amplitude, w=float(2.0 * math.pi * self.frequency), phase=self.phase,
                          bias=self.bias)


class Chirp(Block):
    """A linear swept sine (chirp) from ``f0`` to ``f1`` Hz over ``duration`` s, starting at ``start_time``.

    With ``tau = t_k - start_time`` and ``T = duration``: inside the window ``0 <= tau < T`` (edges with the
    module's round-off tolerance)::

        y_k = bias + amplitude * sin(phi(tau)),   phi(tau) = 2*pi*(f0*tau + (f1 - f0)/(2*T) * tau**2)

    (computed as ``2*pi*(tau*(f0 + half_rate*tau))``, ``half_rate = (f1 - f0)/(2*T)``), so the instantaneous
    frequency ``phi'(tau)/(2*pi) = f0 + (f1 - f0)*tau/T`` rises (or falls) linearly from f0 at the start to f1 at
    the end, and the sweep starts at phase 0 (``y = bias``). Outside the window (before ``start_time`` and from
    ``start_time + duration`` on) ``y_k = bias``: the chirp is a test signal of finite length, after which the
    system under test settles. No inputs, no feedthrough, no state.

    Parameters
    ----------
    f0 : float
        Frequency at the start of the sweep, Hz (>= 0).
    f1 : float
        Frequency at the end of the sweep, Hz (>= 0; below f0 sweeps downwards).
    duration : float
        Length of the sweep, s (> 0).
    start_time : float
        Time at which the sweep starts, s.
    amplitude : float
        Peak value above the bias, in the signal's unit.
    bias : float
        Offset added to the sweep, and the output outside it, in the signal's unit.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(chirp_output)

    def __init__(self, f0: float = 0.1, f1: float = 10.0, duration: float = 10.0, start_time: float = 0.0,
                 amplitude: float = 1.0, bias: float = 0.0):
        self.f0 = check_nonnegative(self, "f0", f0)
        self.f1 = check_nonnegative(self, "f1", f1)
        self.duration = check_positive(self, "duration", duration)
        self.start_time = check_finite(self, "start_time", start_time)
        self.amplitude = check_finite(self, "amplitude", amplitude)
        self.bias = check_finite(self, "bias", bias)
        self._tol = 0.0

    def configure(self, dt):
        self._tol = _EDGE_TOL * dt

    def params(self):
        end = self.start_time + self.duration
        return ChirpParams(start=self.start_time, on=float(self.start_time - self._tol), off=float(end - self._tol),
                           amplitude=self.amplitude, bias=self.bias, two_pi=float(2.0 * math.pi), f0=self.f0,
                           half_rate=float((self.f1 - self.f0) / (2.0 * self.duration)))


class DisturbanceStep(Block):
    """A load-disturbance pulse: 0 before ``start``, ``size`` from ``start`` until ``stop``, 0 again after.

    ``y_k = size`` for ``start <= t_k < stop``, else ``y_k = 0`` (edges with the module's round-off tolerance);
    ``stop`` None (the default) keeps the disturbance on for ever, a plain step of height ``size`` at ``start``.
    It replaces two Steps and a Sum. No inputs, no feedthrough, no state.

    Parameters
    ----------
    start : float
        Time at which the disturbance starts, s.
    size : float
        Value while the disturbance acts, in the signal's unit (negative for a load that pulls the other way).
    stop : float or None
        Time at which it ends, s (> start); None: it never ends.
    """

    inputs: dict = {}
    outputs = {"y": Port(feedthrough=())}
    state_names = ()
    output_kernel = staticmethod(disturbance_step_output)

    def __init__(self, start: float = 0.0, size: float = 1.0, stop: float | None = None):
        self.start = check_finite(self, "start", start)
        self.size = check_finite(self, "size", size)
        if stop is None:
            self.stop = None
        else:
            self.stop = check_finite(self, "stop", stop)
            if not self.stop > self.start:
                raise self.error(f"stop must be > start (or None for no end), got stop={self.stop:g} <= "
                                 f"start={self.start:g}")
        self._tol = 0.0

    def configure(self, dt):
        self._tol = _EDGE_TOL * dt

    def params(self):
        off = math.inf if self.stop is None else self.stop - self._tol
        return DisturbanceStepParams(on=float(self.start - self._tol), off=float(off), size=self.size)
