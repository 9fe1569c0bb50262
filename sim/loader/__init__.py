"""YAML diagram files -> :class:`sim.diagram.Diagram`, with errors that name file:line:col and the key path.

    d = load("diagrams/pid_step.yaml", overrides=["blocks.pid.kp=3", "duration=5"])

Loading never runs code from the file. It is split by concern:

- :mod:`.yamlsource`: YAML text -> data plus the line:col of every key path (safe loader, YAML 1.2 numbers);
- :mod:`.overrides`: ``--set KEY.PATH=VALUE`` applied to the data;
- :mod:`.expressions`: ``$name`` / ``${expression}`` substitution by a small arithmetic evaluator over numbers and
  parameter names (``+ - * / // % **``, parentheses, ``min max abs sqrt sin cos tan radians degrees pi inf``),
  not by ``eval``;
- :mod:`.fileformat`: the file model (pydantic; its field descriptions are the format's reference), its located
  error messages and the JSON Schema (``graspsim schema``);
- :mod:`.building`: the validated data -> blocks from the registry (``sim.registry``), subsystems, wires; each
  leaf block is also compiled once at its sample time on a copy, so a value that fails only there is located;
- :mod:`.usage`: nothing silently ignored: a ``params`` entry that nothing uses, and a ``--set`` that changes
  nothing, are errors (the rule of "used" is that module's docstring).

Every error is one ``sim.errors.UserError`` whose text is one line (control characters quoted from the file are
escaped); names, titles and paths in the file may not hold control characters (a NUL cannot reach a file name).
"""

from __future__ import annotations

from pathlib import Path

from ..diagram import Diagram
from .building import build
from .expressions import evaluate, substitute
from .fileformat import RESERVED_BLOCK_KEYS, DiagramFile, SubsystemSpec, schema
from .includes import compose
from .overrides import apply_overrides
from .yamlsource import Source, parse_yaml, read_yaml


def load(path, overrides=None) -> Diagram:
    """Read a diagram file, apply ``--set`` overrides, and build and check the diagram."""
    src = read_yaml(path)
    return build(src, overrides, base_dir=Path(path).parent)


def loads(text: str, overrides=None, name: str = "<string>", base_dir=".") -> Diagram:
    """Build a diagram from YAML text (for tests and notebooks)."""
    return build(parse_yaml(text, name), overrides, base_dir=Path(base_dir))


__all__ = ["load", "loads", "build", "compose", "schema", "read_yaml", "parse_yaml", "apply_overrides", "evaluate",
           "substitute", "Source", "DiagramFile", "SubsystemSpec", "RESERVED_BLOCK_KEYS"]
