"""What the diagram file asks of the loop, and the nonlinear run that judges each design against it.

- :func:`file_checks`: the file's ``checks:``; :func:`step_check` the step check on the PID's measurement (its
  window, ``step_time`` .. ``stop``, is where the nonlinear step is judged), :func:`disturbance_check` the
  disturbance check on it (its window sets the horizon of the disturbance-rejection target);
- :func:`reference_step`: the size of the reference step the actuator limit is checked on: the diagram's own
  (a Step block at the PID's reference, else the step check's ``initial``/``final``, else a Constant reference
  against the measurement at t = 0), named with where it comes from;
- :func:`load_size`: the size of a DisturbanceStep the diagram adds in the loop (1 without one);
- :func:`nonlinear_step`: the diagram run with a design's gains: the step metrics in the step check's window
  (without a step check: from the reference's first move to the first disturbance), and every check of the
  file evaluated by :func:`sim.checks.evaluate` on that run (name -> passed, metrics, failures).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from ..checks import evaluate, stopped_outcome, tick_of
from ..engine import run
from ..errors import SimulationError
from ..identify import replace_block
from ..linearize import find_block, operating_point
from .analysis import STEP_KEYS, _defined, step_metrics


def file_checks(diagram) -> list:
    """The diagram file's checks (:class:`sim.checks.Check`), in the file's order."""
    return list(getattr(diagram, "checks", None) or [])


def _measurement(diagram, pid_path: str) -> str:
    return diagram.flatten().drivers[f"{pid_path}.y"]


def step_check(diagram, pid_path: str, checks=None):
    """The first step check of the file on the PID's measurement signal, or None."""
    ysrc = _measurement(diagram, pid_path)
    checks = file_checks(diagram) if checks is None else checks
    return next((c for c in checks if c.kind == "step" and c.spec.signal == ysrc), None)


def disturbance_check(diagram, pid_path: str, checks=None):
    """The first disturbance check of the file on the PID's measurement signal, or None."""
    ysrc = _measurement(diagram, pid_path)
    checks = file_checks(diagram) if checks is None else checks
    return next((c for c in checks if c.kind == "disturbance" and c.spec.signal == ysrc), None)


def _step_of(check):
    """(step_time, initial, final) of a step check (its envelope's fields when it has one)."""
    s = check.spec
    if s.envelope is not None:
        return s.envelope.StepTime, s.envelope.InitialValue, s.envelope.FinalValue
    return s.step_time, s.initial, s.final


def reference_step(diagram, pid_path: str, checks=None) -> tuple[float, str]:
    """(size, where it comes from) of the reference step for the actuator-limit test (``--step`` overrides it).

    The PID's reference driven by a Step block: final - initial. Else the step check on the measurement with
    both ``initial`` and ``final``: their difference. Else a Constant reference (or a step check's ``final``)
    against the measurement at t = 0. Else 1, said so."""
    flat = diagram.flatten()
    rsrc = flat.drivers.get(f"{pid_path}.r")
    blk = flat.blocks.get(rsrc.rpartition(".")[0]) if rsrc else None
    name = type(blk).type_name() if blk is not None else None
    if name == "Step" and blk.final != blk.initial:
        return float(blk.final - blk.initial), (f"the reference Step {rsrc.rpartition('.')[0]}: {blk.initial:g} -> "
                                                f"{blk.final:g} at t = {blk.step_time:g} s")
    sc = step_check(diagram, pid_path, checks)
    if sc is not None:
        _, initial, final = _step_of(sc)
        if initial is not None and final is not None and final != initial:
            return float(final - initial), f"the step check {sc.name}: {initial:g} -> {final:g}"
    target, what = None, None
    if name == "Constant" and not isinstance(blk.value, np.ndarray):
        target, what = float(blk.value), f"the reference Constant {rsrc.rpartition('.')[0]} = {blk.value:g}"
    elif sc is not None and _step_of(sc)[2] is not None:
        target, what = float(_step_of(sc)[2]), f"the step check {sc.name}'s final {_step_of(sc)[2]:g}"
    if target is not None:
        try:
            y0 = float(np.ravel(operating_point(diagram, 0.0).signals[_measurement(diagram, pid_path)])[0])
        except Exception:            # noqa: BLE001 - a diagram that cannot give t = 0: from 0
            y0 = 0.0
        if math.isfinite(y0) and target != y0:
            return target - y0, f"{what} against the measurement's {y0:g} at t = 0"
    return 1.0, "no reference step found in the diagram: 1 assumed (give step_size=)"


def load_size(diagram) -> tuple[float, str]:
    """(size, where) of the load disturbance: the first DisturbanceStep of the diagram, else a unit load."""
    flat = diagram.flatten()
    for path, blk in flat.blocks.items():
        if type(blk).type_name() == "DisturbanceStep" and blk.size != 0:
            return float(blk.size), f"the DisturbanceStep {path}"
    return 1.0, "a unit load"


def _disturbance_starts(diagram, checks) -> list[float]:
    """When the diagram's disturbances begin: its DisturbanceStep blocks and disturbance checks (s)."""
    flat = diagram.flatten()
    starts = [float(b.start) for b in flat.blocks.values() if type(b).type_name() == "DisturbanceStep"]
    starts += [float(c.spec.start) for c in checks if c.kind == "disturbance" and not c.spec.after]
    return sorted(starts)


def actuator_limit(diagram, pid_path: str) -> float | None:
    """The loop's actuator limit: the PID's own output limit, else that of a Saturation it drives directly."""
    pid = find_block(diagram, pid_path)
    lim = min(abs(pid.lower), abs(pid.upper))
    if math.isfinite(lim):
        return lim
    flat = diagram.flatten()
    for dst, src in flat.drivers.items():
        if src == f"{pid_path}.u":
            blk = flat.blocks[dst.rpartition(".")[0]]
            if type(blk).type_name() == "Saturation":
                lim = min(abs(blk.lower), abs(blk.upper))
                if math.isfinite(lim):
                    return lim
    return None


def with_gains(diagram, pid_path: str, kp: float, ki: float, kd: float):
    """A copy of ``diagram`` whose PID block at ``pid_path`` has these gains (in the block's form)."""
    pid = copy.copy(find_block(diagram, pid_path))
    pid.kp, pid.ki, pid.kd = float(kp), float(ki), float(kd)
    pid._k = None
    pid.Ts = None
    return replace_block(diagram, pid_path, pid)


def nonlinear_step(diagram, pid_path: str, kp, ki, kd, checks=None) -> dict:
    """Run the diagram with these gains: the PID's measurement against its reference, with step metrics, and the
    file's ``checks`` (default: all of them) evaluated on the run.

    Returns {"t", "y", "r", "k0", "k1", "step", "signal", "window", "check", "checks"}: the step is measured on
    ticks k0..k1 (the step check's window when the file has one on the measurement, else from the PID's first
    restart or the reference's first move to the first disturbance or the end); ``checks`` maps each check's
    name to {"passed", "metrics", "failures", "margin"} (``margin``: the smallest limit margin relative to the
    limit, negative when failing, :meth:`sim.checks.Outcome.margins`).
    """
    checks = file_checks(diagram) if checks is None else list(checks)
    flat = diagram.flatten()
    ysrc = flat.drivers[f"{pid_path}.y"]
    rsrc = flat.drivers.get(f"{pid_path}.r")
    reset = flat.drivers.get(f"{pid_path}.reset")
    log = [ysrc] + ([rsrc] if rsrc else []) + ([reset] if reset else [])
    for c in checks:
        log += [str(ref.name) for _, ref in c.refs()]
    log = list(dict.fromkeys(log))
    stopped = None
    try:
        res = run(with_gains(diagram, pid_path, kp, ki, kd), log=log)
    except SimulationError as e:
        res, stopped = e.result, e.message
    t, y = res.t, np.asarray(res[ysrc], float)
    if y.ndim > 1:
        y = y[0]
    r = np.asarray(res[rsrc], float) if rsrc else np.zeros_like(y)
    if r.ndim > 1:
        r = r[0]
    outcomes = [stopped_outcome(c, res, stopped) for c in checks] if stopped else evaluate(checks, res)
    by_name = {}
    for o in outcomes:
        m = o.margins()
        by_name[o.check.name] = {"passed": bool(o.ok), "metrics": {k: _defined(v[0]) for k, v in o.metrics.items()},
                                 "failures": o.failures(0) or ([o.notes[0]] if o.notes and o.notes[0] else []),
                                 "margin": float(m[0]) if len(m) else math.inf}
    sc = step_check(diagram, pid_path, checks)
    dt = diagram.dt
    if sc is not None:
        o = next(o for o in outcomes if o.check is sc)
        step = {k: _defined(o.metrics[k][0]) for k in STEP_KEYS}
        base = 0
        if sc.spec.after:
            holds = np.flatnonzero(sc.after.holds(res)[0])
            base = int(holds[0]) if holds.size else 0
        step_time = _step_of(sc)[0]
        k0 = min(base + tick_of(step_time, dt), t.size - 1)
        k1 = t.size if sc.spec.stop is None else min(base + tick_of(sc.spec.stop, dt), t.size)
        return {"t": t, "y": y, "r": r, "k0": k0, "k1": k1, "step": step, "signal": ysrc, "check": sc.name,
                "window": (float(t[k0]), float(t[k1 - 1] + dt)), "checks": by_name}
    # a PID that restarts on a pulse (a phase's entry) takes over there: the step is measured from its first
    # restart; otherwise from the first change of the reference
    pulses = np.flatnonzero(np.ravel(np.asarray(res[reset], float))[:t.size] != 0) if reset else np.zeros(0, int)
    moves = np.flatnonzero(r != r[0])
    k0 = int(pulses[0]) if pulses.size else (int(moves[0]) if moves.size else 0)
    # ... until the first disturbance after it: a load rejected is not part of the step
    k1 = t.size
    for s in _disturbance_starts(diagram, checks):
        k = tick_of(s, dt)
        if k0 + 10 < k < k1:
            k1 = k
            break
    step = step_metrics(t[k0:k1], y[k0:k1], float(y[k0]), float(r[k1 - 1]))
    return {"t": t, "y": y, "r": r, "k0": k0, "k1": k1, "step": step, "signal": ysrc, "check": None,
            "window": (float(t[k0]), float(t[k1 - 1] + dt)), "checks": by_name}
