"""The finger-bend report: the paper's Figs. 7, 8 and 9 (load cell against lead-screw position) with the metrics the
synthetic data must meet (the targets shown in each table's header are read off the paper's figures).

    from reports.bends import build_report
    build_report(sim.results.load("runs/bends"), "reports/bends/", touch=sim.results.load("runs/touch"))

Inputs are run results of ``diagrams/finger_bend.yaml`` (an ensemble: one member = one bend) and optionally of
``diagrams/finger_touch.yaml``. Needed signals: ``hand.E1..3`` and ``hand.L1..3``; ``hand.lock1..3`` (the true
lock positions) are used when logged, otherwise the lock is estimated from the steepest rise of L; with
``hand.lockstep1..3`` logged too (``hand.lock*`` logs both) the page shows the distribution of the lock draws.
"""

from __future__ import annotations

import numpy as np

from reports.bends_data import finger_signals

SIGMA_N = 0.03       # N, the plant's default white-noise sd (Fig. 7's "10 sigma_n")
GRID = np.round(np.arange(5.0, 52.0 + 1e-9, 0.1), 10)    # mm, E grid for mean curves


def approach(E: np.ndarray) -> int:
    """Index one past the end of the approach of one run: the first sample at the run's maximum E."""
    return int(np.argmax(E)) + 1


def binned_curve(E, L, grid=GRID, half=0.05):
    """Mean L of the approach samples of one run in E bins [g - half, g + half); NaN where no sample."""
    k = approach(E)
    e, l = E[:k], L[:k]
    idx = np.floor((e - (grid[0] - half)) / (2 * half) + 1e-9).astype(int)
    ok = (idx >= 0) & (idx < grid.size)
    s = np.bincount(idx[ok], weights=l[ok], minlength=grid.size)
    c = np.bincount(idx[ok], minlength=grid.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / np.maximum(c, 1), np.nan)


def level(E, L, e0, half=0.1):
    """Median of L over the approach samples with |E - e0| <= half."""
    k = approach(E)
    m = np.abs(E[:k] - e0) <= half + 1e-9
    return float(np.median(L[:k][m])) if m.any() else float("nan")


def estimate_lock(E, L):
    """Lock position of one run from its data: the centre of the steepest 1-mm rise of L in [35, 55] mm."""
    grid = np.arange(35.0, 55.0, 0.05)
    c = binned_curve(E, L, grid, 0.025)
    ok = np.isfinite(c)
    if ok.sum() < 10:
        return float("nan")
    c = np.interp(grid, grid[ok], c[ok])
    rise = c[20:] - c[:-20]
    return float(grid[10 + int(np.argmax(rise))])


def shift_metrics(E, L, lock):
    """Fig. 7's lock shift of one run: L before (lock - 0.5 mm), the shift L(lock + 0.5) - L(lock - 0.5), and the
    E advance between 10 % and 90 % of the shift (on the 0.05-mm binned curve)."""
    pre, post = level(E, L, lock - 0.5), level(E, L, lock + 0.5)
    shift = post - pre
    grid = np.arange(lock - 1.5, lock + 1.5, 0.05)
    c = binned_curve(E, L, grid, 0.025)
    ok = np.isfinite(c)
    adv = float("nan")
    if ok.sum() > 5 and shift > 0:
        c = np.interp(grid, grid[ok], c[ok])
        # smooth over 5 bins against the noise, then find the crossings
        cs = np.convolve(np.pad(c, 2, mode="edge"), np.ones(5) / 5, mode="valid")
        lo = grid[int(np.argmax(cs >= pre + 0.1 * shift))]
        hi = grid[int(np.argmax(cs >= pre + 0.9 * shift))]
        adv = float(hi - lo)
    return pre, shift, adv


def bends_metrics(r) -> dict:
    """The Fig. 8 and Fig. 9 metrics (lock span, band width, finger differences) for an ensemble of bends."""
    out = {"fingers": {}}
    curves = {}
    for i in (1, 2, 3):
        E, L = finger_signals(r, i)
        n = E.shape[0]
        try:
            lock = finger_signals(r, i, ("lock",))[0][:, 0]
            lock_src = "truth"
        except Exception:
            lock = np.array([estimate_lock(E[k], L[k]) for k in range(n)])
            lock_src = "estimated"
        at20 = np.concatenate([L[k, :approach(E[k])][np.abs(E[k, :approach(E[k])] - 20.0) <= 0.05 + 1e-9]
                               for k in range(n)])
        band = float(np.percentile(at20, 97.5) - np.percentile(at20, 2.5)) if at20.size else float("nan")
        distinct = len({(E[k].tobytes(), L[k].tobytes()) for k in range(n)})
        shifts = np.array([shift_metrics(E[k], L[k], lock[k])[1] for k in range(n)])
        cv = np.array([binned_curve(E[k], L[k]) for k in range(n)])
        curves[i] = np.nanmean(cv, axis=0)
        out["fingers"][i] = {
            "runs": n, "lock_source": lock_src, "lock_mean": float(np.mean(lock)),
            "lock_min": float(np.min(lock)), "lock_max": float(np.max(lock)),
            "lock_span": float(np.max(lock) - np.min(lock)), "band_at_20": band, "distinct_runs": distinct,
            "shift_min": float(np.nanmin(shifts)), "shift_max": float(np.nanmax(shifts)),
            "runs_with_shift": int(np.sum(shifts >= 0.5)),
        }
    pairs = [(1, 2), (1, 3), (2, 3)]
    out["lock_mean_diffs"] = {f"{a}-{b}": abs(out["fingers"][a]["lock_mean"] - out["fingers"][b]["lock_mean"])
                              for a, b in pairs}
    out["curve_max_diffs"] = {f"{a}-{b}": float(np.nanmax(np.abs(curves[a] - curves[b]))) for a, b in pairs}
    out["curves"] = curves
    return out


def touch_metrics(bend_r, touch_r, finger=1) -> dict:
    """Fig. 7: the contact-twice run against the no-contact run (member 0 of each) at the same E."""
    Eb, Lb = (a[0] for a in finger_signals(bend_r, finger))
    Et, Lt = (a[0] for a in finger_signals(touch_r, finger))
    try:
        lock = float(finger_signals(touch_r, finger, ("lock",))[0][0, 0])
    except Exception:
        lock = estimate_lock(Eb, Lb)
    kb = approach(Eb)
    u, first = np.unique(Eb[:kb], return_index=True)
    ref = np.array([np.mean(Lb[:kb][Eb[:kb] == e]) for e in u])
    kt = approach(Et)
    diff = Lt[:kt] - np.interp(Et[:kt], u, ref)
    out = {"lock": lock}
    for name, m in (("before_lock", Et[:kt] < lock - 1.0), ("after_lock", Et[:kt] > lock + 1.0)):
        if m.any():
            j = int(np.argmax(np.where(m, diff, -np.inf)))
            out[name] = {"peak_N": float(diff[j]), "peak_sigma": float(diff[j] / SIGMA_N), "at_E": float(Et[j])}
    return out


def build_report(r, out, touch=None, finger: int = 1, title: str | None = None):
    """Write the Figs. 7-9 page into ``out`` (index.html, report.md, PNGs); returns the HTML path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from reports.page import ReportPage

    m = bends_metrics(r)
    n = m["fingers"][1]["runs"]
    page = ReportPage(title or f"Finger bending: load cell against lead-screw position ({n} bends per finger)")
    page.text("Synthetic data of the lumped Jinki-hand plant (docs/model.md) under the Phase-1 position PID (Eq. 11) "
              "to P_approach with no object; one ensemble member is one bend with its own lock draw. The load "
              "cell rises with gravity and linkage drag, shifts by the lock step near 45 mm as the limiter "
              "engages, then follows the return spring.")

    # ---------------- Fig. 7
    colors = {1: "tab:blue", 2: "tab:orange", 3: "tab:green"}
    E, L = (a[0] for a in finger_signals(r, finger))
    lock0 = m["fingers"][finger]["lock_mean"]
    try:
        lock0 = float(finger_signals(r, finger, ("lock",))[0][0, 0])
    except Exception:
        lock0 = estimate_lock(E, L)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(E, L, color="k", lw=0.8, label="no contact")
    rows = []
    if touch is not None:
        Et, Lt = (a[0] for a in finger_signals(touch, finger))
        ax.plot(Et, Lt, color="tab:red", lw=0.8, label="touched twice")
        tm = touch_metrics(r, touch, finger)
        for k in ("before_lock", "after_lock"):
            if k in tm:
                rows.append([f"touch {k.replace('_', ' ')}: peak above no-contact (N, sigma_n, at E mm)",
                             f"{tm[k]['peak_N']:.2f} N = {tm[k]['peak_sigma']:.0f} sigma at {tm[k]['at_E']:.2f}"])
    ax.axvspan(44, 46, color="0.9", label="[44, 46] mm")
    ax.axvline(lock0, color="0.5", ls="--", lw=0.8, label=f"lock s_L = {lock0:.2f} mm")
    ax.set_xlabel("lead-screw position E [mm]")
    ax.set_ylabel("load cell L [N]")
    ax.set_title(f"Fig. 7: one bend of finger {finger}")
    ax.legend(loc="upper left", fontsize=8)
    pre, shift, adv = shift_metrics(E, L, lock0)
    page.figure(fig, "fig7_single_bend", caption=f"Fig. 7: finger {finger}, one bend"
                + (" without and with two touches" if touch is not None else ""))
    page.table(["Fig. 7 metric (target: L ~ 0.8 N, shift 1.0-2.5 N over < 1 mm inside [44, 46] mm)", "value"],
               [["L before the lock (N)", f"{pre:.2f}"], ["lock shift (N)", f"{shift:.2f}"],
                ["E advance of the shift, 10-90 % (mm)", f"{adv:.2f}"], ["lock position (mm)", f"{lock0:.2f}"]]
               + rows)

    # ---------------- Fig. 8
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), gridspec_kw={"height_ratios": [3, 1]})
    for j, i in enumerate((1, 2, 3)):
        Ei, Li = finger_signals(r, i)
        ax = axes[0, j]
        step = max(1, Ei.shape[1] // 1500)
        for k in range(Ei.shape[0]):
            ax.plot(Ei[k, ::step], Li[k, ::step], color=colors[i], lw=0.4, alpha=max(0.03, min(0.6, 8.0 / n)))
        ax.set_title(f"finger {i}: {Ei.shape[0]} bends")
        ax.set_xlabel("E [mm]")
        ax.set_ylabel("L [N]")
        try:
            locks = finger_signals(r, i, ("lock",))[0][:, 0]
        except Exception:
            locks = np.array([estimate_lock(Ei[k], Li[k]) for k in range(Ei.shape[0])])
        axes[1, j].hist(locks, bins=20, color=colors[i])
        axes[1, j].set_xlabel("lock position [mm]")
    fig.tight_layout()
    page.figure(fig, "fig8_bends", caption="Fig. 8: every bend per finger, and the lock positions")
    page.table(["Fig. 8 metric (target)", "finger 1", "finger 2", "finger 3"], [
        ["runs", *(m["fingers"][i]["runs"] for i in (1, 2, 3))],
        ["lock span (mm, >= 1.0)", *(f"{m['fingers'][i]['lock_span']:.2f}" for i in (1, 2, 3))],
        ["lock positions from", *(m["fingers"][i]["lock_source"] for i in (1, 2, 3))],
        ["band of L at E = 20 mm, 2.5-97.5 % (N, 0.1-0.5)", *(f"{m['fingers'][i]['band_at_20']:.3f}"
                                                             for i in (1, 2, 3))],
        ["distinct runs", *(m["fingers"][i]["distinct_runs"] for i in (1, 2, 3))],
        ["runs showing the shift (>= 0.5 N)", *(m["fingers"][i]["runs_with_shift"] for i in (1, 2, 3))],
        ["shift min / max (N)", *(f"{m['fingers'][i]['shift_min']:.2f} / {m['fingers'][i]['shift_max']:.2f}"
                                  for i in (1, 2, 3))],
    ])

    # ---------------- Fig. 9
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for i in (1, 2, 3):
        Ei, Li = finger_signals(r, i)
        cv = np.array([binned_curve(Ei[k], Li[k]) for k in range(Ei.shape[0])])
        lo, hi = np.nanpercentile(cv, 2.5, axis=0), np.nanpercentile(cv, 97.5, axis=0)
        for ax in axes:
            ax.fill_between(GRID, lo, hi, color=colors[i], alpha=0.25, lw=0)
            ax.plot(GRID, m["curves"][i], color=colors[i], lw=1.2,
                    label=f"finger {i} (mean lock {m['fingers'][i]['lock_mean']:.2f} mm)")
    axes[0].set_title("Fig. 9: the three fingers (mean and 2.5-97.5 % band)")
    axes[1].set_xlim(42, 48)
    axes[1].set_title("near the lock")
    for ax in axes:
        ax.set_xlabel("E [mm]")
        ax.set_ylabel("L [N]")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    page.figure(fig, "fig9_fingers", caption="Fig. 9: the fingers differ by more than the within-finger band")
    page.table(["Fig. 9 metric (target)", "1-2", "1-3", "2-3"], [
        ["mean lock difference (mm, >= 0.3)", *(f"{m['lock_mean_diffs'][k]:.2f}" for k in ("1-2", "1-3", "2-3"))],
        ["max mean-curve difference on [5, 52] mm (N, >= 0.1)",
         *(f"{m['curve_max_diffs'][k]:.2f}" for k in ("1-2", "1-3", "2-3"))],
    ])
    _lock_draws(page, r, colors, plt)
    return page.write(out)


def lock_draws(r) -> dict:
    """Per finger: the lock positions and lock steps of the bends (the plant's truth ``hand.lock<i>`` and
    ``hand.lockstep<i>`` at the end of each run), with their summary. Fingers without those signals are left out."""
    out = {}
    for i in (1, 2, 3):
        try:
            lock = finger_signals(r, i, ("lock",))[0][:, -1]
            step = finger_signals(r, i, ("lockstep",))[0][:, -1]
        except Exception:
            continue
        out[i] = {"lock": lock, "step": step}
    return out


def _lock_draws(page, r, colors, plt) -> None:
    """The distribution of the per-bend lock draws: position and step, with the truncated normal they are drawn
    from (the plant resamples draws outside the bounds, so nothing piles up there)."""
    from scipy import stats
    draws = lock_draws(r)
    if not draws:
        return
    fig, axes = plt.subplots(2, 3, figsize=(13, 6))
    rows = []
    for j, i in enumerate((1, 2, 3)):
        if i not in draws:
            continue
        lock, step = draws[i]["lock"], draws[i]["step"]
        for ax, v, label in ((axes[0, j], lock, "lock position [mm]"), (axes[1, j], step, "lock step [N]")):
            ax.hist(v, bins=20, density=True, color=colors[i], alpha=0.7)
            ax.set_xlabel(label)
        ax = axes[0, j]
        ax.set_title(f"finger {i}: {lock.size} bends")
        rows.append([f"finger {i}", f"{lock.mean():.3f}", f"{lock.std():.3f}", f"{lock.min():.2f} / {lock.max():.2f}",
                     f"{step.mean():.3f}", f"{step.std():.3f}", f"{step.min():.2f} / {step.max():.2f}"])
        # the truncated normals of the defaults (lock: N(mu_L, 0.4^2) within +-0.8 mm; step: dL (1 + N(0, 0.1^2))
    # within +-20 %), drawn over the histograms
    from blocks.hand.params import HandParams
    p = HandParams()
    for j in range(3):
        a = p.lock_clip / p.lock_sd
        x = np.linspace(p.lock_mean[j] - p.lock_clip, p.lock_mean[j] + p.lock_clip, 200)
        axes[0, j].plot(x, stats.truncnorm(-a, a, loc=p.lock_mean[j], scale=p.lock_sd).pdf(x), "k", lw=1)
        b = p.lock_step_clip / p.lock_step_sd
        dl = p.lock_step[j]
        x = np.linspace(dl * (1 - p.lock_step_clip), dl * (1 + p.lock_step_clip), 200)
        axes[1, j].plot(x, stats.truncnorm(-b, b, loc=dl, scale=dl * p.lock_step_sd).pdf(x), "k", lw=1)
    fig.tight_layout()
    page.figure(fig, "lock_draws", caption="Per-bend lock draws: positions and load-cell steps, against the "
                                           "truncated normals of the plant's defaults (black)")
    page.table(["lock draws", "position mean (mm)", "position sd", "position min / max", "step mean (N)", "step sd",
                "step min / max"], rows)
