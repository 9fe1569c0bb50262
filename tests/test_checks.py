"""Response checks (sim/checks.py) against independent references.

Step metrics are compared with python-control's ``step_info`` on the same samples (22 generated responses:
under- and over-damped, non-minimum phase, negative gain, never settling). Both take a level as reached on the
first sample at or beyond it (no interpolation), so every metric agrees to 1e-9, none to "one tick". Disturbance,
bounds and latency metrics are compared with plain loops written here.
"""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import sim
from sim.checks import METRICS, evaluate, parse_checks, step_metrics
from sim.errors import UserError
from sim.results import RunResult

DT = 0.01
T = np.arange(2001) * DT          # 20 s


def _systems():
    s = control.tf("s")
    out = {}
    for z in (0.05, 0.2, 0.4, 0.6, 0.707, 0.9, 1.0, 1.5, 2.5, 4.0):       # 0.05: never settles within 20 s
        out[f"2nd-order zeta={z}"] = 1 / (s**2 + 2 * z * s + 1)
    for a in (0.5, 1.0, 2.0):                                            # non-minimum phase: undershoot
        for z in (0.3, 0.8):
            out[f"nmp a={a} zeta={z}"] = (-a * s + 1) / (s**2 + 2 * z * s + 1)
    out["3rd-order"] = 1 / ((s + 1) * (s**2 + 0.4 * s + 1))
    out["triple pole"] = 1 / (s + 1) ** 3
    out["gain 2/3 with a zero"] = (s + 2) / ((s + 1) * (s + 3))
    out["negative gain"] = -2 / (s**2 + s + 1)
    out["undamped (never settles)"] = 1 / (s**2 + 1)
    out["lead zero (overshoot without oscillation)"] = (3 * s + 1) / (s**2 + 2 * s + 1)
    return out


SYSTEMS = _systems()
PAIRS = {"rise_time": "RiseTime", "settling_time": "SettlingTime", "overshoot": "Overshoot",
         "undershoot": "Undershoot", "peak": "Peak", "peak_time": "PeakTime"}


def _response(sys, noise=0.0, seed=0):
    y = control.step_response(sys, T).outputs
    if noise:
        y = y + noise * np.random.default_rng(seed).standard_normal(len(y))
    return np.asarray(y, float)


def _assert_matches(ours: dict, ref: dict, label: str):
    for m, k in PAIRS.items():
        a, b = float(ours[m]), float(ref[k])
        if math.isnan(b):
            assert math.isnan(a), f"{label}: {m} = {a}, step_info NaN"
        else:
            assert a == pytest.approx(b, abs=1e-9), f"{label}: {m} = {a}, step_info {b}"


def test_at_least_20_generated_responses():
    assert len(SYSTEMS) >= 20
    ys = [_response(sys) for sys in SYSTEMS.values()]
    assert any(control.step_info(y, T)["Undershoot"] > 1 for y in ys)          # non-minimum phase present
    gains = [float(control.dcgain(sys)) for sys in SYSTEMS.values()]
    # never settling (against the DC gain: against the last sample every response "settles" at the end)
    assert sum(math.isnan(control.step_info(y, T, yfinal=g)["SettlingTime"]) for y, g in zip(ys, gains)) >= 2
    assert any(control.step_info(y, T)["Overshoot"] == 0 for y in ys)          # over-damped present


@pytest.mark.parametrize("label", list(SYSTEMS))
@pytest.mark.parametrize("final", ["last sample", "dcgain"])
def test_step_metrics_equal_step_info(label, final):
    y = _response(SYSTEMS[label], noise=0.002 if "zeta=0.6" in label else 0.0)
    yf = y[-1] if final == "last sample" else float(control.dcgain(SYSTEMS[label]))
    ref = control.step_info(y, T, yfinal=yf)
    ours = step_metrics(y[None], T, np.zeros(1), np.array([yf]))
    _assert_matches({k: v[0] for k, v in ours.items()}, ref, label)


def test_step_metrics_band_and_levels_follow_step_info_options():
    y = _response(SYSTEMS["2nd-order zeta=0.4"])
    ref = control.step_info(y, T, SettlingTimeThreshold=0.05, RiseTimeLimits=(0.05, 0.95))
    ours = step_metrics(y[None], T, np.zeros(1), y[-1:], rise=(0.05, 0.95), settling=0.05)
    _assert_matches({k: v[0] for k, v in ours.items()}, ref, "5 % band")


def test_vectorized_over_an_ensemble_equals_row_by_row():
    """All 22 responses as one ensemble: each member's metrics are that response's step_info."""
    Y = np.stack([_response(sys) for sys in SYSTEMS.values()])
    r = RunResult(T, {"p.y": Y}, {"dt": DT, "n_members": len(Y)})
    check = parse_checks([{"name": "s", "kind": "step", "signal": "p.y", "initial": 0.0}], lambda kp: "x")[0]
    (o,) = evaluate([check], r)
    for row, label in enumerate(SYSTEMS):
        _assert_matches({k: v[row] for k, v in o.metrics.items()}, control.step_info(Y[row], T), label)


def test_step_time_and_initial_shift_the_response():
    """A step at 1.5 s from 3.0 to 5.0 of the zeta=0.4 response: the metrics of the response from 0 to 2."""
    y = _response(SYSTEMS["2nd-order zeta=0.4"])
    k0 = 150
    shifted = np.concatenate([np.full(k0, 3.0), 3.0 + 2.0 * y])[: len(T)]
    r = RunResult(T, {"p.y": shifted}, {"dt": DT, "n_members": 1})
    check = parse_checks([{"name": "s", "kind": "step", "signal": "p.y", "step_time": 1.5, "final": 5.0}],
                         lambda kp: "x")[0]
    (o,) = evaluate([check], r)
    ref = control.step_info(2.0 * y[: len(T) - k0], T[: len(T) - k0], yfinal=2.0)
    _assert_matches({k: v[0] for k, v in o.metrics.items()}, ref, "shifted")
    assert o.metrics["steady_state_error"][0] == pytest.approx(abs(5.0 - shifted[-1]), abs=1e-12)


def test_step_check_in_a_diagram_equals_step_info_on_the_logged_signal():
    d = sim.loader.loads("""
name: lti-step
dt: 0.01
duration: 20.0
blocks:
  u: {type: Constant, value: 1.0}
  p: {type: LTI, sys: {tf: [[-1.0, 1.0], [1.0, 0.8, 1.0]]}, method: zoh}
wires: [u.y -> p.u]
checks:
  - {name: nmp, kind: step, signal: p.y, undershoot: {max: 50}}
""")
    r = sim.run(d)
    (o,) = evaluate(d.checks, r)
    _assert_matches({k: v[0] for k, v in o.metrics.items()}, control.step_info(r["p.y"], r.t), "diagram")
    assert o.passed[0] == (o.metrics["undershoot"][0] <= 50)


def test_envelope_form_is_time_to_percent_rise_and_band_settling():
    """Simulink's StepResponseEnvelope fields: RiseTime is reached at PercentRise, settling within PercentSettling."""
    y = _response(SYSTEMS["2nd-order zeta=0.6"])
    r = RunResult(T, {"p.y": y}, {"dt": DT, "n_members": 1})
    env = {"StepTime": 0.0, "InitialValue": 0.0, "FinalValue": 1.0, "RiseTime": 2.0, "PercentRise": 80.0,
           "SettlingTime": 7.0, "PercentSettling": 2.0, "PercentOvershoot": 10.0, "PercentUndershoot": 1.0}
    check = parse_checks([{"name": "e", "kind": "step", "signal": "p.y", "envelope": env}], lambda kp: "x")[0]
    (o,) = evaluate([check], r)
    first_80 = next(k for k in range(len(y)) if y[k] >= 0.8)
    last_out = max(k for k in range(len(y)) if abs(y[k] - 1.0) >= 0.02)
    assert o.metrics["rise_time"][0] == pytest.approx(T[first_80], abs=1e-12)
    assert o.metrics["settling_time"][0] == pytest.approx(T[last_out + 1], abs=1e-12)
    assert o.metrics["overshoot"][0] == pytest.approx(100 * (y.max() - 1.0), abs=1e-9)
    assert check.limits == {"rise_time": {"max": 2.0}, "settling_time": {"max": 7.0}, "overshoot": {"max": 10.0},
                            "undershoot": {"max": 1.0}}
    assert o.passed[0] == (T[first_80] <= 2.0 and T[last_out + 1] <= 7.0 and y.max() <= 1.1)


def test_step_without_a_step_is_undefined_and_fails():
    r = RunResult(T, {"p.y": np.ones(len(T))}, {"dt": DT, "n_members": 1})
    check = parse_checks([{"name": "s", "kind": "step", "signal": "p.y", "initial": 1.0,
                           "rise_time": {"max": 5}}], lambda kp: "x")[0]
    (o,) = evaluate([check], r)
    assert math.isnan(o.metrics["rise_time"][0]) and not o.passed[0]
    assert "undefined" in o.failures(0)[0]


# ---------------------------------------------------------------------- disturbance, bounds, latency
def _disturbed(seed=3):
    """A signal at 2.0 pushed down from 4 s to 6 s, recovering exponentially after, with noise."""
    rng = np.random.default_rng(seed)
    y = np.full(len(T), 2.0)
    for k, t in enumerate(T):
        if 4.0 <= t < 6.0:
            y[k] = 2.0 - 0.8 * (1 - math.exp(-(t - 4.0) / 0.3))
        elif t >= 6.0:
            y[k] = 2.0 - 0.8 * (1 - math.exp(-2.0 / 0.3)) * math.exp(-(t - 6.0) / 1.2) + 0.01
    return y + 0.001 * rng.standard_normal(len(T))


def test_disturbance_metrics_against_hand_computation():
    y = _disturbed()
    r = RunResult(T, {"p.y": y}, {"dt": DT, "n_members": 1})
    spec = {"name": "push", "kind": "disturbance", "signal": "p.y", "start": 4.0, "stop": 6.0, "band": 0.05,
            "max_deviation": {"max": 1.0}, "recovery_time": {"max": 5.0}, "final_offset": {"max": 0.02}}
    (o,) = evaluate(parse_checks([spec], lambda kp: "x"), r)
    k_start, k_stop = 400, 600
    base = y[k_start - 1]
    dev = [abs(y[k] - base) for k in range(k_start, len(y))]
    last_out = max(k for k in range(k_stop, len(y)) if abs(y[k] - base) > 0.05)
    assert o.metrics["max_deviation"][0] == pytest.approx(max(dev), abs=1e-12)
    assert o.metrics["recovery_time"][0] == pytest.approx((last_out + 1 - k_stop) * DT, abs=1e-9)
    assert o.metrics["final_offset"][0] == pytest.approx(abs(y[-1] - base), abs=1e-12)
    assert o.metrics["iae"][0] == pytest.approx(sum(dev) * DT, rel=1e-12)
    assert o.passed[0]


def test_disturbance_band_percent_baseline_and_never_recovering():
    y = _disturbed()
    y[1500:] -= 0.3                         # does not come back
    r = RunResult(T, {"p.y": y}, {"dt": DT, "n_members": 1})
    spec = {"name": "push", "kind": "disturbance", "signal": "p.y", "start": 4.0, "stop": 6.0, "baseline": 2.0,
            "band_percent": 10, "until": 18.0, "recovery_time": {"max": 5.0}}
    (o,) = evaluate(parse_checks([spec], lambda kp: "x"), r)
    dev = [abs(y[k] - 2.0) for k in range(400, 1800)]
    assert o.metrics["max_deviation"][0] == pytest.approx(max(dev), abs=1e-12)
    assert o.metrics["final_offset"][0] == pytest.approx(abs(y[1799] - 2.0), abs=1e-12)
    assert math.isnan(o.metrics["recovery_time"][0]) and not o.passed[0]
    assert "never recovers" in o.failures(0)[0]


def test_bounds_with_window_during_and_after():
    rng = np.random.default_rng(5)
    y = 1.0 + 0.5 * np.sin(T) + 0.01 * rng.standard_normal(len(T))
    phase = np.where(T >= 7.3, 3.0, np.where(T >= 2.0, 2.0, 1.0))
    push = (T >= 9.0) & (T < 11.0)
    r = RunResult(T, {"p.y": y, "ph.phase": phase, "d.on": push}, {"dt": DT, "n_members": 1})
    specs = [{"name": "win", "kind": "bounds", "signal": "p.y", "start": 1.0, "stop": 3.0, "min": 0.0},
             {"name": "push", "kind": "bounds", "signal": "p.y", "during": "d.on", "min": 0.6, "max": 1.6},
             {"name": "ph3", "kind": "bounds", "signal": "p.y", "after": "ph.phase == 3", "start": 0.5,
              "stop": 2.0, "max": 2.0}]
    o = evaluate(parse_checks(specs, lambda kp: "x"), r)
    sel = [k for k in range(len(T)) if 100 <= k < 300]
    assert o[0].metrics["min"][0] == min(y[k] for k in sel) and o[0].metrics["max"][0] == max(y[k] for k in sel)
    sel = [k for k in range(len(T)) if push[k]]
    assert o[1].metrics["min"][0] == min(y[k] for k in sel)
    assert o[1].passed[0] == (min(y[k] for k in sel) >= 0.6 and max(y[k] for k in sel) <= 1.6)
    k_event = next(k for k in range(len(T)) if phase[k] == 3)
    sel = range(k_event + 50, k_event + 200)
    assert o[2].metrics["max"][0] == max(y[k] for k in sel)


def test_latency_ticks_and_seconds():
    n = 4
    fn = np.zeros((n, len(T)))
    contact = np.zeros((n, len(T)), dtype=bool)
    fn[0, 300:] = 0.4
    contact[0, 307:] = True                  # 7 ticks late
    fn[1, 500:] = 0.1
    contact[1, 450:] = True                  # a false detection before the touch: negative
    fn[2, 800:] = 0.2                        # never detected
    contact[3, 100:] = True                  # never touched
    r = RunResult(T, {"hand.fn1": fn, "f1.contact": contact}, {"dt": DT, "n_members": n})
    spec = {"name": "det", "kind": "latency", "trigger": "hand.fn1 > 0", "response": "f1.contact",
            "latency_ticks": {"min": 0, "max": 10}}
    (o,) = evaluate(parse_checks([spec], lambda kp: "x"), r)
    assert o.metrics["latency_ticks"][:2].tolist() == [7.0, -50.0]
    assert o.metrics["latency"][0] == pytest.approx(0.07) and o.metrics["latency"][1] == pytest.approx(-0.5)
    assert np.isnan(o.metrics["latency_ticks"][2:]).all()
    assert o.passed.tolist() == [True, False, False, False]
    assert "f1.contact" in o.notes[2] and "hand.fn1" in o.notes[3]
    assert o.pass_rate == 0.25 and o.worst() in (2, 3)


def test_latency_when_judges_only_the_members_it_holds_for_at_the_trigger():
    """``when``: a member is judged only if the condition holds on the trigger's first tick; the others pass with no
    metric and a note, rank last for the worst rows, and a pair of complementary checks judges every member once
    (the stable grasp's pre-lock 10 and lock-zone 60 samples)."""
    n = 5
    fn = np.zeros((n, len(T)))
    lam = np.zeros((n, len(T)))
    contact = np.zeros((n, len(T)), dtype=bool)
    for i, (touch, late, locked) in enumerate([(300, 7, 0.0), (300, 30, 0.0), (300, 30, 0.5), (400, 70, 0.9),
                                               (None, 0, 0.0)]):
        if touch is not None:
            fn[i, touch:] = 0.3
            contact[i, touch + late:] = True
            lam[i, touch:] = locked              # the lock state from the touch on (0 before it)
    r = RunResult(T, {"hand.fn1": fn, "f1.contact": contact, "hand.lam1": lam}, {"dt": DT, "n_members": n})
    base = {"kind": "latency", "trigger": "hand.fn1 > 0", "response": "f1.contact"}
    pre, lock = evaluate(parse_checks([
        {**base, "name": "pre", "when": "hand.lam1 < 0.02", "latency_ticks": {"min": 0, "max": 10}},
        {**base, "name": "lock", "when": "hand.lam1 >= 0.02", "latency_ticks": {"min": 0, "max": 60}}],
        lambda kp: "x"), r)
    assert pre.passed.tolist() == [True, False, True, True, False]       # 7 ok, 30 late; 2 and 3 not judged
    assert lock.passed.tolist() == [True, True, True, False, False]      # 30 ok, 70 late; 0 and 1 not judged
    assert pre.metrics["latency_ticks"][:2].tolist() == [7.0, 30.0] and np.isnan(pre.metrics["latency_ticks"][2:]).all()
    assert lock.metrics["latency_ticks"][2:4].tolist() == [30.0, 70.0]
    assert "not judged" in pre.notes[2] and "hand.lam1 < 0.02" in pre.notes[2] and "never holds" in pre.notes[4]
    assert pre.failures(2) == [] and pre.failures(1) and pre.worst_rows(5)[-1] in (2, 3)
    assert math.isinf(pre.margins()[2]) and pre.margins()[2] > 0 and pre.margins()[4] == -np.inf
    # every member judged by exactly one of the two (the untouched one by both: its trigger never holds)
    judged = ~np.isnan(pre.metrics["latency_ticks"]) | ~np.isnan(lock.metrics["latency_ticks"])
    assert judged.tolist() == [True, True, True, True, False]


def test_a_bad_latency_when_is_located():
    spec = {"name": "det", "kind": "latency", "trigger": "hand.fn1 > 0", "response": "f1.contact",
            "when": "hand.lam1 >> 1", "latency_ticks": {"max": 10}}
    with pytest.raises(UserError, match=r"checks\.0\.when: expected a condition"):
        parse_checks([spec], lambda kp: ".".join(map(str, ("checks", *kp))))


def test_every_kind_lists_its_metrics():
    assert set(METRICS) == {"step", "disturbance", "bounds", "latency"}
    assert list(METRICS["step"]) == ["rise_time", "settling_time", "overshoot", "undershoot", "peak", "peak_time",
                                     "steady_state_error"]
    assert list(METRICS["disturbance"]) == ["max_deviation", "recovery_time", "final_offset", "iae"]


# ---------------------------------------------------------------------- the file format
BASE = """
name: t
duration: 1.0
blocks:
  ref: {type: Step, step_time: 0.1}
  g: {type: Gain, k: 2.0}
  hp: {type: HandPlant, object: null}
wires: [ref.y -> g.u]
log: [ref.y, g.y, hp.obj, hp.fn1]
checks:
"""


@pytest.mark.parametrize("entry, where, message", [
    ("  - {name: a, kind: step, signal: g.y, overshot: {max: 1}}", ":11:40: checks.0.overshot",
     "did you mean overshoot?"),
    ("  - {name: a, kind: stepp, signal: g.y}", ":11:15: checks.0.kind", "did you mean step?"),
    ("  - {name: a, signal: g.y}", ":11:5: checks.0", "missing required key 'kind'"),
    ("  - {name: a, kind: step, signal: g.yy}", ":11:27: checks.0.signal", "no signal 'g.yy'; did you mean g.y?"),
    ("  - {name: a, kind: step, signal: hp.E1}", ":11:27: checks.0.signal", "hp.E1 is not logged"),
    ("  - {name: a, kind: bounds, signal: hp.obj, max: 1}", "checks.0.signal", "name one component"),
    ("  - {name: a, kind: bounds, signal: 'hp.obj[7]', max: 1}", "checks.0.signal", "out of range"),
    ("  - {name: a, kind: step, signal: g.y, overshoot: 10}", "checks.0.overshoot", "a limit is {max: x}"),
    ("  - {name: a, kind: step, signal: g.y, overshoot: {max: 1, min: 2}}", "checks.0.overshoot", "above max"),
    ("  - {name: a, kind: step, signal: g.y, steady_state_error: {max: 1}}", "checks.0", "needs final"),
    ("  - {name: a, kind: bounds, signal: g.y}", "checks.0", "needs min or max"),
    ("  - {name: a, kind: latency, trigger: g.y >> 1, response: g.y}", "checks.0.trigger", "condition"),
    ("  - {name: a, kind: latency, trigger: g.y > 1, response: x.c}", "checks.0.response", "no signal 'x.c'"),
    ("  - {name: a, kind: step, signal: g.y, after: 'g.y == x'}", "checks.0.after", "not a number"),
    ("  - {name: a, kind: disturbance, signal: g.y, start: 0.5, stop: 0.2}", "checks.0", "before start"),
    ("  - {name: a, kind: step, signal: g.y, envelope: {RiseTme: 1}}", "checks.0.envelope.RiseTme",
     "did you mean RiseTime?"),
    ("  - {name: a, kind: step, signal: g.y, step_time: 0.2, envelope: {RiseTime: 1}}", "checks.0",
     "either envelope or step_time"),
    ("  - {name: a, kind: step, signal: g.y}\n  - {name: a, kind: step, signal: g.y}", "checks.1.name",
     "used twice"),
    ("  - {name: a, kind: step, signal: g.y, rise: [90, 10]}", "checks.0", "rise must be"),
    ("  - {name: a, kind: step, signal: g.y, pass_rate: 1.5}", "checks.0.pass_rate", "less than or equal"),
    ("  - [1, 2]", "checks.0", "a check is a mapping"),
    ("  - {name: a, kind: step, signal: g.y, overshoot: {max: .nan}}", "checks.0.overshoot", "NaN"),
    ("  - {name: a, kind: bounds, signal: g.y, min: .nan}", "checks.0", "NaN"),
])
def test_mistakes_are_located(entry, where, message):
    with pytest.raises(UserError) as e:
        sim.loader.loads(BASE + entry + "\n", name="f.yaml")
    text = str(e.value)
    assert text.startswith("f.yaml:") and where in text and message in text, text
    assert "\n" not in text


def test_checks_must_be_a_list():
    with pytest.raises(UserError, match=r"f.yaml:10:\d+: checks: .*list"):
        sim.loader.loads(BASE.replace("checks:", "checks: {a: 1}"), name="f.yaml")


def test_params_are_substituted_in_checks():
    d = sim.loader.loads(BASE.replace("name: t", "name: t\nparams: {lim: 3.5}") +
                         "  - {name: a, kind: bounds, signal: g.y, max: $lim, after: 'ref.y > ${lim/7}'}\n")
    assert d.checks[0].limits == {"max": {"max": 3.5}} and d.checks[0].spec.after == "ref.y > 0.5"


def test_schema_describes_checks_and_accepts_every_kind():
    jsonschema = pytest.importorskip("jsonschema")
    import yaml
    schema = sim.loader.schema()
    items = schema["properties"]["checks"]["items"]
    assert {d.split("/")[-1] for d in (v["$ref"] for v in items["oneOf"])} == \
        {"StepCheck", "DisturbanceCheck", "BoundsCheck", "LatencyCheck"}
    text = BASE + "\n".join([
        "  - {name: a, kind: step, signal: g.y, final: 2.0, rise_time: {max: 1}}",
        "  - {name: b, kind: disturbance, signal: g.y, start: 0.5, stop: 0.6, recovery_time: {max: 1}}",
        "  - {name: c, kind: bounds, signal: g.y, min: 0, during: 'ref.y > 0'}",
        "  - {name: d, kind: latency, trigger: 'ref.y > 0', response: 'g.y > 1', latency: {max: 0.1}}",
        "  - {name: e, kind: step, signal: g.y, envelope: {RiseTime: 1, PercentRise: 80}}"]) + "\n"
    jsonschema.validate(yaml.safe_load(text), schema)
    bad = yaml.safe_load(BASE + "  - {name: a, kind: step, signal: g.y, overshot: {max: 1}}\n")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_the_examples_in_docs_are_valid_checks():
    """Every YAML example of docs/checks.md (and the README section) with checks parses ($names: 1, 2, 3 ...)."""
    import itertools
    import re
    from pathlib import Path
    import yaml
    root = Path(__file__).resolve().parent.parent
    n = 0
    for doc in ("docs/checks.md", "docs/guide/checks.md"):
        for block in re.findall(r"```yaml\n(.*?)```", (root / doc).read_text(), flags=re.S):
            count = itertools.count(1)
            data = yaml.safe_load(re.sub(r"\$\w+", lambda m: f"{next(count)}.0", block))
            entries = data.get("checks") if isinstance(data, dict) else data
            if isinstance(entries, list) and entries and "kind" in entries[0]:
                assert parse_checks(entries, lambda kp: doc), doc
                n += 1
    assert n >= 4


@settings(max_examples=60, deadline=None, derandomize=True)
@given(zeta=st.floats(0.1, 3.0), wn=st.floats(0.5, 4.0), zero=st.floats(-2.0, 2.0),
       offset=st.floats(-50.0, 50.0), scale=st.floats(0.1, 20.0), negative=st.booleans())
def test_step_metrics_are_invariant_to_offset_and_scale(zeta, wn, zero, offset, scale, negative):
    """A response a + b*y from a to a + b*yf has y's times and percentages and |b| times its peak."""
    s = control.tf("s")
    y = _response((zero * s + 1) * wn**2 / (s**2 + 2 * zeta * wn * s + wn**2))
    b = -scale if negative else scale
    ref = step_metrics(y[None], T, np.zeros(1), y[-1:])
    got = step_metrics((offset + b * y)[None], T, np.array([offset]), np.array([offset + b * y[-1]]))
    # the peak's time is ill-conditioned on a flat peak (no overshoot): compare it only where there is a peak
    for m in ("rise_time", "settling_time") + (("peak_time",) if ref["overshoot"][0] > 1 else ()):
        a, c = float(ref[m][0]), float(got[m][0])
        assert (math.isnan(a) and math.isnan(c)) or a == pytest.approx(c, abs=DT + 1e-12), m   # a level may
    for m in ("overshoot", "undershoot"):                                                    # move by a tick
        assert float(got[m][0]) == pytest.approx(float(ref[m][0]), rel=1e-6, abs=1e-6), m
    assert float(got["peak"][0]) == pytest.approx(abs(b) * float(ref["peak"][0]), rel=1e-9)
