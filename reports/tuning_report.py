"""The gain-tuning report: plant model and fit, methods side by side, Bode, Nyquist, poles and zeros, steps.

    from reports.tuning_report import tuning_report
    tuning_report(results, loop, recommended, reason, out="reports/tuning/position", title=..., notes=[...])

One page (``reports.page.ReportPage``): self-contained HTML with the figures embedded, plus Markdown and PNGs.
"""

from __future__ import annotations

import math

import numpy as np

from reports.page import ReportPage
from sim.linearize import freqresp

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f")


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _layout(fig, left=0.85, right=0.15, bottom=0.5, top=0.3, hspace=0.12):
    """Fixed margins in inches (the figure is then drawn once: no tight bounding box to measure)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, hspace=hspace)
    return fig


def _thin(n: int, most: int = 2000) -> slice:
    """Every k-th sample so that at most about ``most`` are drawn (a figure 880 pixels wide shows no more)."""
    return slice(None, None, max(1, -(-n // most)))


def _fmt(v, spec=".4g"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def methods_table(results) -> tuple[list, list]:
    header = ["method", "type", "kp", "ki", "kd", "GM dB", "PM deg", "wc rad/s", "Ms", "delay margin s",
              "bandwidth rad/s", "overshoot % (lin)", "settling s (lin)", "overshoot % (nonlin)",
              "settling s (nonlin)", "checks"]
    rows = []
    for r in results:
        a, nl = r.analysis, r.nonlinear.get("step", {})
        rows.append([r.method + ("" if r.valid else "*"), r.type, _fmt(r.kp), _fmt(r.ki), _fmt(r.kd),
                     _fmt(a.gm_db, ".3g"), _fmt(a.pm_deg, ".3g"), _fmt(a.wc), _fmt(a.ms, ".3g"), _fmt(a.delay_margin),
                     _fmt(a.bandwidth), _fmt(a.step.get("overshoot"), ".3g"), _fmt(a.step.get("settling_time")),
                     _fmt(nl.get("overshoot"), ".3g"), _fmt(nl.get("settling_time")), checks_cell(r)])
    return header, rows


def checks_cell(r) -> str:
    """The checks column: '-' (the file has none), 'pass', or 'FAIL' and the failing checks' names."""
    if not r.checks:
        return "-"
    failing = [name for name, c in r.checks.items() if not c["passed"]]
    return "pass" if not failing else "FAIL " + ",".join(failing)


def skipped_notes(skipped) -> list[str]:
    """The methods not computed, those with the same reason on one line ('zn-step, simc: skipped: ...')."""
    by = {}
    for s in skipped:
        method, _, why = s.partition(": ")
        by.setdefault(why, []).append(method)
    return [f"{', '.join(m)}: {why}" for why, m in by.items()]


def failing_notes(results) -> list[str]:
    """One line per design that fails a check of the file: which check, and the metric against its limit."""
    return [f"{r.method} fails {'; '.join(r.failures())}" for r in results if r.checks_passed is False]


def setup_lines(loop) -> list[str]:
    """What the tuner took from the diagram: the reference step, the checks it judges designs by, the load."""
    s = loop.setup or {}
    if not s:
        return []
    out = [f"Reference step for the actuator limit: {s['step_size']:g} ({s['step_source']})"
           + (f", |u| <= {s['u_max']:g}." if s.get("u_max") is not None else ", no actuator limit.")]
    checks = s.get("checks") or []
    if checks:
        sc, dc = s.get("step_check"), s.get("disturbance_check")
        parts = []
        for c in checks:
            extra = ""
            if c is sc:
                stop = "the end" if c.spec.stop is None else f"{c.spec.stop:g} s"
                st = c.spec.envelope.StepTime if c.spec.envelope is not None else c.spec.step_time
                extra = f": the nonlinear step is judged in its window {st:g} s .. {stop}"
            elif c is dc:
                extra = f": the disturbance from {c.spec.start:g} s"
            parts.append(f"{c.name} ({c.kind} on {c.signal}{extra})")
        out.append("Checks of the file, evaluated on every design's nonlinear run: " + "; ".join(parts) + ".")
    if s.get("reject"):
        out.append(f"Margin design target: the smallest {'IAE' if s['reject'] == 'iae' else 'peak deviation'} of a "
                   f"load step of {s['load']:g} at the plant input ({s['load_source']}), over "
                   f"{s['load_horizon']:g} s.")
    return out


def invalid_notes(results) -> list[str]:
    """One line per reason a starred method of the table is outside its rule's validity (not recommended)."""
    notes = {}
    for r in results:
        if not r.valid:
            notes.setdefault(r.note, []).append(r.method)
    return [f"* {', '.join(m)}: not recommended, {why}" for why, m in notes.items()]


def _model_text(loop) -> str:
    if loop.source == "linearize":
        head = (f"Plant seen by the PID (its output u to its measurement y), linearized at t = {loop.op_time:g} s: "
                f"{loop.P.nstates} states at dt = {loop.P.dt:g} s.")
    else:
        m = loop.model
        head = (f"Plant identified from a {m.source}: {m.kind} model {m.describe()} (relative RMS of the fit "
                f"{m.fit.get('rel_rms', float('nan')):.3g}).")
    f = loop.fopdt
    rules = f" Step-rule description ({f.kind}, fitted to the model's step response): {f.describe()}." \
        if loop.source == "linearize" and f is not None else ""
    if loop.fit_rms is not None and loop.source == "linearize":
        rules += f" Fit quality: relative RMS {loop.fit_rms:.3g}."
    if loop.fit_warning:
        rules += f" Warning: {loop.fit_warning}."
    ult = ""
    if loop.ultimate:
        ult = f" Ultimate point ({loop.ultimate[2]}): Ku = {loop.ultimate[0]:.4g}, wu = {loop.ultimate[1]:.4g} rad/s."
    if loop.relay is not None:
        r = loop.relay
        ult += (f" Relay test: d = {r.relay:g}, {r.periods} periods, Tu = {r.Tu:.4g} s, Ku = {r.Ku:.4g} (first "
                f"harmonics, phase {r.phase_deg:.1f} deg), describing function {r.Ku_df:.4g}.")
        ult += _relay_samples_text(r, loop.P.dt)
    return head + rules + ult


def _relay_samples_text(relay, dt: float) -> str:
    """Why a sampled relay's cycle sits near, not at, the -180 deg point: it lasts a whole number of samples."""
    n = relay.Tu / dt
    if abs(n - round(n)) > 0.05:
        return ""
    return (f" The cycle lasts {round(n)} samples: a sampled relay switches on samples only, so its period is a "
            f"whole number of them and it measures the loop at 2 pi/({round(n)} dt) = {relay.wu:.4g} rad/s, the "
            f"whole-sample cycle nearest the -180 deg crossing (phase {relay.phase_deg:.1f} deg there), not the "
            f"crossing itself.")


def _fit_figure(loop):
    plt = _plt()
    m = loop.model if loop.model is not None else loop.fopdt
    fit = m.fit
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.plot(fit["t"], fit["y"], color="k", lw=1.2, label=f"experiment ({fit['signal']})")
    t_fit = fit["t0"] + fit["tau"]
    ax.plot(t_fit, fit["y_fit"], color=_COLOURS[1], lw=1.2, ls="--", label=f"{m.kind} fit")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    title = f"step test: u {fit['amplitude']:+g} at t = {fit['t0']:g} s"
    if fit.get("stop") is not None:
        ax.axvline(fit["stop"], color="k", lw=0.6, ls=":")
        title += f"; fitted until the response stops dead at t = {fit['stop']:.4g} s (a limit)"
    ax.set_title(title, fontsize=10)
    return _layout(fig)


def _relay_figure(relay):
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
    n = relay.t.size
    show = slice(max(0, n - int(8 * relay.Tu / max(relay.t[1] - relay.t[0], 1e-12))), n)
    a1.plot(relay.t[show], relay.y[show], color="k", lw=1)
    a1.set_ylabel(relay.signal)
    a2.step(relay.t[show], relay.u[show], where="post", color=_COLOURS[0], lw=1)
    a2.set_ylabel("relay u")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.set_title(f"relay test: Tu = {relay.Tu:.4g} s, Ku = {relay.Ku:.4g}")
    return _layout(fig)


def _bode_figure(results, loop, forms):
    plt = _plt()
    dt = loop.P.dt
    w = np.logspace(-3, math.log10(math.pi / dt), 800)[:-1]
    Pw = freqresp(loop.P, w)
    fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, r in enumerate(results):
        c = _COLOURS[i % len(_COLOURS)]
        Lw = freqresp(forms[r.method], w) * Pw
        am.semilogx(w, 20 * np.log10(np.abs(Lw)), color=c, lw=1, label=r.method)
        ap.semilogx(w, np.degrees(np.unwrap(np.angle(Lw))), color=c, lw=1)
        a = r.analysis
        if a.wc and math.isfinite(a.wc) and math.isfinite(a.pm_deg):
            ap.plot([a.wc], [a.pm_deg - 180.0], "o", color=c, ms=4)
            ap.annotate(f"PM {a.pm_deg:.0f}", (a.wc, a.pm_deg - 180.0), fontsize=7, color=c,
                        xytext=(3, 3), textcoords="offset points")
        if a.w_gm and math.isfinite(a.w_gm) and math.isfinite(a.gm_db):
            am.plot([a.w_gm], [-a.gm_db], "s", color=c, ms=4)
            am.annotate(f"GM {a.gm_db:.0f} dB", (a.w_gm, -a.gm_db), fontsize=7, color=c,
                        xytext=(3, -9), textcoords="offset points")
    am.axhline(0, color="k", lw=0.6)
    ap.axhline(-180, color="k", lw=0.6)
    am.set_ylabel("|L| [dB]")
    ap.set_ylabel("arg L [deg]")
    ap.set_xlabel("w [rad/s]")
    am.set_ylim(-80, 80)
    lo = min(-360.0, float(np.nanmin(ap.get_ylim())))
    ap.set_ylim(max(lo, -540), 0)
    for a in (am, ap):
        a.grid(alpha=0.3, which="both")
    am.legend(fontsize=7, ncol=4)
    am.set_title("open loop L = C P (circles: phase margin at wc; squares: gain margin at the phase crossover)",
                 fontsize=10)
    return _layout(fig)


def _nyquist_figure(results, loop, forms, ms_max, recommended):
    plt = _plt()
    dt = loop.P.dt
    w = np.logspace(-3, math.log10(math.pi / dt), 1500)[:-1]
    Pw = freqresp(loop.P, w)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for i, r in enumerate(results):
        c = _COLOURS[i % len(_COLOURS)]
        Lw = freqresp(forms[r.method], w) * Pw
        keep = np.abs(Lw) < 20
        ax.plot(Lw.real[keep], Lw.imag[keep], color=c, lw=1, label=r.method)
        ax.plot(Lw.real[keep], -Lw.imag[keep], color=c, lw=0.5, ls=":")
    th = np.linspace(0, 2 * math.pi, 400)
    rad = 1.0 / ms_max
    ax.plot(-1 + rad * np.cos(th), rad * np.sin(th), color="k", ls="--", lw=1, label=f"Ms = {ms_max:g} circle")
    if recommended is not None:
        rr = 1.0 / recommended.analysis.ms
        ax.plot(-1 + rr * np.cos(th), rr * np.sin(th), color="k", lw=0.8,
                label=f"Ms of {recommended.method} ({recommended.analysis.ms:.3g})")
    ax.plot([-1], [0], "k+", ms=10)
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-3, 1.5)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("Nyquist (close to -1): a curve must stay outside the circle of radius 1/Ms", fontsize=10)
    return _layout(fig)


def _pzmap_figure(results, loop, forms_ry):
    plt = _plt()
    import control
    fig, ax = plt.subplots(figsize=(6.5, 6))
    th = np.linspace(0, 2 * math.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="k", lw=0.6)
    for i, r in enumerate(results):
        c = _COLOURS[i % len(_COLOURS)]
        cl = forms_ry[r.method]
        p = r.analysis.poles
        ax.plot(p.real, p.imag, "x", color=c, ms=6, label=r.method)
        import warnings
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")      # scipy warns on the tiny coefficients of fast poles
                zr = control.zeros(cl)
        except Exception:
            zr = np.zeros(0)
        zr = zr[np.isfinite(zr)]
        ax.plot(zr.real, zr.imag, "o", mfc="none", color=c, ms=6)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.legend(fontsize=7)
    ax.set_title("closed-loop poles (x) and zeros (o), r -> y; the unit circle", fontsize=10)
    return _layout(fig)


def _pzmap_zoom(results):
    """A second view near z = 1, where the poles of a loop that is slow against the sample rate sit."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    for i, r in enumerate(results):
        p = r.analysis.poles
        if p.size:
            ax.plot(p.real, p.imag, "x", color=_COLOURS[i % len(_COLOURS)], ms=6, label=r.method)
    ax.axvline(1.0, color="k", lw=0.6)
    ax.grid(alpha=0.3)
    ax.set_xlim(0.9, 1.005)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_title("closed-loop poles near z = 1")
    ax.legend(fontsize=7)
    return _layout(fig)


def linear_prediction(cl, nl) -> np.ndarray:
    """The linear loop's answer to the nonlinear run's reference, from rest at the measurement's value at the step.

    Before the step tick k0 nothing moves; from it on the input is r(t) - y(k0), so a reference already on at
    t = 0 (a Constant) counts as a step from the initial measurement.
    """
    from sim.tune import simulate
    t, y, ref, k0 = nl["t"], nl["y"], nl["r"], nl["k0"]
    u = np.where(np.arange(t.size) >= k0, ref - y[k0], 0.0)
    return y[k0] + simulate(cl, u)[0]


def _steps_figure(results, loop, closed):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, r in enumerate(results):
        c = _COLOURS[i % len(_COLOURS)]
        nl = r.nonlinear
        if not nl:
            continue
        t, y = nl["t"], nl["y"]
        k = _thin(t.size)
        ax.plot(t[k], y[k], color=c, lw=1.2, label=f"{r.method} nonlinear")
        if r.analysis.stable:
            ax.plot(t[k], linear_prediction(closed[r.method], nl)[k], color=c, lw=0.9, ls="--")
    if results and results[0].nonlinear:
        k = _thin(results[0].nonlinear["t"].size)
        ax.plot(results[0].nonlinear["t"][k], results[0].nonlinear["r"][k], color="k", lw=0.8, label="reference")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(results[0].nonlinear.get("signal", "y") if results and results[0].nonlinear else "y")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    win = results[0].nonlinear.get("window") if results and results[0].nonlinear else None
    if win:
        ax.axvspan(win[0], win[1], color="k", alpha=0.05, lw=0)
    ax.set_title("the diagram's own step: nonlinear run (solid), the linear loop's prediction (dashed); "
                 "shaded: where it is judged", fontsize=9)
    refs = [r.nonlinear["r"] for r in results if r.nonlinear]
    ys = [r.nonlinear["y"][r.nonlinear["k0"]] for r in results if r.nonlinear]
    if refs:                 # frame the reference and the start; unstable designs leave the frame
        lo = min(min(float(np.min(x)) for x in refs), min(ys))
        hi = max(max(float(np.max(x)) for x in refs), max(ys))
        span = max(hi - lo, 1e-9)
        ax.set_ylim(lo - 0.3 * span, hi + 0.8 * span)
    return _layout(fig)


def tuning_report(results, loop, recommended, reason: str, out, title: str, notes=(), form=None,
                  ms_max: float = 2.0, command: str = "", timing: str = "", diagram=None, pid: str | None = None):
    """Write the report into ``out``; returns the HTML path. With ``diagram`` and ``pid`` (the tuned PID's path)
    the page ends with the diagram's picture, the tuned loop red (:func:`add_loop_diagram`)."""
    from sim.tune import closed_loop
    page = ReportPage(title)
    if command:
        page.text(f"Command: {command}")
    page.text(_model_text(loop))
    for line in setup_lines(loop):
        page.text(line)
    if loop.model is not None or (loop.fopdt is not None and loop.fopdt.fit):
        page.figure(_fit_figure(loop), "plant_fit",
                    caption="the plant's step response and the model fitted to it (least squares)", tight=False)
    if loop.relay is not None:
        page.figure(_relay_figure(loop.relay), "relay", caption="the relay test's limit cycle (last periods)",
                    tight=False)
    header, rows = methods_table(results)
    page.table(header, rows)
    page.text("The row 'current' is the diagram's own gains, analysed the same way.")
    for line in invalid_notes(results) + failing_notes(results):
        page.text(line)
    for n in skipped_notes(notes):
        page.text(f"Not computed: {n}")
    if recommended is not None and recommended.checks_passed is False:
        page.text(f"Recommendation, FAILING the file's checks (no valid design passes them; this is the closest): "
                  f"kp = {recommended.kp:.4g}, ki = {recommended.ki:.4g}, kd = {recommended.kd:.4g} "
                  f"({recommended.method}, {recommended.type}). Why: {reason}.")
    elif recommended is not None:
        page.text(f"Recommendation: kp = {recommended.kp:.4g}, ki = {recommended.ki:.4g}, kd = {recommended.kd:.4g} "
                  f"({recommended.method}, {recommended.type}). Why: {reason}.")
    else:
        page.text(f"No recommendation: {reason}.")
    forms = {r.method: form.controller(r.Kp, r.Ki, r.Kd) for r in results}
    closed = {}
    for r in results:
        cl = closed_loop(loop.P, form, r.Kp, r.Ki, r.Kd)
        closed[r.method] = cl[0, 0]
    page.figure(_bode_figure(results, loop, forms), "bode",
                caption="Bode diagram of each design's loop, margins marked", tight=False)
    page.figure(_nyquist_figure(results, loop, forms, ms_max, recommended), "nyquist",
                caption="Nyquist diagram near -1 with the Ms circles", tight=False)
    page.figure(_pzmap_figure(results, loop, closed), "pzmap", caption="closed-loop pole-zero map", tight=False)
    page.figure(_pzmap_zoom(results), "pzmap_zoom", caption="closed-loop poles near z = 1", tight=False)
    if any(r.nonlinear for r in results):
        page.figure(_steps_figure(results, loop, closed), "steps",
                    caption="linear prediction against the nonlinear diagram, same reference", tight=False)
    if timing:
        page.text(timing)
    if diagram is not None and pid is not None:
        add_loop_diagram(page, diagram, pid)
    return page.write(out)


def add_loop_diagram(page, diagram, pid: str) -> None:
    """A "Diagram" section: ``diagram`` drawn by Graphviz with the tuned loop red, the PID ``pid`` and the blocks
    and wires from its output back to its measurement ``y`` (``sim.graph.loop_of``: read from the wires); the
    subsystems down to the PID's are drawn open. One line instead without Graphviz's dot."""
    from sim.graph import loop_of
    blocks, wires = loop_of(diagram, pid, "y")
    page.heading("Diagram")
    others = ", ".join(blocks[1:]) or "no other block"
    page.diagram(diagram, "diagram", depth=max(1, pid.count(".")),
                 highlight=blocks + [ref for wire in wires for ref in wire],
                 caption=f"The diagram, the tuned loop red: PID {pid} and the plant path from its output back to its "
                         f"measurement y ({others}); dashed blue: feedback wires")
