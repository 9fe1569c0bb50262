"""graspsim graph / sim.graph: the DOT source checked against the diagram's own wiring, collapsing, algebraic loops,
the files written (with and without Graphviz's dot program), bad input, and the SVG in headless Chromium."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("graphviz")

import sim
from sim import registry
from sim.diagram import Diagram
from sim.errors import DiagramError, UserError
from sim.graph import LOOP_COLOR, load_drawable, render, to_dot
from sim.loader import loads

ROOT = Path(__file__).resolve().parent.parent
PID_STEP = ROOT / "diagrams" / "pid_step.yaml"
STABLE_GRASP = ROOT / "diagrams" / "stable_grasp.yaml"

# Two levels of subsystems, a slow block, one loop through a UnitDelay (closed at the delay's input: the one
# feedback wire), an unconnected input with a default (pid.reset) and one subsystem input feeding two blocks.
NESTED = """
name: nested
dt: 0.01
duration: 0.1
subsystems:
  inner:
    blocks:
      sum: {type: Sum, signs: "++"}
      delay: {type: UnitDelay}
      slow: {type: ZeroOrderHold, period: 5, offset: 2}
    wires:
      - sum.y -> delay.u
      - delay.y -> sum.u2
      - delay.y -> slow.u
    inputs: {u: sum.u1}
    outputs: {y: slow.y, s: sum.y}
  outer:
    blocks:
      g: {type: Gain, k: 2.0}
      h: {type: Gain, k: 3.0}
      acc: {type: inner}
    wires:
      - g.y -> acc.u
      - acc.s -> h.u
    inputs: {u: g.u}
    outputs: {y: h.y, z: acc.y}
blocks:
  ref: {type: Constant, value: 1.0}
  a: {type: outer}
  b: {type: outer}
  pid: {type: PID, kp: 1.0}
wires:
  - ref.y -> a.u
  - ref.y -> b.u
  - a.y -> pid.r
  - b.z -> pid.y
"""


# ---------------------------------------------------------------------- reading the DOT back
NODE = re.compile(r'^\s*"?([\w.]+)"? \[label=<(.*)> tooltip=', re.M)
EDGE = re.compile(r'^\s*"?([\w.]+)"?:out_(\w+):e -> "?([\w.]+)"?:in_(\w+):w \[(.*)\]$', re.M)
CLUSTER = re.compile(r'^\s*subgraph "?cluster_([\w.]+)"? \{', re.M)


def parse(dot):
    nodes = {m.group(1): m.group(2) for m in NODE.finditer(dot)}
    edges = {(f"{m.group(1)}.{m.group(2)}", f"{m.group(3)}.{m.group(4)}"): m.group(5) for m in EDGE.finditer(dot)}
    return nodes, edges, set(CLUSTER.findall(dot))


def subsystem_paths(d, prefix="", levels=None, level=1):
    out = set()
    for name, block in d.blocks.items():
        if isinstance(block, Diagram):
            if levels is None or level <= levels:
                out.add(prefix + name)
            out |= subsystem_paths(block, prefix + name + ".", levels, level + 1)
    return out


def reaches(flat, start, goal):
    """Is block ``goal`` reachable from block ``start`` along wires (a small BFS of the test's own)?"""
    succ = {}
    for dst, src in flat.drivers.items():
        succ.setdefault(src.rpartition(".")[0], set()).add(dst.rpartition(".")[0])
    seen, todo = set(), [start]
    while todo:
        b = todo.pop()
        if b == goal:
            return True
        if b not in seen:
            seen.add(b)
            todo += succ.get(b, ())
    return False


def red(label_or_attrs):
    return LOOP_COLOR in label_or_attrs


# ---------------------------------------------------------------------- the DOT source
def test_every_block_cluster_and_wire_with_its_ports():
    d = loads(NESTED)
    flat = d.flatten()
    nodes, edges, clusters = parse(to_dot(d))
    assert set(nodes) == set(flat.blocks)
    assert clusters == subsystem_paths(d) == {"a", "b", "a.acc", "b.acc"}
    # one edge per wire of the flat diagram, from its source port to its destination port
    assert set(edges) == {(src, dst) for dst, src in flat.drivers.items()}
    for path, label in nodes.items():
        block = flat.blocks[path]
        assert type(block).type_name() in label
        assert ("every " in label) == (block.period != 1), path
        for port in block.inputs:                       # every input, wired or left at its default
            assert f'PORT="in_{port}"' in label
    assert "every 5 steps (0.05 s), from step 2" in nodes["a.acc.slow"]


def test_feedback_wires_are_those_closing_a_loop_at_an_input_without_feedthrough():
    d = loads(NESTED)
    flat = d.flatten()
    _, edges, _ = parse(to_dot(d))
    expected = set()
    for dst, src in flat.drivers.items():
        block, _, port = dst.rpartition(".")
        b = flat.blocks[block]
        read_now = any(port in b.output_feedthrough(o) for o in b.outputs)
        if not read_now and reaches(flat, block, src.rpartition(".")[0]):
            expected.add((src, dst))
    assert expected == {("a.acc.sum.y", "a.acc.delay.u"), ("b.acc.sum.y", "b.acc.delay.u")}
    dashed = {w for w, attrs in edges.items() if "style=dashed" in attrs}
    assert dashed == expected
    assert all("color=" in edges[w] for w in dashed) and not any("color=" in edges[w] for w in set(edges) - dashed)


def test_pid_loop_closes_at_the_plant_input():
    d = sim.load(PID_STEP)
    _, edges, _ = parse(to_dot(d))
    assert set(edges) == {(src, dst) for dst, src in d.flatten().drivers.items()}
    # the LTI plant has no direct feedthrough: its input is where the loop is closed
    assert {w for w, a in edges.items() if "style=dashed" in a} == {("sat.y", "plant.u")}


def test_depth_0_collapses_every_subsystem_into_a_box_with_its_exported_ports():
    d = loads(NESTED)
    nodes, edges, clusters = parse(to_dot(d, depth=0))
    assert clusters == set()
    assert set(nodes) == set(d.blocks) == {"ref", "a", "b", "pid"}
    assert set(edges) == {(w.src, w.dst) for w in d.wires}        # exactly the top level's own wires
    assert 'PORT="in_u"' in nodes["a"] and 'PORT="out_y"' in nodes["a"]
    assert "(subsystem, 5 blocks)" in nodes["a"]
    assert not any("style=dashed" in a for a in edges.values())   # the delay loop is inside the boxes


def test_depth_1_draws_the_top_subsystems_and_collapses_the_ones_inside():
    d = loads(NESTED)
    flat = d.flatten()
    nodes, edges, clusters = parse(to_dot(d, depth=1))
    assert clusters == subsystem_paths(d, levels=1) == {"a", "b"}
    assert set(nodes) == {"ref", "pid", "a.g", "a.h", "a.acc", "b.g", "b.h", "b.acc"}
    assert ("a.g.y", "a.acc.u") in edges and ("a.acc.s", "a.h.u") in edges and ("b.acc.y", "pid.y") in edges
    assert len(edges) == len(flat.drivers) - 2 * 3                  # each acc's three inner wires are hidden
    assert set(parse(to_dot(d, depth=2))[0]) == set(flat.blocks)   # deep enough: the full drawing


def test_bad_depth_and_highlight_are_user_errors():
    d = loads(NESTED)
    for depth in (-1, 1.5, "1", True):
        with pytest.raises(UserError, match="depth"):
            to_dot(d, depth=depth)
    with pytest.raises(UserError, match="nosuch"):
        to_dot(d, highlight=["nosuch.y"])
    nodes, edges, _ = parse(to_dot(d, highlight=["ref.y", "a.g.u"]))     # a path of the caller's own
    assert {n for n, label in nodes.items() if red(label)} == {"ref", "a.g"}
    assert {w for w, a in edges.items() if red(a)} == {("ref.y", "a.g.u")}


def algebraic_loop_diagram():
    """ref -> sum -> gain -> back into sum (an algebraic loop), and a loop through a UnitDelay beside it."""
    d = Diagram("alg", dt=0.1, duration=1.0)
    Sum, Gain, UnitDelay, Constant = (registry.lookup(n) for n in ("Sum", "Gain", "UnitDelay", "Constant"))
    d.add("ref", Constant(value=1.0))
    d.add("sum", Sum(signs="+-"))
    d.add("gain", Gain(k=0.5))
    d.add("delay", UnitDelay())
    d.add("acc", Sum(signs="++"))
    for src, dst in [("ref.y", "sum.u1"), ("sum.y", "gain.u"), ("gain.y", "sum.u2"), ("gain.y", "acc.u1"),
                     ("acc.y", "delay.u"), ("delay.y", "acc.u2")]:
        d.connect(src, dst)
    return d


def test_algebraic_loop_highlights_exactly_the_cycle():
    d = algebraic_loop_diagram()
    with pytest.raises(DiagramError, match="algebraic loop"):
        d.flatten()
    nodes, edges, _ = parse(to_dot(d))
    assert set(nodes) == set(d.blocks)
    assert {n for n, label in nodes.items() if red(label)} == {"sum", "gain"}
    assert {w for w, a in edges.items() if red(a)} == {("sum.y", "gain.u"), ("gain.y", "sum.u2")}
    # the loop through the delay is still a feedback wire; the algebraic loop's wires are not
    assert {w for w, a in edges.items() if "style=dashed" in a} == {("acc.y", "delay.u")}
    nodes, edges, _ = parse(to_dot(d, highlight=()))
    assert not any(red(v) for v in [*nodes.values(), *edges.values()])


LOOP_FILE = """
name: loopy
dt: 0.1
duration: 1.0
blocks:
  ref: {type: Constant, value: 1.0}
  sum: {type: Sum, signs: "+-"}
  gain: {type: Gain, k: 0.5}
wires:
  - ref.y -> sum.u1
  - sum.y -> gain.u
  - gain.y -> sum.u2
"""


def test_graph_of_a_file_with_an_algebraic_loop_warns_as_validate_and_draws(tmp_path, run_cli):
    f = tmp_path / "loopy.yaml"
    f.write_text(LOOP_FILE)
    code, _, err = run_cli("validate", f)
    assert code == 2 and err.startswith("graspsim: error: ")
    message = err.removeprefix("graspsim: error: ")
    out = tmp_path / "loopy.dot"
    code, text, err = run_cli("graph", f, "--out", out)
    assert code == 0
    assert err == "graspsim: warning: " + message                 # the same one line, as a warning
    nodes, edges, _ = parse(out.read_text())
    assert {n for n, label in nodes.items() if red(label)} == {"sum", "gain"}
    assert text == f"wrote {out}\n"
    # loading for the drawing switched the loop check off only for itself
    with pytest.raises(DiagramError, match="algebraic loop"):
        sim.load(f)
    assert load_drawable(PID_STEP)[1] is None
    f.write_text(LOOP_FILE.replace("ref.y -> sum.u1", "ref.y -> sum.u9"))      # a second mistake wins
    with pytest.raises(UserError, match="no input 'u9'"):
        load_drawable(f)


# ---------------------------------------------------------------------- the command
def test_cli_writes_dot_to_a_file_and_to_stdout(tmp_path, run_cli):
    out = tmp_path / "pid.dot"
    code, text, err = run_cli("graph", PID_STEP, "--out", out, "--set", "blocks.pid.kp=3")
    assert code == 0 and err == "" and text == f"wrote {out}\n"
    assert out.read_text() == to_dot(sim.load(PID_STEP))
    code, text, err = run_cli("graph", PID_STEP, "--out", "-")
    assert code == 0 and err == "" and text == out.read_text()


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed (apt-get install graphviz)")
def test_cli_draws_svg_and_png_default_name_in_the_current_folder(tmp_path, run_cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, text, err = run_cli("graph", PID_STEP)
    assert code == 0 and err == "" and text == "wrote pid_step.svg\n"
    svg = (tmp_path / "pid_step.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for block in ("ref", "pid", "sat", "plant"):
        assert f"<title>{block}</title>" in svg
    code, _, err = run_cli("graph", PID_STEP, "--out", "sub/p.png")
    assert code == 0 and (tmp_path / "sub" / "p.png").read_bytes().startswith(b"\x89PNG")


def test_without_the_dot_program_the_dot_source_is_written_with_a_hint(tmp_path, run_cli, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))          # no dot on PATH
    code, text, err = run_cli("graph", PID_STEP, "--out", tmp_path / "pic.svg")
    assert code == 0
    assert not (tmp_path / "pic.svg").exists()
    assert (tmp_path / "pic.dot").read_text() == to_dot(sim.load(PID_STEP))
    assert text == f"wrote {tmp_path / 'pic.dot'}\n"
    assert err.count("\n") == 1 and err.startswith("graspsim: warning: ") and "apt-get install graphviz" in err
    with pytest.raises(UserError, match="apt-get install graphviz"):
        render("digraph {}", tmp_path / "x.png")


def test_stable_grasp_draws(tmp_path, run_cli):
    d = sim.load(STABLE_GRASP)
    flat = d.flatten()
    nodes, edges, clusters = parse(to_dot(d))
    assert set(nodes) == set(flat.blocks) and clusters == subsystem_paths(d)
    assert set(edges) == {(src, dst) for dst, src in flat.drivers.items()}
    assert not any(red(a) for a in edges.values())
    target = tmp_path / ("grasp.svg" if shutil.which("dot") else "grasp.dot")
    code, text, err = run_cli("graph", STABLE_GRASP, "--depth", "0", "--out", target)
    assert code == 0 and err == "" and target.stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["nope.yaml"], "nope.yaml: no such file"),
    ([PID_STEP, "--depth", "x"], "--depth: expected a whole number of levels >= 0, got 'x'"),
    ([PID_STEP, "--depth", "-1"], "--depth: expected a whole number of levels >= 0, got '-1'"),
    ([PID_STEP, "--out", "pid.pdf"], "pid.pdf: unknown picture type '.pdf': expected one of .svg, .png, .dot"),
    ([PID_STEP, "--out", "pid"], "pid: unknown picture type '(none)'"),
    ([PID_STEP, "--set", "blocks.pid.nosuch=1"], "blocks.pid.nosuch: unknown parameter of PID"),
])
def test_bad_input_is_one_located_line_and_exit_2(argv, message, tmp_path, run_cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, text, err = run_cli("graph", *argv)
    assert code == 2 and text == ""
    assert err.count("\n") == 1 and err.startswith("graspsim: error: ") and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_svg_renders_in_headless_chromium(tmp_path):
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it)")
    if shutil.which("dot") is None:
        pytest.skip("Graphviz's dot is not installed (apt-get install graphviz)")
    svg = render(to_dot(loads(NESTED)), tmp_path / "nested.svg")
    # a page that shows the SVG as an image and lists its natural size once it has loaded
    page = tmp_path / "probe.html"
    page.write_text(f'<html><body><img src="{svg.name}"><script>window.addEventListener("load",function(){{'
                    f'var i=document.images[0];var p=document.createElement("pre");p.id="probe";'
                    f'p.textContent=i.naturalWidth+"x"+i.naturalHeight;document.body.appendChild(p);}});'
                    f'</script></body></html>')
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout
    found = re.search(r'<pre id="probe">(\d+)x(\d+)</pre>', dom)
    assert found, dom[-2000:]
    assert int(found.group(1)) > 300 and int(found.group(2)) > 100
    shot = tmp_path / "nested.png"
    subprocess.run(flags + ["--window-size=1200,800", f"--screenshot={shot}", svg.as_uri()],
                   capture_output=True, timeout=120)
    assert shot.stat().st_size > 5000
    print(f"\nscreenshot: {shot}")
