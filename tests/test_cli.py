"""The graspsim command: real runs, saved results, and bad input -> one line on stderr and exit code 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sim

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = str(ROOT / "diagrams" / "pid_step.yaml")


def test_run_saves_results_that_load_back(tmp_path, run_cli):
    out = tmp_path / "pid"
    code, text, err = run_cli("run", PID_STEP, "--out", str(out), "--set", "blocks.pid.kp=3")
    assert code == 0, err
    assert "pid-step: 10000 ticks" in text and "plant.y" in text
    r = sim.results.load(out)
    assert r["plant.y"].shape == (10000,) and r.t[-1] == pytest.approx(9.999)
    assert {p.name for p in out.iterdir()} >= {"signals.npz", "signals.csv", "config.yaml", "summary.json"}
    cfg = (out / "config.yaml").read_text()
    assert "kp: 3" in cfg                      # the override is in the resolved configuration
    rerun = sim.run(sim.loader.loads(cfg))     # ... which reproduces the run from its files alone
    assert np.array_equal(rerun["plant.y"], r["plant.y"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 0 and "versions" in summary and summary["timings"]["run_s"] > 0
    header = (out / "signals.csv").read_text().splitlines()[0]
    assert header == "t,plant.y,pid.u,ref.y,sat.y"        # the log: order


def test_run_ensemble_with_plot(tmp_path, run_cli):
    out = tmp_path / "ens"
    code, text, err = run_cli("run", PID_STEP, "--out", str(out), "--ensemble", "3", "--plot",
                              "--duration", "1")
    assert code == 0, err
    r = sim.results.load(out)
    assert r["plant.y"].shape == (3, 1000)
    # pid_step.yaml has a plot: section: one figure of its scopes instead of one per block
    assert (out / "plot.png").exists() and not (out / "plant.png").exists()
    assert not (out / "signals.csv").exists()


def test_validate_blocks_schema(run_cli, tmp_path):
    code, text, _ = run_cli("validate", PID_STEP)
    assert code == 0 and "ok (4 blocks" in text
    code, text, _ = run_cli("blocks")
    assert code == 0 and "PID" in text and "LTI" in text
    code, text, _ = run_cli("blocks", "PID")
    assert code == 0 and "Inputs:" in text and "reset" in text and "kp" in text
    code, text, _ = run_cli("schema")
    schema = json.loads(text)
    assert "blocks" in schema["properties"] and "duration" in schema["required"]
    titles = {v.get("title") for v in schema["properties"]["blocks"]["additionalProperties"]["oneOf"]}
    assert {"PID", "LTI", "Saturation"} <= titles


def test_schema_accepts_the_shipped_diagrams(run_cli):
    jsonschema = pytest.importorskip("jsonschema")
    import yaml
    run_cli("schema")
    code, text, _ = run_cli("schema")
    schema = json.loads(text)
    for path in sorted((ROOT / "diagrams").glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        jsonschema.validate(data, schema)


def _write(tmp_path, text, name="d.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


GOOD = """dt: 1.0e-3
duration: 0.1
blocks:
  ref:  {type: Constant, value: 1.0}
  g:    {type: Gain, k: 2.0}
wires:
  - ref.y -> g.u
"""


@pytest.mark.parametrize("text, expect", [
    ("", r"d.yaml:1:1: the file is empty"),
    ("blocks: [unclosed\n", r"d.yaml:2:1: not valid YAML"),
    ("- just\n- a list\n", r"expected a mapping at the top"),
    (GOOD.replace("duration: 0.1", "duration: fast"), r"d.yaml:2:1: duration: input should be a valid number"),
    (GOOD.replace("duration: 0.1", "duraton: 0.1"), r"d.yaml:2:1: duraton: unknown key; did you mean duration\?"),
    (GOOD.replace("type: Gain", "type: Gian"), r"d.yaml:5:10: blocks.g.type: unknown block type 'Gian'; "
                                               r"did you mean Gain\?"),
    (GOOD.replace("k: 2.0", "kk: 2.0"), r"d.yaml:5:22: blocks.g.kk: unknown parameter of Gain; did you mean k\?"),
    (GOOD.replace("k: 2.0", "k: .nan"), r"d.yaml:5:22: blocks.g.k: Gain: k must be finite, got nan"),
    (GOOD.replace("k: 2.0", "k: [1, 2]"), r"blocks.g.k: Gain: k must be a number"),
    (GOOD.replace("ref.y -> g.u", "ref.y -> g.x"), r"d.yaml:7:5: wires.0: Gain block 'g' has no input 'x'"),
    (GOOD.replace("ref.y -> g.u", "ref.y => g.u"), r"d.yaml:7:5: wires.0: a wire is 'src.port -> dst.port'"),
    (GOOD.replace("  - ref.y -> g.u\n", "").replace("wires:", "wires: []"),
     r"d.yaml:5:3: blocks.g: input g.u is not connected"),
    (GOOD.replace("value: 1.0", "value: $level"), r"d.yaml:4:26: blocks.ref.value: unknown parameter \$level"),
    (GOOD + "log: [g.z]\n", r"d.yaml:8:1: log: log pattern 'g.z' matches no signal; did you mean 'g.y'\?"),
    (GOOD.replace("dt: 1.0e-3", "dt: -1"), r"d.yaml:1:1: dt: input should be greater than 0"),
    (GOOD.replace("k: 2.0", "k: 2.0, period: 0"), r"blocks.g.period: period must be an integer >= 1"),
])
def test_bad_diagram_exits_2_with_one_line(tmp_path, run_cli, text, expect):
    import re
    path = _write(tmp_path, text)
    for cmd in ("validate", "run"):
        code, out, err = run_cli(cmd, path, "--out", str(tmp_path / "o")) if cmd == "run" else \
            run_cli(cmd, path)
        assert code == 2, (cmd, err)
        assert len(err.strip().splitlines()) == 1, err
        assert re.search(expect, err), err
        assert "Traceback" not in err


@pytest.mark.parametrize("argv, expect", [
    (["run", "missing.yaml"], "missing.yaml: no such file"),
    (["run", PID_STEP, "--set", "blocks.pid.kpp=1"], "blocks.pid.kpp: unknown parameter of PID; did you mean kp"),
    (["run", PID_STEP, "--set", "blocks.pd.kp=1"], "--set blocks.pd.kp: no key 'pd' under blocks; did you mean pid"),
    (["run", PID_STEP, "--set", "novalue"], "expected KEY.PATH=VALUE"),
    (["run", PID_STEP, "--ensemble", "0"], "--ensemble must be between 1 and 1,000,000"),
    (["blocks", "PDI"], "unknown block type 'PDI'; did you mean PID"),
    (["validate", str(ROOT / "diagrams")], "is a folder"),
])
def test_bad_command_line_exits_2(run_cli, tmp_path, argv, expect):
    code, out, err = run_cli(*argv)
    assert code == 2 and expect in err and len(err.strip().splitlines()) == 1, err


def test_nan_during_run_keeps_partial_results(tmp_path, run_cli):
    text = """dt: 0.01
duration: 1.0
blocks:
  ramp: {type: Ramp, slope: 1.0}
  g:    {type: Gain, k: 1.0e309}
wires: [ramp.y -> g.u]
"""
    text = text.replace("1.0e309", "1.0e308")
    path = _write(tmp_path, text.replace("ramp.y -> g.u]", "ramp.y -> g.u, g.y -> h.u]").replace(
        "wires", "  h:    {type: Gain, k: 100.0}\nwires"))
    out = tmp_path / "partial"
    code, _, err = run_cli("run", path, "--out", str(out))
    assert code == 2 and "h.y became inf at t = 0.02 s" in err and "partial results" in err
    assert len(sim.results.load(out).t) == 3


def test_console_entry_point_prints_no_traceback(tmp_path):
    """The real process: python -m sim.cli with a broken file."""
    path = _write(tmp_path, "blocks: {a: {type: Nope}}\nduration: 1\n")
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "run", path], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "unknown block type 'Nope'" in proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize("argv, expect", [
    (["run", PID_STEP, "--seed", "-1"], "seed must be >= 0"),
    (["run", PID_STEP, "--ensemble", "2", "--member", "3"], "member 3 is outside the ensemble of 2"),
    (["run", PID_STEP, "--ensemble", "4", "--member", "-1"], "member -1 is outside the ensemble of 4"),
    (["run", PID_STEP, "--duration", "1e9"], "steps of dt = 0.001 s (at most 1,000,000,000)"),
    (["run", PID_STEP, "--duration", "999999"], "GiB (limit"),
    (["run", PID_STEP, "--duration", "2000", "--ensemble", "1000", "--memory", "16MiB"],
     "--memory: one member's log needs"),
    (["run", PID_STEP, "--ensemble", "1000", "--memory", "16MiB", "--keep", "all"],
     "--keep all: the signals of 1,000 members"),
    (["run", PID_STEP, "--ensemble", "10", "--memory", "lots"], "--memory: expected a size"),
    (["run", PID_STEP, "--ensemble", "10", "--keep", "some"], "--keep: expected a number"),
    (["run", PID_STEP, "--log-every", "0"], "log_every must be a whole number"),
    (["run", PID_STEP, "--set", "dt=0"], "--set dt: input should be greater than 0"),
])
def test_bad_run_options_exit_2(run_cli, tmp_path, argv, expect):
    code, out, err = run_cli(*argv, "--out", str(tmp_path / "o"))
    assert code == 2 and expect in err and len(err.strip().splitlines()) == 1, err


def test_unwritable_output_exits_2(run_cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, out, err = run_cli("run", PID_STEP, "--out", str(blocker / "sub"), "--duration", "0.01")
    assert code == 2 and "graspsim: error:" in err and len(err.strip().splitlines()) == 1, err


def test_config_records_command_line_seed_duration_and_member(run_cli, tmp_path):
    out = tmp_path / "r"
    code, _, err = run_cli("run", str(ROOT / "diagrams" / "finger_touch.yaml"), "--seed", "5",
                           "--duration", "0.3", "--ensemble", "4", "--member", "2", "--out", str(out))
    assert code == 0, err
    r = sim.results.load(out)
    assert r.info["members"] == [2] and r.info["seed"] == 5
    import yaml
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert (cfg["seed"], cfg["duration"], cfg["ensemble"]) == (5, 0.3, 4)
    again = sim.run(sim.loader.loads((out / "config.yaml").read_text()), members=[2])
    assert np.array_equal(again["hand.L1"], r["hand.L1"])       # the saved configuration reproduces the run


# ---------------------------------------------------------------------- interrupted and failing runs
class Interrupter(sim.Block):
    """Passes its input through; at t = at_time it delivers a SIGINT to this process (as Ctrl-C does)."""
    inputs = {"u": sim.Port()}
    outputs = {"y": sim.Port(feedthrough=("u",))}

    def __init__(self, at_time: float = 0.0):
        self.at_time = at_time

    def output(self, t, x, u):
        if abs(t - self.at_time) < 1e-12:
            import os
            import signal
            os.kill(os.getpid(), signal.SIGINT)
        return u


class Exploder(sim.Block):
    """Raises ValueError from t = at_time on."""
    inputs = {"u": sim.Port()}
    outputs = {"y": sim.Port(feedthrough=("u",))}

    def __init__(self, at_time: float = 0.0):
        self.at_time = at_time

    def output(self, t, x, u):
        if t >= self.at_time - 1e-12:
            raise ValueError("the model table has no row for this input\nsecond line of detail")
        return u


@pytest.fixture
def test_blocks():
    from sim import registry
    for cls in (Interrupter, Exploder):
        registry.register(cls)
    yield
    for cls in (Interrupter, Exploder):
        registry.block_types().pop(cls.__name__)


def _loop_diagram(tmp_path, block: str, duration: float = 20.0):
    return _write(tmp_path, f"""
name: sub-loop
duration: {duration}
subsystems:
  wrap:
    blocks: {{b: {block}}}
    inputs: {{u: b.u}}
    outputs: {{y: b.y}}
blocks:
  src: {{type: Ramp}}
  w: {{type: wrap}}
wires: [src.y -> w.u]
""")


def test_ctrl_c_stops_at_the_next_chunk_saves_and_exits_130(run_cli, tmp_path, test_blocks):
    path = _loop_diagram(tmp_path, "{type: Interrupter, at_time: 0.5}")
    code, out, err = run_cli("run", str(path), "--out", str(tmp_path / "r"))
    assert code == 130 and out == "", err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("graspsim: error: interrupted at t = ") and f"(partial results in {tmp_path / 'r'}/)" in err
    r = sim.results.load(tmp_path / "r")
    ticks = len(r.t)
    assert 500 < ticks < 20_000                          # past the interrupt, well before the end
    assert r["w.y"].tolist() == pytest.approx((np.arange(ticks) * 1e-3).tolist())   # complete ticks only
    assert r.info["stopped"].startswith("interrupted at")
    import signal
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler     # the handler is restored


def test_block_exception_is_one_line_with_block_path_tick_and_time(run_cli, tmp_path, test_blocks):
    path = _loop_diagram(tmp_path, "{type: Exploder, at_time: 0.004}", duration=0.01)
    code, out, err = run_cli("run", str(path), "--out", str(tmp_path / "r"))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert ("block w.b (Exploder) raised ValueError: the model table has no row for this input at "
            "t = 0.004 s (tick 4)") in err
    r = sim.results.load(tmp_path / "r")
    assert len(r.t) == 4                                  # ticks 0..3 were complete
    code, out, err = run_cli("--debug", "run", str(path), "--out", str(tmp_path / "r2"))
    assert code == 2 and "Traceback" in err and "# w.b (Exploder)" in err     # the loop's own line, annotated
    assert err.strip().splitlines()[-1].startswith("graspsim: error: block w.b (Exploder) raised ValueError")
    code, _, err2 = run_cli("run", str(path), "--out", str(tmp_path / "r3"), "--debug")
    assert code == 2 and "Traceback" in err2


def test_dump_loop_prints_the_generated_source_with_block_comments(run_cli):
    code, out, err = run_cli("run", PID_STEP, "--dump-loop")
    assert code == 0 and err == ""
    assert out.startswith("def _make_loop(F):")
    for comment in ("# pid (PID)", "# plant (LTI)", "# sat (Saturation)", "# log plant.y"):
        assert comment in out
    compile(out, "dumped", "exec")                        # it is the real, complete source


def test_version_help_and_broken_pipe():
    exe = [sys.executable, "-m", "sim.cli"]
    v = subprocess.run(exe + ["--version"], capture_output=True, text=True, cwd=ROOT)
    from importlib import metadata
    assert v.returncode == 0 and v.stdout.strip() == f"graspsim {metadata.version('graspsim')}"
    h = subprocess.run(exe, capture_output=True, text=True, cwd=ROOT)
    assert h.returncode == 0 and h.stdout.startswith("usage: graspsim") and "COMMAND" in h.stdout
    p = subprocess.run(" ".join(exe) + " schema | head -1", shell=True, capture_output=True, text=True, cwd=ROOT,
                       executable="/bin/bash")
    assert p.stdout.strip() == "{" and p.stderr == ""     # quietly, no BrokenPipeError traceback


# ---------------------------------------------------------------------- reruns, permissions
def test_config_yaml_reruns_bit_for_bit_with_relative_model_paths_and_members(run_cli, tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    import bands
    from blocks.contact import ContactModel
    (tmp_path / "models").mkdir()
    (tmp_path / "exp").mkdir()
    ContactModel(max_pts=10, fos=1.5).fit(bands.points(bands.make_bands(2, seed=3, e_max=20.0))).save(
        tmp_path / "models" / "finger.npz")
    diagram = _write(tmp_path / "exp", """
name: touch
duration: 0.05
ensemble: 5
blocks:
  e: {type: Ramp, slope: 200.0}
  l: {type: Noise, std: 1.0}
  det: {type: ContactDetector, model: ../models/finger.npz}
  sum: {type: Sum}
wires: [e.y -> det.E, l.y -> det.L, e.y -> sum.u1, l.y -> sum.u2]
""", name="touch.yaml")
    first, again = tmp_path / "runs" / "a", tmp_path / "elsewhere" / "b"
    code, _, err = run_cli("run", str(diagram), "--out", str(first), "--member", "3", "--member", "1")
    assert code == 0, err
    code, _, err = run_cli("run", str(first / "config.yaml"), "--out", str(again))   # the file alone
    assert code == 0, err
    a, b = sim.results.load(first), sim.results.load(again)
    assert a.info["members"] == b.info["members"] == [3, 1] and a["l.y"].shape == (2, 50)
    for name in a.names:
        assert np.array_equal(a[name], b[name]), name
    assert not np.array_equal(a["l.y"][0], a["l.y"][1])          # the members differ: the test can fail


def test_output_files_honour_the_umask(run_cli, tmp_path):
    import os
    old = os.umask(0o022)
    try:
        code, _, err = run_cli("run", PID_STEP, "--out", str(tmp_path / "r"), "--duration", "0.01")
    finally:
        os.umask(old)
    assert code == 0, err
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "r").iterdir()}
    assert modes and set(modes.values()) == {0o644}, modes
