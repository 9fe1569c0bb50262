"""graspsim tune against the diagram file's checks, and honest designs: two user diagrams (a DC motor's speed loop
and a mass-spring-damper's position loop, each a PID, a reference Step, a load pulse added at the plant input and
`checks:` with a step and a disturbance check) and the findings behind them, each a regression test:

- the nonlinear step was judged over the whole run, the load pulse included (the DC motor's imc design "settled" at
  3.925 s, the pulse at 3 s; the MSD's current gains read 68 % overshoot where `graspsim check` measures 5.4 %);
- the file's checks were not read, `--write` wrote gains failing the file's own disturbance check, there was no
  disturbance-rejection target;
- the actuator-limit test used `--step` (default 1), not the diagram's reference step (0.1 on the MSD), silently;
- on the MSD (damping ratio 0.22) the step rules fitted 0.05172 e^(-0.1705 s)/(0.09084 s + 1) without a word on
  the fit; SIMC gave PM -7.2 deg (unstable), AMIGO 5.9 deg, IMC 10.3 deg, all printed like valid designs.
"""

import json
import math

import control
import numpy as np
import pytest

import sim
from sim import checks as sim_checks
from sim import tune
from sim.checks import run_checks
from sim.cli import main

DC_MOTOR = """# A DC motor's speed loop: PI on the speed (rad/s), a +/-12 V drive, a load torque (as volts at the
# motor's input) from 3 s to 3.5 s. Motor: 2 rad/s per V, a 0.5 s mechanical and a 10 ms electrical time constant.
name: dc-motor-speed
dt: 1.0e-3
duration: 5.0
params:
  kp: 0.5      # V per rad/s
  ki: 2.0      # V per rad
  kd: 0.0
blocks:
  ref:   {type: Step, step_time: 0.5, initial: 0.0, final: 10.0}
  pid:   {type: PID, kp: $kp, ki: $ki, kd: $kd, N: 100.0, lower: -12.0, upper: 12.0}
  load:  {type: DisturbanceStep, start: 3.0, stop: 3.5, size: -4.0}
  sum:   {type: Sum, signs: "++"}
  motor: {type: LTI, sys: {tf: [[2.0], [0.005, 0.51, 1.0]]}, method: zoh}
wires:
  - ref.y -> pid.r
  - motor.y -> pid.y
  - pid.u -> sum.u1
  - load.y -> sum.u2
  - sum.y -> motor.u
log: [motor.y, ref.y, pid.u]
checks:
  - name: speed-step
    kind: step
    signal: motor.y
    step_time: 0.5
    stop: 3.0
    final: 10.0
    overshoot: {max: 20.0}
    settling_time: {max: 1.5}
  - name: load-rejection
    kind: disturbance
    signal: motor.y
    start: 3.0
    stop: 3.5
    max_deviation: {max: 2.0}
    recovery_time: {max: 1.5}
"""

MSD = """# A mass-spring-damper's position loop: m = 1 kg, c = 2 N s/m, k = 20 N/m (damping ratio 0.22), a PID on the
# position (m), a +/-20 N actuator, a 5 N load force from 3 s to 3.5 s.
name: msd-position
dt: 1.0e-3
duration: 5.0
params:
  kp: 60.0     # N/m
  ki: 80.0     # N/(m s)
  kd: 6.0      # N s/m
blocks:
  ref:   {type: Step, step_time: 0.5, initial: 0.0, final: 0.1}
  pid:   {type: PID, kp: $kp, ki: $ki, kd: $kd, N: 100.0, lower: -20.0, upper: 20.0}
  load:  {type: DisturbanceStep, start: 3.0, stop: 3.5, size: 5.0}
  sum:   {type: Sum, signs: "++"}
  mass:  {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 20.0]]}, method: zoh}
wires:
  - ref.y -> pid.r
  - mass.y -> pid.y
  - pid.u -> sum.u1
  - load.y -> sum.u2
  - sum.y -> mass.u
log: [mass.y, ref.y, pid.u]
checks:
  - name: position-step
    kind: step
    signal: mass.y
    step_time: 0.5
    stop: 3.0
    final: 0.1
    overshoot: {max: 15.0}
    settling_time: {max: 1.5}
  - name: load-rejection
    kind: disturbance
    signal: mass.y
    start: 3.0
    stop: 3.5
    max_deviation: {max: 0.03}
    iae: {max: 0.02}
"""

FIXTURES = {"dc_motor": DC_MOTOR, "msd": MSD}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune_checks")
    out = {}
    for name, text in FIXTURES.items():
        (d / f"{name}.yaml").write_text(text)
        out[name] = d / f"{name}.yaml"
    return out


def tune_json(path, *argv):
    import io
    from contextlib import redirect_stdout
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["tune", str(path), "--pid", "pid", "--json", *argv])
    assert code == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def all_json(files):
    return {name: tune_json(path, "--method", "all") for name, path in files.items()}


def check_with_gains(path, kp, ki, kd):
    """`graspsim check`'s numbers for the file with these gains (its own code path: sim.checks.run_checks)."""
    rep = run_checks(path, overrides=[f"params.kp={kp!r}", f"params.ki={ki!r}", f"params.kd={kd!r}"])
    return {o.check.name: (o.ok, {k: float(v[0]) for k, v in o.metrics.items()}) for o in rep.outcomes}


# ---------------------------------------------------------------------- the step judged in the check's window
def test_every_design_is_judged_by_the_files_checks_as_graspsim_check_judges_it(files, all_json):
    """Each design's `checks` and `nonlinear_step` are exactly what `graspsim check` measures with its gains, and
    the nonlinear settling time lies in the step check's window (0.5-3 s), not at the load pulse (3 s): the
    DC motor's imc design read 3.925 s over the whole run."""
    for name, objs in all_json.items():
        step_name = "speed-step" if name == "dc_motor" else "position-step"
        for o in objs:
            ref = check_with_gains(files[name], o["kp"], o["ki"], o["kd"])
            assert set(o["checks"]) == set(ref)
            for cname, (ok, metrics) in ref.items():
                got = o["checks"][cname]
                assert got["passed"] is ok
                for k, v in metrics.items():
                    assert (got["metrics"][k] is None) if math.isnan(v) else got["metrics"][k] == pytest.approx(v)
            for k in ("rise_time", "settling_time", "overshoot"):
                v = ref[step_name][1][k]
                assert (o["nonlinear_step"][k] is None) if math.isnan(v) else \
                    o["nonlinear_step"][k] == pytest.approx(v)
            assert o["nonlinear_window_s"] == pytest.approx([0.5, 3.0])
            if o["nonlinear_step"]["settling_time"] is not None:
                assert o["nonlinear_step"]["settling_time"] < 2.5
    imc = next(o for o in all_json["dc_motor"] if o["method"] == "imc")
    assert imc["nonlinear_step"]["settling_time"] == pytest.approx(1.044, abs=2e-3)


def test_the_current_gains_read_what_graspsim_check_measures(files):
    """The MSD's own gains: 5.446 % overshoot by `graspsim check`, and in the report's 'current' row (it read 68 %
    over the whole run, the load pulse counted as overshoot of the 0.1 m step)."""
    d = sim.load(files["msd"])
    results, lm, _ = tune.tune(d, "pid", methods=["margin"], kind="PID")
    cur = tune.current_design(d, "pid", lm, "PID")
    ref = check_with_gains(files["msd"], 60.0, 80.0, 6.0)
    assert cur.nonlinear["step"]["overshoot"] == pytest.approx(ref["position-step"][1]["overshoot"])
    assert cur.nonlinear["step"]["overshoot"] == pytest.approx(5.446, abs=1e-3)
    assert cur.checks_passed is False and not cur.checks["load-rejection"]["passed"]


def test_without_a_step_check_the_step_ends_at_the_first_disturbance(files, tmp_path):
    """The same DC motor without its checks: the step is measured from the reference's move to the DisturbanceStep's
    start (3 s), so the numbers equal the step check's on the same window."""
    text = DC_MOTOR[:DC_MOTOR.index("checks:")]
    f = tmp_path / "nochecks.yaml"
    f.write_text(text)
    d = sim.load(f)
    kp, ki = 1.0, 6.0
    nl = tune.nonlinear_step(d, "pid", kp, ki, 0.0)
    assert nl["checks"] == {} and nl["check"] is None
    assert nl["window"] == pytest.approx((0.5, 3.0))
    ref = check_with_gains(files["dc_motor"], kp, ki, 0.0)["speed-step"][1]
    # the same window; the target is the reference's value (10), the check's final
    assert nl["step"]["overshoot"] == pytest.approx(ref["overshoot"])
    assert nl["step"]["settling_time"] == pytest.approx(ref["settling_time"])


# ---------------------------------------------------------------------- recommendation and --write
def test_the_recommendation_passes_the_files_checks(all_json, files, capsys):
    """The old recommendation (imc on the DC motor: settling 3.92 s read as the fastest; margin on the MSD) fails the
    file's disturbance check; now the recommended design passes every check of the file."""
    for name, path in files.items():
        code = main(["tune", str(path), "--pid", "pid", "--method", "all"])
        out = capsys.readouterr().out
        assert code == 0
        rec = out.splitlines()[-1]
        assert rec.startswith("recommended: ") and "FAILS" not in rec and "pass the file's checks" in rec
        method = rec.split()[1].rstrip(":")
        o = next(o for o in all_json[name] if o["method"] == method)
        assert o["valid"] and all(c["passed"] for c in o["checks"].values())
        assert "checks" in out.splitlines()[3]           # the table's column
    imc = next(o for o in all_json["dc_motor"] if o["method"] == "imc")
    assert not imc["checks"]["load-rejection"]["passed"]


def test_the_closest_design_is_named_as_failing_when_none_passes(files):
    d = sim.load(files["msd"])
    d.checks[1].limits["iae"] = {"max": 1e-6}          # a load-rejection no design meets
    results, _, _ = tune.tune(d, "pid", methods=["margin", "relay"], kind="PID")
    best, why = tune.recommend(results)
    assert best is not None and best.checks_passed is False
    assert why.startswith(f"{best.method}: FAILS the file's checks (load-rejection: iae = ")


def test_write_refuses_gains_that_fail_a_check_unless_forced(files, tmp_path, capsys):
    f = tmp_path / "motor.yaml"
    f.write_text(DC_MOTOR)
    code = main(["tune", str(f), "--pid", "pid", "--method", "imc", "--write"])
    out, err = capsys.readouterr()
    assert code == 1 and "--write: not written" in err and "load-rejection" in err and "--force" in err
    assert f.read_text() == DC_MOTOR
    code = main(["tune", str(f), "--pid", "pid", "--method", "imc", "--write", "--force"])
    out, err = capsys.readouterr()
    assert code == 0 and "wrote kp = " in out and f.read_text() != DC_MOTOR
    f.write_text(DC_MOTOR)
    code = main(["tune", str(f), "--pid", "pid", "--method", "all", "--write"])     # the recommendation passes
    out, err = capsys.readouterr()
    assert code == 0, err
    d = sim.load(f)
    blk = sim.linearize.find_block(d, "pid")
    assert all(ok for ok, _ in check_with_gains(f, blk.kp, blk.ki, blk.kd).values())
    code = main(["tune", str(f), "--pid", "pid", "--force"])
    assert code == 2 and "--force goes with --write" in capsys.readouterr().err


# ---------------------------------------------------------------------- the reference step
def test_the_reference_step_comes_from_the_diagram_and_step_overrides_it(files, capsys):
    """The MSD's Step goes 0 -> 0.1 m: the margin design keeps |u| <= 20 N on that step, not on 1 m; --step 1 is
    the old behaviour, printed as given."""
    o = tune_json(files["msd"])
    assert o["reference_step"] == pytest.approx(0.1)
    main(["tune", str(files["msd"]), "--pid", "pid"])
    assert "Reference step for the actuator limit: 0.1 (the reference Step ref: 0 -> 0.1 at t = 0.5 s), |u| <= 20." \
        in capsys.readouterr().out
    o1 = tune_json(files["msd"], "--step", "1")
    assert o1["reference_step"] == 1.0 and o1["kp"] < o["kp"] / 3
    main(["tune", str(files["msd"]), "--pid", "pid", "--step", "1"])
    assert "Reference step for the actuator limit: 1 (--step)" in capsys.readouterr().out
    # the design's linear effort on the diagram's step stays within the limit (the derivative kick's 5/N s aside)
    d = sim.load(files["msd"])
    form = tune.LoopForm.of(sim.linearize.find_block(d, "pid"), d.dt)
    lm = tune.plant_model(d, "pid")
    u = tune.simulate(tune.closed_loop(lm.P, form, o["kp"], o["ki"], o["kd"]), np.full(5000, 0.1))[1]
    assert np.max(np.abs(u[int(5.0 / (100.0 * d.dt)):])) <= 20.0 + 1e-6


def test_reference_step_sources(tmp_path):
    """A Step block: final - initial; a Constant: its value against the measurement at t = 0; the step check's
    initial -> final; nothing: 1, said so."""
    d = sim.load(tmp_path_write(tmp_path, "s.yaml", DC_MOTOR))
    assert tune.reference_step(d, "pid")[0] == 10.0
    const = DC_MOTOR.replace("{type: Step, step_time: 0.5, initial: 0.0, final: 10.0}", "{type: Constant, value: 4.0}")
    d = sim.load(tmp_path_write(tmp_path, "c.yaml", const))
    size, where = tune.reference_step(d, "pid")
    assert size == 4.0 and "Constant ref = 4" in where and "at t = 0" in where
    checked = const.replace("    final: 10.0\n", "    initial: 1.0\n    final: 3.0\n")
    d = sim.load(tmp_path_write(tmp_path, "k.yaml", checked))
    assert tune.reference_step(d, "pid") == (2.0, "the step check speed-step: 1 -> 3")


def tmp_path_write(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    return tmp_path / name


# ---------------------------------------------------------------------- honest designs
def test_the_fit_quality_is_given_and_a_resonance_skips_the_step_rules(all_json, files, capsys):
    msd = all_json["msd"]
    assert {o["method"] for o in msd} == {"margin", "zn-ultimate", "relay"}
    for o in msd:
        assert o["fit_rms"] == pytest.approx(0.106, abs=0.002)
        assert "resonance, damping ratio about 0.21" in o["fit_warning"]
    for o in all_json["dc_motor"]:
        assert o["fit_rms"] < 1e-6 and o["fit_warning"] is None
    main(["tune", str(files["msd"]), "--pid", "pid", "--method", "all"])
    out = capsys.readouterr().out
    assert "Fit quality: relative RMS 0.106. Warning: the plant's step response overshoots its final value by" in out
    assert "not computed: zn-step, cohen-coon, simc, amigo, imc: skipped: the plant's step response overshoots" in out
    code = main(["tune", str(files["msd"]), "--pid", "pid", "--method", "simc"])
    assert code == 2 and "skipped: the plant's step response overshoots" in capsys.readouterr().err


def test_unusable_designs_are_starred_and_never_recommended(files):
    """The MSD's step rules forced onto its first-order fit (the old behaviour): SIMC's loop is unstable, AMIGO has
    PM 5.9 deg and IMC 10.3 deg; each is starred with the reason, valid false, never recommended."""
    from reports.tuning_report import invalid_notes, methods_table
    d = sim.load(files["msd"])
    lm = tune.plant_model(d, "pid")
    assert lm.resonant
    lm.resonant = False
    results, _, _ = tune.tune(d, "pid", methods=["simc", "amigo", "imc", "margin"], kind="PID", loop=lm)
    by = {r.method: r for r in results}
    assert not by["simc"].analysis.stable and by["simc"].note == "the linear closed loop is unstable"
    assert by["amigo"].analysis.pm_deg == pytest.approx(5.85, abs=0.05)
    assert by["amigo"].note.startswith("PM 5.85 deg < 20 deg and Ms 11.4 > 3")
    assert by["imc"].note.startswith("PM 10.3 deg < 20 deg")
    for m in ("simc", "amigo", "imc"):
        assert by[m].valid is False and by[m].as_json()["valid"] is False
        assert tune.recommend([by[m]])[0] is None
    assert by["margin"].valid
    _, rows = methods_table(results)
    assert [row[0] for row in rows] == ["simc*", "amigo*", "imc*", "margin"]
    notes = invalid_notes(results)
    assert any(n.startswith("* simc: not recommended, the linear closed loop is unstable") for n in notes)
    assert tune.recommend(results)[0].method == "margin"


def test_design_flaw_thresholds():
    a = tune.analyze(control.c2d(control.ss(control.tf([1], [1, 2, 1])), 1e-3, "zoh"), tune.LoopForm(1e-3, 100.0),
                     2.0, 1.0, 0.05, horizon=10.0)
    assert tune.design_flaw(a) is None
    import dataclasses
    assert tune.design_flaw(dataclasses.replace(a, pm_deg=19.9)).startswith("PM 19.9 deg < 20 deg")
    assert tune.design_flaw(dataclasses.replace(a, pm_deg=20.0)) is None
    assert tune.design_flaw(dataclasses.replace(a, ms=3.01)).startswith("Ms 3.01 > 3")
    assert tune.design_flaw(dataclasses.replace(a, stable=False)) == "the linear closed loop is unstable"


# ---------------------------------------------------------------------- the disturbance-rejection target
def test_the_disturbance_rejection_target(files, capsys):
    """--reject iae: among the phase margins 30-75 deg, the design with the smallest IAE of a load step at the plant
    input; it rejects the load better than the PM 60 design, within Ms <= 2 and the actuator limit."""
    pm = tune_json(files["msd"])
    for measure, key in (("iae", "iae"), ("peak", "max_deviation")):
        o = tune_json(files["msd"], "--reject", measure)
        assert o["method"] == "margin" and o["ms"] <= 2.0 and o["valid"]
        assert o["load_step"][key] <= pm["load_step"][key] * (1 + 1e-9)
        assert ("smallest IAE" if measure == "iae" else "smallest peak deviation") in o["note"]
    o = tune_json(files["msd"], "--reject", "iae")
    assert o["load_step"]["iae"] < 0.6 * pm["load_step"]["iae"]         # 0.00124 against 0.00242 per N
    main(["tune", str(files["msd"]), "--pid", "pid", "--reject", "iae"])
    assert "Margin design target: the smallest IAE of a load step of 5 at the plant input (the DisturbanceStep load)" \
        in capsys.readouterr().out


def test_the_load_step_loop_is_python_controls_p_over_1_plus_pc():
    TS = 1e-3
    P = control.c2d(control.ss(control.tf([1.0], [1.0, 2.0, 20.0])), TS, "zoh")
    form = tune.LoopForm(TS, 100.0)
    kp, Ki, Kd = 50.0, 80.0, 5.0
    C = form.controller(kp, Ki, Kd)
    ref = control.feedback(P, C)                       # d -> y: P/(1 + C P)
    n = 3000
    t = np.arange(n) * TS
    y_ref = control.forced_response(ref, T=t, U=np.ones(n)).outputs
    y = tune.simulate(tune.closed_loop(P, form, kp, Ki, Kd, input="d"), np.ones(n))[0]
    assert np.max(np.abs(y - y_ref)) < 1e-10
    m = tune.load_step_metrics(P, form, kp, Ki, Kd, n * TS)
    assert m["iae"] == pytest.approx(np.sum(np.abs(y_ref)) * TS) and m["max_deviation"] == pytest.approx(
        np.max(np.abs(y_ref)))


# ---------------------------------------------------------------------- one step-metrics function
@pytest.mark.parametrize("case", ["settles", "never settles", "no step", "not finite", "on the band"])
def test_tunes_step_metrics_are_the_checks_function(case):
    t = np.arange(2000) * 0.005
    y = control.step_response(control.tf([4.0], [1.0, 1.2, 4.0]), T=t).outputs.ravel()
    target = 1.0
    if case == "never settles":
        y = y + 0.1 * np.sin(3 * t)
    elif case == "no step":
        target = 0.0
    elif case == "not finite":
        y = y.copy()
        y[5] = np.nan
    elif case == "on the band":
        y = np.where(t > 5, 1.02, y)            # exactly 2 % off from 5 s on: outside (checks count >= band)
    ours = tune.step_metrics(t, y, 0.0, target)
    assert set(ours) == {"rise_time", "settling_time", "overshoot"}
    if case in ("no step", "not finite"):
        assert ours == dict.fromkeys(ours)
        return
    ref = sim_checks.step_metrics(y[None], t, np.array([0.0]), np.array([target]))
    for k, v in ours.items():
        r = float(ref[k][0])
        assert (v is None) if math.isnan(r) else v == r
    if case == "never settles":
        assert ours["settling_time"] is None
    if case == "on the band":
        assert ours["settling_time"] is None
