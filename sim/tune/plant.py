"""The plant a PID drives, as the tuner sees it (:class:`LoopModel`): linearized or identified, its step-rule
description, and how well that description fits (:func:`fit_quality`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import identify
from ..errors import UserError
from ..linearize import find_block, freqresp, operating_point, plant_seen_by
from .analysis import _freq_grid
from .loop import simulate

#: a self-regulating step response overshooting its final value by more than this fraction is resonant: a
#: first- or second-order-plus-dead-time description (which never overshoots) cannot represent it
RESONANCE_OVERSHOOT = 0.10
#: a fit whose RMS residual exceeds this fraction of the response's range is flagged (a rough description)
FIT_RMS_WARN = 0.05


@dataclass
class LoopModel:
    """The plant a PID drives, as the tuner sees it."""

    P: object                 # discrete StateSpace, u -> y
    source: str               # linearize | step | relay
    model: object = None      # sim.identify.PlantModel when identified or fitted
    fopdt: object = None      # the step-rule description (PlantModel of kind fopdt/sopdt/integrating)
    ultimate: tuple = None    # (Ku, wu, where)
    relay: object = None      # sim.identify.RelayResult
    op_time: float = None
    fit_rms: float = None     # relative RMS residual of the step-rule description's fit (None: no fit)
    fit_warning: str = None   # why that description cannot represent the response, or None
    resonant: bool = False    # the response oscillates: the step rules are skipped (their model has no resonance)
    setup: dict = None        # what tune took from the diagram: reference step, checks, load (sim.tune.tune)


def plant_model(diagram, pid_path: str, source: str = "linearize", at: float | None = None,
                amplitude: float | None = None) -> LoopModel:
    """The loop's plant for tuning: linearized at ``at`` (None: the end of the run) or identified (a step test of
    ``amplitude`` from the operating point at ``at``, or from rest at a tenth of the run when ``at`` is None)."""
    block = find_block(diagram, pid_path)
    if type(block).type_name() != "PID":
        raise UserError(f"block is a {type(block).type_name()}, not a PID", pid_path)
    if source == "linearize":
        op = operating_point(diagram, at)
        P = plant_seen_by(diagram, pid_path, op=op)
        w = _freq_grid(diagram.dt, 400)
        if P.nstates == 0 or not np.any(np.abs(freqresp(P, w)) > 1e-12):
            raise UserError(f"the linearized loop of {pid_path} has zero gain at t = {op.t:g} s (the plant sticks, "
                            f"saturates or quantizes small signals there); identify a model instead: source='step' "
                            f"or source='relay'")
        lm = LoopModel(P, "linearize", op_time=op.t)
        lm.fopdt = _fit_linear_step(P, diagram.dt, diagram.duration)
        fit_quality(lm)
        return lm
    if source in ("step", "relay"):
        exp = identify.step_test(diagram, pid_path, amplitude=amplitude, at=at)
        model = identify.fit_step(exp)
        lm = LoopModel(model.sysd, source, model=model, fopdt=model)
        if source == "relay":
            lm.relay = identify.relay_test(diagram, pid_path)
            lm.ultimate = (lm.relay.Ku, lm.relay.wu, "relay test")
        fit_quality(lm)
        return lm
    raise UserError(f"source must be linearize, step or relay, got {source!r}")


def _fit_linear_step(P, dt, duration):
    """A step-rule description of a linear model: its own step response fitted like an experiment."""
    horizon = duration
    n = max(int(round(horizon / dt)), 50)
    t = np.arange(n) * dt
    t0 = 0.1 * horizon
    u = (t >= t0 - 1e-9).astype(float)
    y = simulate(P, u)[0]
    exp = identify.StepExperiment(t, u, y, t0, 0.0, 1.0, "linear model")
    return identify.fit_step(exp)


def _rule_inputs(m):
    """(K, T, L, T2) for the step rules from a fitted model; T = inf for an integrating one (K = Kv)."""
    p = m.params
    if m.kind == "fopdt":
        return p["K"], p["T"], p["L"], 0.0
    if m.kind == "sopdt":
        return p["K"], p["T1"], p["L"], p["T2"]
    return p["Kv"], math.inf, p["L"], p["T"]


def _fopdt_view(m):
    """(K, T, L) of a single-lag description (the half rule folds a second lag or an integrator's lag)."""
    K, T, L, T2 = _rule_inputs(m)
    if math.isfinite(T):
        return K, T + T2 / 2, L + T2 / 2
    return K, math.inf, L + T2



def sampling_made_dead_time(lm, Ts: float) -> str | None:
    """Why the delay-based step rules are outside their validity on this model, or None.

    Their gains grow as 1/L. The delay they see is the model's own (with a second lag folded in by the half rule)
    plus the zero-order hold's half sample. When the model's own part is under half a sample, the sampling
    makes up most of that L and sets the gains (the force loop: an integrator with a 0.1 ms lag and no dead
    time gives AMIGO kp = 0.35/(Kv L) = 92 V/N at Kv = 6.4 N/(V s)). SIMC is not flagged: its tau_c keeps the
    first move within the actuator limit (docs/tuning.md section 4).
    """
    if lm.fopdt is None:
        return None
    _, _, L_own = _fopdt_view(lm.fopdt)
    if L_own >= 0.5 * Ts:
        return None
    return (f"the model has next to no dead time of its own ({L_own:.3g} s, under half a sample): the delay these "
            f"rules see is the zero-order hold's half sample, which then sets their gains (they grow as 1/L), "
            f"outside their validity")


def fit_quality(lm: LoopModel) -> LoopModel:
    """Set ``lm.fit_rms`` (the relative RMS residual of the step-rule description's fit: the identified model's,
    or the fit of a linearized plant's own step response) and ``lm.fit_warning``/``lm.resonant``: a
    self-regulating response that overshoots its final value by more than :data:`RESONANCE_OVERSHOOT` is
    resonant (the damping ratio of the second-order system with that overshoot is given), which no first- or
    second-order-plus-dead-time model represents; a fit off by more than :data:`FIT_RMS_WARN` of the response's
    range is rough. Returns ``lm``."""
    m = lm.fopdt if lm.fopdt is not None else lm.model
    fit = getattr(m, "fit", None) or {}
    if "rel_rms" not in fit:
        return lm
    rms = float(fit["rel_rms"])
    lm.fit_rms = rms
    warn = None
    if m.kind != "integrating" and "tau" in fit:
        after = np.asarray(fit["t"]) >= fit["t0"] - 1e-9
        dy = (np.asarray(fit["y"], float)[after] - fit["y0"]) / fit["amplitude"]
        final = float(np.mean(dy[-max(3, dy.size // 20):])) if dy.size else 0.0
        if final != 0 and np.all(np.isfinite(dy)):
            g = dy / final
            os_ = float(np.max(g)) - 1.0
            if os_ > RESONANCE_OVERSHOOT:
                zeta = -math.log(os_) / math.sqrt(math.pi ** 2 + math.log(os_) ** 2) if os_ < 1 else 0.0
                lm.resonant = True
                warn = (f"the plant's step response overshoots its final value by {100 * os_:.3g} % and rings (a "
                        f"resonance, damping ratio about {zeta:.2g}): a first- or second-order-plus-dead-time "
                        f"model never overshoots and cannot represent it (the {m.kind} fit misses by "
                        f"{100 * rms:.3g} % RMS)")
    if warn is None and rms > FIT_RMS_WARN:
        warn = (f"the {m.kind} fit misses the step response by {100 * rms:.3g} % RMS of its range: the step rules' "
                f"description of the plant is rough")
    lm.fit_warning = warn
    return lm
