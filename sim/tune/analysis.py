"""The analysis of a design (python-control): margins, Ms, bandwidth, stability, the linear loop's reference step
and load step, and whether the design is usable at all (:func:`design_flaw`).

Step metrics are those of the file's checks: :func:`step_metrics` is :func:`sim.checks.step_metrics` on one
response (one function for ``graspsim check`` and ``graspsim tune``), its undefined values (NaN there) given as
None here.
"""

from __future__ import annotations

import math
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..checks import step_metrics as checks_step_metrics
from ..linearize import freqresp
from .loop import LoopForm, _delay_of, closed_loop, simulate

#: the step metrics tune reports (the linear loop's and the nonlinear run's)
STEP_KEYS = ("rise_time", "settling_time", "overshoot")
#: a design below this phase margin (deg), or above this Ms, or with an unstable closed loop is not a usable design:
#: starred, ``valid`` false, never recommended (whatever rule made it)
PM_MIN = 20.0
MS_MAX_VALID = 3.0


def step_metrics(t, y, y0: float, target: float, rise=(0.1, 0.9), settling: float = 0.02,
                 band: float | None = None) -> dict:
    """Rise time (``rise`` fractions of the step, default 10-90 %), settling time (within ``settling`` of the step,
    default 2 %, or the absolute ``band``), overshoot in % of the step, of the response ``y`` at times ``t`` from
    ``y0`` to ``target``.

    :func:`sim.checks.step_metrics` on this one response (first samples at or beyond each level, no interpolation;
    the settling time is that of the first sample after the last one outside the band). Times are measured from
    t[0]. A level never reached, a response that never stays in the band, no step (target = y0) or a response
    that is not finite gives None.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    if y.size == 0 or not (math.isfinite(target - y0) and target != y0) or not np.all(np.isfinite(y)):
        return dict.fromkeys(STEP_KEYS)
    m = checks_step_metrics(y[None, :], t - t[0], np.array([float(y0)]), np.array([float(target)]), rise,
                            settling, band)
    return {k: _defined(m[k][0]) for k in STEP_KEYS}


def _defined(v):
    v = float(v)
    return v if math.isfinite(v) else None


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
    load: dict = field(default_factory=dict)   # a unit load step at the plant input: iae, max_deviation (linear)


@contextmanager
def _margin_numerics():
    """python-control's ``stability_margins`` without its spurious warnings: overflow and invalid values
    (numpy's errstate) and scipy's BadCoefficients, which ``tf2zpk`` emits when python-control picks the
    frequency grid from the poles and zeros of a loop whose leading numerator coefficients are ~0 after
    normalizing (an identified plant's tiny high-order terms): the margins come from the frequency response on
    that grid and are checked by the caller (a non-finite margin is reported as such), as the LTI block checks
    its matrices (``blocks/linear.py``). Other warnings pass."""
    from scipy.signal import BadCoefficients
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", BadCoefficients)
        yield


def analyze(P, form: LoopForm, kp, Ki, Kd, horizon: float, with_step: bool = True) -> Analysis:
    import control
    C = form.controller(kp, Ki, Kd)
    d = _delay_of(P)
    w = _analysis_grid(form.Ts, d)
    if d:
        # R(z) z^-d: the loop's frequency response with the exact delay factor; python-control's margins of it
        L = P.series(C)
        Lw = freqresp(L, w)
        with _margin_numerics():
            gm, pm, sm, wpc, wgc, wms = control.stability_margins(control.frd(Lw, w), method="frd")
    else:
        L = C * P
        with _margin_numerics():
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
            an.step = dict.fromkeys(STEP_KEYS)
        an.t, an.y, an.u = t, y, u
        an.load = load_step_metrics(P, form, kp, Ki, Kd, horizon) if stable else \
            {"iae": None, "max_deviation": None}
    return an


def load_step_metrics(P, form: LoopForm, kp, Ki, Kd, horizon: float, size: float = 1.0) -> dict:
    """IAE (sum |y| Ts) and peak deviation max |y| of the linear loop's answer to a load step of ``size`` added to
    the plant's input at t = 0 (the reference held), over ``horizon`` s: the disturbance response P S."""
    n = max(int(round(horizon / form.Ts)), 10)
    y = simulate(closed_loop(P, form, kp, Ki, Kd, input="d"), np.full(n, float(size)))[0]
    if not np.all(np.isfinite(y)):
        return {"iae": None, "max_deviation": None}
    e = np.abs(y)
    return {"iae": float(e.sum() * form.Ts), "max_deviation": float(e.max())}


def design_flaw(an: Analysis) -> str | None:
    """Why a design is not usable whatever rule made it, or None: an unstable closed loop, a phase margin under
    :data:`PM_MIN` deg, or a sensitivity peak Ms above :data:`MS_MAX_VALID`."""
    if not an.stable:
        return "the linear closed loop is unstable"
    why = []
    if math.isfinite(an.pm_deg) and an.pm_deg < PM_MIN:
        why.append(f"PM {an.pm_deg:.3g} deg < {PM_MIN:g} deg")
    if not an.ms <= MS_MAX_VALID:
        why.append(f"Ms {an.ms:.3g} > {MS_MAX_VALID:g}")
    if not why:
        return None
    return " and ".join(why) + ": too little robustness for a usable design"

