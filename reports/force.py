"""The force-estimation report: the paper's Figs. 15/16 for a run with a plant, a contact detector and estimators.

    from reports.force import build_report
    build_report(sim.results.load("runs/force"), "reports/force/")

Needed signals (``graspsim run diagrams/force_touch.yaml`` logs them): for the finger the estimators read, the
plant's ``L<i>``, ``E<i>``, ``Ftip<i>`` and the load-cell terms ``Lgrav<i> Llock<i> Ldrag<i> Lcontact<i>
Lnoise<i>``; for each estimator ``<name>.F`` and ``<name>.L_ch`` (``<name>.F_std`` is drawn when logged); and the
detector's ``<name>.contact``. Estimators are the blocks with both F and L_ch logged; the finger and the detector
come from the run's config.yaml wires (``hand.L1 -> alg3.L``, ``det.contact -> alg3.contact``) when present.

Figures: Fig. 15, L and its decomposition (gravity, lock, drag, contact, noise) over time with the detection
marked; Fig. 16, the samples before detection with each estimator's L_ch against the true L_challenges
(L_true - L_contact,true = Lgrav + Llock + Ldrag); the estimated force against the true tip force. The table gives,
over every member of the run, each estimator's error at the detection sample and over the first 2 s of contact.
"""

from __future__ import annotations

import numpy as np

from sim.errors import DataError

WINDOW_S = 2.0                        # s: "the first 2 s of contact"
TERMS = ("Lgrav", "Llock", "Ldrag", "Lcontact", "Lnoise")


# ---------------------------------------------------------------------- figures of merit
def detection(contact_row: np.ndarray, ftip_row: np.ndarray):
    """(first detection index or None, touch start index or None, kind) of one run: kind is 'ok', 'missed' (a
    touch, never detected), 'early' (flagged before the touch began, or a touch never reached) or 'none'."""
    touched = ftip_row > 0
    k0 = int(np.argmax(touched)) if touched.any() else None
    kd = int(np.argmax(contact_row)) if contact_row.any() else None
    if k0 is None:
        return kd, None, ("early" if kd is not None else "none")
    if kd is None:
        return None, k0, "missed"
    return kd, k0, ("early" if kd < k0 else "ok")


def touch_figures(Ftip, ref, contact, F, Lch, window: int) -> dict:
    """Figures of merit over the members (rows) of a run.

    At the first detection sample kd of each touched run: |L_ch - ref| (ref = the true L_challenges); over
    kd .. kd + window - 1 (clipped to the run): |F - Ftip|. Returns n (detections used), within (share with
    |L_ch - ref| <= 0.1 N), median and p95 of that error, the lag from the touch start in samples (min, median,
    max), F_mean / F_p95 / F_bias (mean of F - Ftip) and the counts of early and missed detections.
    """
    at_det, lags, ferr, fsig = [], [], [], []
    early = missed = 0
    for m in range(contact.shape[0]):
        kd, k0, kind = detection(contact[m], Ftip[m])
        if kind == "early":
            early += 1
        elif kind == "missed":
            missed += 1
        if kind != "ok":
            continue
        lags.append(kd - k0)
        at_det.append(abs(Lch[m, kd] - ref[m, kd]))
        e = F[m, kd:kd + window] - Ftip[m, kd:kd + window]
        ferr.append(np.abs(e))
        fsig.append(e)
    if not at_det:
        return {"n": 0, "early": early, "missed": missed}
    at_det, ferr, fsig = np.array(at_det), np.concatenate(ferr), np.concatenate(fsig)
    return {"n": int(at_det.size), "within": float(np.mean(at_det <= 0.1)), "median": float(np.median(at_det)),
            "p95": float(np.percentile(at_det, 95)),
            "lag": (int(np.min(lags)), int(np.median(lags)), int(np.max(lags))),
            "F_mean": float(ferr.mean()), "F_p95": float(np.percentile(ferr, 95)), "F_bias": float(fsig.mean()),
            "early": early, "missed": missed}


# ---------------------------------------------------------------------- finding the signals
def _rows(a) -> np.ndarray:
    a = np.asarray(a)
    return a[None, :] if a.ndim == 1 else a


def _wires(config) -> list[tuple[str, str]]:
    out = []
    for w in (config or {}).get("wires", []) or []:
        if isinstance(w, str) and "->" in w:
            src, dst = (p.strip() for p in w.split("->", 1))
            out.append((src, dst))
    return out


class ForceRun:
    """The signals of one results folder that the report needs, as (members, T) arrays, with one-line errors."""

    def __init__(self, r, finger: int | None = None):
        self.t = np.asarray(r.t)
        names = set(r.names)
        self.estimators = sorted(n[:-2] for n in names if n.endswith(".F") and n[:-2] + ".L_ch" in names)
        if not self.estimators:
            raise DataError("no force estimator in the results: log '<name>.F' and '<name>.L_ch' of a "
                            "ForceEstimator or KalmanForceEstimator (e.g. 'log: [alg3.*]')")
        wires = _wires(r.config)
        drivers = {dst: src for src, dst in wires}
        src_L = drivers.get(f"{self.estimators[0]}.L")
        if finger is None:
            finger = int(src_L[-1]) if src_L and src_L[-1] in "123" else 1
        plant = src_L.rpartition(".")[0] if src_L else "hand"
        self.finger = finger
        need = [f"{plant}.{nm}{finger}" for nm in ("L", "E", "Ftip") + TERMS]
        missing = [n for n in need if n not in names]
        if missing:
            raise DataError(f"the results lack {', '.join(missing)} (finger {finger}); log them, e.g. "
                            f"'log: [{plant}.L*, {plant}.E*, {plant}.Ftip*, {plant}.Lgrav*, {plant}.Llock*, "
                            f"{plant}.Ldrag*, {plant}.Lcontact*, {plant}.Lnoise*]'")
        self.plant = plant
        src_c = drivers.get(f"{self.estimators[0]}.contact")
        if src_c is None or src_c not in names:
            cands = sorted(n for n in names if n.endswith(".contact"))
            if not cands:
                raise DataError("no contact signal in the results: log the detector's output "
                                "(e.g. 'log: [det.contact]')")
            src_c = cands[0]
        self.contact_name = src_c
        sig = {nm: _rows(r[f"{plant}.{nm}{finger}"]).astype(float) for nm in ("L", "E", "Ftip") + TERMS}
        self.L, self.E, self.Ftip = sig["L"], sig["E"], sig["Ftip"]
        self.terms = {nm: sig[nm] for nm in TERMS}
        self.contact = _rows(r[src_c]).astype(bool)
        self.est = {}
        for e in self.estimators:
            d = {"F": _rows(r[f"{e}.F"]).astype(float), "L_ch": _rows(r[f"{e}.L_ch"]).astype(float)}
            if f"{e}.F_std" in names:
                d["F_std"] = _rows(r[f"{e}.F_std"]).astype(float)
            self.est[e] = d
        shapes = {a.shape for a in [self.L, self.contact] + [v for d in self.est.values() for v in d.values()]}
        if len(shapes) != 1 or self.L.shape[-1] != self.t.size:
            raise DataError(f"the results' signals differ in shape ({sorted(shapes)}); were they logged by one run?")
        if not np.all(np.isfinite(self.L)):
            raise DataError(f"{plant}.L{finger} holds non-finite values (did the run stop early?)")
        self.ref = self.terms["Lgrav"] + self.terms["Llock"] + self.terms["Ldrag"]   # true L_challenges
        dt = float(self.t[1] - self.t[0]) if self.t.size > 1 else 1e-3
        self.window = max(1, int(round(WINDOW_S / dt)))

    @property
    def members(self) -> int:
        return self.L.shape[0]

    def figures(self, est: str) -> dict:
        d = self.est[est]
        return touch_figures(self.Ftip, self.ref, self.contact, d["F"], d["L_ch"], self.window)


# ---------------------------------------------------------------------- the page
def build_report(r, out, finger: int | None = None, member: int = 0, title: str | None = None):
    import matplotlib
    matplotlib.use("Agg")
    from reports.page import ReportPage
    run = ForceRun(r, finger)
    if not 0 <= member < run.members:
        raise DataError(f"--member {member} is out of range: the results hold {run.members} member(s)")
    f = run.finger
    page = ReportPage(title or f"Force estimation, finger {f}")
    kd, k0, kind = detection(run.contact[member], run.Ftip[member])
    desc = {"ok": f"touch at t = {run.t[k0]:.3f} s, detected {kd - k0} samples later (t = {run.t[kd]:.3f} s, "
                  f"E = {run.E[member, kd]:.2f} mm, Ftip = {run.Ftip[member, kd]:.3f} N)",
            "early": "flagged before any touch (a false detection)" if kd is not None else "",
            "missed": f"touch at t = {run.t[k0]:.3f} s, never detected" if k0 is not None else "",
            "none": "no touch and no detection"}[kind]
    page.text(f"Member {member} of {run.members}: {desc}. Estimators: {', '.join(run.estimators)}; contact from "
              f"{run.contact_name}. L_ch is compared with the true L_challenges = Lgrav + Llock + Ldrag (the load "
              f"cell's true value without the contact term and without sensor errors).")
    page.figure(_fig15(run, member, kd, k0), "fig15_decomposition",
                "Fig. 15: the load cell L and its terms; detection marked")
    if kd is not None:
        page.figure(_fig16(run, member, kd, k0), "fig16_weighted_average",
                    "Fig. 16: samples before detection and each estimator's L_ch against the true L_challenges")
    page.figure(_fig_force(run, member, kd, k0), "force",
                f"Estimated fingertip force against the true tip force {run.plant}.Ftip{f}")
    rows = []
    for e in run.estimators:
        m = run.figures(e)
        if m["n"] == 0:
            rows.append([e, 0, "-", "-", "-", "-", "-", "-", m["early"], m["missed"]])
            continue
        rows.append([e, m["n"], f"{100 * m['within']:.1f} %", round(m["median"], 4), round(m["p95"], 4),
                     round(m["F_mean"], 4), round(m["F_p95"], 4), round(m["F_bias"], 4), m["early"], m["missed"]])
    page.text(f"Errors over the {run.members} member(s): at the detection sample |L_ch - L_challenges,true| "
              f"(the Figs. 15/16 criterion is <= 0.1 N), and |F - Ftip| over the first {WINDOW_S:g} s of contact.")
    page.table(["estimator", "detections", "within 0.1 N", "median L_ch err N", "p95 L_ch err N",
                "mean abs F err N", "p95 abs F err N", "mean F - Ftip N", "early", "missed"], rows)
    return page.write(out)


def _span(run, kd, k0):
    T = run.t.size
    start = (k0 if k0 is not None else (kd if kd is not None else 0))
    lo = max(0, start - int(0.5 * run.window))
    hi = min(T, start + int(1.25 * run.window))
    return slice(lo, hi)


def _mark(ax, run, kd, k0):
    if k0 is not None:
        ax.axvline(run.t[k0], color="0.5", ls=":", lw=1, label="touch starts")
    if kd is not None:
        ax.axvline(run.t[kd], color="r", ls="--", lw=1, label="detection")


def _fig15(run, m, kd, k0):
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = run.t
    a1.plot(t, run.L[m], lw=0.8, color="k", label="L (sensor)")
    a1.plot(t, run.ref[m], lw=1.2, color="C2", label="L_challenges,true = Lgrav + Llock + Ldrag")
    _mark(a1, run, kd, k0)
    a1.set_ylabel("N")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    for i, nm in enumerate(TERMS):
        a2.plot(t, run.terms[nm][m], lw=0.9, color=f"C{i}", label=nm)
    _mark(a2, run, kd, k0)
    a2.set_xlabel("t [s]")
    a2.set_ylabel("N")
    a2.legend(fontsize=8, ncol=3)
    a2.grid(alpha=0.3)
    a1.set_title(f"Load cell of finger {run.finger} and its decomposition")
    return fig


def _fig16(run, m, kd, k0):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4))
    lo, hi = max(0, kd - 60), min(run.t.size, kd + 40)
    s = slice(lo, hi)
    t = run.t[s]
    ax.plot(t, run.L[m, s], ".", ms=3, color="k", label="L samples")
    ax.plot(t, run.ref[m, s], color="C2", lw=1.5, label="L_challenges,true")
    for i, e in enumerate(run.estimators):
        ax.plot(t, run.est[e]["L_ch"][m, s], lw=1.2, color=f"C{i + 3}", label=f"{e}.L_ch")
    _mark(ax, run, kd, k0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("N")
    ax.set_title("Around detection: L_ch (held from detection) against the true L_challenges")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _fig_force(run, m, kd, k0):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4))
    s = _span(run, kd, k0)
    t = run.t[s]
    ax.plot(t, run.Ftip[m, s], color="k", lw=1.5, label="Ftip (true)")
    for i, e in enumerate(run.estimators):
        F = run.est[e]["F"][m, s]
        ax.plot(t, F, lw=1.0, color=f"C{i + 3}", label=f"{e}.F")
        if "F_std" in run.est[e]:
            sd = run.est[e]["F_std"][m, s]
            ax.fill_between(t, F - sd, F + sd, color=f"C{i + 3}", alpha=0.2, lw=0, label=f"{e}.F +- F_std")
    _mark(ax, run, kd, k0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("N")
    ax.set_title(f"Fingertip force, finger {run.finger}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig
