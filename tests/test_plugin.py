"""The pytest plugin (sim/pytest_plugin.py), run in pytester subprocesses."""

import os
import shutil
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parent.parent

# the entry point (pytest11 'graspsim') may or may not be installed: block it and load this tree's module
PLUGIN = ("-p", "no:graspsim", "-p", "sim.pytest_plugin", "-p", "no:cacheprovider")

FAILING = """
name: too-aggressive
duration: 3.0
blocks:
  ref:   {type: Constant, value: 1.0}
  pid:   {type: PID, kp: 8.0, ki: 1.0, kd: 0.05, N: 100.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}}
wires: [ref.y -> pid.r, plant.y -> pid.y, pid.u -> plant.u]
log: [plant.y, pid.u]
checks:
  - {name: overshoot-small, kind: step, signal: plant.y, final: 1.0, overshoot: {max: 10}}
  - {name: effort-bounded, kind: bounds, signal: pid.u, start: 0.1, max: 50}
"""


@pytest.fixture
def tree(pytester, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    d = pytester.path / "diagrams"
    d.mkdir()
    shutil.copy(ROOT / "diagrams" / "pid_step.yaml", d / "pid_step.yaml")
    (d / "aggressive.yaml").write_text(FAILING)
    (d / "no_checks.yaml").write_text("name: x\nduration: 1.0\nblocks: {c: {type: Constant}}\n")
    (d / "not_a_diagram.yaml").write_text("just: [some, yaml]\n")
    return pytester


def test_every_check_is_an_item_and_a_failure_shows_metric_value_limit(tree):
    (tree.path / "diagrams" / "broken.yaml").write_text(FAILING.replace("signal: pid.u", "signal: pid.v"))
    r = tree.runpytest_subprocess(*PLUGIN, "--graspsim", "diagrams", "-v", "--continue-on-collection-errors")
    r.assert_outcomes(passed=3, failed=1, errors=1)
    r.stdout.fnmatch_lines([
        "*diagrams/aggressive.yaml::overshoot-small FAILED*",
        "*diagrams/aggressive.yaml::effort-bounded PASSED*",
        "*diagrams/pid_step.yaml::step-response PASSED*",
        "*diagrams/pid_step.yaml::envelope PASSED*",
        "*check overshoot-small (step, plant.y) failed at *aggressive.yaml:11:5: checks.0:*",
        "overshoot = * % > max 10",
    ])
    # a bad diagram file is one located collection error, not a traceback
    r.stdout.fnmatch_lines(["*broken.yaml:12:*: checks.1.signal: no signal 'pid.v'*"])
    assert "Traceback" not in r.stdout.str()


def test_options_reach_the_run_and_an_ensemble_failure_names_the_worst_member(tree):
    r = tree.runpytest_subprocess(*PLUGIN, "--graspsim", "diagrams/pid_step.yaml", "-k", "step-response",
                                  "--graspsim-set", "blocks.pid.kp=8", "--graspsim-set", "duration=4",
                                  "--graspsim-ensemble", "3")
    r.assert_outcomes(failed=1, deselected=1)               # kp = 8 overshoots: the override reached the run
    r.stdout.fnmatch_lines(["*0 of 3 members pass*worst member*",
                            "*overshoot = * > max 10*",
                            "*rerun it alone: graspsim check diagrams/pid_step.yaml --ensemble 3 --seed 0 --member * "
                            "--set blocks.pid.kp=8 --set duration=4*"])


def test_without_the_option_it_collects_nothing_and_imports_nothing_heavy(tree):
    tree.makepyfile(test_modules="""
        import sys
        def test_light():
            heavy = [m for m in ("numpy", "scipy", "yaml", "pydantic", "sim.checks", "sim.loader", "sim.engine")
                     if m in sys.modules]
            assert heavy == [], heavy
            assert "sim.pytest_plugin" in sys.modules      # the plugin is loaded ...
    """)
    r = tree.runpytest_subprocess(*PLUGIN, "diagrams", "test_modules.py")
    r.assert_outcomes(passed=1)                                # ... and the YAML files are not collected
