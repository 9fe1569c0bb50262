"""Plant models from experiments on the nonlinear diagram: a step test fitted to simple models, a relay test.

Where linearization says nothing useful (a self-locking screw at rest has zero small-signal gain; an encoder
quantizes small changes away), practitioners identify the loop from an experiment. Both experiments here replace
one PID block by a probe with the same ports and run the diagram as it is, everything else unchanged:

- :func:`step_test`: the probe outputs u = u0 before ``t0`` and u0 + amplitude after it (the loop is open);
  the value arriving at the PID's input ``y`` is recorded and :func:`fit_step` fits, by scipy's least squares,
  a first-order-plus-dead-time model K e^{-Ls}/(Ts + 1), a second-order one K e^{-Ls}/((T1 s + 1)(T2 s + 1)) and
  an integrating one Kv e^{-Ls}/(s (Ts + 1)), and picks one (see :func:`fit_step`).
- :func:`relay_test` (Astrom and Hagglund 1984): the probe is a relay u = u0 + d sign(r - y) (with optional
  hysteresis eps). The loop settles into a limit cycle at about the ultimate period Tu; with the oscillation's
  first harmonics of y and u, Ku = 1/|Y1/U1| (the describing function 4 d / (pi sqrt(a^2 - eps^2)) is kept too).

Models are :class:`PlantModel`: a continuous rational part plus a dead time, and its discrete equivalent at the
diagram's step (zero-order hold of the rational part, the dead time rounded to whole samples), which is what the
tuning rules and the analysis of :mod:`sim.tune` use.
"""

from __future__ import annotations

import copy
import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from .block import Block, Port
from .diagram import Diagram
from .engine import run
from .errors import UserError
from .linearize import Delayed, find_block, freqresp

__all__ = ["PlantModel", "step_test", "fit_step", "relay_test", "RelayResult", "StepExperiment",
           "replace_block", "ultimate_point", "sampling_made_ultimate_point", "discrete_model", "DELAY_STATES_MAX",
           "NEGLIGIBLE_DEAD_TIME", "negligible_dead_time"]


# ---------------------------------------------------------------------- models
@dataclass
class PlantModel:
    """A plant model: ``kind`` (fopdt, sopdt, integrating, linearized, nominal), its parameters, its systems.

    ``params`` holds K (gain, output unit per input unit), T or T1/T2 (time constants, s), Kv (integrating gain,
    output unit per input unit per s) and L (dead time, s) as they apply. ``sysd`` is the discrete model at the
    loop's step ``dt``: a StateSpace, or a :class:`sim.linearize.Delayed` when the dead time is longer than
    :data:`DELAY_STATES_MAX` samples; ``sysc`` the continuous rational part (None for a linearized model) and
    ``delay`` L.
    """

    kind: str
    params: dict
    dt: float
    sysd: object
    sysc: object = None
    delay: float = 0.0
    source: str = ""
    fit: dict = field(default_factory=dict)      # experiment data and the model's response, for reports

    def describe(self) -> str:
        """The model as text; a dead time of 0 (see :data:`NEGLIGIBLE_DEAD_TIME`) prints no factor e^(-L s)."""
        p = self.params
        dead = _delay_text(p.get("L", self.delay))
        if self.kind == "fopdt":
            return f"{p['K']:.4g}{dead} / ({p['T']:.4g} s + 1)"
        if self.kind == "sopdt":
            return f"{p['K']:.4g}{dead} / (({p['T1']:.4g} s + 1)({p['T2']:.4g} s + 1))"
        if self.kind == "integrating":
            return f"{p['Kv']:.4g}{dead} / (s ({p['T']:.4g} s + 1))"
        if self.sysc is not None:
            return _tf_text(self.sysc) + _delay_text(self.delay)
        return f"discrete model with {self.sysd.nstates} states at dt = {self.dt:g} s"


def _delay_text(L: float) -> str:
    return f" e^(-{L:.4g} s)" if L else ""


#: a fitted dead time under this share of the sample time is none: it is set to exactly 0 (model, fits, text).
#: On delay-free data a fit leaves L at the optimizer's resolution, not at 0: 2e-21 to 2.1e-6 s at 1 ms
#: (2.1e-3 of a sample; tests/test_tune.py). Zeroing below a hundredth of a sample changes nothing else: the
#: discrete model rounds the dead time to whole samples anyway, and the step rules add the zero-order hold's
#: half sample to L, so the L they see moves by under 2 %, where the artefact itself moved it by 0.4 % at most.
NEGLIGIBLE_DEAD_TIME = 0.01


def negligible_dead_time(L: float, dt: float) -> float:
    """``L``, or exactly 0.0 when it is under :data:`NEGLIGIBLE_DEAD_TIME` samples of ``dt`` (a fit's artefact)."""
    return 0.0 if abs(L) < NEGLIGIBLE_DEAD_TIME * dt else float(L)


def _tf_text(sys) -> str:
    import control
    tf = control.tf(sys)
    num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
    def poly(c):
        n = len(c) - 1
        terms = []
        for i, a in enumerate(c):
            if a == 0:
                continue
            pw = n - i
            terms.append(f"{a:.4g}" + ("" if pw == 0 else " s" if pw == 1 else f" s^{pw}"))
        return " + ".join(terms) or "0"
    return f"({poly(num)}) / ({poly(den)})"


#: dead times up to this many samples are realized as states; a longer one stays the exact factor z^-d
#: (:class:`sim.linearize.Delayed`), so the tuner's frequency responses cost nothing extra per sample of delay
DELAY_STATES_MAX = 16


def discrete_model(sysc, delay: float, dt: float, realize_up_to: float = math.inf):
    """Zero-order-hold discretization of ``sysc`` at ``dt`` in series with d = round(delay/dt) sample delays.

    A StateSpace with the d delays as shift states when d <= ``realize_up_to`` (default: always), else a
    :class:`sim.linearize.Delayed` (the rational part and d): the same transfer function.
    """
    import control
    P = Delayed(control.c2d(control.ss(sysc), dt, "zoh"), int(round(max(delay, 0.0) / dt)))
    return P.realization() if P.d <= realize_up_to else P


def model_from_params(kind: str, params: dict, dt: float, source: str = "", fit=None) -> PlantModel:
    import control
    if kind == "fopdt":
        sysc = control.tf([params["K"]], [params["T"], 1.0])
    elif kind == "sopdt":
        sysc = control.tf([params["K"]], np.polymul([params["T1"], 1.0], [params["T2"], 1.0]))
    elif kind == "integrating":
        sysc = control.tf([params["Kv"]], [params["T"], 1.0, 0.0])
    else:
        raise ValueError(kind)
    params = dict(params)
    if "L" in params:
        params["L"] = negligible_dead_time(params["L"], dt)
    L = params.get("L", 0.0)
    return PlantModel(kind, params, dt, discrete_model(sysc, L, dt, DELAY_STATES_MAX), sysc, L, source,
                      fit or {})


# ---------------------------------------------------------------------- the probe
#: the probe's params: mode 0 = step (u0 until the edge t0 - 1e-6*dt, u0 + amp from it; before the edge the
#: replayed ``before[round(t/dt)]`` when has_before), mode 1 = relay (u0 + amp*side, hysteresis eps)
ProbeParams = namedtuple("ProbeParams", "mode u0 amp edge dt eps has_before before")
SIDE = 0


def probe_output(t, x, p, r, y, *rest):
    if p.mode == 0:
        if t >= p.edge:
            return p.u0 + p.amp
        if p.has_before:
            return float(p.before[min(int(round(t / p.dt)), p.before.size - 1)])
        return p.u0
    e = r - y
    side = 1.0 if e > p.eps else (-1.0 if e < -p.eps else x[SIDE])
    return p.u0 + p.amp * side


def probe_update(t, x, p, r, y, *rest):
    e = r - y
    if e > p.eps:
        x[SIDE] = 1.0
    elif e < -p.eps:
        x[SIDE] = -1.0


class _Probe(Block):
    """Stands in for a PID block during an experiment: same inputs, output u from a step or a relay.

    State: ``side``, the relay's last side (+1 or -1; starts at +1)."""

    outputs = {"u": Port(feedthrough=("r", "y"))}
    state_names = ("side",)
    output_kernel = staticmethod(probe_output)
    update_kernel = staticmethod(probe_update)

    def __init__(self, pid, mode: str, u0: float, amplitude: float, t0: float = 0.0, hysteresis: float = 0.0,
                 before=None):
        self.inputs = dict(pid.inputs)
        self.name = pid.name
        self.mode, self.u0, self.amp, self.t0, self.eps = mode, float(u0), float(amplitude), float(t0), \
            float(hysteresis)
        # the PID's own output, tick by tick, replayed before the step (the loop reaches its operating point)
        self.before = None if before is None else np.ascontiguousarray(before, dtype=np.float64)
        self.dt = None

    def configure(self, dt):
        self.dt = dt

    def params(self):
        dt = float(self.dt)
        return ProbeParams(mode=0 if self.mode == "step" else 1, u0=self.u0, amp=self.amp,
                           edge=self.t0 - 1e-6 * dt, dt=dt, eps=self.eps, has_before=self.before is not None,
                           before=self.before if self.before is not None else np.zeros(0))

    def init(self, n, rng=None):
        return np.ones((n, 1))                # the relay's last side (+1 or -1)


def replace_block(diagram: Diagram, path: str, new: Block) -> Diagram:
    """A copy of ``diagram`` with the leaf block at dotted ``path`` replaced (other blocks are shared)."""
    parts = path.split(".")
    top = copy.copy(diagram)
    top.blocks = dict(diagram.blocks)
    node = top
    for name in parts[:-1]:
        sub = node.blocks.get(name)
        if not isinstance(sub, Diagram):
            raise UserError(f"no subsystem {name!r} on the path {path!r}")
        sub = copy.copy(sub)
        sub.blocks = dict(sub.blocks)
        node.blocks[name] = sub
        node = sub
    if parts[-1] not in node.blocks:
        raise UserError(f"no block {path!r} in the diagram")
    node.blocks[parts[-1]] = new
    return top


def _pid_and_measurement(diagram: Diagram, pid_path: str):
    pid = find_block(diagram, pid_path)
    if type(pid).type_name() != "PID":
        raise UserError(f"block {pid_path!r} is a {type(pid).type_name()}, not a PID")
    flat = diagram.flatten()
    src = flat.drivers.get(f"{pid_path}.y")
    if src is None:
        raise UserError(f"PID {pid_path}: its input y is not wired, so it closes no loop")
    return pid, src, flat.drivers.get(f"{pid_path}.r")


def _default_amplitude(pid, fraction: float) -> float:
    lim = min(abs(pid.lower), abs(pid.upper))
    return fraction * lim if math.isfinite(lim) and lim > 0 else 1.0


# ---------------------------------------------------------------------- step test
@dataclass
class StepExperiment:
    t: np.ndarray           # s, from the start of the run
    u: np.ndarray
    y: np.ndarray
    t0: float
    u0: float
    amplitude: float
    signal: str             # the measured signal


def step_test(diagram: Diagram, pid_path: str, amplitude: float | None = None, u0: float = 0.0,
              t0: float | None = None, duration: float | None = None, at: float | None = None) -> StepExperiment:
    """Open the loop at PID ``pid_path`` and apply a step of its output; record what arrives at its ``y``.

    Defaults: amplitude a third of the PID's smaller output limit (1 without limits), u0 = 0, duration the
    diagram's, step time t0 = a tenth of it. With ``at`` (s) the step starts from the operating point there: the
    diagram's own run gives the PID's output u(t), the probe replays it until ``at`` (so phases, contacts and
    states are those of the run) and then holds u0 = u(at) + amplitude; t0 = ``at``.
    """
    pid, src, _ = _pid_and_measurement(diagram, pid_path)
    duration = diagram.duration if duration is None else float(duration)
    amplitude = _default_amplitude(pid, 1.0 / 3.0) if amplitude is None else float(amplitude)
    if not (math.isfinite(amplitude) and amplitude != 0.0):
        raise UserError(f"step amplitude must be a non-zero number, got {amplitude}")
    before = None
    if at is not None:
        if not 0.0 < at < duration:
            raise UserError(f"at {at:g}: the step test's operating point must lie inside the run (0, {duration:g}) s")
        own = run(diagram, duration=duration, log=[f"{pid_path}.u"])
        before = np.asarray(own[f"{pid_path}.u"], float)
        t0 = float(at)
        u0 = float(before[min(int(round(t0 / diagram.dt)), before.size - 1)])
    t0 = 0.1 * duration if t0 is None else float(t0)
    probe = _Probe(pid, "step", u0, amplitude, t0, before=before)
    res = run(replace_block(diagram, pid_path, probe), duration=duration, log=[src, f"{pid_path}.u"])
    return StepExperiment(res.t, np.asarray(res[f"{pid_path}.u"], float), np.asarray(res[src], float), t0, u0,
                          amplitude, src)


def _shape_fopdt(tau, K, T, L):
    s = np.clip(tau - L, 0.0, None)
    return K * (1.0 - np.exp(-s / T))


def _shape_sopdt(tau, K, T1, T2, L):
    s = np.clip(tau - L, 0.0, None)
    if abs(T1 - T2) < 1e-7 * max(T1, T2):
        T = 0.5 * (T1 + T2)
        return K * (1.0 - (1.0 + s / T) * np.exp(-s / T))
    return K * (1.0 - (T1 * np.exp(-s / T1) - T2 * np.exp(-s / T2)) / (T1 - T2))


def _shape_integrating(tau, Kv, T, L):
    s = np.clip(tau - L, 0.0, None)
    return Kv * (s - T * (1.0 - np.exp(-s / T)))


def _shape_first_order(tau, b, a, L):
    """b e^{-Ls}/(s - a): stable (a < 0), integrating (a = 0) or unstable (a > 0)."""
    s = np.clip(tau - L, 0.0, None)
    if abs(a) * (s.max() if s.size else 0.0) < 1e-9:
        return b * s
    return b / a * np.expm1(a * s)


def fit_step(exp: StepExperiment, structure: str = "auto") -> PlantModel:
    """Fit the step experiment; ``structure`` fopdt | sopdt | integrating | auto.

    auto: an unstable first-order fit (pole a with a*t_end > 1 and a better residual) is refused as an unstable
    plant; a response still moving at the end (slope over the last fifth > 5 % of its range per that fifth's
    duration... i.e. not settled) gets the integrating model; otherwise the second-order model if it reduces the
    RMS residual by more than 30 %, else the first-order one. Every fit is kept in ``model.fit['fits']``.
    """
    from scipy.optimize import least_squares
    dt = float(exp.t[1] - exp.t[0]) if exp.t.size > 1 else 1e-3
    after = exp.t >= exp.t0 - 1e-9
    tau = exp.t[after] - exp.t[after][0]
    i0 = int(np.argmax(after))
    y0 = exp.y[i0]
    dy = (exp.y[after] - y0) / exp.amplitude
    if tau.size < 10:
        raise UserError("the step test is too short to fit a model (fewer than 10 samples after the step)")
    span = float(np.max(np.abs(dy)))
    if not span > 0:
        raise UserError(f"the step test shows no response on {exp.signal} (the loop has zero gain there: a stuck "
                        f"actuator, a dead zone, or the wrong signal)")
    stop = _hard_stop(dy, dt)
    if stop is not None:                 # the response ran into a limit: what follows says nothing of the plant
        tau, dy = tau[:stop], dy[:stop]
    t_end = float(tau[-1])
    final = float(np.mean(dy[-max(3, dy.size // 20):]))
    # initial guesses from the curve
    crossed = np.flatnonzero(np.abs(dy) > 0.02 * span)
    L0 = float(tau[crossed[0]]) if crossed.size else 0.0
    hit63 = np.flatnonzero(np.abs(dy) >= 0.632 * abs(final)) if final else np.array([])
    T0 = max(float(tau[hit63[0]]) - L0, 2 * dt) if hit63.size else t_end / 3
    tail = tau >= 0.8 * t_end
    slope = float(np.polyfit(tau[tail], dy[tail], 1)[0]) if tail.sum() > 2 else 0.0
    fits = {}

    def run_fit(name, shape, x0, lo, hi):
        def resid(p):
            return shape(tau, *p) - dy
        try:
            sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", max_nfev=400)
        except ValueError:
            return
        x = sol.x.copy()
        x[-1] = negligible_dead_time(x[-1], dt)          # L, the last parameter of every shape
        rms = float(np.sqrt(np.mean(resid(x) ** 2)))
        fits[name] = {"params": x.tolist(), "rms": rms, "rel_rms": rms / span}

    Lmax = 0.9 * t_end
    run_fit("fopdt", _shape_fopdt, [final or span, T0, L0], [-np.inf, dt / 10, 0.0], [np.inf, 100 * t_end, Lmax])
    run_fit("sopdt", _shape_sopdt, [final or span, 0.7 * T0, 0.3 * T0, L0],
            [-np.inf, dt / 10, dt / 10, 0.0], [np.inf, 100 * t_end, 100 * t_end, Lmax])
    kv0 = slope if slope else span / t_end
    run_fit("integrating", _shape_integrating, [kv0, max(T0 / 3, dt), L0], [-np.inf, dt / 10, 0.0],
            [np.inf, 10 * t_end, Lmax])
    a_hi = 30.0 / t_end
    run_fit("first_order", _shape_first_order, [kv0, 0.0, L0], [-np.inf, -1e3 / dt, 0.0], [np.inf, a_hi, Lmax])
    if not fits:
        raise UserError("the step test could not be fitted by any model")
    fo = fits.get("first_order")
    if fo and fo["params"][1] * t_end > 1.0 and fo["rel_rms"] < 0.5 * min(
            f["rel_rms"] for k, f in fits.items() if k != "first_order"):
        raise UserError(f"the identified model is unstable (a pole at +{fo['params'][1]:.3g} 1/s: the step "
                        f"response of {exp.signal} grows exponentially); these tuning rules need a stable or "
                        f"integrating plant")
    if structure == "auto":
        settled = abs(slope) * (0.2 * t_end) < 0.05 * span
        if not settled and "integrating" in fits:
            structure = "integrating"
        elif "sopdt" in fits and "fopdt" in fits and fits["sopdt"]["rms"] < 0.7 * fits["fopdt"]["rms"]:
            structure = "sopdt"
        else:
            structure = "fopdt"
    if structure not in fits:
        raise UserError(f"no {structure} fit of the step test (known: fopdt, sopdt, integrating)")
    p = fits[structure]["params"]
    if structure == "fopdt":
        params = {"K": p[0], "T": p[1], "L": p[2]}
        yfit = _shape_fopdt(tau, *p)
    elif structure == "sopdt":
        T1, T2 = max(p[1], p[2]), min(p[1], p[2])
        params = {"K": p[0], "T1": T1, "T2": T2, "L": p[3]}
        yfit = _shape_sopdt(tau, *p)
    else:
        params = {"Kv": p[0], "T": p[1], "L": p[2]}
        yfit = _shape_integrating(tau, *p)
    fit = {"t": exp.t, "y": exp.y, "u": exp.u, "t0": exp.t0, "y0": y0, "amplitude": exp.amplitude,
           "tau": tau, "y_fit": y0 + exp.amplitude * yfit, "fits": fits, "signal": exp.signal,
           "rel_rms": fits[structure]["rel_rms"], "stop": None if stop is None else exp.t0 + float(tau[-1])}
    cut = "" if stop is None else (f"; fitted until t = {exp.t0 + float(tau[-1]):.4g} s, where {exp.signal} stops "
                                   f"dead at {exp.y[i0 + stop]:.4g} (a limit)")
    return model_from_params(structure, params, dt, f"step test on {exp.signal} "
                             f"(u {exp.u0:g} -> {exp.u0 + exp.amplitude:g} at t = {exp.t0:g} s{cut})", fit)


def _hard_stop(dy: np.ndarray, dt: float) -> int | None:
    """Where a step response runs into a limit (a joint's stop, a saturated sensor), or None.

    A limit stops the response dead: from some sample on the value never changes again, and just before it the
    response was still moving fast (over the 5 % of the window before, at least a quarter of its mean speed
    over the window). A response that settles, even quantized by an encoder, approaches its final value
    slowly and is not cut.
    """
    n = dy.size
    moving = np.flatnonzero(np.diff(dy) != 0)
    if not moving.size:
        return None
    k = int(moving[-1]) + 1                      # dy[k:] is constant
    if n - k < max(10, n // 20) or k < 20:
        return None
    w = max(5, n // 20)
    speed_before = abs(dy[k] - dy[max(0, k - w)]) / (min(w, k) * dt)
    mean_speed = np.max(np.abs(dy[:k + 1])) / (k * dt)
    return k + 1 if speed_before >= 0.25 * mean_speed else None


# ---------------------------------------------------------------------- relay test
@dataclass
class RelayResult:
    Ku: float
    Tu: float
    wu: float
    amplitude: float        # a, of y
    relay: float            # d
    hysteresis: float
    periods: int
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    signal: str
    Ku_df: float = math.nan          # the describing function's 4 d / (pi sqrt(a^2 - eps^2))
    phase_deg: float = math.nan      # arg(Y1/U1), deg: how close the cycle is to -180 deg

    def as_dict(self) -> dict:
        return {"Ku": self.Ku, "Tu": self.Tu, "wu": self.wu, "amplitude": self.amplitude, "relay": self.relay,
                "hysteresis": self.hysteresis, "periods": self.periods, "Ku_df": self.Ku_df,
                "phase_deg": self.phase_deg}


def relay_test(diagram: Diagram, pid_path: str, relay: float | None = None, hysteresis: float = 0.0,
               u0: float | None = None, duration: float | None = None, min_periods: int = 4) -> RelayResult:
    """Replace PID ``pid_path`` by a relay on its error and measure the limit cycle (Astrom-Hagglund).

    Ku is 1/|Y1/U1|, the first Fourier harmonics of y and u over whole periods of the cycle: a point of the
    frequency response near -180 deg (``phase_deg`` says how near). The describing function's estimate
    Ku_df = 4 d / (pi sqrt(a^2 - eps^2)) from the peak amplitude a is kept too; with some 20-30 samples per
    period (a fast loop at 1 kHz) the cycle is far from a sine and Ku_df reads 25-30 % low on the hand's position
    loop, while the harmonics match the model's |P| at the cycle's frequency within a few percent. A sampled relay
    switches only at samples, so the cycle lasts whole samples and sits near, not exactly at, -180 deg.

    The relay amplitude d defaults to the PID's smaller output limit (1 without limits); its bias u0 to the
    PID's output at the end of the diagram's own run (the steady state it holds there), so that the relay
    switches around the operating point. The cycle is measured
    over the second half of the relay's switchings: Tu is the mean time between upward switchings, a half the
    peak-to-peak of y over those whole periods.
    """
    pid, src, rsrc = _pid_and_measurement(diagram, pid_path)
    d = _default_amplitude(pid, 1.0) if relay is None else float(relay)
    if not (math.isfinite(d) and d > 0):
        raise UserError(f"relay amplitude must be > 0, got {relay}")
    eps = float(hysteresis)
    if not (math.isfinite(eps) and eps >= 0):
        raise UserError(f"relay hysteresis must be >= 0, got {hysteresis}")
    duration = diagram.duration if duration is None else float(duration)
    if u0 is None:
        u0 = float(np.asarray(run(diagram, log=[f"{pid_path}.u"])[f"{pid_path}.u"])[-1])
    probe = _Probe(pid, "relay", u0, d, hysteresis=eps)
    res = run(replace_block(diagram, pid_path, probe), duration=duration, log=[src, f"{pid_path}.u"])
    t, u, y = res.t, np.asarray(res[f"{pid_path}.u"], float), np.asarray(res[src], float)
    up = np.flatnonzero((u[1:] > u0) & (u[:-1] <= u0)) + 1          # upward switchings
    if up.size < 2 * min_periods + 1:
        raise UserError(f"the relay test on {pid_path} gave {max(up.size - 1, 0)} oscillation periods in "
                        f"{duration:g} s (need {2 * min_periods}): the loop does not oscillate; lengthen the run, "
                        f"raise the relay amplitude or check the loop's sign")
    use = up[up.size // 2:]
    periods = np.diff(t[use])
    Tu = float(np.mean(periods))
    if np.std(periods) > 0.25 * Tu:
        raise UserError(f"the relay oscillation on {pid_path} is not steady (periods {periods.min():.4g} to "
                        f"{periods.max():.4g} s); lengthen the run or add hysteresis above the noise")
    seg = slice(use[0], use[-1])
    a = 0.5 * float(np.max(y[seg]) - np.min(y[seg]))
    if not a > eps:
        raise UserError(f"the relay oscillation amplitude ({a:.3g}) is not above the hysteresis ({eps:.3g})")
    # first harmonics of u and y over the whole periods: a point of the frequency response at wu, more accurate
    # than the describing function's peak amplitude when the cycle is far from a sine
    wu = 2 * math.pi / Tu
    phase = np.exp(-1j * wu * t[seg])
    G1 = complex(np.sum((y[seg] - y[seg].mean()) * phase) / np.sum((u[seg] - u[seg].mean()) * phase))
    Ku_df = 4.0 * d / (math.pi * math.sqrt(a * a - eps * eps))
    return RelayResult(1.0 / abs(G1), Tu, wu, a, d, eps, int(periods.size), t, u, y, src, Ku_df,
                       math.degrees(np.angle(G1)))


# ---------------------------------------------------------------------- ultimate point of a model
def ultimate_point(sys, w_max: float | None = None, extra_delay: float = 0.0) -> tuple[float, float]:
    """(Ku, wu): the gain that puts the loop at the stability limit and the frequency where the phase is -180 deg.

    Found on the frequency response (continuous or discrete ``sys``, times e^{-j w extra_delay} when
    ``extra_delay`` s is given): the first crossing of -180 deg with the unwrapped phase, refined by bisection.
    Raises UserError if the phase never reaches -180 deg.
    """
    from scipy.optimize import brentq
    dt = sys.dt if sys.isdtime() else 0.0
    if w_max is None:
        w_max = math.pi / dt if dt else 1e4
    w = np.logspace(-4, math.log10(w_max), 4000)
    if dt:
        w = w[w < math.pi / dt * (1 - 1e-9)]

    import control
    if not isinstance(sys, Delayed):
        sys = control.ss(sys)

    def response(x):
        return freqresp(sys, x) * np.exp(-1j * np.asarray(x) * extra_delay)

    def resp(x):
        return complex(response([x])[0])

    h = response(w)
    ph = np.unwrap(np.angle(h))
    # the phase relative to -180 deg, allowing for an initial offset of whole turns
    k = np.flatnonzero((ph[:-1] > -math.pi) & (ph[1:] <= -math.pi))
    if not k.size:
        raise UserError("the model's phase never reaches -180 deg, so it has no ultimate point "
                        "(use a tuning method that needs none)")
    i = int(k[0])
    ref = ph[i]

    def f(x):
        val = np.angle(resp(x))
        # unwrap against the grid value
        val = ref + np.angle(np.exp(1j * (val - ref)))
        return val + math.pi

    wu = brentq(f, w[i], w[i + 1], xtol=1e-12 * w[i])
    return 1.0 / abs(resp(wu)), wu


#: an extra half sample of delay moving the ultimate frequency by more than this share marks an ultimate point
#: that the sampling makes (see :func:`sampling_made_ultimate_point`)
ULTIMATE_SAMPLING_SHIFT = 0.25


def sampling_made_ultimate_point(sys) -> str | None:
    """Why the discrete model's ultimate point is the sampling's rather than the plant's, or None.

    Ziegler-Nichols' ultimate-cycle rule and the relay rules were derived for processes whose own lags and dead
    time bring the phase to -180 deg. A plant that gets there only through the zero-order hold's half-sample delay
    (1/(s + 1)^2 sampled at 1 ms: the continuous phase tends to -180 deg and never reaches it) has an ultimate
    point that moves with the sample time: one more half sample of delay moves wu by a large share (on that plant
    from 63.2 to 44.7 rad/s, as wu ~ 1/sqrt(delay)), where a process's own ultimate point barely moves
    (1/(s + 1)^3: 1.732 rad/s either way). Such an ultimate point gives gains set by the sampling (Ku = 4001
    there), outside the rules' validity.
    """
    try:
        Ku, wu = ultimate_point(sys)
        _, wu2 = ultimate_point(sys, extra_delay=0.5 * sys.dt)
    except UserError:
        return None
    shift = abs(wu2 - wu) / wu
    if shift <= ULTIMATE_SAMPLING_SHIFT:
        return None
    return (f"the model's ultimate point (Ku = {Ku:.4g}, wu = {wu:.4g} rad/s) is made by the sampling: half a "
            f"sample more delay moves wu to {wu2:.4g} rad/s ({100 * shift:.0f} %), so the ultimate-point rules "
            f"(Ziegler-Nichols ultimate cycle, relay) are outside their validity here")
