"""The margin design: the phase margin placed at a crossover, solved exactly for the PID block's discrete C(z)
(:func:`design_margin`), and the disturbance-rejection target (:func:`design_rejection`): among the phase margins
:data:`REJECT_PMS`, the design whose linear loop rejects a load step at the plant input best (smallest IAE or
peak deviation), every constraint of the margin design kept."""

from __future__ import annotations

import math

import numpy as np

from ..errors import UserError
from ..linearize import freqresp
from .analysis import _analysis_grid, load_step_metrics
from .loop import LoopForm, _delay_of, closed_loop, simulate
from .rules import Infeasible

#: the phase margins (deg) the disturbance-rejection target searches
REJECT_PMS = tuple(range(30, 80, 5))
#: the disturbance-rejection measures: the IAE or the peak deviation of a load step at the plant input
REJECT_MEASURES = {"iae": "IAE", "peak": "peak deviation"}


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
                  horizon: float = 10.0, explain: bool = True):
    """(kp, Ki, Kd, wc) placing the phase margin ``pm_deg`` at crossover ``wc`` (None: the fastest feasible one).

    Raises :class:`Infeasible` when no design meets the constraints; with ``explain`` its message names the
    reachable phase margin nearest to the target (a search over the margins, skipped by ``explain=False``)."""
    if not 0 < pm_deg < 180:
        raise UserError(f"pm_deg must lie between 0 and 180 deg, got {pm_deg:g}")
    w = _analysis_grid(form.Ts, _delay_of(P))
    Pw = freqresp(P, w)
    if kind == "P":
        if wc is not None:
            raise UserError("a P controller cannot place both the crossover and the phase margin; omit wc=")
        cands = _p_design(P, form, pm_deg, ms_max, w, Pw)
    else:
        if wc is not None:
            if not (math.isfinite(wc) and 0 < wc < math.pi / form.Ts):
                raise UserError(f"wc must lie between 0 and the Nyquist frequency {math.pi / form.Ts:.4g} rad/s, "
                                f"got {wc:g}")
            wcs = np.array([float(wc)])
        else:
            wcs = np.logspace(-3, math.log10(0.5 * math.pi / form.Ts), 240)
        cands = _candidates(kind, P, form, pm_deg, wcs, ms_max, w, Pw)
    if u_max is not None:
        cands = _within_effort(P, form, cands, u_max, step_size, horizon)
    if not cands and not explain:
        raise Infeasible(f"cannot meet PM {pm_deg:g} deg with a {kind} controller")
    if not cands:
        best = _best_pm(kind, P, form, pm_deg, wc, ms_max, w, Pw, u_max, step_size, horizon)
        where = f" at wc = {wc:g} rad/s" if wc is not None else ""
        limits = f" with Ms <= {ms_max:g}" + (f" and |u| <= {u_max:g}" if u_max is not None else "")
        if best is None:
            raise Infeasible(f"cannot meet PM {pm_deg:g} deg{where}{limits} with a {kind} controller; no phase "
                             f"margin is reachable (try another kind= or relax ms_max=)")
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



def design_rejection(P, form: LoopForm, kind: str = "PI", measure: str = "iae", wc: float | None = None,
                     ms_max: float = 2.0, u_max: float | None = None, step_size: float = 1.0,
                     horizon: float = 10.0, load: float = 1.0):
    """(kp, Ki, Kd, wc, pm_deg, value): the margin design, over the phase margins :data:`REJECT_PMS` (at ``wc``, or
    the fastest feasible crossover of each), with the smallest ``measure`` (``iae`` or ``peak``) of the linear
    loop's answer to a load step of ``load`` at the plant input over ``horizon`` s. Every constraint of
    :func:`design_margin` (Ms, one crossover, stability, the actuator limit on a reference step of ``step_size``)
    holds for the result."""
    if measure not in REJECT_MEASURES:
        raise UserError(f"measure must be one of {', '.join(REJECT_MEASURES)}, got {measure!r}")
    key = "iae" if measure == "iae" else "max_deviation"
    best = None
    for pm in REJECT_PMS:
        try:
            kp, Ki, Kd, wc_ = design_margin(P, form, kind, pm, wc, ms_max, u_max, step_size, horizon,
                                            explain=False)
        except Infeasible:
            continue
        v = load_step_metrics(P, form, kp, Ki, Kd, horizon, load)[key]
        if v is not None and (best is None or v < best[5]):
            best = (kp, Ki, Kd, wc_, float(pm), v)
    if best is None:
        limits = f"Ms <= {ms_max:g}" + (f" and |u| <= {u_max:g}" if u_max is not None else "")
        raise Infeasible(f"no {kind} design with a phase margin of {REJECT_PMS[0]}-{REJECT_PMS[-1]} deg meets "
                         f"{limits}" + (f" at wc = {wc:g} rad/s" if wc is not None else ""))
    return best
