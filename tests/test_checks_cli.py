"""``graspsim check`` and the checks of ``graspsim run``: exit codes, the table, --json, --junit, ensembles."""

import json
import shlex
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import sim

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = str(ROOT / "diagrams" / "pid_step.yaml")

#: a noisy PID loop: every member has its own measurement noise, so members differ
NOISY = """
name: noisy-loop
dt: 1.0e-3
duration: 4.0
params: {kp: 2.0}
blocks:
  ref:   {type: Constant, value: 1.0}
  noise: {type: Noise, std: 0.02}
  meas:  {type: Sum, signs: '++'}
  pid:   {type: PID, kp: $kp, ki: 1.0, kd: 0.05, N: 100.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}}
wires:
  - ref.y -> pid.r
  - plant.y -> meas.u1
  - noise.y -> meas.u2
  - meas.y -> pid.y
  - pid.u -> plant.u
log: [plant.y, pid.u]
checks:
  - {name: rise, kind: step, signal: plant.y, final: 1.0, rise_time: {max: 1.6}, overshoot: {max: 6.5}}
  - {name: effort, kind: bounds, signal: pid.u, start: 0.5, max: 3.0}
"""


@pytest.fixture
def noisy(tmp_path):
    p = tmp_path / "noisy.yaml"
    p.write_text(NOISY)
    return p


def test_shipped_pid_step_passes_with_a_table(run_cli):
    code, out, err = run_cli("check", PID_STEP)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[1].split() == ["check", "metric", "value", "limit", "pass"]
    row = next(l for l in lines if "rise_time" in l).split()
    assert row[0] == "step-response" and row[-1] == "pass" and float(row[2]) < 1.5
    assert out.strip().endswith("all 2 checks passed")


def test_failing_check_exits_1_and_says_why(run_cli):
    code, out, err = run_cli("check", PID_STEP, "--set", "blocks.pid.kp=8")
    assert code == 1, err
    assert "FAIL step-response" in out and "overshoot = " in out and "> max 10" in out


@pytest.mark.parametrize("argv, message", [
    (["check", "missing.yaml"], "no such file"),
    (["check", PID_STEP, "--set", "blocks.pid.kq=1"], "--set blocks.pid.kq"),
    (["check", PID_STEP, "--ensemble", "0"], "--ensemble must be >= 1"),
    (["check", str(ROOT / "diagrams" / "finger_touch.yaml")], "no checks"),
])
def test_bad_input_exits_2_with_one_line(run_cli, argv, message):
    code, out, err = run_cli(*argv)
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err


def test_json_single_run_shape(run_cli):
    code, out, _ = run_cli("check", PID_STEP, "--json")
    assert code == 0
    (line,) = out.splitlines()
    obj = json.loads(line)
    assert list(obj) == ["diagram", "passed", "checks"] and obj["passed"] is True
    c, envelope = obj["checks"]
    assert envelope["limits"] == {"rise_time": {"max": 1.5}, "settling_time": {"max": 7.0},
                                  "overshoot": {"max": 10.0}, "undershoot": {"max": 1.0}}
    assert list(c) == ["name", "kind", "signal", "passed", "metrics", "limits"]
    assert (c["name"], c["kind"], c["signal"]) == ("step-response", "step", "plant.y")
    assert set(c["metrics"]) == {"rise_time", "settling_time", "overshoot", "undershoot", "peak", "peak_time",
                                 "steady_state_error"}
    assert c["limits"]["overshoot"] == {"max": 10.0}
    r = sim.run(sim.load(PID_STEP))            # the metrics are those of the run
    assert c["metrics"]["steady_state_error"] == pytest.approx(abs(1.0 - r["plant.y"][-1]), abs=1e-15)


def test_json_ensemble_distribution_and_worst_member_rerun(run_cli, noisy):
    code, out, _ = run_cli("check", noisy, "--ensemble", "8", "--seed", "4", "--json")
    obj = json.loads(out)
    c = {x["name"]: x for x in obj["checks"]}["rise"]
    assert set(c) == {"name", "kind", "signal", "passed", "metrics", "limits", "pass_rate", "pass_rate_ci95",
                      "required_pass_rate", "members", "failed_members", "worst_member", "worst_members"}
    dist = c["metrics"]["overshoot"]
    assert list(dist) == ["min", "p05", "median", "p95", "max"]
    assert dist["min"] <= dist["p05"] <= dist["median"] <= dist["p95"] <= dist["max"]
    assert dist["min"] < dist["max"]            # the members differ
    # independent: the overshoot of every member from the run itself, by hand
    r = sim.run(sim.load(noisy), ensemble=8, seed=4)
    y = r["plant.y"]
    by_hand = 100 * (y.max(axis=1) - 1.0)
    assert dist["max"] == pytest.approx(by_hand.max(), abs=1e-9)
    assert dist["median"] == pytest.approx(np.median(by_hand), abs=1e-9)
    passed = (by_hand <= 6.5) & [1.6 >= _rise(row, r.t) for row in y]
    assert c["pass_rate"] == pytest.approx(passed.mean())
    assert code == (0 if passed.all() else 1)
    w = c["worst_member"]
    assert w["command"] == (f"graspsim check {noisy} --ensemble 8 --seed 4 --member {w['member']}")
    # the command reruns that member alone, with the same metrics
    code2, out2, _ = run_cli(*shlex.split(w["command"])[1:], "--json")
    alone = {x["name"]: x for x in json.loads(out2)["checks"]}["rise"]
    assert alone["metrics"] == w["metrics"]


def _rise(y, t):
    """10-90 % rise time against final 1.0: first samples at or above each level."""
    return t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]


def test_worst_member_is_the_one_furthest_past_its_limit(run_cli, noisy):
    code, out, _ = run_cli("check", noisy, "--ensemble", "6", "--set", "params.kp=6", "--json")
    assert code == 1
    c = {x["name"]: x for x in json.loads(out)["checks"]}["rise"]
    r = sim.run(sim.load(noisy, overrides=["params.kp=6"]), ensemble=6)
    by_hand = 100 * (r["plant.y"].max(axis=1) - 1.0)
    assert c["worst_member"]["member"] == int(np.argmax(by_hand))      # overshoot is the binding limit here
    assert any("overshoot" in f for f in c["worst_member"]["failures"])
    assert "--set params.kp=6" in c["worst_member"]["command"]


def test_junit_xml_parses_with_one_case_per_check(run_cli, tmp_path, noisy):
    junit = tmp_path / "checks.xml"
    code, out, _ = run_cli("check", PID_STEP, noisy, "--set", "params.kp=6", "--junit", junit)
    assert code == 1
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites" and root.get("tests") == "4"
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == [PID_STEP, str(noisy)]
    cases = {(c.get("classname"), c.get("name")): c for s in suites for c in s.findall("testcase")}
    assert set(cases) == {("pid-step", "step-response"), ("pid-step", "envelope"), ("noisy-loop", "rise"),
                          ("noisy-loop", "effort")}
    fail = cases[("noisy-loop", "rise")].find("failure")
    assert fail is not None and "overshoot = " in fail.get("message") and "> max 6.5" in fail.get("message")
    assert cases[("pid-step", "step-response")].find("failure") is not None      # kp=6 applies to both files
    assert int(root.get("failures")) == sum(len(s.findall("testcase/failure")) for s in suites)


def test_run_records_checks_in_summary(run_cli, tmp_path, noisy):
    out = tmp_path / "r"
    code, text, err = run_cli("run", noisy, "--out", out, "--ensemble", "3")
    assert code == 0, err
    assert "checks: " in text
    s = json.loads((out / "summary.json").read_text())
    assert set(s["checks"]) == {"passed", "checks"}
    names = [c["name"] for c in s["checks"]["checks"]]
    assert names == ["rise", "effort"] and "worst_member" in s["checks"]["checks"][0]
    code, text, err = run_cli("run", PID_STEP, "--out", out / "single")
    s = json.loads((out / "single" / "summary.json").read_text())
    assert s["checks"]["passed"] is True and s["checks"]["checks"][0]["metrics"]["rise_time"] < 1.5


def test_a_run_that_blows_up_fails_its_checks(run_cli, tmp_path):
    p = tmp_path / "unstable.yaml"
    p.write_text(NOISY.replace("value: 1.0}", "value: 1.0e300}").replace("duration: 4.0", "duration: 1.0"))
    code, out, err = run_cli("check", p, "--json")
    assert code == 1
    obj = json.loads(out)
    assert obj["passed"] is False and all(not c["passed"] for c in obj["checks"])
