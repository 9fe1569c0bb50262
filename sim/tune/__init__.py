"""PID tuning for the PID block's exact discretization, analysed with python-control, judged by the file's checks.

    from sim.tune import tune
    results = tune(diagram, "pid", methods=["margin", "simc"], kind="PI")
    results[0].kp, results[0].ki, results[0].kd, results[0].pm_deg, results[0].ms

The loop is the PID block's own: C(z) is the block's linear model (:func:`sim.linearize.pid_state_space`, for its
form, integrator and filter methods and N), P(z) the plant the block drives (linearized, or identified from an
experiment: :mod:`sim.identify`), L(z) = C(z) P(z) with negative feedback. The gains returned plug into the block
unchanged (in its own ``form``).

Methods (``kind`` P, PI, PD or PID; a method without a rule for that kind is skipped with a note):

- ``margin``: the loop's phase margin is placed at the target (default 60 deg) at the crossover wc, as MATLAB's
  pidtune does: L(e^{j wc Ts}) = e^{j(PM - 180 deg)}, solved exactly for the block's discrete C(z) (its gains
  enter C linearly); a PID also keeps Ti = 4 Td. Without a given wc the fastest wc on a grid is chosen whose design
  is stable, has a single gain crossover, Ms <= ``ms_max`` and keeps the control effort of the linear loop's
  response to a reference step of ``step_size`` (default: the diagram's own, :func:`reference_step`) within the
  actuator limit ``u_max`` (default: the PID's own output limit, else that of a Saturation block it drives
  directly; no limit, no constraint). A P controller places the phase margin only (wc follows from it). With
  ``reject`` ``iae`` or ``peak`` the phase margin is searched too (30-75 deg) and the design with the smallest
  IAE or peak deviation of a load step at the plant input wins (:func:`design_rejection`).
- ``zn-step`` (Ziegler-Nichols 1942, reaction curve): a = K L / T; P kp = 1/a; PI kp = 0.9/a, Ti = 3L;
  PID kp = 1.2/a, Ti = 2L, Td = L/2.
- ``zn-ultimate`` (Ziegler-Nichols 1942, ultimate cycle): P kp = 0.5 Ku; PI kp = 0.45 Ku, Ti = Tu/1.2;
  PID kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8.
- ``cohen-coon`` (Cohen and Coon 1953), r = L/T: P kp K = (1/r)(1 + r/3); PI kp K = (1/r)(0.9 + r/12),
  Ti = L (30 + 3r)/(9 + 20r); PD kp K = (1/r)(1.25 + r/6), Td = L (6 - 2r)/(22 + 3r); PID kp K = (1/r)(4/3 + r/4),
  Ti = L (32 + 6r)/(13 + 8r), Td = 4L/(11 + 2r).
- ``simc`` (Skogestad 2003), tau_c = L, raised where needed so that the first move Kc * ``step_size`` stays
  within the actuator limit (:func:`simc_tau_c`; a plant with almost no delay otherwise gets absurd gains):
  FOPDT PI kp = T/(K (tau_c + L)), Ti = min(T, 4 (tau_c + L));
  SOPDT PID (series) kp = T1/(K (tau_c + L)), Ti = min(T1, 4 (tau_c + L)), Td = T2; integrating
  Kv e^{-Ls}/s: kp = 1/(Kv (tau_c + L)), Ti = 4 (tau_c + L) (with a lag T as Td for PID, or half of it added to
  L for PI).
- ``amigo`` (Astrom and Hagglund 2004): PI kp = 0.15/K + (0.35 - L T/(L + T)^2) T/(K L),
  Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2); PID kp = (0.2 + 0.45 T/L)/K, Ti = L (0.4 L + 0.8 T)/(L + 0.1 T),
  Td = 0.5 L T/(0.3 L + T); integrating plants (the limits T -> inf): PI kp = 0.35/(Kv L), Ti = 13.4 L;
  PID kp = 0.45/(Kv L), Ti = 8 L, Td = 0.5 L.
- ``imc`` (Rivera, Morari and Skogestad 1986, first-order Pade of the delay), closed-loop time constant lambda:
  PI kp K = (2T + L)/(2 lambda), Ti = T + L/2; PID kp K = (2T + L)/(2 (lambda + L)), Ti = T + L/2,
  Td = T L/(2T + L); integrating (Chien and Fruehauf 1990) PI kp = (2 lambda + L)/(Kv (lambda + L)^2),
  Ti = 2 lambda + L. Default lambda = max(1.7 L, T/5) for PI, max(0.8 L, T/5) for PID (their smallest
  recommended lambda/L, and at most five times faster than the open loop).
- ``relay`` (Tyreus and Luyben 1992, on the ultimate point of a relay test on the nonlinear diagram):
  PI kp = Ku/3.2, Ti = 2.2 Tu; PID kp = Ku/2.2, Ti = 2.2 Tu, Td = Tu/6.3.

The step-response rules use a first-order-plus-dead-time (or integrating) description of the plant (its fit
quality in ``LoopModel.fit_rms`` and ``fit_warning``; on a resonant plant they are skipped with the reason): the fitted
model itself, or, for a linearized plant, a fit of its own step response. Their dead time L gets half a sample
added for the zero-order hold of the discrete loop (Skogestad's advice for sampled control): a sampled step
response shows the continuous one exactly, so the fit cannot see that delay of the loop.
Ideal-form results (kp, Ti, Td) become the parallel gains Ki = kp/Ti, Kd = kp Td (series SIMC first goes to
ideal form), then the block's form.

Analysis of each design (python-control, ``stability_margins(..., method='frd')`` on the discrete loop): gain
margin (dB) and its frequency, phase margin (deg) at the crossover wc, Ms = max |1/(1 + L)|, the delay margin
PM/wc (s), the closed-loop bandwidth (the first frequency where |T| falls 3 dB below |T(1)|), closed-loop
stability from the poles, and the step metrics of the linear closed loop r -> y (with the block's setpoint
weights b, c): 10-90 % rise time (first samples at or above each level), 2 % settling time, overshoot (% of
the step), by :func:`sim.checks.step_metrics` (the checks' own function), and the IAE and peak deviation of a
load step at the plant input. A design whose closed loop is unstable, whose PM is under 20 deg or whose Ms
exceeds 3 is flagged (``valid`` false, the reason in ``note``) like a rule outside its validity, and never
recommended.

The diagram is then run with the gains (its own reference, disturbances and limits) and judged as the file
asks: the step in the window of its step check on the PID's measurement (``step_time`` .. ``stop``; without one,
from the reference's first move to the first disturbance), and every check of the file evaluated on the run
(:mod:`sim.tune.requirements`). The reference step of the actuator-limit test is the diagram's own unless
``step_size`` is given. The recommendation passes the file's checks (or is the closest design, named as failing).

Modules: :mod:`.rules` (the formulas), :mod:`.loop` (C(z), the closed loop, simulation), :mod:`.analysis`,
:mod:`.margin` (the margin design and the disturbance-rejection target), :mod:`.plant` (the plant model and its
fit quality), :mod:`.requirements` (the file's checks and the nonlinear run), :mod:`.design` (orchestration and
the recommendation).
"""

from __future__ import annotations

#: every name this package offers -> its submodule; imported on first use (PEP 562), so that
#: ``from sim.tune.rules import METHODS`` (graspsim's parser of ``tune``) does not import numpy and the
#: analysis (python-control is imported by the functions that use it)
_NAMES = {
    "MS_MAX_VALID": "analysis", "PM_MIN": "analysis", "STEP_KEYS": "analysis", "Analysis": "analysis",
    "_analysis_grid": "analysis", "_freq_grid": "analysis", "analyze": "analysis", "design_flaw": "analysis",
    "load_step_metrics": "analysis", "step_metrics": "analysis", "TuneResult": "design", "_ideal_for": "design",
    "_num": "design", "_ultimate": "design", "current_design": "design", "recommend": "design", "tune": "design",
    "LoopForm": "loop", "_delay_of": "loop", "closed_loop": "loop", "simulate": "loop", "REJECT_MEASURES": "margin",
    "REJECT_PMS": "margin", "design_margin": "margin", "design_rejection": "margin", "LoopModel": "plant",
    "_fit_linear_step": "plant", "_fopdt_view": "plant", "_rule_inputs": "plant", "fit_quality": "plant",
    "plant_model": "plant", "sampling_made_dead_time": "plant", "actuator_limit": "requirements",
    "disturbance_check": "requirements", "file_checks": "requirements", "load_size": "requirements",
    "nonlinear_step": "requirements", "reference_step": "requirements", "step_check": "requirements",
    "with_gains": "requirements", "DELAY_RULES": "rules", "KINDS": "rules", "METHODS": "rules",
    "RELAY_MIN_SAMPLES": "rules", "STEP_RULES": "rules", "ULTIMATE_RULES": "rules", "Infeasible": "rules",
    "NoRule": "rules", "_ideal": "rules", "_parallel": "rules", "relay_cycle_too_short": "rules",
    "rule_amigo": "rules", "rule_cohen_coon": "rules", "rule_imc": "rules", "rule_simc": "rules",
    "rule_tyreus_luyben": "rules", "rule_zn_step": "rules", "rule_zn_ultimate": "rules", "simc_tau_c": "rules",
}

__all__ = ["METHODS", "KINDS", "TuneResult", "Infeasible", "LoopForm", "tune", "design_margin", "analyze",
           "step_metrics", "rule_zn_step", "rule_zn_ultimate", "rule_cohen_coon", "rule_simc", "rule_amigo",
           "rule_imc", "rule_tyreus_luyben", "simc_tau_c", "with_gains", "plant_model", "design_rejection",
           "current_design", "recommend", "closed_loop", "simulate", "nonlinear_step", "LoopModel", "NoRule",
           "reference_step", "fit_quality", "design_flaw", "load_step_metrics", "actuator_limit"]


def __getattr__(name):
    module = _NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_NAMES))
