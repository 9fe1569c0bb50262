"""The diagram's picture in the reports: ``graspsim report grasp`` (a single run and an ensemble's page) and the
tuning report of ``graspsim tune --out`` embed the diagram's SVG under a "Diagram" heading (the file beside the page
too, in its manifest); the tuning report's picture draws exactly the tuned loop red (the PID and the blocks and
wires of the cycles from its output back to its measurement), checked against a loop found here from the wires
with a search of our own; without Graphviz's dot every report still builds and says so in one line.

Cheap runs only: pid_step.yaml for the tuning report, a 0.2 s interpreted stable grasp (and a 2-member ensemble
of it) for the grasp report."""

from __future__ import annotations

import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import sim
from reports.page import MANIFEST
from sim.graph import LOOP_COLOR, LOOP_FILL, DotNotFound, loop_refs, to_dot

ROOT = Path(__file__).resolve().parents[1]
PID_STEP = ROOT / "diagrams" / "pid_step.yaml"
GRASP = ROOT / "diagrams" / "stable_grasp.yaml"
SHORT = ["duration=0.2"]
needs_dot = pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot program is not installed")
NO_DOT_LINE = "The diagram's picture needs Graphviz's dot program, which is not installed"


def _grasp_run():
    folder = Path(tempfile.mkdtemp(prefix="graspsim-report-graph-")) / "run"
    sim.run(sim.load(GRASP, overrides=SHORT), seed=0, backend="interpreted").save(folder)
    return folder


@pytest.fixture
def grasp_run(expensive):
    return expensive("report_graph_short_grasp", _grasp_run)


@pytest.fixture
def no_dot(monkeypatch):
    def render(dot, out_path):
        raise DotNotFound(f"cannot draw {out_path}: Graphviz's dot program is not installed")
    monkeypatch.setattr("sim.graph.render", render)


# ---------------------------------------------------------------------- the loop, found here independently
def independent_loop(diagram, pid: str) -> tuple[set[str], set[tuple[str, str]]]:
    """(blocks, wires) on the simple cycles of wires through ``pid`` that enter it at ``pid.y``: every simple path
    of blocks from ``pid`` to the block driving ``pid.y``, by plain recursion over the flattened wires."""
    drivers = diagram.flatten().drivers                     # dst ref -> src ref
    block = lambda ref: ref.rpartition(".")[0]              # noqa: E731
    closing = drivers[f"{pid}.y"]
    edges: dict[str, set[str]] = {}
    for dst, src in drivers.items():
        if block(dst) != pid:
            edges.setdefault(block(src), set()).add(block(dst))
    paths = []

    def walk(path):
        if path[-1] == block(closing):
            paths.append(list(path))
            return
        for nxt in edges.get(path[-1], ()):
            if nxt not in path:
                walk(path + [nxt])
    walk([pid])
    steps = {(a, b) for p in paths for a, b in zip(p, p[1:])}
    wires = {(src, dst) for dst, src in drivers.items() if (block(src), block(dst)) in steps}
    return {b for p in paths for b in p}, wires | {(closing, f"{pid}.y")}


def red_in_dot(dot: str) -> tuple[set[str], set[tuple[str, str]]]:
    """(nodes filled red, edges drawn red as (src "node.port", dst "node.port")) of to_dot's DOT text."""
    nodes, edges = set(), set()
    for line in dot.splitlines():
        edge = re.match(r'\s*"?([\w.]+)"?:out_(\w+):e -> "?([\w.]+)"?:in_(\w+):w \[(.*)\]', line)
        if edge:
            if f'color="{LOOP_COLOR}"' in edge[5]:
                edges.add((f"{edge[1]}.{edge[2]}", f"{edge[3]}.{edge[4]}"))
            continue
        node = re.match(r'\s*"?([\w.]+)"? \[label=<(.*)', line)
        if node and f'BGCOLOR="{LOOP_FILL}"' in node[2]:
            nodes.add(node[1])
    return nodes, edges


def red_in_svg(svg: Path) -> set[str]:
    """The nodes of a Graphviz SVG with a shape filled in the highlight colour (the node's <title> is its id)."""
    ns = {"s": "http://www.w3.org/2000/svg"}
    out = set()
    for g in ET.parse(svg).getroot().iterfind(".//s:g[@class='node']", ns):
        if any(e.get("fill", "").lower() == LOOP_FILL for e in g.iter()):
            out.add(g.find("s:title", ns).text)
    return out


@pytest.mark.parametrize("diagram, pid, expected", [
    (PID_STEP, "pid", {"pid", "sat", "plant"}),
    # one HandPlant block for three fingers: pid2 and pid3 reach the hand too, but only through it (no simple
    # cycle through pid1 passes them), so pid1's loop is pid1 and the hand
    (ROOT / "diagrams" / "finger_bend.yaml", "pid1", {"pid1", "hand"}),
])
def test_the_highlight_is_exactly_the_loop_found_from_the_wires(diagram, pid, expected):
    d = sim.load(diagram)
    blocks, wires = independent_loop(d, pid)
    assert blocks == expected
    nodes, edges = red_in_dot(to_dot(d, depth=1, highlight=loop_refs(d, pid)))
    assert nodes == blocks
    assert edges == wires


# ---------------------------------------------------------------------- the tuning report
@needs_dot
def test_the_tuning_report_embeds_the_diagram_with_the_tuned_loop_red(run_cli, tmp_path):
    out = tmp_path / "tune"
    code, _, err = run_cli("tune", PID_STEP, "--pid", "pid", "--out", out)
    assert code == 0, err
    html, md = (out / "index.html").read_text(), (out / "report.md").read_text()
    assert "<h2>Diagram</h2>" in html and "## Diagram" in md
    assert html.count("<svg") == 1 and "<?xml" not in html          # inline, the page self-contained
    assert '<img src="diagram.svg"' in md and "diagram.svg" in (out / MANIFEST).read_text().split()
    blocks, _ = independent_loop(sim.load(PID_STEP), "pid")
    assert red_in_svg(out / "diagram.svg") == blocks
    assert html.index("<h2>Diagram</h2>") > html.index("Recommendation")


def test_without_dot_the_tuning_report_builds_and_says_so(run_cli, tmp_path, no_dot):
    out = tmp_path / "tune"
    code, _, err = run_cli("tune", PID_STEP, "--pid", "pid", "--out", out)
    assert code == 0, err
    md = (out / "report.md").read_text()
    assert md.count(NO_DOT_LINE) == 1 and "## Diagram" in md
    assert not (out / "diagram.svg").exists() and "<svg" not in (out / "index.html").read_text()
    assert (out / "bode.png").is_file()


# ---------------------------------------------------------------------- the grasp report
@needs_dot
def test_the_grasp_report_embeds_the_runs_diagram(run_cli, grasp_run, tmp_path):
    out = tmp_path / "grasp"
    code, _, err = run_cli("report", "grasp", grasp_run, "--out", out)
    assert code == 0, err
    html, md = (out / "index.html").read_text(), (out / "report.md").read_text()
    assert "<h2>Diagram</h2>" in html and html.count("<svg") == 1 and html.count("<img ") == 5
    svg = (out / "diagram.svg").read_text()
    # depth 0: the finger controllers are one box each, the top-level blocks drawn, nothing red
    titles = set(re.findall(r'<g id="node\d+" class="node">\s*<title>([^<]+)</title>', svg))
    assert {"hand", "phase", "finger1", "finger2", "finger3", "angle1", "angle3"} <= titles
    assert not any("." in t for t in titles) and LOOP_FILL not in svg
    assert "diagram.svg" in (out / MANIFEST).read_text().split() and '<img src="diagram.svg"' in md


def test_without_dot_the_grasp_report_builds_and_says_so(run_cli, grasp_run, tmp_path, request):
    out = tmp_path / "grasp"
    if shutil.which("dot"):            # a page drawn with dot first: rewritten without, its picture goes
        assert run_cli("report", "grasp", grasp_run, "--out", out)[0] == 0
        assert (out / "diagram.svg").is_file()
    request.getfixturevalue("no_dot")
    code, _, err = run_cli("report", "grasp", grasp_run, "--out", out)
    assert code == 0, err
    md = (out / "report.md").read_text()
    assert md.count(NO_DOT_LINE) == 1 and "## Diagram" in md and not (out / "diagram.svg").exists()
    assert (out / "forces.png").is_file()


@needs_dot
def test_the_ensemble_page_embeds_the_diagram_also_without_kept_signals(run_cli, tmp_path):
    ens = tmp_path / "ens"
    code, _, err = run_cli("run", GRASP, "--ensemble", "2", "--keep", "0", "--backend", "interpreted",
                           "--set", SHORT[0], "--out", ens)
    assert code == 0, err
    out = tmp_path / "report"
    code, _, err = run_cli("report", "grasp", ens, "--out", out)
    assert code == 0, err
    html = (out / "index.html").read_text()
    assert "Ensemble: 2 members" in html and "<h2>Diagram</h2>" in html and html.count("<svg") == 1
    assert html.index("<h2>Diagram</h2>") > html.index("Ensemble: 2 members")
    assert (out / "diagram.svg").is_file()


def test_an_svg_beside_the_page_is_an_img_of_the_file(tmp_path):
    from reports.page import ReportPage
    page = ReportPage("p")
    page.svg('<?xml version="1.0"?>\n<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"/>', "pic",
             caption="a picture", inline=False)
    page.write(tmp_path)
    html = (tmp_path / "index.html").read_text()
    assert '<img src="pic.svg" alt="a picture">' in html and "<svg" not in html
    assert (tmp_path / "pic.svg").read_text().startswith("<?xml")
    assert (tmp_path / MANIFEST).read_text().split() == ["index.html", "report.md", "pic.svg"]
