"""Block diagrams drawn with Graphviz (``graspsim graph``; docs/guide/graph.md).

    import sim
    from sim.graph import render, to_dot
    dot = to_dot(sim.load("diagrams/stable_grasp.yaml"), depth=1)
    render(dot, "stable_grasp.svg")          # .svg, .png (needs Graphviz's dot program) or .dot (text only)

The picture, left to right: every block a box with its inputs on the left, its name, type and (when it runs slower
than the base step) its rate in the middle, its outputs on the right; a wire an arrow from output port to input port.
A subsystem is a framed cluster, or past ``depth`` one box with its exported ports. Feedback wires, those that run
against the engine's schedule on a loop (so the loop closes through an input without same-tick feedthrough: a
delay, a plant), are dashed blue; an algebraic loop's blocks and wires are red.

Everything is read from the diagram's own structures: the flattening of :mod:`sim.diagram` (leaf blocks, wires,
effective rates, exported ports), its schedule (``FlatDiagram.schedule``) and its loop search
(``FlatDiagram.find_algebraic_loop``). Nothing here is used by a run.
"""

from __future__ import annotations

import copy
import html
import threading
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from .diagram import Diagram, FlatDiagram
from .errors import DiagramError, UserError

#: the suffixes ``render`` writes, and Graphviz's output format for each (``None``: the DOT text itself)
FORMATS = {".svg": "svg", ".png": "png", ".dot": None}
FEEDBACK_COLOR = "#1f5fbf"
LOOP_COLOR = "#d62728"
LOOP_FILL = "#fde3e3"
INSTALL_HINT = ("install Graphviz: apt-get install graphviz (Debian, Ubuntu), brew install graphviz (macOS), "
                "or see graphviz.org/download")


class DotNotFound(UserError):
    """Graphviz's ``dot`` program is not installed, so an SVG or PNG cannot be drawn (the DOT text still can)."""


def to_dot(diagram: Diagram, depth: int | None = None, highlight=None) -> str:
    """The diagram as Graphviz DOT source (plain text; :func:`render` draws it).

    Arguments:
        diagram: a :class:`sim.diagram.Diagram`, built in Python or by ``sim.load``. It is flattened for drawing
            only (the diagram is not changed); an algebraic loop does not stop the drawing.
        depth: how many levels of subsystems are drawn as clusters of their blocks: ``None`` (the default) all of
            them, ``0`` none (every top-level subsystem one box with its exported ports), ``1`` the top-level
            subsystems as clusters with the subsystems inside them as boxes, and so on. An integer >= 0 or None.
        highlight: what to draw red. ``None`` (the default): the diagram's algebraic loop, if it has one (the cycle
            ``graspsim validate`` reports). Otherwise an iterable of leaf ``"block.port"`` refs and/or leaf block
            paths, e.g. the list ``FlatDiagram.find_algebraic_loop()`` returns: the blocks named are red, and so is
            every wire from one ref to the next (``"a.y", "b.u"`` where ``a.y`` drives ``b.u``). ``()``: nothing.
            A block inside a collapsed subsystem makes that subsystem's box red.

    Returns the DOT source of a ``digraph``: one ``subgraph cluster_<path>`` per drawn subsystem, one node per
    drawn block (id: its dotted path) with HTML-table ports ``in_<name>`` and ``out_<name>``, one edge per wire
    (``"src":out_y -> "dst":in_u``; wires that meet the same ports of a collapsed subsystem are one edge). Feedback
    edges have ``style=dashed``, highlighted ones ``color`` red. Raises :class:`UserError` for a bad ``depth`` or
    ``highlight``, and when the ``graphviz`` Python package is missing.
    """
    if depth is not None and (isinstance(depth, bool) or not isinstance(depth, int) or depth < 0):
        raise UserError(f"depth must be a whole number >= 0 or None, got {depth!r}")
    graphviz = _graphviz()
    flat = _flatten_for_drawing(diagram)
    view = _View(diagram, flat, depth)
    cycle = flat.find_algebraic_loop() if highlight is None else \
        [highlight] if isinstance(highlight, str) else list(highlight)
    red_blocks, red_wires = _highlighted(flat, cycle or ())
    feedback = feedback_wires(flat)

    edges: dict[tuple, dict] = {}
    for dst, src in flat.drivers.items():
        ends = view.edge_ends(src, dst)
        if ends is None:                     # a wire inside a collapsed subsystem
            continue
        e = edges.setdefault(ends, {"feedback": False, "red": False, "wires": []})
        e["feedback"] |= (src, dst) in feedback
        e["red"] |= (src, dst) in red_wires
        e["wires"].append(f"{src} -> {dst}")

    g = graphviz.Digraph(name=diagram.title or "diagram")
    g.attr(rankdir="LR", newrank="true", fontname="Helvetica", fontsize="12", labelloc="t", labeljust="l")
    g.attr("node", shape="plain", fontname="Helvetica", fontsize="11")
    g.attr("edge", fontname="Helvetica", fontsize="9", arrowsize="0.7")
    view.draw(g, {view.node_of(b) for b in red_blocks}, {(sn, sp) for sn, sp, _, _ in edges})
    for (sn, sp, dn, dp), e in edges.items():
        attrs = {"tooltip": "; ".join(e["wires"])}
        if e["feedback"]:
            attrs.update(style="dashed", color=FEEDBACK_COLOR)
        if e["red"]:
            attrs.update(color=LOOP_COLOR, penwidth="2.2")
        g.edge(f"{sn}:out_{sp}:e", f"{dn}:in_{dp}:w", **attrs)
    legend = [f"{html.escape(diagram.title)}  (dt = {diagram.dt:g} s)"]
    if any(e["feedback"] for e in edges.values()):
        legend.append(f'<FONT COLOR="{FEEDBACK_COLOR}">dashed: feedback wire (closes a loop through an input '
                      f'without same-tick feedthrough)</FONT>')
    if red_blocks:
        legend.append(f'<FONT COLOR="{LOOP_COLOR}">red: '
                      f'{"algebraic loop" if highlight is None else "highlighted"}</FONT>')
    g.attr(label="<" + "".join(line + '<BR ALIGN="LEFT"/>' for line in legend) + ">")   # last: no cluster inherits it
    return g.source


def render(dot: str, out_path) -> Path:
    """Write DOT source ``dot`` to ``out_path``, drawn by Graphviz for ``.svg``/``.png``, as text for ``.dot``.

    Returns the path written. Raises :class:`UserError` for another suffix and :class:`DotNotFound` when a
    picture is asked for and Graphviz's ``dot`` program is not installed (nothing is written then).
    """
    from .fileio import atomic_write_bytes, atomic_write_text
    out_path = Path(out_path)
    fmt = output_format(out_path)
    if fmt is None:
        return atomic_write_text(out_path, dot)
    graphviz = _graphviz()
    try:
        data = graphviz.Source(dot).pipe(format=fmt, engine="dot")
    except graphviz.ExecutableNotFound:
        raise DotNotFound(f"cannot draw {out_path}: Graphviz's dot program is not installed ({INSTALL_HINT})") \
            from None
    return atomic_write_bytes(out_path, data)


def output_format(out_path) -> str | None:
    """Graphviz's format for ``out_path``'s suffix (``None`` for ``.dot``); a UserError for any other suffix."""
    suffix = Path(out_path).suffix.lower()
    if suffix not in FORMATS:
        raise UserError(f"unknown picture type {suffix or '(none)'!r}: expected one of "
                        f"{', '.join(FORMATS)}", str(out_path))
    return FORMATS[suffix]


def load_drawable(path, overrides=None) -> tuple[Diagram, str | None]:
    """``sim.load(path, overrides)``, except that an algebraic loop does not stop it: (the diagram, None), or
    (the diagram, the loader's one-line loop error, as ``graspsim validate`` prints it) for a diagram with a loop.

    Every other mistake in the file raises as from ``sim.load``. The loader has no switch for its loop check, so
    a file that fails to load is loaded once more with ``FlatDiagram.find_algebraic_loop`` answering "no loop" on
    this thread only; if that load succeeds, the loop was the only problem.
    """
    from .loader import load
    try:
        return load(path, overrides=overrides), None
    except DiagramError as first:
        with _loop_check_off():
            try:
                diagram = load(path, overrides=overrides)
            except UserError:
                raise first from None
        return diagram, str(first)


def feedback_wires(flat: FlatDiagram) -> set[tuple[str, str]]:
    """The wires ``(src "block.port", dst "block.port")`` of ``flat`` that close a loop against the schedule.

    A wire is feedback when its two blocks are on a common cycle of wires and its source comes at or after its
    destination in ``flat.schedule()`` (so the destination does not read that input at the same tick). A diagram
    with an algebraic loop has no schedule: its loops' wires are left out, loop by loop, until one exists (those
    wires are then not feedback: they are the loop). Empty when no schedule can be had at all.
    """
    position, dropped = _schedule_positions(flat)
    if position is None:
        return set()
    component = _cycles(flat)
    out = set()
    for dst, src in flat.drivers.items():
        a, b = src.rpartition(".")[0], dst.rpartition(".")[0]
        if component[a] == component[b] and position[a] >= position[b] and (src, dst) not in dropped:
            out.add((src, dst))
    return out


def loop_refs(diagram: Diagram, block: str, port: str = "y") -> list[str]:
    """The loop closed around ``block`` at its input ``port`` (:func:`loop_of`) as a ``highlight`` list for
    :func:`to_dot`: ``block`` and the loop's other blocks, then each wire of the loop as its two refs in a row."""
    blocks, wires = loop_of(diagram, block, port)
    return blocks + [ref for wire in wires for ref in wire]


def loop_of(diagram: Diagram, block: str, port: str = "y") -> tuple[list[str], list[tuple[str, str]]]:
    """(blocks, wires) of the loop closed around leaf ``block`` at its input ``port``, read from the flattened
    diagram's wires.

    The loop: the blocks on a directed cycle of wires through ``block`` that enters it at ``port`` (a simple
    path of wires from ``block``'s outputs to the block driving ``block.port``: no block twice), and the wires
    along those cycles. For a PID, ``port="y"``: the plant path from its output back to its measurement (what
    ``graspsim tune`` tunes). A loop of many cycles is searched for at most ``_LOOP_BUDGET`` steps; past that,
    every block on a path of wires from ``block`` to that driver (which may revisit a block) counts. ``blocks``:
    ``block`` first, then the others sorted; ``wires``: ``(src "block.port", dst "block.port")`` sorted, the wire
    into ``block.port`` last. ``([block], [])`` when no wire closes a loop there. Raises :class:`UserError` when
    ``block`` is not a leaf block or has no input ``port``.
    """
    flat = _flatten_for_drawing(diagram)
    if block not in flat.blocks:
        raise UserError(f"{block!r} is not a block of the diagram (give the dotted path of a leaf block)")
    if port not in flat.blocks[block].inputs:
        raise UserError(f"{block!r} has no input {port!r}")
    target = f"{block}.{port}"
    closing = flat.drivers.get(target)
    if closing is None:
        return [block], []
    end = closing.rpartition(".")[0]
    if end == block:                                             # the block's own output, wired back
        return [block], [(closing, target)]
    wires: dict[tuple[str, str], list[tuple[str, str]]] = {}     # (block, block) -> its wires
    for dst, src in flat.drivers.items():
        if dst.rpartition(".")[0] != block:                      # the loop enters block at port only
            wires.setdefault((src.rpartition(".")[0], dst.rpartition(".")[0]), []).append((src, dst))
    succ: dict[str, list[str]] = {}
    for a, b in sorted(wires):
        succ.setdefault(a, []).append(b)
    pairs = _simple_path_steps(succ, block, end)
    if pairs is None:
        return [block], []
    inner = {b for pair in pairs for b in pair} - {block}
    return [block] + sorted(inner), sorted(w for pair in pairs for w in wires[pair]) + [(closing, target)]


#: most search steps :func:`loop_refs` spends on a loop's simple paths
_LOOP_BUDGET = 200_000


def _simple_path_steps(succ: dict[str, list[str]], start: str, end: str) -> set[tuple[str, str]] | None:
    """The (block, block) steps of every simple path ``start`` -> ``end`` in ``succ`` (None: there is none).

    A depth-first search that only enters blocks from which ``end`` can still be reached; past ``_LOOP_BUDGET``
    steps it gives the steps between the blocks on any path from ``start`` to ``end``."""
    pred: dict[str, set[str]] = {}
    for a, bs in succ.items():
        for b in bs:
            pred.setdefault(b, set()).add(a)
    back = {end}
    todo = [end]
    while todo:
        for a in pred.get(todo.pop(), ()):
            if a not in back and a != start:
                back.add(a)
                todo.append(a)
    steps: set[tuple[str, str]] = set()
    path, on_path, budget = [start], {start}, _LOOP_BUDGET
    stack = [iter(succ.get(start, ()))]
    while stack:
        budget -= 1
        if budget < 0:                                  # too many paths: every block between start and end
            ahead = {start}
            todo = [start]
            while todo:
                for b in succ.get(todo.pop(), ()):
                    if b not in ahead and b in back:
                        ahead.add(b)
                        todo.append(b)
            return {(a, b) for a in ahead for b in succ.get(a, ()) if b in ahead and b != start} or None
        b = next(stack[-1], None)
        if b is None:
            stack.pop()
            on_path.discard(path.pop())
        elif b == end:
            steps |= set(zip(path, path[1:] + [end]))
        elif b in back and b not in on_path:
            path.append(b)
            on_path.add(b)
            stack.append(iter(succ.get(b, ())))
    return steps or None


# ---------------------------------------------------------------------- the tree as drawn
class _View:
    """Which subsystems are clusters and which are boxes, and where every leaf port is drawn."""

    def __init__(self, diagram: Diagram, flat: FlatDiagram, depth: int | None):
        self.diagram, self.flat, self.depth = diagram, flat, depth
        self.collapsed: dict[str, Diagram] = {}          # subsystem path -> the subsystem, drawn as one box
        self.rates: dict[str, tuple[int, int]] = {}      # subsystem path -> its effective (period, offset)
        self._walk(diagram, "", 1, 0, 1)
        self.leaves = Counter(self.node_of(b) for b in flat.blocks)   # node -> leaf blocks it stands for
        self.up: dict[str, str] = {}                     # inner input ref -> the exported input feeding it
        for outer, targets in flat.exports.items():
            for t in targets:
                self.up[t] = outer
        self.exported_output: dict[tuple[str, str], str] = {}   # (subsystem, leaf output) -> its exported name
        for ref, leaf in flat.aliases.items():
            sub, _, name = ref.rpartition(".")
            self.exported_output.setdefault((sub, leaf), name)

    def _walk(self, d: Diagram, prefix: str, period: int, offset: int, level: int) -> None:
        for name, block in d.blocks.items():
            if isinstance(block, Diagram):
                path = prefix + name
                # the composition rule of Diagram.flatten, for subsystems (leaves carry their own)
                p, o = period * block.period, offset + period * block.offset
                self.rates[path] = (p, o)
                if self.depth is not None and level > self.depth:
                    self.collapsed[path] = block
                else:
                    self._walk(block, path + ".", p, o, level + 1)

    def node_of(self, leaf: str) -> str:
        """The drawn node of a leaf block: itself, or the collapsed subsystem that holds it."""
        parts = leaf.split(".")
        for i in range(1, len(parts)):
            prefix = ".".join(parts[:i])
            if prefix in self.collapsed:
                return prefix
        return leaf

    def edge_ends(self, src: str, dst: str) -> tuple[str, str, str, str] | None:
        """(source node, output port, destination node, input port) of a leaf wire; None inside one box."""
        s_leaf, _, s_port = src.rpartition(".")
        d_leaf, _, d_port = dst.rpartition(".")
        sn, dn = self.node_of(s_leaf), self.node_of(d_leaf)
        if dn != d_leaf:                      # climb the exported inputs up to the collapsed subsystem
            ref = dst
            while ref is not None and ref.rpartition(".")[0] != dn:
                ref = self.up.get(ref)
            if ref is None:                   # driven from inside the box
                return None
            d_port = ref.rpartition(".")[2]
        if sn != s_leaf:
            s_port = self.exported_output.get((sn, src))
            if s_port is None:                # cannot happen in a checked diagram: the signal leaves the box
                return None
        return sn, s_port, dn, d_port

    def draw(self, g, red_nodes: set[str], wired: set[tuple[str, str]]) -> None:
        """Clusters and boxes into ``g``; ``wired``: the (node, output) pairs that drive an edge."""
        self.red_nodes, self.wired = red_nodes, wired
        self._draw_level(g, self.diagram, "")

    def _draw_level(self, g, d: Diagram, prefix: str) -> None:
        for name, block in d.blocks.items():
            path = prefix + name
            if isinstance(block, Diagram) and path not in self.collapsed:
                with g.subgraph(name=f"cluster_{path}") as c:
                    rate = self._rate(*self.rates[path]).replace("<BR/>", '<BR ALIGN="LEFT"/>')
                    label = f"<<B>{html.escape(name)}</B>: {html.escape(block.title)}{rate}>"
                    c.attr(label=label, style="rounded", color="#888888", fontsize="11", labeljust="l",
                           tooltip=f"subsystem {path}")
                    self._draw_level(c, block, path + ".")
            elif isinstance(block, Diagram):
                n = self.leaves[path]
                kind = f"{html.escape(block.title)}<BR/>(subsystem, {n} block{'s' if n != 1 else ''})"
                g.node(path, label=self._box(path, kind, self._rate(*self.rates[path]), block.inputs,
                                             block.outputs), tooltip=f"subsystem {path}")
            else:
                leaf = self.flat.blocks[path]
                g.node(path, label=self._box(path, html.escape(type(leaf).type_name()),
                                             self._rate(leaf.period, leaf.offset), leaf.inputs, leaf.outputs),
                       tooltip=self.flat.where.get(path) or path)

    def _rate(self, period: int, offset: int) -> str:
        if period == 1:
            return ""
        text = f"every {period} steps ({period * self.diagram.dt:g} s)" + (f", from step {offset}" if offset else "")
        return f'<BR/><FONT POINT-SIZE="9">{text}</FONT>'

    def _box(self, path: str, kind: str, rate: str, inputs, outputs) -> str:
        """A block's HTML table: every input, its name, kind and rate, the outputs that drive a wire (the rest
        counted: a plant logs many signals that nothing reads)."""
        red = path in self.red_nodes
        colour = LOOP_COLOR if red else "#444444"
        fill = f' BGCOLOR="{LOOP_FILL}"' if red else ""
        shown = [o for o in outputs if (path, o) in self.wired]
        hidden = len(outputs) - len(shown)

        def ports(cells, side):
            if not cells:
                return ""
            rows = "".join(f'<TR><TD{port} ALIGN="{"LEFT" if side == "in" else "RIGHT"}">'
                           f'<FONT POINT-SIZE="9">{text}</FONT></TD></TR>' for port, text in cells)
            return (f'<TD BORDER="0" CELLPADDING="0"><TABLE BORDER="0" CELLBORDER="1" CELLSPACING="0" '
                    f'CELLPADDING="2" COLOR="{colour}">{rows}</TABLE></TD>')
        ins = [(f' PORT="in_{p}"', html.escape(p)) for p in inputs]
        outs = [(f' PORT="out_{p}"', html.escape(p)) for p in shown]
        if hidden:
            outs.append(("", f"<I>+{hidden} unwired</I>"))
        middle = (f'<TD CELLPADDING="5" BORDER="1"{fill}><B>{html.escape(path.rpartition(".")[2])}</B><BR/>'
                  f'<FONT POINT-SIZE="9">{kind}</FONT>{rate}</TD>')
        return (f'<<TABLE BORDER="0" CELLBORDER="0" CELLSPACING="0" CELLPADDING="0" COLOR="{colour}"><TR>'
                f'{ports(ins, "in")}{middle}{ports(outs, "out")}</TR></TABLE>>')


# ---------------------------------------------------------------------- helpers
def _graphviz():
    try:
        import graphviz
    except ImportError:
        raise UserError("drawing a diagram needs the graphviz Python package: pip install graphviz") from None
    return graphviz


def _flatten_for_drawing(diagram: Diagram) -> FlatDiagram:
    """Diagram.flatten's leaves, wires and exports, without its checks (a diagram with an algebraic loop is drawn
    too; bad ports and shapes still raise)."""
    if not isinstance(diagram, Diagram):
        raise UserError(f"expected a sim.diagram.Diagram, got {type(diagram).__name__}")
    flat = FlatDiagram(diagram.title)
    diagram._flatten_into(flat, prefix="", period=1, offset=0)
    return flat


def _highlighted(flat: FlatDiagram, refs) -> tuple[set[str], set[tuple[str, str]]]:
    """(leaf blocks, leaf wires) named by ``refs``: blocks and ``block.port`` refs, wires between consecutive refs."""
    refs = [str(r) for r in refs]
    blocks = set()
    for r in refs:
        b = r if r in flat.blocks else r.rpartition(".")[0]
        if b not in flat.blocks:
            raise UserError(f"highlight: {r!r} is not a block or a block's port of the diagram")
        blocks.add(b)
    wires = {(a, b) for a, b in zip(refs, refs[1:]) if flat.drivers.get(b) == a}
    return blocks, wires


def _schedule_positions(flat: FlatDiagram) -> tuple[dict[str, int] | None, set[tuple[str, str]]]:
    """(block -> its place in ``flat.schedule()``, the wires left out to get one): with algebraic loops, the
    schedule of the diagram without their wires. (None, ...) when there is no schedule (a block whose outputs
    differ in feedthrough inside a loop)."""
    work, dropped = flat, set()
    for _ in range(len(flat.drivers) + 1):        # every round drops at least one wire
        try:
            return {b: i for i, b in enumerate(work.schedule())}, dropped
        except DiagramError:
            pass
        cycle = work.find_algebraic_loop()
        if not cycle:
            break
        on_cycle = {(s, d) for s, d in zip(cycle, cycle[1:]) if work.drivers.get(d) == s}
        dropped |= on_cycle
        work = copy.copy(work)
        work.drivers = {d: s for d, s in work.drivers.items() if (s, d) not in on_cycle}
    return None, dropped


def _cycles(flat: FlatDiagram) -> dict[str, int]:
    """Block -> the number of its strongly connected component in the graph of wires (Tarjan, with an explicit
    stack: a chain of 100,000 blocks is deeper than Python's recursion limit)."""
    succ: dict[str, list[str]] = {b: [] for b in flat.blocks}
    for dst, src in flat.drivers.items():
        succ[src.rpartition(".")[0]].append(dst.rpartition(".")[0])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    component: dict[str, int] = {}
    stack: list[str] = []
    count = 0
    for root in succ:
        if root in index:
            continue
        work = [(root, iter(succ[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    work.append((w, iter(succ[w])))
                elif w not in component:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                while True:
                    w = stack.pop()
                    component[w] = count
                    if w == v:
                        break
                count += 1
    return component


_LOOP_CHECK_LOCK = threading.Lock()


@contextmanager
def _loop_check_off():
    """``FlatDiagram.find_algebraic_loop`` answers None on this thread (other threads see the real one)."""
    with _LOOP_CHECK_LOCK:
        original = FlatDiagram.find_algebraic_loop
        me = threading.get_ident()

        def find(self):
            return None if threading.get_ident() == me else original(self)
        FlatDiagram.find_algebraic_loop = find
        try:
            yield
        finally:
            FlatDiagram.find_algebraic_loop = original
