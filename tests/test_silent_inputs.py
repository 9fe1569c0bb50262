"""Nothing silently ignored: unused params, --set typos, and every crash class found by hand, as one located line.

Each test is a regression test of a finding: the input that was accepted and did nothing, or crashed with a
traceback, or let a library's warning reach the terminal.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest
import yaml

import sim
from sim.cli import main
from sim.errors import ParameterError, UserError
from sim.loader import load, loads

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = str(ROOT / "diagrams" / "pid_step.yaml")
STABLE = ROOT / "diagrams" / "stable_grasp.yaml"

LOOP = """\
duration: 0.01
params: {kp: 2.0, lim: 5.0}
blocks:
  c: {type: Constant, value: 1.0}
  g: {type: Gain, k: $kp}
wires: [c.y -> g.u]
checks: [{name: b, kind: bounds, signal: g.y, max: $lim}]
"""

SCALED = """\
duration: 0.01
subsystems:
  scaled:
    params: {gain: 1.0}
    inputs: {u: g.u}
    outputs: {y: g.y}
    blocks:
      g: {type: Gain, k: $gain}
blocks:
  c: {type: Constant, value: 1.0}
  a: {type: scaled}
wires: [c.y -> a.u]
"""


def cli(capsys, *argv) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


def one_line(capsys, *argv) -> str:
    """The command fails with exit 2 and exactly one line on stderr (no traceback); that line."""
    code, err = cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def error_of(text: str, overrides=None, name: str = "f.yaml", base_dir=".") -> str:
    with pytest.raises(UserError) as e:
        loads(text, overrides, name=name, base_dir=base_dir)
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


# ---------------------------------------------------------------------- --set of a params entry nothing uses
@pytest.mark.parametrize("command", ["run", "check", "validate"])
def test_set_of_a_misspelt_param_is_refused_with_the_nearest_name(capsys, tmp_path, command):
    """Finding: `--set params.kpp=3` ran (exit 0) with the gain unchanged; it is refused as a sweep refuses it."""
    extra = ["--out", str(tmp_path / "r")] if command == "run" else []
    line = one_line(capsys, command, PID_STEP, "--set", "params.kpp=3", *extra)
    assert line == ("graspsim: error: --set params.kpp: no key 'kpp' under params; did you mean kp? (nothing in "
                    "the diagram uses $kpp)")
    assert not (tmp_path / "r").exists()


def test_set_of_a_param_that_the_run_no_longer_uses_is_refused():
    with pytest.raises(UserError, match=r"^--set params\.kp: nothing in the diagram uses \$kp, so setting it "
                                        r"changes nothing$"):
        load(PID_STEP, overrides=["params.kp=3", "blocks.pid.kp=5"])
    # the block's own parameter set from the command line: kp, used by the file as written, is no error
    assert load(PID_STEP, overrides=["blocks.pid.kp=5"]).blocks["pid"].kp == 5
    d = load(PID_STEP, overrides=["params.kp=3"])        # and a used param set works, of course
    assert d.blocks["pid"].kp == 3


def test_set_of_a_whole_params_mapping_needs_every_entry_used():
    with pytest.raises(UserError, match=r"^--set params: nothing in the diagram uses \$zz"):
        loads(LOOP, ["params={kp: 1.0, lim: 2.0, zz: 3.0}"], name="f.yaml")


@pytest.mark.parametrize("item, message", [
    ("blocks.pid.kpp=3", "--set blocks.pid.kpp: unknown parameter of PID; did you mean kp?"),
    ("blockz.pid.kp=3", "--set blockz.pid.kp: no key 'blockz' under the file; did you mean blocks?"),
    ("blocks.pidd.kp=3", "--set blocks.pidd.kp: no key 'pidd' under blocks; did you mean pid?"),
])
def test_set_of_a_key_path_that_does_not_exist_is_refused_with_the_nearest_name(capsys, item, message):
    line = one_line(capsys, "validate", PID_STEP, "--set", item)
    assert line.startswith("graspsim: error: " + message), line


def test_set_message_is_the_sweeps():
    """Both name a missing key with sim.loader.overrides.no_key_message."""
    from sim.loader.overrides import no_key_message
    with pytest.raises(UserError) as e:
        load(PID_STEP, overrides=["params.kpp=3"])
    assert no_key_message(["params", "kpp"], 1, ["kp", "ki", "kd", "u_max"]) in str(e.value)


def test_set_of_a_subsystem_default_that_every_instance_overrides_is_refused():
    with pytest.raises(UserError, match=r"^--set subsystems\.fingertip_controller\.params\.kp_pos: nothing in "
                                        r"subsystem fingertip_controller uses \$kp_pos, so setting it changes "
                                        r"nothing \(every fingertip_controller block gives its own kp_pos\)$"):
        load(STABLE, overrides=["subsystems.fingertip_controller.params.kp_pos=3"])
    with pytest.raises(UserError, match=r"no key 'kp_poss' under subsystems\.fingertip_controller\.params; did "
                                        r"you mean kp_pos\?"):
        load(STABLE, overrides=["subsystems.fingertip_controller.params.kp_poss=3"])
    load(STABLE, overrides=["subsystems.fingertip_controller.params.rest=0.3"])    # a default no instance gives


def test_set_into_a_subsystem_no_block_instantiates_is_refused():
    text = SCALED.replace("  a: {type: scaled}", "  a: {type: Gain}")
    with pytest.raises(UserError, match=r"^--set subsystems\.scaled\.blocks\.g\.k: no block of the diagram is a "
                                        r"scaled, so setting it changes nothing$"):
        loads(text + "documented: []\n", ["subsystems.scaled.blocks.g.k=3"], name="f.yaml")


# ---------------------------------------------------------------------- a params entry nothing in the file uses
def test_a_written_param_that_nothing_uses_is_an_error_at_its_line():
    msg = error_of(LOOP.replace("{kp: 2.0, lim: 5.0}", "{kp: 2.0, lim: 5.0, kd: 0.1}"))
    assert msg == ("f.yaml:2:29: params.kd: nothing uses $kd (no block, setting, subsystem, check, plot or variant "
                   "refers to it); delete it, or list it under documented: to keep it as a note")


@pytest.mark.parametrize("text", [
    LOOP,                                                                           # a block and checks
    LOOP.replace("{kp: 2.0, lim: 5.0}", "{kp: 2.0, lim: 5.0, s: g.y}") + "plot: {a: [$s]}\n",   # plot
    LOOP.replace("{kp: 2.0, lim: 5.0}", "{kp: 2.0, lim: 5.0, T: 0.02}").replace("duration: 0.01",
                                                                                 "duration: $T"),  # a setting
    LOOP.replace("{kp: 2.0, lim: 5.0}", "{k0: 1.0, kp: '${2*k0}', lim: 5.0}"),      # a used param's value
    LOOP.replace("{kp: 2.0, lim: 5.0}", "{kp: 2.0, lim: 5.0, note: 1}") + "documented: [note]\n",
])
def test_a_param_used_anywhere_in_the_file_is_used(text):
    loads(text, name="f.yaml")


def test_a_param_used_only_by_an_unused_param_is_reported_at_that_one():
    msg = error_of(LOOP.replace("{kp: 2.0, lim: 5.0}", "{k0: 1.0, k1: '${2*k0}', kp: 2.0, lim: 5.0}"))
    assert "params.k1: nothing uses $k1" in msg


def test_documented_names_a_param():
    msg = error_of(LOOP + "documented: [lin]\n")
    assert msg.startswith("f.yaml:8:14: documented.0: no parameter 'lin' to keep as documentation; did you mean lim?")


def test_params_used_inside_subsystems():
    # a top-level param used only inside a subsystem definition (looked up where it is instantiated)
    loads(SCALED.replace("params: {gain: 1.0}", "params: {}").replace("$gain", "$top") + "params: {top: 3.0}\n",
          name="f.yaml")
    # a subsystem's own param shadows the top-level one: the top-level one is unused
    msg = error_of(SCALED + "params: {gain: 3.0}\n")
    assert "params.gain: nothing uses $gain" in msg
    # a subsystem default nothing inside uses
    msg = error_of(SCALED.replace("params: {gain: 1.0}", "params: {gain: 1.0, bias: 0.5}"))
    assert msg == ("f.yaml:4:25: subsystems.scaled.params.bias: nothing in subsystem scaled uses $bias (none of "
                   "its blocks or parameters refers to it); delete it")
    # ... unless a subsystem it instantiates refers to the name without defining it
    nested = ("duration: 0.01\nsubsystems:\n"
              "  inner: {inputs: {u: g.u}, outputs: {y: g.y}, blocks: {g: {type: Gain, k: $x}}}\n"
              "  outer: {params: {x: 2.0}, inputs: {u: i.u}, outputs: {y: i.y}, blocks: {i: {type: inner}}}\n"
              "blocks:\n  c: {type: Constant, value: 1.0}\n  o: {type: outer}\nwires: [c.y -> o.u]\n")
    assert sim.run(loads(nested, name="f.yaml"))["o.y"][-1] == 2.0


def write(folder: Path, files: dict) -> None:
    for name, text in files.items():
        (folder / name).write_text(text)


BASE = LOOP.replace("{kp: 2.0, lim: 5.0}", "{kp: 2.0, lim: 5.0, push: 1.0}")


def test_extends_a_base_param_used_only_by_a_variant_counts_as_used(tmp_path):
    write(tmp_path, {"base.yaml": BASE,
                     "push.yaml": "extends: base.yaml\nblocks:\n  c: {type: Constant, value: $push}\n"})
    load(tmp_path / "base.yaml")
    load(tmp_path / "push.yaml")
    (tmp_path / "push.yaml").unlink()            # without the variant, push is used by nothing
    with pytest.raises(UserError, match=r"base\.yaml:2:29: params\.push: nothing uses \$push"):
        load(tmp_path / "base.yaml")


def test_extends_a_variant_answers_for_the_params_it_writes(tmp_path):
    write(tmp_path, {"base.yaml": LOOP,
                     # the variant replaces what used kp: the base's kp is the base's business
                     "v1.yaml": "extends: base.yaml\nblocks:\n  g: {type: Gain, k: 4.0}\n",
                     # ... but a param the variant writes and nothing uses is an error in the variant
                     "v2.yaml": "extends: base.yaml\nparams: {extra: 3.0}\n",
                     "v3.yaml": "extends: base.yaml\nparams: {kp: 3.0}\nblocks:\n  g: {type: Gain, k: 4.0}\n"})
    assert load(tmp_path / "v1.yaml").blocks["g"].k == 4.0
    with pytest.raises(UserError, match=r"v2\.yaml:2:10: params\.extra: nothing uses \$extra"):
        load(tmp_path / "v2.yaml")
    with pytest.raises(UserError, match=r"v3\.yaml:2:10: params\.kp: nothing uses \$kp"):
        load(tmp_path / "v3.yaml")
    with pytest.raises(UserError, match=r"^--set params\.kp: nothing in the diagram uses \$kp"):
        load(tmp_path / "v1.yaml", overrides=["params.kp=5"])


def test_the_shipped_diagrams_use_every_param():
    for path in sorted((ROOT / "diagrams").glob("*.yaml")):
        load(path)


def test_a_saved_configuration_reruns_and_refuses_a_set_of_a_substituted_param(tmp_path, capsys):
    out = tmp_path / "run"
    code, err = cli(capsys, "run", PID_STEP, "--set", "duration=0.05", "--out", str(out))
    assert code == 0, err
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["params"]["kp"] == 2.0 and cfg["documented"] == ["kp", "ki", "kd", "u_max"]
    again = sim.run(load(out / "config.yaml"))
    assert again["plant.y"].shape == (50,)
    line = one_line(capsys, "validate", str(out / "config.yaml"), "--set", "params.kp=3")
    assert line.endswith("--set params.kp: nothing in the diagram uses $kp, so setting it changes nothing (it is "
                         "listed under documented:, as a note)")


def test_a_saved_configuration_notes_subsystem_params_made_unused_by_set():
    d = loads(SCALED, ["subsystems.scaled.blocks.g.k=5.0"], name="f.yaml")
    assert d.source["subsystems"]["scaled"]["documented"] == ["gain"]
    assert sim.run(loads(yaml.safe_dump(d.source), name="f.yaml"))["a.y"][-1] == 5.0


# ---------------------------------------------------------------------- crashes, each now one located line
def test_a_type_that_is_a_mapping_in_a_variant_is_located(tmp_path):
    """Finding: TypeError: unhashable type: 'dict' (building.py, `type_name in self.subsystems`)."""
    write(tmp_path, {"base.yaml": LOOP, "v.yaml": "extends: base.yaml\nblocks:\n  g: {type: {}}\n"})
    with pytest.raises(UserError, match=r"v\.yaml:3:7: blocks\.g\.type: type must be a block type name, got \{\}"):
        load(tmp_path / "v.yaml")
    for bad in ("{}", "[1]", "[]"):
        assert "blocks.g.type: type must be a block type name" in error_of(LOOP.replace("type: Gain", f"type: {bad}"))


@pytest.mark.parametrize("item, key", [
    ("blocks.squeeze.hold=1e308", "hold"), ("blocks.squeeze.hold=1e300", "hold"),
    ("params.align_timeout=1e308", "timeout"), ("params.lift_after=1e308", "delay"),
])
def test_a_time_beyond_any_run_in_a_grasp_block_is_refused_with_its_parameter(item, key):
    """Finding: OverflowError (int(round(hold / T)) of an infinite quotient) at the first run."""
    with pytest.raises(ParameterError, match=rf": {key} = 1e\+\d+ s is more than 1,000,000,000 samples of 0\.001 s "
                                             rf"\(the most ticks a run can have\)$") as e:
        load(STABLE, overrides=[item])
    assert f".{key}: " in str(e.value)          # located at the block's parameter (in the file or --set)


def test_samples_rounds_and_bounds():
    from blocks.grasp import OnDelay, samples
    b = OnDelay()
    assert samples(b, "delay", 0.05, 1e-3) == 50 and samples(b, "delay", 0.0005, 1e-3) == 1
    for bad in (1e6 + 1.0, math.inf, math.nan):
        with pytest.raises(ParameterError, match="^OnDelay: delay = "):
            samples(b, "delay", bad, 1e-3)


@pytest.mark.parametrize("value, why", [("1.0e308", "OverflowError"), ("1.0e-308", "ZeroDivisionError")])
def test_an_object_radius_beyond_floats_is_refused_with_its_parameter(value, why):
    """Finding: OverflowError / ZeroDivisionError in the hand plant's physics constants (R_o**2, 1/I_o)."""
    text = f"duration: 0.01\nblocks:\n  hand:\n    type: HandPlant\n    object: {{radius: {value}}}\n"
    msg = error_of(text)
    assert msg.startswith(f"f.yaml:5:14: blocks.hand.object.radius: HandPlant: object.radius = {float(value):g} "
                          f"puts the physics out of the range of floats") and why in msg


def test_an_error_a_block_raises_only_at_its_sample_time_is_located_at_load():
    text = ("duration: 0.01\nblocks:\n  c: {type: Constant, value: 1.0}\n"
            "  p: {type: LTI, sys: {tf: [[1.0], [1.0, 1.0]], dt: 0.01}}\nwires: [c.y -> p.u]\n")
    assert error_of(text).startswith("f.yaml:4:3: blocks.p: LTI: block p: the discrete system has dt = 0.01 s")
    # a delay in seconds is checked at the block's sample time, so only at load: still one located line
    delay = "duration: 0.01\nblocks:\n  c: {type: Constant}\n  d: {type: TransportDelay, delay: 1.0e308}\n" \
            "wires: [c.y -> d.u]\n"
    assert error_of(delay).startswith("f.yaml:4:29: blocks.d.delay: TransportDelay: delay = 1e+308 s is more than "
                                      "1,000,000 samples")


@pytest.mark.parametrize("text, where", [
    ('name: "pid\\0step"\n' + LOOP, "f.yaml:1:1: name: name must not contain control characters, got 'pid\\x00step'"),
    ('name: "a\\nb"\n' + LOOP, "f.yaml:1:1: name: name must not contain control characters"),
    ('base_dir: "a\\0b"\n' + LOOP, "f.yaml:1:1: base_dir: base_dir must not contain control characters"),
    ('include: ["a\\0b.yaml"]\n' + LOOP, "f.yaml:1:11: include.0: an included file's path must not contain"),
    ('extends: "a\\0b.yaml"\n' + LOOP, "f.yaml:1:1: extends: the extended file's path must not contain"),
    ("duration: 0.01\nblocks:\n  d: {type: ContactDetector, model: \"m\\0.npz\"}\n",
     "f.yaml:3:30: blocks.d.model: a file path must not contain control characters"),
])
def test_control_characters_in_names_and_paths_are_refused_where_they_are_written(text, where):
    """Finding: ValueError: embedded null character (the title in the compiled loop's file name, sim/engine.py)
    and embedded null byte (a path)."""
    assert error_of(text).startswith(where)


def test_a_nul_in_the_title_is_refused_by_run_in_one_line(capsys, tmp_path):
    f = tmp_path / "t.yaml"
    f.write_text('name: "pid\\0step"\n' + LOOP)
    line = one_line(capsys, "run", str(f), "--out", str(tmp_path / "r"))
    assert "name: name must not contain control characters" in line


@pytest.mark.parametrize("text", [
    'duration: 0.01\nparams: {"a\\nb": 1}\nblocks: {c: {type: Constant}}\n',
    'duration: 0.01\nblocks: {c: {type: Constant, "va\\nlue": 1}}\n',
    'duration: 0.01\nblocks: {c: {type: Constant}}\n"na\\nme": 1\n',
])
def test_a_key_holding_a_newline_stays_one_line(text):
    assert "\\n" in error_of(text)


@pytest.mark.parametrize("tf, method, expect", [
    ("[[1.0], [1.0e-308, 1.0]]", "zoh", "gives non-finite matrices"),
    ("[[1.0], [1.0, 1.0e308]]", "zoh", "gives non-finite matrices"),
    ("[[1.0e200], [1.0e-200, 1.0]]", "zoh", "C must be finite"),
    ("[[1.0], [1.0, 1.0e200, 1.0]]", "tustin", "is ill-conditioned"),
])
def test_lti_overflow_is_a_located_parameter_error_and_no_warning_leaks(tf, method, expect):
    """Finding: scipy's RuntimeWarning (overflow in divide), LinAlgWarning and numpy's matmul overflow reached the
    terminal."""
    text = (f"duration: 0.01\nblocks:\n  c: {{type: Constant, value: 1.0}}\n"
            f"  p: {{type: LTI, sys: {{tf: {tf}}}, method: {method}}}\nwires: [c.y -> p.u]\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        msg = error_of(text)
    assert msg.startswith("f.yaml:4:") and "blocks.p.sys" in msg and expect in msg, msg
    assert not caught, [str(w.message) for w in caught]


def test_lti_with_a_tiny_gain_runs_exactly_without_a_warning():
    """scipy's BadCoefficients for a numerator near zero is spurious: the realization is exact."""
    text = ("duration: 10.0\nblocks:\n  c: {type: Constant, value: 1.0}\n"
            "  p: {type: LTI, sys: {tf: [[1.0e-15], [1.0, 1.0]]}}\nwires: [c.y -> p.u]\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = sim.run(loads(text, name="f.yaml"))
    assert not caught and r["p.y"][-1] == pytest.approx(1e-15 * (1 - math.exp(-9.999)), rel=1e-4)


@pytest.mark.parametrize("name, near", [("pid", "PID"), ("lti", "LTI"), ("Pdi", "PID"),
                                        ("kalmanforceestimator", "KalmanForceEstimator")])
def test_blocks_suggests_the_name_in_its_letter_case(capsys, name, near):
    """Finding: `graspsim blocks pid` said unknown block type with no "did you mean PID"."""
    line = one_line(capsys, "blocks", name)
    assert line == f"graspsim: error: unknown block type {name!r}; did you mean {near}?"
    assert f"did you mean {near}?" in error_of(LOOP.replace("type: Gain", f"type: {name}"))


@pytest.mark.parametrize("block, where", [
    ("{type: PhaseSelect, n_inputs: 1.0e308}", "f.yaml:3:26: blocks.b.n_inputs: PhaseSelect: n_inputs must be at "
                                               "most 10,000 inputs, got 1e+308"),
    ("{type: PhaseSelect, n_inputs: 100000000}", "PhaseSelect: n_inputs must be at most 10,000 inputs"),
    ("{type: Sum, signs: 100000000000}", "f.yaml:3:18: blocks.b.signs: Sum: signs must be at most 10,000 inputs"),
])
def test_a_count_of_inputs_is_bounded_before_its_ports_are_made(block, where):
    """Finding (bench/fuzz.py, composed family): `--set subsystems.fingertip_controller.blocks.sel.n_inputs=1e+308`
    ran past the time limit building ports until memory ran out."""
    assert where in error_of(f"duration: 0.01\nblocks:\n  b: {block}\n")
    assert len(loads("duration: 0.01\nblocks:\n  c: {type: Constant}\n  b: {type: Sum, signs: 40}\n"
                     "wires: [" + ", ".join(f"c.y -> b.u{i}" for i in range(1, 41)) + "]\n",
                     name="f.yaml").blocks["b"].inputs) == 40


@pytest.mark.parametrize("text, where", [
    ("include: ['" + "x" * 300 + "']\n" + LOOP, "f.yaml:1:11: include.0: included file 'xxx"),
    ("extends: '" + "x" * 300 + "'\n" + LOOP, "f.yaml:1:1: extends: extended file 'xxx"),
    ("base_dir: '" + "x" * 300 + "'\n" + LOOP, "f.yaml:1:1: base_dir: folder 'xxx"),
    ("duration: 0.01\nblocks:\n  d: {type: ContactDetector, model: '" + "x" * 300 + "'}\n",
     "f.yaml:3:30: blocks.d.model: ContactDetector: cannot read "),
])
def test_a_path_too_long_for_the_file_system_is_one_located_line(text, where):
    """Finding (bench/fuzz.py, strings family): OSError [Errno 36] File name too long from Path.resolve()."""
    msg = error_of(text)
    assert msg.startswith(where) and msg.endswith("File name too long"), msg


def test_a_step_so_small_the_tick_count_overflows_is_located():
    """Finding (bench/fuzz.py, structural family): dt 1e-308 made n_ticks() int() an infinite quotient."""
    msg = error_of(LOOP.replace("duration: 0.01", "duration: 5.0\ndt: 1.0e-308"))
    assert msg == "f.yaml:1:1: duration: duration 5.0 s is more than 1,000,000,000 steps of dt = 1e-308 s"


def test_a_subsystem_input_exported_to_no_port_is_refused():
    """Finding (bench/fuzz.py, composed family): `inputs: {Ad: []}` in lib/grasp.yaml gave IndexError in
    Diagram.export_input."""
    text = ("duration: 0.01\nsubsystems:\n  s: {inputs: {u: []}, outputs: {y: g.y}, blocks: {g: {type: Gain}}}\n"
            "blocks:\n  c: {type: Constant}\n  a: {type: s}\n")
    assert error_of(text).startswith("f.yaml:3:16: subsystems.s.inputs.u: list should have at least 1 item")
