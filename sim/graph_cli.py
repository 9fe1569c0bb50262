"""Command ``graspsim graph``: a diagram file drawn with Graphviz (the drawing itself is :mod:`sim.graph`).

Exit codes: 0 the drawing (or, without Graphviz's dot program, its DOT source) was written, also for a diagram with
an algebraic loop (one warning line on stderr); 2 bad input (one line on stderr).
"""

from __future__ import annotations

import sys
from pathlib import Path

from .errors import UserError


def add_graph(commands):
    p = commands.add_parser(
        "graph", help="draw a diagram file's blocks and wires with Graphviz (SVG, PNG or DOT)",
        description="Draw a diagram file with Graphviz: blocks with their ports, type and rate; subsystems as "
                    "clusters; feedback wires dashed blue; an algebraic loop red (drawn anyway, with the "
                    "loop's one-line message as a warning). Without Graphviz's dot program the DOT source is "
                    "written instead (FILE.dot beside the requested FILE), with a hint how to install it. "
                    "See docs/guide/graph.md.")
    p.add_argument("diagram", help="diagram YAML file")
    p.add_argument("--out", metavar="FILE",
                   help="FILE.svg, FILE.png or FILE.dot (DOT source, no Graphviz needed); '-' writes the DOT "
                        "source to stdout (default: <diagram file name>.svg in the current folder, e.g. "
                        "stable_grasp.svg)")
    p.add_argument("--depth", metavar="N",
                   help="draw subsystems as clusters down to N levels; deeper ones are one box each (0: every "
                        "top-level subsystem one box; default: all levels)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the file, e.g. blocks.pid.kp=3 (repeatable)")
    return p


def cmd_graph(args) -> int:
    from . import graph
    depth = _depth(args.depth)
    out = args.out if args.out is not None else Path(args.diagram).stem + ".svg"
    if out != "-":
        graph.output_format(out)                 # a bad suffix fails before the file is read
    diagram, loop = graph.load_drawable(args.diagram, args.set)
    if loop:
        print(f"graspsim: warning: {loop}", file=sys.stderr)
    dot = graph.to_dot(diagram, depth=depth)
    if out == "-":
        sys.stdout.write(dot)
        return 0
    try:
        written = graph.render(dot, out)
    except graph.DotNotFound as e:
        written = graph.render(dot, Path(out).with_suffix(".dot"))
        print(f"graspsim: warning: {e}; wrote its DOT source {written} instead", file=sys.stderr)
    print(f"wrote {written}")
    return 0


def _depth(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise UserError(f"expected a whole number of levels >= 0, got {text!r}", "--depth")
    return value
