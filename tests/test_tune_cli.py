"""graspsim tune: JSON fields, the report in a real browser, --write keeping the file's layout, every bad input.

pid_step's designs fail its own checks (the margin PID overshoots 27 % where step-response allows 10 %), so the
tests of the writer's mechanics pass --force (tests/test_tune_checks.py tests the refusal itself)."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

import sim
from sim.cli import main

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = str(ROOT / "diagrams" / "pid_step.yaml")
FIELDS = {"pid", "method", "type", "kp", "ki", "kd", "N", "pm_deg", "gm_db", "wc_rad_s", "ms", "step"}


@pytest.fixture(scope="module")
def all_methods(tmp_path_factory):
    """One `--method all --out DIR --json` run shared by the tests below."""
    out = tmp_path_factory.mktemp("tune") / "report"
    import io
    from contextlib import redirect_stdout
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["tune", PID_STEP, "--pid", "pid", "--method", "all", "--out", str(out), "--json"])
    return code, json.loads(buf.getvalue()), out


def test_json_has_the_documented_fields(run_cli):
    code, out, err = run_cli("tune", PID_STEP, "--pid", "pid", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert FIELDS <= set(obj)
    assert set(obj["step"]) == {"rise_time", "settling_time", "overshoot"}
    assert obj["pid"] == "pid" and obj["method"] == "margin" and obj["type"] == "PID" and obj["N"] == 100.0
    assert obj["pm_deg"] == pytest.approx(60.0, abs=0.5)


def test_method_all_gives_a_list_and_a_report(all_methods):
    code, objs, out = all_methods
    assert code == 0
    assert isinstance(objs, list) and [o["method"] for o in objs] == \
        ["margin", "zn-step", "zn-ultimate", "cohen-coon", "simc", "amigo", "imc", "relay"]
    for o in objs:
        assert FIELDS <= set(o)
    html = (out / "index.html").read_text()
    md = (out / "report.md").read_text()
    for name in ("plant_fit", "bode", "nyquist", "pzmap", "steps", "relay"):
        assert (out / f"{name}.png").is_file()
        assert f"({name}.png)" in md
    assert html.count("data:image/png;base64,") == md.count("](") and "Recommendation" in html
    # no design of pid_step passes its checks (its own gains do): the closest is recommended, named as failing
    assert "Recommendation, FAILING the file's checks" in md and "envelope: rise_time = 1.517 s &gt; max 1.5" in html
    assert "<script" not in html and "src=\"http" not in html        # self-contained
    # pid_step's sampled ultimate point is the zero-order hold's: the ultimate-point rules are flagged, starred in
    # the table and never recommended
    assert [o["method"] for o in objs if not o["valid"]] == ["zn-ultimate", "relay"]
    assert "| zn-ultimate* |" in md and "| relay* |" in md and "made by the sampling" in md
    assert "(imc, PID)" in md
    # 1/(s + 1)^2 has no dead time: its step-rule description prints none (it read e^(-2.582e-09 s))
    assert "Step-rule description (sopdt, fitted to the model's step response): 1 / ((1 s + 1)(" in md
    assert "e^(" not in md


def test_report_renders_in_headless_chromium(all_methods, tmp_path):
    """Every image decodes, the console stays quiet; the screenshot is kept as a test artefact."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (Debian's `chromium` package; .ci/run installs it)")
    _, _, out = all_methods
    flags = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    shot = tmp_path / "report.png"
    subprocess.run(flags + [f"--screenshot={shot}", "--window-size=1100,6000", (out / "index.html").as_uri()],
                   check=True, capture_output=True, timeout=120)
    assert shot.stat().st_size > 50_000
    # console: the page itself, with Chromium's logging on
    log = subprocess.run(flags + ["--enable-logging=stderr", "--v=0", "--dump-dom", (out / "index.html").as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert [line for line in log.stderr.splitlines() if ":CONSOLE" in line] == []
    # images: a copy of the page with a check that writes its verdict into the DOM
    page = (out / "index.html").read_text()
    check = ("<script>window.addEventListener('load',function(){var i=[].slice.call(document.images);"
             "var bad=i.filter(function(x){return !(x.complete&&x.naturalWidth>0)});var p=document.createElement"
             "('pre');p.id='verdict';p.textContent='images='+i.length+' broken='+bad.length;"
             "document.body.appendChild(p);});</script>")
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("</body>", check + "</body>"))
    dom = subprocess.run(flags + ["--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120).stdout
    n_images = page.count("<img ")
    assert n_images >= 6
    assert f"images={n_images} broken=0" in dom


def test_write_keeps_comments_and_puts_gains_in_params(tmp_path, run_cli):
    f = tmp_path / "pid_step.yaml"
    shutil.copy(PID_STEP, f)
    before = f.read_text()
    code, out, err = run_cli("tune", str(f), "--pid", "pid", "--method", "margin", "--type", "PI",
                             "--write", "--force")
    assert code == 0, err
    after = f.read_text()
    assert "params.kp" in out and "params.ki" in out and "params.kd" in out
    # only the three parameter lines change: comments, alignment, flow mappings are kept
    changed = [(a, b) for a, b in zip(before.splitlines(), after.splitlines()) if a != b]
    assert [a.split(":")[0].strip() for a, _ in changed] == ["kp", "ki", "kd"]
    assert len(before.splitlines()) == len(after.splitlines())
    d = sim.load(f)
    obj = json.loads(run_cli("tune", PID_STEP, "--pid", "pid", "--type", "PI", "--json")[1])
    blk = sim.linearize.find_block(d, "pid")
    assert blk.kp == pytest.approx(obj["kp"], rel=1e-5) and blk.ki == pytest.approx(obj["ki"], rel=1e-5)
    assert blk.kd == 0.0


def test_write_literal_gains_and_refuse_expressions(tmp_path, run_cli):
    text = Path(PID_STEP).read_text().replace(PARAM_LINES["kp"], "", 1)        # params.kp is no longer used
    text = text.replace("kp: $kp", "kp: 2.0").replace("blocks:", "blocks:   # literal gain")
    f = tmp_path / "lit.yaml"
    f.write_text(text)
    code, out, err = run_cli("tune", str(f), "--pid", "pid", "--write", "--force")
    assert code == 0, err
    after = f.read_text()
    assert "blocks.pid.kp" in out and "blocks:   # literal gain" in after
    changed = [(a, b) for a, b in zip(text.splitlines(), after.splitlines()) if a != b]
    assert len(changed) == 3                         # the pid line (kp) and params ki, kd; nothing else moved
    assert len(text.splitlines()) == len(after.splitlines())
    g = tmp_path / "expr.yaml"
    g.write_text(Path(PID_STEP).read_text().replace("kp: $kp", "kp: '${2*kp}'"))
    code, out, err = run_cli("tune", str(g), "--pid", "pid", "--write", "--force")
    assert code == 2 and "expression" in err and len(err.strip().splitlines()) == 1


UNSTABLE = """
name: unstable
dt: 1.0e-3
duration: 3.0
blocks:
  pid:   {type: PID, kp: 2.0, ki: 0.5, kd: 0.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, -1.0]]}}
wires:
  - plant.y -> pid.y
  - pid.u -> plant.u
"""

OPEN = """
name: open
dt: 1.0e-3
duration: 1.0
blocks:
  c:     {type: Constant, value: 0.5}
  pid:   {type: PID, kp: 1.0, ki: 1.0, kd: 0.0}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 1.0]]}}
wires:
  - c.y -> pid.y
  - pid.u -> plant.u
"""


@pytest.mark.parametrize("argv,expect", [
    (["--pid", "pdi"], "--pid pdi: no block 'pdi' in the diagram; did you mean 'pid'?"),
    (["--pid", "plant"], "--pid plant: block is a LTI, not a PID"),
    (["--pid", "pid", "--pm", "-5"], "--pm must be a positive finite number"),
    (["--pid", "pid", "--wc", "1e9"], "--wc must lie between 0 and the Nyquist frequency"),
    (["--pid", "pid", "--ms", "0.5"], "--ms must be >= 1"),
    (["--pid", "pid", "--type", "P", "--wc", "2"], "cannot place both the crossover and the phase margin"),
    (["--pid", "pid", "--set", "blocks.pid.kq=1"], "unknown parameter"),
    (["--pid", "pid", "--model", "step", "--amplitude", "0"], "--amplitude must be a non-zero finite number"),
    (["--pid", "pid", "--model", "step", "--at", "12"], "--at 12: the step test's operating point must lie inside"),
])
def test_bad_input_is_one_line_and_exit_2(run_cli, argv, expect):
    code, out, err = run_cli("tune", PID_STEP, *argv)
    assert code == 2
    assert expect in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_loop_without_feedback_and_unstable_plant_are_exit_2(tmp_path, run_cli):
    f = tmp_path / "open.yaml"
    f.write_text(OPEN)
    code, out, err = run_cli("tune", str(f), "--pid", "pid")
    assert code == 2 and "zero gain" in err and "--model step" in err and len(err.strip().splitlines()) == 1
    g = tmp_path / "unstable.yaml"
    g.write_text(UNSTABLE)
    code, out, err = run_cli("tune", str(g), "--pid", "pid", "--model", "step")
    assert code == 2 and "unstable" in err and len(err.strip().splitlines()) == 1


def test_unreachable_target_is_exit_1(run_cli):
    code, out, err = run_cli("tune", PID_STEP, "--pid", "pid", "--type", "PI", "--pm", "89",
                             "--ms", "1.01")
    assert code == 1
    assert "cannot meet PM 89 deg" in err and len(err.strip().splitlines()) == 1


def test_identified_model_on_the_hand(run_cli):
    code, out, err = run_cli("tune", str(ROOT / "diagrams" / "finger_bend.yaml"), "--pid", "pid1",
                             "--model", "step", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["type"] == "PI" and obj["pm_deg"] == pytest.approx(60.0, abs=0.5) and obj["ms"] <= 2.0
    # the hand's linearization at rest has zero gain: a clear message
    code, out, err = run_cli("tune", str(ROOT / "diagrams" / "finger_bend.yaml"), "--pid", "pid1")
    assert code == 2 and "zero gain" in err


LIB = """# controller library
subsystems:
  ctl:
    params:
      kp: 1.5        # V per unit (default)
      ki: 0.5        # V per unit s
    inputs: {r: pid.r, y: pid.y}
    outputs: {u: pid.u}
    blocks:
      pid: {type: PID, kp: $kp, ki: $ki, kd: 0.0}
"""

TOP = """name: inc
dt: 1.0e-3
duration: 5.0
include: [lib/ctl.yaml]
params:
  k: 2.0     # the instance's gain
blocks:
  ref: {type: Constant, value: 1.0}
  c: {type: ctl, kp: $k}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}}
wires: [ref.y -> c.r, plant.y -> c.y, c.u -> plant.u]
"""


def _library_case(tmp_path, top=TOP):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "ctl.yaml").write_text(LIB)
    (tmp_path / "top.yaml").write_text(top)
    return tmp_path / "top.yaml", tmp_path / "lib" / "ctl.yaml"


def test_write_follows_params_through_an_included_library(tmp_path, run_cli):
    """kp is the instance's $k -> params.k of the diagram; ki is the library's default (the instance does not set
    it) -> written in the library; kd = 0 stays untouched. Comments and every other line stay."""
    top, lib = _library_case(tmp_path)
    code, out, err = run_cli("tune", str(top), "--pid", "c.pid", "--method", "margin", "--json")
    assert code == 0, err
    obj = json.loads(out)                                           # the tuner's own design, before the write
    code, out, err = run_cli("tune", str(top), "--pid", "c.pid", "--method", "margin", "--write")
    assert code == 0, err
    new_top, new_lib = top.read_text(), lib.read_text()
    changed_top = [b for a, b in zip(TOP.splitlines(), new_top.splitlines()) if a != b]
    changed_lib = [b for a, b in zip(LIB.splitlines(), new_lib.splitlines()) if a != b]
    assert len(changed_top) == 1 and changed_top[0].startswith("  k: ") and "# the instance's gain" in changed_top[0]
    assert len(changed_lib) == 1 and changed_lib[0].lstrip().startswith("ki: ") and "# V per unit s" in changed_lib[0]
    assert "params.k" in out and "subsystems.ctl.params.ki" in out and str(lib) in out
    # the diagram as loaded now has the gains the tuner printed (not merely what the file says)
    blk = sim.linearize.find_block(sim.load(top), "c.pid")
    assert obj["kd"] == 0.0 and blk.kd == 0.0
    assert blk.kp == pytest.approx(obj["kp"], rel=1e-5) and blk.ki == pytest.approx(obj["ki"], rel=1e-5)
    assert obj["kp"] != pytest.approx(2.0, rel=1e-3) and obj["ki"] != pytest.approx(0.5, rel=1e-3)


def test_write_refuses_an_expression_behind_a_parameter_with_its_location(tmp_path, run_cli):
    top, lib = _library_case(tmp_path, TOP.replace("  k: 2.0", "  k: ${2*1.5}"))
    before = (top.read_text(), lib.read_text())
    code, out, err = run_cli("tune", str(top), "--pid", "c.pid", "--method", "margin", "--write")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"{top}:6:3: params.k: --write: kp of c.pid is the expression '${{2*1.5}}'" in err
    assert (top.read_text(), lib.read_text()) == before               # nothing written


def test_write_from_a_variant_goes_to_the_file_that_defines_the_value(tmp_path, run_cli):
    """A variant (extends: top.yaml) that sets only its duration: the gains live in the base's params and the
    library's default, so those are written and the variant itself stays as it was."""
    top, lib = _library_case(tmp_path)
    variant = tmp_path / "variant.yaml"
    variant.write_text("extends: top.yaml\nname: variant   # only the name differs\nduration: 5.0\n")
    before = variant.read_text()
    code, out, err = run_cli("tune", str(variant), "--pid", "c.pid", "--method", "margin", "--write")
    assert code == 0, err
    assert variant.read_text() == before
    assert top.read_text() != TOP and lib.read_text() != LIB and f"params.k ({top})" in out
    blk = sim.linearize.find_block(sim.load(variant), "c.pid")
    assert blk.kp == sim.linearize.find_block(sim.load(top), "c.pid").kp != 2.0


PID_LINE = ("  pid:   {type: PID, kp: $kp, ki: $ki, kd: $kd, N: 100.0, integrator: forward_euler, "
            "filter_method: forward_euler}")


PARAM_LINES = {"kp": "  kp: 2.0\n", "ki": "  ki: 1.0\n", "kd": "  kd: 0.05\n"}


def _pid_step_copy(tmp_path, name, old=None, new=None, newline="\n", drop=()):
    """pid_step.yaml with ``old`` replaced by ``new`` and the parameters ``drop`` (no longer used) removed."""
    text = Path(PID_STEP).read_text()
    for k in drop:
        assert PARAM_LINES[k] in text
        text = text.replace(PARAM_LINES[k], "", 1)
    if old is not None:
        assert old in text
        text = text.replace(old, new)
    f = tmp_path / name
    f.write_bytes(text.replace("\n", newline).encode())
    return f


def _tuned(run_cli, f, *argv):
    """(exit code, the tuner's own JSON design, stderr) of `tune f --pid pid ARGV --write --json`."""
    code, out, err = run_cli("tune", str(f), "--pid", "pid", *argv, "--write", "--force", "--json")
    return code, (json.loads(out.splitlines()[-1]) if code == 0 else None), err


def _gains(f):
    blk = sim.linearize.find_block(sim.load(f), "pid")
    return blk.kp, blk.ki, blk.kd


def test_write_refuses_two_gains_sharing_one_parameter_with_different_values(tmp_path, run_cli):
    """kp: $k, ki: $k on a PI: the tuned kp and ki differ, and one number cannot hold both. Refused with the
    place of params.k, both gains and their values named, the file untouched; the values are the ones the same
    design gives without --write."""
    f = _pid_step_copy(tmp_path, "shared.yaml", "kp: $kp, ki: $ki", "kp: $k, ki: $k", drop=("ki",))
    f.write_text(f.read_text().replace("  kp: 2.0\n", "  k: 2.0\n"))
    before = f.read_bytes()
    code, out, err = run_cli("tune", str(f), "--pid", "pid", "--method", "imc", "--type", "PI", "--write", "--force")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"{f}:9:3: params.k: --write: kp and ki of pid both come from params.k" in err
    obj = json.loads(run_cli("tune", str(f), "--pid", "pid", "--method", "imc", "--type", "PI",
                             "--json")[1])
    kp, ki = (float(f"{obj[k]:.6g}") for k in ("kp", "ki"))
    assert kp != ki and f"(kp = {kp:g}, ki = {ki:g}); give each gain its own parameter or number" in err
    assert f.read_bytes() == before


def test_write_puts_equal_gains_into_the_one_parameter_they_share(tmp_path, run_cli):
    """ki: $z, kd: $z on a P design: both tuned values are 0, so params.z (0.5) becomes 0.0, written once; kp goes to
    params.kp as usual. Only those two lines of the file change."""
    f = _pid_step_copy(tmp_path, "zero.yaml", "ki: $ki, kd: $kd", "ki: $z, kd: $z")
    f.write_text(f.read_text().replace("  ki: 1.0\n  kd: 0.05\n", "  z: 0.5\n"))
    before = f.read_text().splitlines()
    code, obj, err = _tuned(run_cli, f, "--method", "margin", "--type", "P")
    assert code == 0, err
    assert obj["ki"] == obj["kd"] == 0.0 and obj["kp"] > 0
    after = f.read_text().splitlines()
    kp = float(f"{obj['kp']:.6g}")
    assert ([(a, b) for a, b in zip(before, after) if a != b]
            == [("  kp: 2.0", f"  kp: {kp!r}"), ("  z: 0.5", "  z: 0.0")])
    assert _gains(f) == (pytest.approx(obj["kp"], rel=1e-5), 0.0, 0.0)


def test_write_gains_shared_by_two_gains_equal_to_the_written_precision(tmp_path):
    """write_gains itself: kp: $k, ki: $k with values equal to the 6 significant digits written (1.2345671 and
    1.2345674 both write 1.23457) go to params.k once; 1.2345 and 1.2346 are refused, located, nothing written."""
    from reports.tune_write import write_gains
    from sim.errors import UserError
    f = _pid_step_copy(tmp_path, "shared.yaml", "kp: $kp, ki: $ki", "kp: $k, ki: $k", drop=("ki",))
    f.write_text(f.read_text().replace("  kp: 2.0\n", "  k: 2.0\n"))
    before = f.read_bytes()
    with pytest.raises(UserError) as e:
        write_gains(f, "pid", 1.2345, 1.2346, 0.05)
    assert "kp and ki of pid both come from params.k" in str(e.value) and "(kp = 1.2345, ki = 1.2346)" in \
        str(e.value) and f"{f}:9:3" in str(e.value.where)
    assert f.read_bytes() == before
    msg = write_gains(f, "pid", 1.2345671, 1.2345674, 0.05)
    assert "kp = 1.23457, ki = 1.23457" in msg
    text = f.read_text()
    assert "  k: 1.23457\n" in text and text.count("1.23457") == 1
    assert _gains(f) == (1.23457, 1.23457, 0.05)


def test_write_leaves_out_a_missing_gain_at_its_default_and_inserts_another(tmp_path, run_cli):
    """kd not in the block: a PI's kd = 0 is the PID block's default, so only params.kp, ki change; a PID's kd is
    added to the block's flow mapping, or as a line of a block mapping, every comment kept."""
    f = _pid_step_copy(tmp_path, "pi.yaml", " kd: $kd,", "", drop=("kd",))
    before = f.read_text()
    code, obj, err = _tuned(run_cli, f, "--type", "PI")
    assert code == 0, err
    assert obj["kd"] == 0.0
    changed = [(a, b) for a, b in zip(before.splitlines(), f.read_text().splitlines()) if a != b]
    assert [a.split(":")[0].strip() for a, _ in changed] == ["kp", "ki"]
    assert _gains(f) == (pytest.approx(obj["kp"], rel=1e-5), pytest.approx(obj["ki"], rel=1e-5), 0.0)

    g = _pid_step_copy(tmp_path, "pid.yaml", " kd: $kd,", "", drop=("kd",))
    before = g.read_text().splitlines()
    code, obj, err = _tuned(run_cli, g, "--type", "PID")
    assert code == 0, err
    assert obj["kd"] > 0.0
    after = g.read_text().splitlines()
    assert len(after) == len(before)
    pid_line = [b for a, b in zip(before, after) if a != b and a.startswith("  pid:")]
    kd = float(f"{obj['kd']:.6g}")
    assert pid_line == [f"  pid:   {{kd: {kd!r}, type: PID, kp: $kp, ki: $ki, N: 100.0, "
                        f"integrator: forward_euler, filter_method: forward_euler}}"]
    assert _gains(g) == tuple(pytest.approx(obj[k], rel=1e-5) for k in ("kp", "ki", "kd"))

    block = ("  pid:                 # the controller\n    type: PID         # parallel form\n    kp: $kp\n"
             "    ki: $ki\n    N: 100.0\n")
    h = _pid_step_copy(tmp_path, "block.yaml", PID_LINE + "\n", block, drop=("kd",))
    before = h.read_text()
    code, obj, err = _tuned(run_cli, h, "--type", "PID")
    assert code == 0, err
    after = h.read_text()
    assert "# the controller\n    kd: " in after and "    type: PID         # parallel form\n" in after
    assert len(after.splitlines()) == len(before.splitlines()) + 1
    assert _gains(h) == tuple(pytest.approx(obj[k], rel=1e-5) for k in ("kp", "ki", "kd"))


MERGED = "x-pid: &pid {type: PID, kp: 2.0, ki: 1.0, kd: 0.05, N: 100.0, filter_method: forward_euler}\nblocks:\n"


def test_write_refuses_a_gain_set_through_a_merge_key(tmp_path, run_cli):
    f = _pid_step_copy(tmp_path, "merge.yaml", "blocks:\n", MERGED, drop=("kp", "ki", "kd"))
    f.write_text(f.read_text().replace(PID_LINE, "  pid:   {<<: *pid, integrator: forward_euler}"))
    before = f.read_bytes()
    line = 1 + f.read_text().splitlines().index("  pid:   {<<: *pid, integrator: forward_euler}")
    code, out, err = run_cli("tune", str(f), "--pid", "pid", "--write", "--force")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"kp of pid is set through the merge key `<<: *pid` at {f}:{line}" in err
    assert "edit the anchor &pid" in err and "write kp in the block" in err
    assert f.read_bytes() == before
    # $name in the anchor: the number is the diagram's parameter, which is written as usual
    g = _pid_step_copy(tmp_path, "merge_params.yaml", "blocks:\n", MERGED.replace("kp: 2.0, ki: 1.0, kd: 0.05",
                                                                                  "kp: $kp, ki: $ki, kd: $kd"))
    g.write_text(g.read_text().replace(PID_LINE, "  pid:   {<<: *pid, integrator: forward_euler}"))
    code, obj, err = _tuned(run_cli, g)
    assert code == 0, err
    assert _gains(g) == tuple(pytest.approx(obj[k], rel=1e-5) for k in ("kp", "ki", "kd"))


def test_write_keeps_crlf_line_endings(tmp_path, run_cli):
    f = _pid_step_copy(tmp_path, "crlf.yaml", newline="\r\n")
    before = f.read_bytes()
    code, obj, err = _tuned(run_cli, f, "--type", "PID")
    assert code == 0, err
    after = f.read_bytes()
    assert after.count(b"\r\n") == after.count(b"\n") == before.count(b"\r\n")
    old_lines, new_lines = before.split(b"\r\n"), after.split(b"\r\n")
    changed = {a: b for a, b in zip(old_lines, new_lines) if a != b}
    assert set(changed) == {b"  kp: 2.0", b"  ki: 1.0", b"  kd: 0.05"} and len(old_lines) == len(new_lines)
    for old, new in changed.items():
        key = old.split(b":")[0].strip().decode()
        assert new.startswith(f"  {key}: ".encode())
        assert float(new.split(b":")[1]) == pytest.approx(obj[key], rel=1e-5)
    assert _gains(f) == tuple(pytest.approx(obj[k], rel=1e-5) for k in ("kp", "ki", "kd"))
