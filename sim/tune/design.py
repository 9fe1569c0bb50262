"""Tuning orchestration: every method on one loop (:func:`tune`), each design analysed, flagged where it is not
usable, run on the nonlinear diagram and judged against the file's checks; the recommendation
(:func:`recommend`)."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field

from .. import identify
from ..errors import UserError
from ..identify import sampling_made_ultimate_point, ultimate_point
from ..linearize import find_block, pid_model_parameters
from .analysis import Analysis, analyze, design_flaw
from .loop import LoopForm
from .margin import REJECT_MEASURES, design_margin, design_rejection
from .plant import LoopModel, _fopdt_view, _rule_inputs, fit_quality, plant_model, sampling_made_dead_time
from .requirements import (actuator_limit, disturbance_check, file_checks, load_size, nonlinear_step,
                           reference_step, step_check)
from .rules import (DELAY_RULES, KINDS, METHODS, STEP_RULES, ULTIMATE_RULES, NoRule, _parallel,
                    relay_cycle_too_short, rule_amigo, rule_cohen_coon, rule_imc, rule_simc, rule_tyreus_luyben,
                    rule_zn_step, rule_zn_ultimate, simc_tau_c)


@dataclass
class TuneResult:
    pid: str
    method: str
    type: str
    kp: float                  # the block's own gains (its form)
    ki: float
    kd: float
    N: float | None
    Kp: float                  # parallel gains
    Ki: float
    Kd: float
    analysis: Analysis
    nonlinear: dict = field(default_factory=dict)   # sim.tune.requirements.nonlinear_step's dict
    note: str = ""
    valid: bool = True         # False: outside the rule's validity or not a usable design (``note`` says why)
    fit_rms: float | None = None
    fit_warning: str | None = None
    reference_step: float | None = None

    @property
    def checks(self) -> dict:
        """The file's checks on this design's nonlinear run: name -> {passed, metrics, failures, margin}."""
        return self.nonlinear.get("checks", {}) if self.nonlinear else {}

    @property
    def checks_passed(self) -> bool | None:
        """Whether every check of the file passes on this design's run (None: the file has none, or no run)."""
        return all(c["passed"] for c in self.checks.values()) if self.checks else None

    def failures(self) -> list[str]:
        """'name: what fails' per failing check."""
        return [f"{name}: {'; '.join(c['failures']) or 'fails'}" for name, c in self.checks.items()
                if not c["passed"]]

    def flag(self, why: str) -> None:
        """Mark the design invalid (starred, never recommended) with the reason, keeping an earlier one."""
        self.note = why if self.valid or not self.note else f"{self.note}; {why}"
        self.valid = False

    def as_json(self) -> dict:
        a = self.analysis
        return {"pid": self.pid, "method": self.method, "type": self.type, "kp": _num(self.kp),
                "ki": _num(self.ki), "kd": _num(self.kd), "N": _num(self.N),
                "pm_deg": _num(a.pm_deg), "gm_db": _num(a.gm_db), "wc_rad_s": _num(a.wc), "ms": _num(a.ms),
                "step": {k: _num(v) for k, v in a.step.items()},
                "delay_margin_s": _num(a.delay_margin), "bandwidth_rad_s": _num(a.bandwidth),
                "stable": a.stable,
                "load_step": {k: _num(v) for k, v in a.load.items()},
                "nonlinear_step": {k: _num(v) for k, v in self.nonlinear.get("step", {}).items()},
                "nonlinear_window_s": ([_num(v) for v in self.nonlinear["window"]]
                                       if self.nonlinear.get("window") else None),
                "checks": {name: {"passed": c["passed"], "metrics": {k: _num(v) for k, v in c["metrics"].items()},
                                  "failures": list(c["failures"])} for name, c in self.checks.items()},
                "reference_step": _num(self.reference_step),
                "fit_rms": _num(self.fit_rms), "fit_warning": self.fit_warning,
                "valid": self.valid, "note": self.note}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _ideal_for(method, kind, lm: LoopModel, pm_deg, diagram, pid_path, u_max=None, step_size=1.0):
    if method in STEP_RULES and lm.resonant:
        raise NoRule(f"skipped: {lm.fit_warning}; the step rules would tune that model, not the plant")
    K, T, L, T2 = _rule_inputs(lm.fopdt)
    K1, T1, L1 = _fopdt_view(lm.fopdt)
    half = 0.5 * diagram.dt                       # the zero-order hold's delay (docs/tuning.md section 4)
    L, Lpos = L + half, L1 + half
    if method == "zn-step":
        return rule_zn_step(kind, K1, T1, Lpos)
    if method == "cohen-coon":
        return rule_cohen_coon(kind, K1, T1, Lpos)
    if method == "simc":
        if kind == "PI" and T2 > 0:           # the half rule, as rule_simc applies it, before the input bound
            Ts_, Ls_ = (T + T2 / 2 if math.isfinite(T) else T), L + T2 / 2
        else:
            Ts_, Ls_ = T, L
        return rule_simc(kind, K, T, L, T2, tau_c=simc_tau_c(K, Ts_, Ls_, u_max, step_size))
    if method == "amigo":
        return rule_amigo(kind, K1, T1, Lpos)
    if method == "imc":
        return rule_imc(kind, K1, T1, Lpos)
    if method == "zn-ultimate":
        Ku, wu = _ultimate(lm)
        return rule_zn_ultimate(kind, Ku, 2 * math.pi / wu)
    if method == "relay":
        if lm.relay is None:
            lm.relay = identify.relay_test(diagram, pid_path)
        return rule_tyreus_luyben(kind, lm.relay.Ku, lm.relay.Tu)
    raise UserError(f"unknown method {method!r}")


def _ultimate(lm: LoopModel):
    if lm.ultimate is None:
        Ku, wu = ultimate_point(lm.P)
        lm.ultimate = (Ku, wu, "model")
    return lm.ultimate[0], lm.ultimate[1]


def tune(diagram, pid_path: str, methods=("margin",), kind: str = "PI", pm_deg: float = 60.0,
         wc: float | None = None, source: str = "linearize", ms_max: float = 2.0, u_max: float | None = None,
         step_size: float | None = None, at: float | None = None, loop: LoopModel | None = None,
         amplitude: float | None = None, run_nonlinear: bool = True, reject: str | None = None,
         checks=None) -> tuple[list[TuneResult], LoopModel, list[str]]:
    """Tune PID ``pid_path`` of ``diagram`` by each method; returns (results, the loop model, skipped notes).

    ``step_size`` None: the diagram's reference step (:func:`sim.tune.requirements.reference_step`); ``reject``
    ``iae`` or ``peak``: the margin method minimizes that measure of a load step at the plant input instead of
    placing ``pm_deg`` at the fastest crossover; ``checks`` (default: the file's) are evaluated on every design's
    nonlinear run. What was taken from the diagram is in ``loop.setup``."""
    if kind not in KINDS:
        raise UserError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    for m in methods:
        if m not in METHODS:
            near = difflib.get_close_matches(m, METHODS, n=1)
            raise UserError(f"methods {m!r}: not a method" + (f"; did you mean {near[0]!r}?" if near else
                            f" (methods: {', '.join(METHODS)})"))
    if reject is not None and reject not in REJECT_MEASURES:
        raise UserError(f"reject must be one of {', '.join(REJECT_MEASURES)}, got {reject!r}")
    block = find_block(diagram, pid_path)
    if type(block).type_name() != "PID":
        raise UserError(f"block is a {type(block).type_name()}, not a PID", pid_path)
    if block.period != 1:
        raise UserError(f"the PID runs every {block.period} steps; tuning needs it at the base step", pid_path)
    form = LoopForm.of(block, diagram.dt)
    if kind in ("PD", "PID") and form.N is not None and form.filter_method == "forward_euler" \
            and form.N * form.Ts >= 2:
        raise UserError(f"PID {pid_path}: N*Ts >= 2 makes the forward-Euler derivative filter unstable")
    checks = file_checks(diagram) if checks is None else list(checks)
    if step_size is None:
        step_size, step_source = reference_step(diagram, pid_path, checks)
    else:
        step_source = "step_size="
    lm = loop or plant_model(diagram, pid_path, source, at, amplitude)
    if lm.fit_rms is None:
        fit_quality(lm)
    if u_max is None:
        u_max = actuator_limit(diagram, pid_path)
    elif u_max <= 0 or not math.isfinite(u_max):
        u_max = None                       # no actuator constraint
    dc = disturbance_check(diagram, pid_path, checks)
    horizon_load = diagram.duration
    if dc is not None:
        horizon_load = (dc.spec.until if dc.spec.until is not None else diagram.duration) - dc.spec.start
    load, load_source = load_size(diagram)
    lm.setup = {"step_size": step_size, "step_source": step_source, "u_max": u_max, "checks": checks,
                "step_check": step_check(diagram, pid_path, checks), "disturbance_check": dc,
                "load": load, "load_source": load_source, "reject": reject, "load_horizon": horizon_load}
    results, skipped = [], []
    invalid_ultimate = invalid_delay = None
    for method in methods:
        try:
            if method == "margin" and reject:
                kp, Ki, Kd, wc_, pm_, v = design_rejection(lm.P, form, kind, reject, wc, ms_max, u_max, step_size,
                                                           horizon_load, load)
                note = (f"the smallest {REJECT_MEASURES[reject]} of a load step at the plant input "
                        f"({v:.4g} for {load:g}, linear loop): PM {pm_:g} deg at wc = {wc_:.4g} rad/s")
            elif method == "margin":
                kp, Ki, Kd, _ = design_margin(lm.P, form, kind, pm_deg, wc, ms_max, u_max, step_size,
                                              diagram.duration)
                note = f"PM {pm_deg:g} deg placed at the crossover"
            else:
                kp_i, Ti, Td = _ideal_for(method, kind, lm, pm_deg, diagram, pid_path, u_max, step_size)
                kp, Ki, Kd = _parallel(kp_i, Ti, Td)
                note = ""
        except NoRule as e:
            skipped.append(f"{method}: {e}")
            continue
        except UserError as e:          # Infeasible, or a model this method cannot use (no ultimate point)
            if len(methods) == 1:
                raise
            skipped.append(f"{method}: {e.message}")
            continue
        if not all(math.isfinite(v) for v in (kp, Ki, Kd)):
            skipped.append(f"{method}: the rule gives non-finite gains for this model")
            continue
        bk = form.block_gains(kp, Ki, Kd)
        an = analyze(lm.P, form, kp, Ki, Kd, diagram.duration)
        res = TuneResult(pid_path, method, kind, *bk, form.N, kp, Ki, Kd, an, note=note, fit_rms=lm.fit_rms,
                         fit_warning=lm.fit_warning, reference_step=step_size)
        if method in DELAY_RULES:
            if invalid_delay is None:
                invalid_delay = sampling_made_dead_time(lm, diagram.dt) or ""
            if invalid_delay:
                res.flag(invalid_delay)
        if method in ULTIMATE_RULES:
            if invalid_ultimate is None:
                invalid_ultimate = sampling_made_ultimate_point(lm.P) or ""
            if invalid_ultimate:
                res.flag(invalid_ultimate)
            elif method == "relay" and lm.relay is not None and relay_cycle_too_short(lm.relay.Tu, diagram.dt):
                res.flag(f"the relay's cycle lasts {lm.relay.Tu / diagram.dt:.3g} samples (Tu = {lm.relay.Tu:.4g} "
                         f"s): a cycle that short is set by the sampling and the sensor's resolution, not by the "
                         f"plant, so the relay rule is outside its validity here")
        flaw = design_flaw(an)
        if flaw:
            res.flag(flaw)
        if run_nonlinear:
            res.nonlinear = nonlinear_step(diagram, pid_path, *bk, checks=checks)
        results.append(res)
    return results, lm, skipped


def current_design(diagram, pid_path: str, lm: LoopModel, kind: str, checks=None) -> TuneResult:
    """The gains the diagram has now, analysed and judged like a design (method 'current')."""
    block = find_block(diagram, pid_path)
    form = LoopForm.of(block, diagram.dt)
    p = pid_model_parameters(block)
    an = analyze(lm.P, form, p["kp"], p["Ki"], p["Kd"], diagram.duration)
    setup = lm.setup or {}
    res = TuneResult(pid_path, "current", kind, block.kp, block.ki, block.kd, form.N, p["kp"], p["Ki"], p["Kd"], an,
                     note="the gains in the diagram file", fit_rms=lm.fit_rms, fit_warning=lm.fit_warning,
                     reference_step=setup.get("step_size"))
    flaw = design_flaw(an)
    if flaw:
        res.flag(flaw)
    if checks is None:
        checks = setup.get("checks")
    res.nonlinear = nonlinear_step(diagram, pid_path, block.kp, block.ki, block.kd, checks=checks)
    return res


def recommend(results: list[TuneResult], ms_max: float = 2.0, overshoot_max: float = 10.0):
    """(result, reason): among the valid designs (never one starred: outside its rule's validity, unstable,
    PM < 20 deg or Ms > 3), those that pass the file's checks on the nonlinear diagram, Ms <= ``ms_max`` and (when no
    step check of the file judges the step) overshoot <= ``overshoot_max`` %; of them the fastest nonlinear settling
    (ties within 2 %: the smaller overshoot, then Ms). When the file has checks and no valid design passes them: the
    closest one (the largest smallest limit margin), named as failing. Without checks and no design within the
    limits: the stable design with the smallest Ms. (None, why) when no design is valid."""
    results = [r for r in results if r.method != "current" and r.valid]
    if not results:
        return None, "no valid design (each is starred: outside its rule's validity or not usable)"
    with_checks = any(r.checks for r in results)
    def nl(r, k):
        return (r.nonlinear.get("step") or r.analysis.step).get(k)
    def os_ok(r):
        if r.nonlinear.get("check"):          # the file's step check judges the overshoot (if it limits it)
            return True
        return nl(r, "overshoot") is not None and nl(r, "overshoot") <= overshoot_max
    ok = [r for r in results if r.analysis.stable and r.analysis.ms <= ms_max and os_ok(r)
          and nl(r, "settling_time") is not None and (r.checks_passed is not False)]
    judged = "pass the file's checks" if with_checks else ""
    if ok:
        fastest = min(nl(r, "settling_time") for r in ok)
        # designs that settle within 2 % of the fastest are a tie (a saturated approach sets the time for all):
        # then the smaller overshoot, then the smaller Ms
        tied = [r for r in ok if nl(r, "settling_time") <= 1.02 * fastest]
        best = min(tied, key=lambda r: (round(nl(r, "overshoot") or 0.0, 1), r.analysis.ms))
        limits = f"Ms <= {ms_max:g}" + ("" if best.nonlinear.get("check") else
                                         f" and overshoot <= {overshoot_max:g} %")
        win = best.nonlinear.get("window")
        where = (f" in the step check {best.nonlinear['check']}'s window {win[0]:g}-{win[1]:g} s"
                 if best.nonlinear.get("check") and win else "")
        why = (f"{best.method}: the fastest settling on the nonlinear diagram ({nl(best, 'settling_time'):.3g} s"
               f"{where}) among the {len(ok)} valid stable designs with {limits}"
               + (f" that {judged}" if judged else ""))
        if len(tied) > 1:
            why += (f"; {len(tied)} of them settle within 2 % of each other, and this one has the smallest "
                    f"overshoot there ({nl(best, 'overshoot'):.3g} %), then Ms ({best.analysis.ms:.3g})")
        return best, why
    stable = [r for r in results if r.analysis.stable]
    if with_checks and stable:
        passing = [r for r in stable if r.checks_passed]
        if passing:             # they pass the checks but miss Ms or settle nowhere: the smallest Ms of them
            best = min(passing, key=lambda r: r.analysis.ms)
            return best, (f"{best.method}: passes the file's checks, but no design does so with Ms <= {ms_max:g} "
                          f"and a settled step; this one has the smallest Ms ({best.analysis.ms:.3g})")
        best = max(stable, key=lambda r: (min(c["margin"] for c in r.checks.values()), -r.analysis.ms))
        return best, (f"{best.method}: FAILS the file's checks ({'; '.join(best.failures())}); no valid design "
                      f"passes them, and this one comes closest (its worst limit margin is the largest)")
    if stable:
        best = min(stable, key=lambda r: r.analysis.ms)
        return best, (f"{best.method}: no design settles within Ms <= {ms_max:g} and {overshoot_max:g} % "
                      f"overshoot; this one has the smallest Ms ({best.analysis.ms:.3g})")
    return None, "no design gives a stable linear loop"
