"""Response metrics on arrays of members x ticks: step (python-control's ``step_info`` definitions), disturbance
and bounds. One step-metrics function serves the checks and ``graspsim tune``."""

from __future__ import annotations

import math

import numpy as np

from .spec import EDGE_TOL


# ---------------------------------------------------------------------- metrics on arrays
def tick_of(time_s: float, dt: float) -> int:
    """The first tick k with k*dt >= time_s - EDGE_TOL*dt."""
    return int(math.ceil(time_s / dt - EDGE_TOL))


def step_metrics(Y, T, initial, final, rise=(0.1, 0.9), settling=0.02, band=None, target=None) -> dict:
    """Step metrics of each row of Y (members, samples), sampled at T (s from the step tick).

    initial, final: (members,) values before and after the step; rise: fractions of the step; settling: fraction
    (or ``band``: absolute); target: the value for ``steady_state_error``. Definitions as python-control's
    ``step_info`` on ``Y - initial`` (first sample at or beyond a level; no interpolation).
    """
    m, L = Y.shape
    rows = np.arange(m)
    D = np.asarray(final, float) - initial
    sgn = np.sign(D)[:, None]
    d = Y - initial[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        if rise[0] == 0:     # "from the step": the step tick itself
            i_lo, has_lo = np.zeros(m, dtype=int), np.ones(m, dtype=bool)
        else:
            c = sgn * (d - rise[0] * D[:, None]) >= 0
            i_lo = c.argmax(axis=1)
            has_lo = c[rows, i_lo]
        c = sgn * (d - rise[1] * D[:, None]) >= 0
        i_hi = c.argmax(axis=1)
        has_hi = c[rows, i_hi]
        rise_time = np.where(has_lo & has_hi, T[i_hi] - T[i_lo], np.nan)

        # "not inside" rather than ">=": a NaN sample is outside the band, never settled
        outside = ~(np.abs(d / D[:, None] - 1) < settling) if band is None else ~(np.abs(d - D[:, None]) < band)
        last = L - 1 - outside[:, ::-1].argmax(axis=1)
        settled = np.where(outside[rows, last], last + 1, 0)
        settling_time = np.where(settled < L, T[np.minimum(settled, L - 1)], np.nan)

        sd = sgn * d
        dy_os = np.abs(sd.max(axis=1)) - np.abs(D)
        overshoot = np.where(dy_os > 0, np.abs(100.0 * dy_os / D), 0.0)
        y_us = d[rows, sd.argmin(axis=1)]
        undershoot = np.where(sgn[:, 0] * y_us < 0, -100.0 * y_us / D, 0.0)

        a = np.abs(d)
        i_pk = a.argmax(axis=1)
        peak, peak_time = a[rows, i_pk], T[i_pk]
        sse = np.abs(target - Y[:, -1]) if target is not None else np.zeros(m)
    out = {"rise_time": rise_time, "settling_time": settling_time, "overshoot": overshoot,
           "undershoot": undershoot, "peak": peak, "peak_time": peak_time, "steady_state_error": sse}
    undefined = ~((D != 0) & np.isfinite(D))     # no step: nothing is defined
    if undefined.any():
        for k in out:
            if k != "steady_state_error":
                out[k] = np.where(undefined, np.nan, out[k])
    return out


def disturbance_metrics(Y, T, baseline, i_origin, dt, band=None, band_percent=None) -> dict:
    """Disturbance metrics of each row of Y (members, samples from the start tick on), at T (s from start).

    baseline: (members,); i_origin: sample index recovery is measured from (the stop tick); band: absolute
    recovery band; band_percent: % of max_deviation (the larger of the two; neither given: 2 %).
    """
    m, L = Y.shape
    rows = np.arange(m)
    e = np.abs(Y - baseline[:, None])
    max_dev = e.max(axis=1)
    if band is None and band_percent is None:
        band_percent = 2.0
    b = np.maximum(band or 0.0, (band_percent or 0.0) / 100.0 * max_dev)
    recovery = np.full(m, np.nan)
    if i_origin < L:
        outside = e[:, i_origin:] > b[:, None]
        n = L - i_origin
        last = n - 1 - outside[:, ::-1].argmax(axis=1)
        rec = np.where(outside[rows, last], last + 1, 0) + i_origin
        recovery = np.where(rec < L, T[np.minimum(rec, L - 1)] - T[i_origin], np.nan)
    return {"max_deviation": max_dev, "recovery_time": recovery, "final_offset": e[:, -1],
            "iae": e.sum(axis=1) * dt}


def bounds_metrics(Y, mask=None) -> dict:
    """min and max of each row of Y over the samples where mask holds (NaN where none)."""
    if mask is None:
        if Y.shape[1] == 0:
            nan = np.full(len(Y), np.nan)
            return {"min": nan, "max": nan.copy()}
        return {"min": Y.min(axis=1), "max": Y.max(axis=1)}
    lo = np.where(mask, Y, np.inf).min(axis=1, initial=np.inf)
    hi = np.where(mask, Y, -np.inf).max(axis=1, initial=-np.inf)
    empty = ~mask.any(axis=1)
    return {"min": np.where(empty, np.nan, lo), "max": np.where(empty, np.nan, hi)}
