"""The stable-grasp report (``graspsim report grasp RESULTS --out DIR [--animate]``): the paper's Figs. 21-24 for
one run of ``diagrams/stable_grasp.yaml`` (or a variant), drawn from the plant's ground truth.

    from reports.grasp_report import build_report
    build_report(sim.results.load("runs/stable-grasp"), "reports/grasp/", animate=True)

Figures: per finger, the load cell L against the lead-screw position E over the contact model's non-contact data D
(the band Algorithm 2 tests against), coloured by phase, with the detected contact point; per finger the desired,
estimated and true tip forces against time with the phases shaded; the object's path in the palm plane and its
displacement and slip against time, with the push; the rotation angles of fingers 1 and 3 against their targets;
a top view of the palm at the key moments (approach, each contact, Phase 3, the lift, the push): fingertips, object,
true contact-force arrows, the virtual frame's point P and desired-force directions; with ``animate`` the same top
view as an animated GIF (an MP4 as well when ffmpeg is installed). Tables: the grasp summary of ``graspsim run``
and the acceptance criteria of Figs. 22-24 with pass/fail (reports/grasp_criteria.py; the return after the push
is a soft criterion, reported only).

Of an ensemble's folder (``graspsim run ... --ensemble N``: members.csv, summary.json and the kept members'
signals), :func:`build_ensemble_report`: the ensemble's distributions first (reports/ensemble_figures.py: the
success rate, the checks' pass rates with their intervals, histograms of the summary metrics), then the report above
of one kept member, ``--member`` naming the ensemble member.

Conventions: palm-plane coordinates in mm (finger 2's base at y = -90 mm pushing toward +y, fingers 1 and 3 at
y = +90 mm); forces in N; rotation angles phi in deg (a finger at rotation phi pushes at the force angle
180 - phi); the virtual frame's P and desired directions are the controller's own (nominal kinematics), the
fingertips, object and contact forces the plant's truth.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from reports import grasp_criteria as crit
from reports.grasp_summary import grasp_metrics, push_window
from sim.errors import DataError
from sim.fileio import atomic_write_bytes, atomic_write_text

#: signals the report reads (``diagrams/stable_grasp.yaml`` logs them all)
REQUIRED = tuple(f"{p}{i}" for i in (1, 2, 3) for p in (
    "hand.E", "hand.L", "hand.fn", "hand.Ftip", "hand.v", "hand.X", "fk.X", "vf.Fd", "phase.phase")) + tuple(
    f"finger{i}.{s}" for i in (1, 2, 3) for s in ("contact", "F_est")) + (
    "hand.A1", "hand.A3", "vf.Ad1", "vf.Ad3", "hand.obj", "hand.slip", "hand.dropped", "vf.P")
COLOURS = ("tab:blue", "tab:orange", "tab:green")          # fingers 1, 2, 3
PHASE_SHADES = {2: "#fff2b3", 3: "#d9f2d9"}                 # Phase 2 yellow, Phase 3 green (Phase 1 white)
N_PER_MM = 0.3                                              # arrow length: 1 N draws 1/0.3 = 3.3 mm
MAX_FRAMES = 200


# ---------------------------------------------------------------------- inputs
def check_signals(result, where="results") -> None:
    missing = [n for n in REQUIRED if n not in result]
    if missing:
        raise DataError(f"{where}: not a stable-grasp run: missing logged signal(s) {', '.join(missing[:6])}"
                        f"{' ...' if len(missing) > 6 else ''} (run diagrams/stable_grasp.yaml or a variant, "
                        f"which logs them)")


def _model_path(result, finger: int, models: Path | None) -> Path | None:
    """The contact model file of a finger: --models DIR, else the config's path under the repository's diagrams."""
    try:
        rel = result.config["blocks"][f"finger{finger}"]["model"]
    except (KeyError, TypeError):
        rel = f"models/finger{finger}.npz"
    if models is not None:
        p = Path(models) / Path(rel).name
        if not p.is_file():
            raise DataError(f"--models {models}: no contact model {p.name} there")
        return p
    candidates = [Path.cwd() / "diagrams" / rel, Path(__file__).resolve().parents[1] / "diagrams" / rel]
    return next((p for p in candidates if p.is_file()), None)


def _band(path: Path):
    """The non-contact data D of a contact model as (E mm, L N) arrays."""
    from blocks.contact import ContactModel
    ContactModel.load(path)                        # validates the file (one-line DataError otherwise)
    with np.load(path, allow_pickle=False) as z:
        D, res = np.asarray(z["D"], dtype=float), np.asarray(z["resolution"], dtype=float)
    return D[:, 0] * res[0], D[:, 1] * res[1]


def _object_radius(config) -> float:
    try:
        return float(config["blocks"]["hand"]["object"].get("radius", 30.0))
    except (KeyError, TypeError, AttributeError):
        return 30.0


def _push_direction(config) -> float:
    try:
        return float(config["blocks"]["hand"]["disturbance"].get("direction", 90.0))
    except (KeyError, TypeError, AttributeError):
        return 90.0


def push_profile(t, window) -> np.ndarray:
    """Push magnitude (as a fraction of its peak) against time: ramp up over ``ramp`` from ``start``, hold, ramp
    down from ``stop`` (the HandPlant's trapezoid)."""
    start, stop, ramp = window
    up = np.clip((t - start) / ramp, 0.0, 1.0) if ramp > 0 else (t >= start).astype(float)
    down = np.clip((t - stop) / ramp, 0.0, 1.0) if ramp > 0 else (t >= stop).astype(float)
    return up - down


# ---------------------------------------------------------------------- key moments
def key_moments(g, t, config, has_lift=False) -> list[tuple[str, int]]:
    """(label, tick) of the approach, each contact, Phase 3 entry, the lift and the push's peak."""
    kds = [(crit.first(g(f"finger{i}.contact")), i) for i in (1, 2, 3)]
    seen = sorted((k, i) for k, i in kds if k is not None)
    k3 = crit.first(g("phase.phase1") >= 3)
    first_k = seen[0][0] if seen else t.size // 2
    out = [("approach", first_k // 2)]
    for k, i in seen:
        out.append((f"finger {i} contact" + (" = Phase 3 entry" if k == k3 else ""), k))
    if k3 is not None and all(k != k3 for k, _ in seen):
        out.append(("Phase 3 entry", k3))
    dt = t[1] - t[0]
    window = push_window(config)
    k_lift = crit.first(np.asarray(g("lift.y")) > 0.5) if has_lift else None
    if k_lift is None and k3 is not None:        # lift.y not logged: the diagram's lift_after
        k_lift = k3 + int(round(float(config.get("params", {}).get("lift_after", 1.0)) / dt))
    if k_lift is not None and k_lift < t.size:
        out.append(("lift (support removed)", k_lift))
        k_hold = k_lift + int(round(1.0 / dt))
        if window is None and k_hold < t.size:
            out.append(("held, 1 s after the lift", k_hold))
    if window is not None:
        k0, _, _, k_rel = crit.push_ticks(config["blocks"]["hand"]["disturbance"], dt)
        if k0 < t.size:
            xy = g("hand.obj")[:2]
            disp = np.hypot(xy[0] - xy[0, k0], xy[1] - xy[1, k0])
            out.append(("push, peak displacement", k0 + int(np.argmax(disp[k0:min(k_rel, t.size - 1) + 1]))))
            k_back = min(t.size - 1, k_rel + int(round(3.0 / dt)))
            if k_back > k_rel:
                out.append(("3 s after the push", k_back))
    if out[-1][1] < t.size - 1 and len(out) < 8:
        out.append(("end", t.size - 1))
    return out


# ---------------------------------------------------------------------- the top view
def draw_palm(ax, g, k, t, config, title=None):
    """The palm plane at tick k: finger bases and bending planes, fingertips, object, true contact forces, the
    virtual frame's P and desired-force directions (Phase 3), and the push."""
    from matplotlib.patches import Circle
    from blocks.hand.kinematics import FINGER_BASES
    ax.clear()
    R = _object_radius(config)
    r_tip = float(config.get("blocks", {}).get("hand", {}).get("tip_radius", 8.0) or 8.0)
    obj = g("hand.obj")[:, k]
    ax.add_patch(Circle(obj[:2], R, facecolor="#dddddd", edgecolor="0.3", lw=1.2, zorder=1))
    th = np.radians(obj[3])
    ax.plot([obj[0], obj[0] + R * np.cos(th)], [obj[1], obj[1] + R * np.sin(th)], color="0.4", lw=0.8, zorder=2)
    phase = int(g("phase.phase1")[k])
    for i in (1, 2, 3):
        c = COLOURS[i - 1]
        B = np.array(FINGER_BASES[i - 1])
        X = g(f"hand.X{i}")[:2, k]
        ax.plot(*B, marker="s", color=c, ms=7, zorder=3)
        ax.plot([B[0], X[0]], [B[1], X[1]], color=c, lw=2.5, alpha=0.6, zorder=3)
        ax.add_patch(Circle(X, r_tip, facecolor=c, edgecolor="k", lw=0.8, alpha=0.9, zorder=4))
        fn = float(g(f"hand.fn{i}")[k])
        if fn > 0:
            n = obj[:2] - X
            n = n / np.linalg.norm(n)
            p0 = X + r_tip * n
            ax.annotate("", xy=p0 + n * fn / N_PER_MM, xytext=p0, zorder=6,
                        arrowprops=dict(arrowstyle="-|>", color="crimson", lw=2))
        if phase >= 3:
            Xn, P = g(f"fk.X{i}")[:, k], g("vf.P")[:, k]
            u = P - Xn
            nu = np.linalg.norm(u)
            if nu > 0:
                u = u / nu
                ax.annotate("", xy=Xn + u * g(f"vf.Fd{i}")[k] / N_PER_MM, xytext=Xn, zorder=5,
                            arrowprops=dict(arrowstyle="-|>", color="k", lw=1.2, ls="--"))
    if phase >= 3:
        ax.plot(*g("vf.P")[:, k], marker="*", color="k", ms=11, zorder=7)
    window = push_window(config)
    if window is not None:
        frac = float(push_profile(np.array([t[k]]), window)[0])
        if frac > 0:
            F = float(config["blocks"]["hand"]["disturbance"].get("force", 12.0)) * frac
            d = np.radians(_push_direction(config))
            u = np.array([np.cos(d), np.sin(d)])
            ax.annotate("", xy=obj[:2] + u * F / N_PER_MM, xytext=obj[:2] - 0 * u, zorder=8,
                        arrowprops=dict(arrowstyle="-|>", color="purple", lw=2.5))
            ax.text(*(obj[:2] + u * F / N_PER_MM + [3, 0]), f"push {F:.1f} N", color="purple", fontsize=8)
    ax.set_xlim(-80, 80)
    ax.set_ylim(-100, 100)
    ax.set_aspect("equal")
    ax.set_xticks([-60, 0, 60])
    ax.set_yticks([-90, 0, 90])
    ax.tick_params(labelsize=7)
    ax.set_title(title or f"t = {t[k]:.2f} s", fontsize=9)
    ax.text(-77, -97, f"t {t[k]:.2f} s, phase {phase}, slip {g('hand.slip')[k]:.1f} mm", fontsize=7)


def fig_topview(g, t, config, has_lift=False):
    import matplotlib.pyplot as plt
    moments = key_moments(g, t, config, has_lift)
    n = len(moments)
    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 4.0 * rows), squeeze=False)
    for ax, (label, k) in zip(axes.flat, moments):
        draw_palm(ax, g, k, t, config, title=f"{label}\nt = {t[k]:.3f} s")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=c, lw=3, label=f"finger {i}") for i, c in enumerate(COLOURS, 1)]
    handles += [Line2D([], [], color="crimson", lw=2, label=f"true contact force ({1 / N_PER_MM:.1f} mm/N)"),
                Line2D([], [], color="k", lw=1.2, ls="--", label="desired force direction x F_d (controller)"),
                Line2D([], [], color="k", marker="*", ls="", label="virtual frame P")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def animation_bytes(g, t, config, max_frames=MAX_FRAMES, fps=20):
    """(media, frames): the top view over the whole run, at most ``max_frames`` frames evenly spread in time, as
    an animated GIF (media['gif']), and an MP4 (media['mp4']) as well when ffmpeg is installed."""
    import matplotlib.pyplot as plt
    from matplotlib import animation
    ks = np.unique(np.linspace(0, t.size - 1, min(max_frames, t.size)).round().astype(int))
    fig, ax = plt.subplots(figsize=(3.4, 4.0), dpi=80)
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.07, top=0.93)

    def frame(j):
        draw_palm(ax, g, int(ks[j]), t, config)
        return []

    anim = animation.FuncAnimation(fig, frame, frames=len(ks), blit=False)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        gif = Path(tmp) / "a.gif"
        anim.save(gif, writer=animation.PillowWriter(fps=fps))
        out["gif"] = gif.read_bytes()
        if shutil.which("ffmpeg") and animation.writers.is_available("ffmpeg"):
            mp4 = Path(tmp) / "a.mp4"
            anim.save(mp4, writer=animation.FFMpegWriter(fps=fps))
            out["mp4"] = mp4.read_bytes()
    plt.close(fig)
    return out, len(ks)


# ---------------------------------------------------------------------- the time plots
def _shade_phases(ax, t, phase):
    """Shade the spans where ``phase`` is 2 or 3."""
    for p, colour in PHASE_SHADES.items():
        on = np.flatnonzero(np.diff(np.r_[0, (phase == p).astype(int), 0]))
        for a, b in zip(on[::2], on[1::2]):
            ax.axvspan(t[a], t[b - 1], color=colour, lw=0, zorder=0)


def _events(ax, t, config, k_lift):
    if k_lift is not None and k_lift < t.size:
        ax.axvline(t[k_lift], color="0.3", ls=":", lw=1)
    w = push_window(config)
    if w is not None:
        ax.axvspan(w[0], w[1] + w[2], facecolor="none", edgecolor="purple", hatch="//", alpha=0.35, lw=0)
        for x in (w[0], w[1] + w[2]):
            ax.axvline(x, color="purple", lw=1)


def fig_el(g, result, models):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=False)
    notes = []
    for ax, i in zip(axes, (1, 2, 3)):
        path = _model_path(result, i, models)
        if path is not None:
            E_D, L_D = _band(path)
            ax.hist2d(E_D, L_D, bins=(240, 160), cmin=1, cmap="Greys", norm="log", alpha=0.45,
                      zorder=1)
            ax.plot([], [], color="0.5", lw=6, label=f"D ({path.name})")
        else:
            notes.append(f"finger {i}: no contact model found (give --models DIR)")
        E, L, ph = g(f"hand.E{i}"), g(f"hand.L{i}"), g(f"phase.phase{i}")
        for p, c in ((1, "tab:blue"), (2, "goldenrod"), (3, "tab:green")):
            m = ph == p
            if m.any():
                ax.plot(np.where(m, E, np.nan), np.where(m, L, np.nan), color=c, lw=1.2, label=f"Phase {p}",
                        zorder=3)
        kd = crit.first(g(f"finger{i}.contact"))
        kt = crit.first(g(f"hand.fn{i}") > 0)
        if kt is not None:
            ax.plot(E[kt], L[kt], "o", mfc="none", mec="k", ms=8, zorder=5, label="first true contact")
        if kd is not None:
            ax.plot(E[kd], L[kd], "x", color="red", ms=10, mew=2.5, zorder=6, label=f"detected (E {E[kd]:.2f} mm)")
            # zoom on the approach and the contact: D from 0 to just past the detection
            lo = min(np.min(L[:kd + 1]), 0) - 0.3
            ax.set_xlim(0, max(E[kd] + 4, 10))
            ax.set_ylim(lo, max(np.max(L[:kd + 1]), 1.0) + 1.0)
        ax.set_title(f"finger {i}")
        ax.set_xlabel("lead-screw position E, mm")
        ax.set_ylabel("load cell L, N")
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig, notes


def fig_forces(g, t, config, k_lift):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    k1 = min((k for k in (crit.first(g(f"finger{i}.contact")) for i in (1, 2, 3)) if k is not None),
             default=0)
    t0 = t[max(0, k1 - int(round(0.5 / (t[1] - t[0]))))]
    for ax, i in zip(axes, (1, 2, 3)):
        _shade_phases(ax, t, g(f"phase.phase{i}"))
        _events(ax, t, config, k_lift)
        ph3 = g("phase.phase1") >= 3
        ax.plot(t, np.where(ph3, g(f"vf.Fd{i}"), np.nan), color="k", lw=1.5, label="desired F_d")
        ax.plot(t, g(f"finger{i}.F_est"), color=COLOURS[i - 1], lw=1.1, label="estimated F (Algorithm 3)")
        ax.plot(t, g(f"hand.Ftip{i}"), color="crimson", lw=1.0, ls="--", label="true tip force")
        ax.set_ylabel(f"finger {i}, N")
        ax.grid(alpha=0.3)
        ax.set_xlim(t0, t[-1])
    axes[0].legend(fontsize=8, ncol=3, loc="upper left")
    axes[-1].set_xlabel("time, s (yellow: Phase 2, green: Phase 3; dotted: lift; purple hatching: the push)")
    fig.tight_layout()
    return fig


def fig_object(g, t, config, k_lift):
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [1, 1.6]})
    xy = g("hand.obj")[:2]
    sc = a.scatter(xy[0], xy[1], c=t, s=2, cmap="viridis")
    fig.colorbar(sc, ax=a, label="time, s")
    a.plot(*xy[:, 0], "o", color="k", ms=5, label="start")
    k3 = crit.first(g("phase.phase1") >= 3)
    if k3 is not None:
        a.plot(*xy[:, k3], "^", color="tab:green", mec="k", ms=7, label="Phase 3 entry")
    if k_lift is not None and k_lift < t.size:
        a.plot(*xy[:, k_lift], "s", color="0.6", mec="k", ms=6, label="lift")
    window = push_window(config)
    if window is not None:
        d = np.radians(_push_direction(config))
        k0 = min(t.size - 1, int(round(window[0] / (t[1] - t[0]))))
        a.annotate("", xy=xy[:, k0] + 3 * np.array([np.cos(d), np.sin(d)]), xytext=xy[:, k0],
                   arrowprops=dict(arrowstyle="-|>", color="purple", lw=2))
        a.plot([], [], color="purple", lw=2, label="push (nominal direction)")
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("object x, mm")
    a.set_ylabel("object y, mm")
    a.set_title("object centre in the palm plane")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    ref = min(int(round(window[0] / (t[1] - t[0]))), t.size - 1) if window is not None else 0
    disp = np.hypot(xy[0] - xy[0, ref], xy[1] - xy[1, ref])
    _events(b, t, config, k_lift)
    b.plot(t, disp, color="tab:blue", label=f"planar displacement from t = {t[ref]:.2f} s, mm")
    b.plot(t, g("hand.slip"), color="tab:red", label="vertical slip since the lift, mm")
    if window is not None:
        F = float(config["blocks"]["hand"]["disturbance"].get("force", 12.0))
        b2 = b.twinx()
        b2.plot(t, F * push_profile(t, window), color="purple", lw=1, alpha=0.6)
        b2.set_ylabel("push, N", color="purple")
    b.set_xlabel("time, s (dotted: lift)")
    b.set_ylabel("mm")
    b.legend(fontsize=8, loc="upper left")
    b.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_angles(g, t, config, k_lift):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), sharey=True)
    for ax, j in zip(axes, (1, 3)):
        _shade_phases(ax, t, g("phase.phase1"))
        _events(ax, t, config, k_lift)
        ax.plot(t, g(f"hand.A{j}"), color=COLOURS[j - 1], lw=1.5, label=f"rotation phi{j} (encoder)")
        target = np.where(g("phase.phase1") >= 3, np.clip(180.0 - g(f"vf.Ad{j}"), 0, 100),
                          float(config.get("params", {}).get("A_approach", 20.0)))
        ax.plot(t, target, color="k", ls="--", lw=1, label="target (A_approach; clamp(180 - A_d, 0, 100))")
        ax.set_title(f"finger {j}")
        ax.set_xlabel("time, s")
        ax.set_ylabel("deg")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------- tables
def criteria(result, member=None) -> dict:
    """The Fig. 22, 23 and 24 metrics and their (criterion, value, limit, passed) rows for one member."""
    g = crit.member_getter(result, member)
    t = np.asarray(result.t)
    dt = float(t[1] - t[0])
    dist = None
    try:
        dist = result.config["blocks"]["hand"].get("disturbance")
    except (KeyError, TypeError, AttributeError):
        pass
    dist = dist if isinstance(dist, dict) and dist.get("force") else None
    k_end = crit.push_ticks(dist, dt)[0] if dist else None
    out = {"fig22": crit.fig22(g), "fig23": crit.fig23(g, k_end=k_end, dt=dt), "fig24": None}
    out["rows22"] = crit.fig22_pass(out["fig22"])
    out["rows23"] = crit.fig23_pass(out["fig23"]) if out["fig23"] else []
    if dist and crit.push_ticks(dist, dt)[3] < t.size:
        out["fig24"] = crit.fig24(g, dist, dt)
        out["rows24"] = crit.fig24_pass(out["fig24"])
    return out


def _why_no_fig23(m, t, window) -> str:
    if m["phase3"] is None:
        return ("Fig. 23: not judged: Phase 3 never began" + (f" ({m['reason']})." if m.get("reason") else "."))
    ks = m["phase3"] + crit.SETTLE
    end, what = (window[0], "the push starts") if window is not None and window[0] < t[-1] else (t[-1], "the run ends")
    return (f"Fig. 23: not judged: Phase 3 began at {m['phase3']:.3f} s, so {crit.SETTLE:g} s into it ({ks:.3f} s) "
            f"is not before {what} ({end:.2f} s); run longer, or push later (--set params.push_start=...).")


def _rows(rows):
    """Table rows; a soft criterion that is not met reads "not met (soft)", not FAIL; one not judged (passed None:
    nothing to judge it on) reads "not judged"."""
    return [[name, _val(v), lim, "not judged" if ok is None else "pass" if ok else
             ("not met (soft)" if name.endswith("(soft)") else "FAIL")] for name, v, lim, ok in rows]


def _val(v):
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}"
    return v


# ---------------------------------------------------------------------- the page
def build_report(result, out, animate=False, member=0, models=None, title=None, where="results",
                 frames=MAX_FRAMES) -> Path:
    """Write the report of member ``member`` of ``result`` into ``out`` (index.html, report.md, PNGs, and with
    ``animate`` animation.gif of at most ``frames`` frames; metrics.json: the numbers of the tables); returns the
    HTML path. ``models``: folder of the contact models (default: the repository's diagrams/models); ``where``
    names the results in errors."""
    from reports.page import ReportPage
    _check_run(result, where, frames)
    if result.n_members > 1 and not 0 <= member < result.n_members:
        raise DataError(f"--member {member}: the run has members 0..{result.n_members - 1}")
    config = result.config or {}
    page = ReportPage(title or f"Stable grasp: {config.get('name', 'run')}"
                      + (f", member {member}" if result.n_members > 1 else ""))
    metrics = add_run(page, result, out, member if result.n_members > 1 else None, animate, models, frames)
    add_diagram(page, result.config)
    atomic_write_text(Path(out) / "metrics.json", json.dumps(_jsonable(metrics), indent=1))
    return page.write(out)


def build_ensemble_report(ensemble, result, out, member=None, animate=False, models=None, title=None,
                          where="results", frames=MAX_FRAMES) -> Path:
    """The report of an ensemble's results folder (``reports.ensemble_figures.load_ensemble``): its distributions
    first (reports/ensemble_figures.py), then the per-run report of one kept member, ``member`` being the
    ensemble's member index (default: the first kept); ``result``: the kept members' signals, None when none was
    kept (the page is then the ensemble section alone, with a note on keeping members). metrics.json holds the
    ensemble's numbers under ``ensemble`` and, with a member drawn, that member's as :func:`build_report`'s."""
    from reports.ensemble_figures import (add_ensemble_section, ensemble_json, keep_command, keep_hint,
                                          kept_row)
    from reports.page import ReportPage
    page = ReportPage(title or f"Stable grasp ensemble: {ensemble.name}, {ensemble.n_members:,} members")
    add_ensemble_section(page, ensemble)
    metrics = {"ensemble": ensemble_json(ensemble), "member": None}
    if result is None:
        if member is not None:
            raise DataError(f"--member {member}: no member's signals were kept in {where} (no signals.npz); keep "
                            f"some with {keep_command(ensemble)}")
        page.text(keep_hint(ensemble))
    else:
        _check_run(result, where, frames)
        member, row, kept = kept_row(result, member, ensemble)
        page.text(f"Member {member}: the per-run report of one kept member (signals kept: member"
                  f"{'s' if len(kept) > 1 else ''} {', '.join(map(str, kept))}; --member K draws another).")
        metrics.update(add_run(page, result, out, row, animate, models, frames), member=member)
    add_diagram(page, ensemble.config if ensemble.config is not None else getattr(result, "config", None))
    atomic_write_text(Path(out) / "metrics.json", json.dumps(_jsonable(metrics), indent=1))
    return page.write(out)


def add_diagram(page, config, depth: int = 0) -> None:
    """A "Diagram" section: the block diagram of the run's configuration (the results folder's config.yaml, a
    whole diagram file), every top-level subsystem one box (``depth`` 0), drawn by Graphviz; one line instead when
    the configuration is missing or does not load, or Graphviz's dot is not installed."""
    import yaml

    from sim.errors import UserError
    from sim.loader import loads
    page.heading("Diagram")
    if not isinstance(config, dict):
        page.text("No diagram: the results have no configuration (config.yaml).")
        return
    try:
        diagram = loads(yaml.safe_dump(config, sort_keys=False), name="config.yaml")
    except (UserError, OSError, ValueError) as e:
        page.text(f"No diagram: the run's configuration does not load: {getattr(e, 'message', e)}")
        return
    page.diagram(diagram, "diagram", depth=depth,
                 caption=f"The run's diagram ({diagram.title}, from its config.yaml): each top-level subsystem one "
                         "box (graspsim graph --depth N draws inside them); dashed blue: feedback wires")


def _check_run(result, where, frames) -> None:
    check_signals(result, where)
    if frames < 2:
        raise DataError(f"--frames {frames}: an animation needs at least 2 frames")


def add_run(page, result, out, k, animate=False, models=None, frames=MAX_FRAMES) -> dict:
    """Add the per-run report of row ``k`` of ``result`` (None: a single run) to ``page``: its summary, the Figs.
    22-24 tables, the figures and with ``animate`` the animation (animation.mp4 written into ``out`` when ffmpeg
    is installed); returns the numbers of the tables (metrics.json)."""
    g = crit.member_getter(result, k)
    t = np.asarray(result.t)
    config = result.config or {}
    k_lift = crit.first(g("lift.y") > 0.5) if "lift.y" in result else None
    m = grasp_metrics(result, k)
    state = "held" if m["held"] else ("dropped" if m["dropped"] else "not held")
    page.text(f"{t.size} ticks of {t[1] - t[0]:g} s, seed {config.get('seed', '-')}. Object {state}; slip "
              f"{m['slip']:.2f} mm after the support went away. Phase 3 from "
              f"{'-' if m['phase3'] is None else format(m['phase3'], '.3f')} s.")
    if m.get("reason"):
        page.text(f"The attempt ended before Phase 3: {m['reason']} (docs/grasp.md, \"Approach and reach\").")
    page.table(["finger", "detected, s", "E at detection, mm", "true tip force at detection, N",
                "lag, samples", "E moved after, mm"],
               [[f["finger"], _val(f["detected"]), _val(f["E"]), _val(f["F_tip"]), _val(f["lag"]),
                 _val(f["moved"])] for f in m["fingers"]])
    c = criteria(result, k)
    header = ["criterion", "value", "limit", "result"]
    page.text("Fig. 22, detection during the grasp (from the plant's true contact forces):")
    page.table(header, _rows(c["rows22"]))
    if c["rows23"]:
        page.text(f"Fig. 23, force tracking from {crit.SETTLE:g} s after Phase 3 begins"
                  f"{' until the push' if c['fig24'] else ''} (true tip forces and object from the plant):")
        page.table(header, _rows(c["rows23"]))
    else:
        page.text(_why_no_fig23(m, t, push_window(config)))
    if c["fig24"]:
        page.text(f"Fig. 24, the push (peak planar displacement {c['fig24']['peak']:.2f} mm; the return is soft: "
                  "reported, not a failure):")
        page.table(header, _rows(c["rows24"]))
    fig, notes = fig_el(g, result, models)
    page.figure(fig, "el_curves", caption="Load cell L against lead-screw position E per finger, coloured by "
                "phase, over the contact model's non-contact data D (grey, log density): the detection (red x) is "
                "where the curve leaves D's band" + ("; " + "; ".join(notes) if notes else ""))
    page.figure(fig_forces(g, t, config, k_lift), "forces",
                caption="Desired (Phase 3), estimated and true tip force per finger; yellow Phase 2, green Phase 3")
    page.figure(fig_object(g, t, config, k_lift), "object",
                caption="The object's path in the palm plane and its displacement and slip against time")
    page.figure(fig_angles(g, t, config, k_lift), "angles",
                caption="Rotation angles of fingers 1 and 3 against their targets (green: Phase 3)")
    page.figure(fig_topview(g, t, config, "lift.y" in result), "topview",
                caption="Top view of the palm at the key moments, from the plant's truth; P and the desired-force "
                        "directions are the controller's (nominal kinematics)")
    if animate:
        media, n = animation_bytes(g, t, config, max_frames=frames)
        page.image(media["gif"], "animation", "gif", caption=f"The whole run, {n} frames")
        if "mp4" in media:
            atomic_write_bytes(Path(out) / "animation.mp4", media["mp4"])
            page.text("animation.mp4: the same animation as video.")
    return {"summary": m, "fig22": c["fig22"], "fig23": c["fig23"], "fig24": c["fig24"],
            "criteria": {key: [{"criterion": r[0], "value": r[1], "limit": r[2], "passed": r[3]} for r in c[key]]
                         for key in ("rows22", "rows23", "rows24") if key in c}}


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    return v
